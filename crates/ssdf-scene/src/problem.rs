//! The problem file: one JSON document a user can read and edit (format `ssdf-problem`, version 1).
//!
//! Everything is in the robot's base frame. The planner sees only `noise_free` obstacles and the
//! `sensed_spheres` (observed centres, radii, the sensing model); `true_geometry` (the sensed
//! objects' real shapes) is kept for evaluation.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ssdf_robot::{RobotModel, UrdfOptions};

use crate::error::{field_err, SceneError};
use crate::primitives::{Obstacle, Pose};

/// Which robot a problem is for.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RobotSpec {
    /// A built-in model (`fetch`).
    Builtin {
        /// Model name.
        name: String,
    },
    /// A URDF file with an optional package root and planning group.
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// Package root for `package://` meshes.
        #[serde(default)]
        package_root: Option<PathBuf>,
        /// Planning group joint names (default: all non-fixed joints).
        #[serde(default)]
        group: Option<Vec<String>>,
    },
}

impl std::fmt::Display for RobotSpec {
    /// `built-in fetch`, or `URDF FILE` (with its package root and group where given).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RobotSpec::Builtin { name } => write!(f, "built-in {name}"),
            RobotSpec::Urdf { path, package_root, group } => {
                write!(f, "URDF {}", path.display())?;
                if let Some(r) = package_root {
                    write!(f, " (package root {})", r.display())?;
                }
                if let Some(g) = group {
                    write!(f, " (group {})", g.join(", "))?;
                }
                Ok(())
            }
        }
    }
}

impl RobotSpec {
    /// The built-in Fetch.
    pub fn fetch() -> Self {
        RobotSpec::Builtin { name: "fetch".into() }
    }

    /// Builds the robot model.
    pub fn load(&self) -> Result<RobotModel, SceneError> {
        match self {
            RobotSpec::Builtin { name } if name == "fetch" => Ok(RobotModel::fetch()),
            RobotSpec::Builtin { name } => {
                Err(field_err("problem", "robot.name", format!("unknown built-in robot '{name}' (known: fetch)")))
            }
            RobotSpec::Urdf { path, package_root, group } => {
                let m = RobotModel::from_urdf_file(path, &UrdfOptions { package_root: package_root.clone() })?;
                Ok(match group {
                    Some(g) => m.with_group(g)?,
                    None => m,
                })
            }
        }
    }
}

/// Largest sensing σ a problem may hold (m): beyond it no sensed sphere says where anything is.
pub const MAX_SIGMA_M: f64 = 1.0;
/// Largest sensed-sphere radius a problem may hold (m).
pub const MAX_SPHERE_RADIUS_M: f64 = 10.0;
/// Largest |coordinate| of a sensed centre (m, base frame). Far spheres are fine (the collision
/// grid stays bounded); this only keeps the arithmetic meaningful.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// How the sensed spheres' centres are observed.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SensingModel {
    /// Each centre is observed as true centre + N(0, σ²I₃) (the paper: σ = 0.02 m).
    Isotropic {
        /// σ (m).
        sigma_m: f64,
    },
}

impl SensingModel {
    /// The per-axis standard deviation (m).
    pub fn sigma_m(&self) -> f64 {
        match *self {
            SensingModel::Isotropic { sigma_m } => sigma_m,
        }
    }
}

/// One sensed sphere as the planner sees it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SensedSphere {
    /// Observed centre (m, base frame).
    pub centre: [f64; 3],
    /// Radius (m).
    pub radius_m: f64,
    /// The object it was sensed on (for display; unknown to a real sensor).
    #[serde(default)]
    pub object: String,
}

/// The IK target of the goal.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GoalPose {
    /// Tip (tool) link name.
    pub link: String,
    /// Target pose of the link (base frame).
    pub pose: Pose,
    /// The tool's approach direction in the link's frame: the planner's straight approach moves
    /// the tip along it onto the goal. Absent: the robot's own (+x for the built-in Fetch, +z
    /// for a URDF robot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub approach_axis: Option<[f64; 3]>,
}

/// A planning problem.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Problem {
    /// Always `ssdf-problem`.
    pub format: String,
    /// Format version (1).
    pub version: u32,
    /// Name.
    pub name: String,
    /// Where it came from (generator seed, MotionBenchMaker files).
    pub source: String,
    /// The robot.
    pub robot: RobotSpec,
    /// Pose of the robot base in the scene's nominal (table) frame; informational.
    pub world_from_base: Pose,
    /// Obstacles known exactly (the table).
    pub noise_free: Vec<Obstacle>,
    /// The sensing model of the sensed spheres.
    pub sensing: SensingModel,
    /// Sensed spheres (observed).
    pub sensed_spheres: Vec<SensedSphere>,
    /// The sensed objects' true shapes (evaluation only; the planner never reads them).
    pub true_geometry: Vec<Obstacle>,
    /// Start configuration (planning-group order).
    pub start: Vec<f64>,
    /// Goal configuration.
    pub goal: Vec<f64>,
    /// Goal pose of the IK tip link, if known.
    #[serde(default)]
    pub goal_pose: Option<GoalPose>,
}

