//! The built-in Fetch robot (no files needed).
//!
//! Kinematics: `fetch_description/robots/fetch.urdf` (ZebraDevs/fetch_ros), as tabulated in the
//! project's reference notes (`shared/reference/fetch.md`). Collision geometry: the 111-sphere
//! model of KavrakiLab/vamp (`resources/fetch/fetch_spherized.urdf`, Apache-2.0), with the head
//! fixed at 0 and the fingers fixed open (0.05 m each), as in that model. The planning group is
//! MoveIt's `arm_with_torso` (8 joints), the IK tip `wrist_roll_link`, and the distance links the
//! paper's K = 11 end-effector-chain links (§V).

use nalgebra::{Point3, Vector3};

use crate::geometry::{CollisionShape, Geometry};
use crate::model::{JointKind, JointLimits, JointSpec, RobotModel};
use crate::urdf::pose;

/// MoveIt's `arm_with_torso` planning group, in order.
pub const FETCH_ARM_WITH_TORSO: [&str; 8] = [
    "torso_lift_joint",
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
];

/// The paper's K = 11 distance links (the end-effector chain, torso and fingers included).
pub const FETCH_DISTANCE_LINKS: [&str; 11] = [
    "torso_lift_link",
    "shoulder_pan_link",
    "shoulder_lift_link",
    "upperarm_roll_link",
    "elbow_flex_link",
    "forearm_roll_link",
    "wrist_flex_link",
    "wrist_roll_link",
    "gripper_link",
    "l_gripper_finger_link",
    "r_gripper_finger_link",
];

/// MotionBenchMaker's tuck configuration (the table_pick start), `arm_with_torso` order.
pub const FETCH_TUCK: [f64; 8] = [0.1, 1.32, 1.4, -0.2, 1.72, 0.0, 1.66, 0.0];

