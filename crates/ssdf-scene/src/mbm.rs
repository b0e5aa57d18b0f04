//! MotionBenchMaker / MoveIt files: `sceneNNNN.yaml` (PlanningScene) and `requestNNNN.yaml`
//! (MotionPlanRequest). Keys may come in any order; unknown keys are ignored.

use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;
use ssdf_robot::RobotModel;

use crate::error::{field_err, SceneError};
use crate::primitives::{Obstacle, Pose, Primitive};

#[derive(Deserialize)]
struct SceneFile {
    world: World,
}

#[derive(Deserialize)]
struct World {
    #[serde(default)]
    collision_objects: Vec<CollisionObject>,
}

#[derive(Deserialize)]
struct CollisionObject {
    id: String,
    #[serde(default)]
    primitives: Vec<SolidPrimitive>,
    #[serde(default)]
    primitive_poses: Vec<YamlPose>,
    #[serde(default)]
    pose: Option<YamlPose>,
    #[serde(default)]
    header: Option<Header>,
    /// Meshes are not imported: an object that has any is refused, never dropped.
    #[serde(default)]
    meshes: Vec<serde_yaml::Value>,
}

#[derive(Deserialize)]
struct Header {
    #[serde(default)]
    frame_id: String,
}

/// The frames an object's pose may be given in: the robot's base (the problem's frame).
const BASE_FRAMES: [&str; 3] = ["", "base_link", "/base_link"];

#[derive(Deserialize)]
struct SolidPrimitive {
    #[serde(rename = "type")]
    kind: String,
    dimensions: Vec<f64>,
}

#[derive(Deserialize, Clone, Copy)]
struct YamlPose {
    position: [f64; 3],
    orientation: [f64; 4],
}

/// Reads the collision objects of a MoveIt PlanningScene YAML file (box, cylinder, sphere
/// primitives; several primitives per object become `id`, `id#1`, ...).
pub fn read_scene(path: &Path) -> Result<Vec<Obstacle>, SceneError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: p.clone(), source })?;
    let scene: SceneFile =
        serde_yaml::from_str(&text).map_err(|e| SceneError::Parse { path: p.clone(), message: e.to_string() })?;
    let mut out = Vec::new();
    for o in scene.world.collision_objects {
        let ctx = format!("{p}: object '{}'", o.id);
        if !o.meshes.is_empty() {
            return Err(field_err(
                &ctx,
                "meshes",
                format!(
                    "{} mesh(es): meshes are not imported (primitives only); replace them by primitives",
                    o.meshes.len()
                ),
            ));
        }
        if let Some(h) = &o.header {
            if !BASE_FRAMES.contains(&h.frame_id.as_str()) {
                return Err(field_err(
                    &ctx,
                    "header.frame_id",
                    format!("'{}': only poses in the robot's base frame (base_link) are imported", h.frame_id),
                ));
            }
        }
        if o.primitives.len() != o.primitive_poses.len() {
            return Err(field_err(
                &format!("{p}: object '{}'", o.id),
                "primitive_poses",
                format!("{} primitives but {} poses", o.primitives.len(), o.primitive_poses.len()),
            ));
        }
        let object_pose = o.pose.map(|yp| Pose { position: yp.position, orientation_xyzw: yp.orientation }.isometry());
        for (i, (prim, yp)) in o.primitives.iter().zip(&o.primitive_poses).enumerate() {
            let ctx = format!("{p}: object '{}'", o.id);
            let d = &prim.dimensions;
            let need = |n: usize| {
                if d.len() < n {
                    Err(field_err(&ctx, "dimensions", format!("{} needs {n} values, got {}", prim.kind, d.len())))
                } else {
                    Ok(())
                }
            };
            let shape = match prim.kind.to_ascii_lowercase().as_str() {
                "box" => {
                    need(3)?;
                    Primitive::Box { size_m: [d[0], d[1], d[2]] }
                }
                "cylinder" => {
                    need(2)?;
                    Primitive::Cylinder { height_m: d[0], radius_m: d[1] }
                }
                "sphere" => {
                    need(1)?;
                    Primitive::Sphere { radius_m: d[0] }
                }
                other => {
                    return Err(field_err(
                        &ctx,
                        "type",
                        format!("unsupported primitive '{other}' (box, cylinder, sphere)"),
                    ))
                }
            };
            let mut pose = Pose { position: yp.position, orientation_xyzw: yp.orientation };
            if let Some(op) = object_pose {
                pose = Pose::from_isometry(&(op * pose.isometry()));
            }
            let ob = Obstacle { name: if i == 0 { o.id.clone() } else { format!("{}#{i}", o.id) }, shape, pose };
            ob.validate(&p)?;
            out.push(ob);
        }
    }
    Ok(out)
}

#[derive(Deserialize)]
struct RequestFile {
    start_state: StartState,
    #[serde(default)]
    goal_constraints: Vec<GoalConstraint>,
}

#[derive(Deserialize)]
struct StartState {
    joint_state: JointState,
}

#[derive(Deserialize)]
struct JointState {
    name: Vec<String>,
    position: Vec<f64>,
}

#[derive(Deserialize)]
struct GoalConstraint {
    #[serde(default)]
    joint_constraints: Vec<JointConstraint>,
}

#[derive(Deserialize)]
struct JointConstraint {
    joint_name: String,
    position: f64,
}

/// Reads a MotionPlanRequest: (start, goal) in the robot's planning-group order, by joint name.
/// Start-state joints the model lacks are ignored; goal constraints must name known joints;
/// every group joint must be present in both.
pub fn read_request(path: &Path, robot: &RobotModel) -> Result<(Vec<f64>, Vec<f64>), SceneError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: p.clone(), source })?;
    let req: RequestFile =
        serde_yaml::from_str(&text).map_err(|e| SceneError::Parse { path: p.clone(), message: e.to_string() })?;
    let js = &req.start_state.joint_state;
    if js.name.len() != js.position.len() {
        return Err(field_err(
            &p,
            "start_state.joint_state",
            format!("{} names but {} positions", js.name.len(), js.position.len()),
        ));
    }
    let known: Vec<String> = robot.joints().iter().map(|j| j.name.clone()).collect();
    let check_name = |n: &str, field: &str| -> Result<(), SceneError> {
        if known.iter().any(|k| k == n) {
            Ok(())
        } else {
            Err(field_err(&p, field, format!("unknown joint '{n}' for robot '{}'", robot.name())))
        }
    };
    // The start state lists every joint of the real robot (wheels, bellows, ...): names the
    // model does not have are ignored here; a missing group joint is an error below.
    let mut start_map = HashMap::new();
    for (n, v) in js.name.iter().zip(&js.position) {
        start_map.insert(n.as_str(), *v);
    }
    let goal = req.goal_constraints.first().ok_or_else(|| field_err(&p, "goal_constraints", "is empty"))?;
    let mut goal_map = HashMap::new();
    for c in &goal.joint_constraints {
        check_name(&c.joint_name, "goal_constraints[0].joint_constraints.joint_name")?;
        goal_map.insert(c.joint_name.as_str(), c.position);
    }
    let group = robot.group_joint_names();
    let pick = |m: &HashMap<&str, f64>, field: &str| -> Result<Vec<f64>, SceneError> {
        group
            .iter()
            .map(|j| m.get(j).copied().ok_or_else(|| field_err(&p, field, format!("no value for group joint '{j}'"))))
            .collect()
    };
    Ok((pick(&start_map, "start_state")?, pick(&goal_map, "goal_constraints[0]")?))
}