impl Problem {
    /// Structural checks that need no robot: finiteness, positive sizes and σ.
    pub fn validate(&self, context: &str) -> Result<(), SceneError> {
        if self.format != "ssdf-problem" {
            return Err(field_err(context, "format", format!("'{}' is not 'ssdf-problem'", self.format)));
        }
        if self.version != 1 {
            return Err(field_err(context, "version", format!("{} is not supported (1 is)", self.version)));
        }
        self.world_from_base.validate(&format!("{context}: world_from_base"))?;
        for o in self.noise_free.iter().chain(&self.true_geometry) {
            o.validate(context)?;
        }
        let s = self.sensing.sigma_m();
        if !(s.is_finite() && (0.0..=MAX_SIGMA_M).contains(&s)) {
            return Err(field_err(context, "sensing.sigma_m", format!("must be in [0, {MAX_SIGMA_M}] m, got {s}")));
        }
        for (i, sp) in self.sensed_spheres.iter().enumerate() {
            if !sp.centre.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE_M) {
                return Err(field_err(
                    context,
                    &format!("sensed_spheres[{i}].centre"),
                    format!("must be finite and within ±{MAX_COORDINATE_M:e} m of the base"),
                ));
            }
            if !(sp.radius_m.is_finite() && sp.radius_m > 0.0 && sp.radius_m <= MAX_SPHERE_RADIUS_M) {
                return Err(field_err(
                    context,
                    &format!("sensed_spheres[{i}].radius_m"),
                    format!("must be in (0, {MAX_SPHERE_RADIUS_M}] m, got {}", sp.radius_m),
                ));
            }
        }
        for (name, q) in [("start", &self.start), ("goal", &self.goal)] {
            if let Some(v) = q.iter().find(|v| !v.is_finite()) {
                return Err(field_err(context, name, format!("value {v} is not finite")));
            }
        }
        if let Some(g) = &self.goal_pose {
            g.pose.validate(&format!("{context}: goal_pose"))?;
            if let Some(a) = g.approach_axis {
                if ssdf_robot::unit_axis(a).is_none() {
                    return Err(field_err(
                        context,
                        "goal_pose.approach_axis",
                        format!("{a:?} must be a non-zero finite vector"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks start/goal against the robot (count, limits) and the goal link's existence.
    pub fn validate_for(&self, robot: &RobotModel, context: &str) -> Result<(), SceneError> {
        self.validate(context)?;
        for (name, q) in [("start", &self.start), ("goal", &self.goal)] {
            robot.check_configuration(q).map_err(|e| field_err(context, name, e.to_string()))?;
        }
        if let Some(g) = &self.goal_pose {
            robot.link_index(&g.link).map_err(|e| field_err(context, "goal_pose.link", e.to_string()))?;
        }
        Ok(())
    }

    /// Sensed spheres as (centre, radius) pairs.
    pub fn sphere_list(&self) -> Vec<([f64; 3], f64)> {
        self.sensed_spheres.iter().map(|s| (s.centre, s.radius_m)).collect()
    }

    /// Reads and validates a problem file. A relative URDF path or package root in it is
    /// relative to the file's folder (not to the working directory).
    pub fn read(path: &Path) -> Result<Self, SceneError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { path: p.clone(), source })?;
        let mut prob: Problem =
            serde_json::from_str(&text).map_err(|e| SceneError::Parse { path: p.clone(), message: e.to_string() })?;
        prob.validate(&p)?;
        if let RobotSpec::Urdf { path: urdf, package_root, .. } = &mut prob.robot {
            let dir = path.parent().unwrap_or(Path::new(""));
            for f in std::iter::once(urdf).chain(package_root.as_mut()) {
                if f.is_relative() {
                    *f = dir.join(&*f);
                }
            }
        }
        Ok(prob)
    }

    /// Writes the problem as pretty JSON (atomically).
    pub fn write(&self, path: &Path) -> Result<(), SceneError> {
        let p = path.display().to_string();
        let text = serde_json::to_string_pretty(self).expect("problem serialises");
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, text).map_err(|source| SceneError::Io { path: p.clone(), source })?;
        std::fs::rename(&tmp, path).map_err(|source| SceneError::Io { path: p, source })
    }
}