type JointRow =
    (&'static str, JointKind, &'static str, &'static str, [f64; 3], [f64; 3], [f64; 3], Option<(f64, f64)>, f64);

/// (name, kind, parent, child, origin xyz, origin rpy, axis, limits, velocity).
const JOINTS: [JointRow; 14] = [
    (
        "torso_lift_joint",
        JointKind::Prismatic,
        "base_link",
        "torso_lift_link",
        [-0.086875, 0.0, 0.37743],
        [-6.123e-17, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        Some((0.0, 0.38615)),
        0.1,
    ),
    (
        "torso_lift_collision_2_joint",
        JointKind::Fixed,
        "torso_lift_link",
        "torso_lift_link_collision_2",
        [0.0; 3],
        [0.0; 3],
        [0.0, 0.0, 1.0],
        None,
        0.0,
    ),
    (
        "head_pan_joint",
        JointKind::Fixed,
        "torso_lift_link",
        "head_pan_link",
        [0.053125, 0.0, 0.603001417713939],
        [0.0; 3],
        [0.0, 0.0, 1.0],
        None,
        0.0,
    ),
    (
        "head_tilt_joint",
        JointKind::Fixed,
        "head_pan_link",
        "head_tilt_link",
        [0.14253, 0.0, 0.057999],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        None,
        0.0,
    ),
    (
        "shoulder_pan_joint",
        JointKind::Revolute,
        "torso_lift_link",
        "shoulder_pan_link",
        [0.119525, 0.0, 0.34858],
        [0.0; 3],
        [0.0, 0.0, 1.0],
        Some((-1.6056, 1.6056)),
        1.256,
    ),
    (
        "shoulder_lift_joint",
        JointKind::Revolute,
        "shoulder_pan_link",
        "shoulder_lift_link",
        [0.117, 0.0, 0.06],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        Some((-1.221, 1.518)),
        1.454,
    ),
    (
        "upperarm_roll_joint",
        JointKind::Continuous,
        "shoulder_lift_link",
        "upperarm_roll_link",
        [0.219, 0.0, 0.0],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        None,
        1.571,
    ),
    (
        "elbow_flex_joint",
        JointKind::Revolute,
        "upperarm_roll_link",
        "elbow_flex_link",
        [0.133, 0.0, 0.0],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        Some((-2.251, 2.251)),
        1.521,
    ),
    (
        "forearm_roll_joint",
        JointKind::Continuous,
        "elbow_flex_link",
        "forearm_roll_link",
        [0.197, 0.0, 0.0],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        None,
        1.571,
    ),
    (
        "wrist_flex_joint",
        JointKind::Revolute,
        "forearm_roll_link",
        "wrist_flex_link",
        [0.1245, 0.0, 0.0],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        Some((-2.16, 2.16)),
        2.268,
    ),
    (
        "wrist_roll_joint",
        JointKind::Continuous,
        "wrist_flex_link",
        "wrist_roll_link",
        [0.1385, 0.0, 0.0],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        None,
        2.268,
    ),
    (
        "gripper_axis",
        JointKind::Fixed,
        "wrist_roll_link",
        "gripper_link",
        [0.16645, 0.0, 0.0],
        [0.0; 3],
        [1.0, 0.0, 0.0],
        None,
        0.0,
    ),
    (
        "r_gripper_finger_joint",
        JointKind::Fixed,
        "gripper_link",
        "r_gripper_finger_link",
        [0.0, 0.065425, 0.0],
        [0.0; 3],
        [0.0, 1.0, 0.0],
        None,
        0.0,
    ),
    (
        "l_gripper_finger_joint",
        JointKind::Fixed,
        "gripper_link",
        "l_gripper_finger_link",
        [0.0, -0.065425, 0.0],
        [0.0; 3],
        [0.0, -1.0, 0.0],
        None,
        0.0,
    ),
];

const TORSO_FIXED_JOINT: JointRow = (
    "torso_fixed_joint",
    JointKind::Fixed,
    "base_link",
    "torso_fixed_link",
    [-0.086875, 0.0, 0.377425],
    [0.0; 3],
    [1.0, 0.0, 0.0],
    None,
    0.0,
);

/// Spheres per link: (x, y, z, r) in the link frame (m).
const SPHERES: [(&str, &[[f64; 4]]); 16] = [
    (
        "base_link",
        &[
            [-0.12, 0.0, 0.182, 0.24],
            [0.225, 0.0, 0.31, 0.066],
            [0.08, -0.06, 0.16, 0.22],
            [0.215, -0.07, 0.31, 0.066],
            [0.185, -0.135, 0.31, 0.066],
            [0.13, -0.185, 0.31, 0.066],
            [0.065, -0.2, 0.31, 0.066],
            [0.01, -0.2, 0.31, 0.066],
            [0.08, 0.06, 0.16, 0.22],
            [0.215, 0.07, 0.31, 0.066],
            [0.185, 0.135, 0.31, 0.066],
            [0.13, 0.185, 0.31, 0.066],
            [0.065, 0.2, 0.31, 0.066],
            [0.01, 0.2, 0.31, 0.066],
        ],
    ),
    (
        "torso_fixed_link",
        &[
            [-0.1, -0.07, 0.35, 0.12],
            [-0.1, 0.07, 0.35, 0.12],
            [-0.1, -0.07, 0.2, 0.12],
            [-0.1, 0.07, 0.2, 0.12],
            [-0.1, 0.07, 0.07, 0.12],
            [-0.1, -0.07, 0.07, 0.12],
        ],
    ),
    (
        "torso_lift_link",
        &[
            [-0.1, -0.05, 0.15, 0.15],
            [-0.1, 0.05, 0.15, 0.15],
            [-0.1, 0.05, 0.3, 0.15],
            [-0.1, 0.05, 0.45, 0.15],
            [-0.1, -0.05, 0.45, 0.15],
            [-0.1, -0.05, 0.3, 0.15],
        ],
    ),
    ("torso_lift_link_collision_2", &[[0.1, 0.0, 0.24, 0.07]]),
    (
        "head_pan_link",
        &[
            [0.0, 0.0, 0.06, 0.15],
            [0.145, 0.0, 0.058, 0.05],
            [0.145, -0.0425, 0.058, 0.05],
            [0.145, 0.0425, 0.058, 0.05],
            [0.145, 0.085, 0.058, 0.05],
            [0.145, -0.085, 0.058, 0.05],
            [0.0625, -0.115, 0.03, 0.03],
            [0.088, -0.115, 0.03, 0.03],
            [0.1135, -0.115, 0.03, 0.03],
            [0.139, -0.115, 0.03, 0.03],
            [0.0625, -0.115, 0.085, 0.03],
            [0.088, -0.115, 0.085, 0.03],
            [0.1135, -0.115, 0.085, 0.03],
            [0.139, -0.115, 0.085, 0.03],
            [0.16, -0.115, 0.075, 0.03],
            [0.168, -0.115, 0.0575, 0.03],
            [0.16, -0.115, 0.04, 0.03],
            [0.0625, 0.115, 0.03, 0.03],
            [0.088, 0.115, 0.03, 0.03],
            [0.1135, 0.115, 0.03, 0.03],
            [0.139, 0.115, 0.03, 0.03],
            [0.0625, 0.115, 0.085, 0.03],
            [0.088, 0.115, 0.085, 0.03],
            [0.1135, 0.115, 0.085, 0.03],
            [0.139, 0.115, 0.085, 0.03],
            [0.16, 0.115, 0.075, 0.03],
            [0.168, 0.115, 0.0575, 0.03],
            [0.16, 0.115, 0.04, 0.03],
        ],
    ),
    ("head_tilt_link", &[]),
    (
        "shoulder_pan_link",
        &[
            [0.0, 0.0, 0.0, 0.055],
            [0.025, -0.015, 0.035, 0.055],
            [0.05, -0.03, 0.06, 0.055],
            [0.12, -0.03, 0.06, 0.055],
        ],
    ),
    (
        "shoulder_lift_link",
        &[
            [0.025, 0.04, 0.025, 0.04],
            [-0.025, 0.04, -0.025, 0.04],
            [0.025, 0.04, -0.025, 0.04],
            [-0.025, 0.04, 0.025, 0.04],
            [0.08, 0.0, 0.0, 0.055],
            [0.11, 0.0, 0.0, 0.055],
            [0.14, 0.0, 0.0, 0.055],
        ],
    ),
    (
        "upperarm_roll_link",
        &[
            [-0.02, 0.0, 0.0, 0.055],
            [0.03, 0.0, 0.0, 0.055],
            [0.08, 0.0, 0.0, 0.055],
            [0.11, -0.045, 0.02, 0.03],
            [0.11, -0.045, -0.02, 0.03],
            [0.155, -0.045, 0.02, 0.03],
            [0.155, -0.045, -0.02, 0.03],
            [0.13, 0.0, 0.0, 0.055],
        ],
    ),
    (
        "elbow_flex_link",
        &[
            [0.02, 0.045, 0.02, 0.03],
            [0.02, 0.045, -0.02, 0.03],
            [-0.02, 0.045, 0.02, 0.03],
            [-0.02, 0.045, -0.02, 0.03],
            [0.08, 0.0, 0.0, 0.055],
            [0.14, 0.0, 0.0, 0.055],
        ],
    ),
    (
        "forearm_roll_link",
        &[
            [0.0, 0.0, 0.0, 0.055],
            [0.05, -0.06, 0.02, 0.03],
            [0.05, -0.06, -0.02, 0.03],
            [0.1, -0.06, 0.02, 0.03],
            [0.1, -0.06, -0.02, 0.03],
            [0.15, -0.06, 0.02, 0.03],
            [0.15, -0.06, -0.02, 0.03],
        ],
    ),
    (
        "wrist_flex_link",
        &[
            [0.0, 0.0, 0.0, 0.055],
            [0.06, 0.0, 0.0, 0.055],
            [0.02, 0.045, 0.02, 0.03],
            [0.02, 0.045, -0.02, 0.03],
            [-0.02, 0.045, 0.02, 0.03],
            [-0.02, 0.045, -0.02, 0.03],
        ],
    ),
    ("wrist_roll_link", &[[-0.03, 0.0, 0.0, 0.055], [0.0, 0.0, 0.0, 0.055]]),
    (
        "gripper_link",
        &[[-0.07, 0.02, 0.0, 0.05], [-0.07, -0.02, 0.0, 0.05], [-0.1, 0.02, 0.0, 0.05], [-0.1, -0.02, 0.0, 0.05]],
    ),
    (
        "r_gripper_finger_link",
        &[
            [0.017, -0.0085, -0.005, 0.012],
            [0.017, -0.0085, 0.005, 0.012],
            [0.0, -0.0085, -0.005, 0.012],
            [0.0, -0.0085, 0.005, 0.012],
            [-0.017, -0.0085, -0.005, 0.012],
            [-0.017, -0.0085, 0.005, 0.012],
        ],
    ),
    (
        "l_gripper_finger_link",
        &[
            [0.017, 0.0085, -0.005, 0.012],
            [0.017, 0.0085, 0.005, 0.012],
            [0.0, 0.0085, -0.005, 0.012],
            [0.0, 0.0085, 0.005, 0.012],
            [-0.017, 0.0085, -0.005, 0.012],
            [-0.017, 0.0085, 0.005, 0.012],
        ],
    ),
];

/// Self-collision pairs worth checking (all others are adjacent or can never touch), from the
/// reference notes on the spherized model.
fn self_collision_pairs() -> Vec<(&'static str, &'static str)> {
    let arm_far = [
        "elbow_flex_link",
        "forearm_roll_link",
        "wrist_flex_link",
        "wrist_roll_link",
        "gripper_link",
        "l_gripper_finger_link",
        "r_gripper_finger_link",
    ];
    let mut pairs = Vec::new();
    for body in ["base_link", "torso_fixed_link", "torso_lift_link", "head_pan_link"] {
        if body != "base_link" {
            pairs.push((body, "upperarm_roll_link"));
        }
        for l in arm_far {
            pairs.push((body, l));
        }
    }
    for l in ["upperarm_roll_link", "wrist_roll_link", "gripper_link", "l_gripper_finger_link", "r_gripper_finger_link"]
    {
        pairs.push(("shoulder_pan_link", l));
    }
    for l in ["gripper_link", "l_gripper_finger_link", "r_gripper_finger_link"] {
        pairs.push(("shoulder_lift_link", l));
    }
    pairs.push(("torso_lift_link_collision_2", "shoulder_lift_link"));
    pairs.push(("torso_lift_link_collision_2", "upperarm_roll_link"));
    for l in arm_far {
        pairs.push(("torso_lift_link_collision_2", l));
    }
    pairs
}

impl RobotModel {
    /// The built-in Fetch: real kinematics, the 111-sphere collision model, planning group
    /// `arm_with_torso`, tip `wrist_roll_link`, the paper's 11 distance links.
    pub fn fetch() -> Self {
        let links = SPHERES
            .iter()
            .map(|&(name, spheres)| {
                let shapes = spheres
                    .iter()
                    .map(|s| {
                        CollisionShape::new(
                            pose([s[0], s[1], s[2]], [0.0; 3]),
                            Geometry::Sphere { radius_m: s[3] },
                            name,
                        )
                        .expect("built-in spheres are valid")
                    })
                    .collect();
                (name.to_string(), shapes)
            })
            .collect();
        let joints = JOINTS
            .iter()
            .chain(std::iter::once(&TORSO_FIXED_JOINT))
            .map(|&(name, kind, parent, child, xyz, rpy, axis, limits, velocity)| JointSpec {
                name: name.into(),
                kind,
                parent: parent.into(),
                child: child.into(),
                parent_from_joint: pose(xyz, rpy),
                axis: Vector3::from(axis),
                limits: limits.map(|(lower, upper)| JointLimits { lower, upper }),
                velocity_limit: (velocity > 0.0).then_some(velocity),
            })
            .collect();
        RobotModel::assemble("fetch".into(), "built-in fetch", links, joints)
            .and_then(|m| m.with_group(&FETCH_ARM_WITH_TORSO))
            .and_then(|m| m.with_distance_links(&FETCH_DISTANCE_LINKS))
            .and_then(|m| m.with_self_collision_pairs(&self_collision_pairs()))
            .and_then(|m| m.with_tip_link("wrist_roll_link"))
            .and_then(|m| m.with_approach_axis([1.0, 0.0, 0.0]))
            .expect("the built-in Fetch model is valid")
    }

    /// Number of collision spheres of the built-in model's tables (111 for Fetch), for tests.
    pub fn sphere_count(&self) -> usize {
        self.links.iter().flat_map(|l| &l.shapes).filter(|s| matches!(s.geometry, Geometry::Sphere { .. })).count()
    }

    /// Sphere centres (world) and radii of every sphere shape of `link` at `poses`.
    pub fn link_spheres_in_world<'a>(
        &'a self,
        poses: &'a crate::LinkPoses,
        link: usize,
    ) -> impl Iterator<Item = (Point3<f64>, f64)> + 'a {
        let w = poses.world_from_link(link);
        self.links[link].shapes.iter().filter_map(move |s| match s.geometry {
            Geometry::Sphere { radius_m } => Some((w * s.link_from_shape * Point3::origin(), radius_m)),
            _ => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fetch_model_shape() {
        let m = RobotModel::fetch();
        assert_eq!(m.dof(), 8);
        assert_eq!(m.group_joint_names(), FETCH_ARM_WITH_TORSO.to_vec());
        assert_eq!(m.distance_links().len(), 11);
        assert_eq!(m.sphere_count(), 111);
    }
}
