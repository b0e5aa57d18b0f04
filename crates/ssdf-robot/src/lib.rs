//! # ssdf-robot
//!
//! The robot model of ssdf: everything the rest of the pipeline needs to know about the robot's
//! body and kinematics.
//!
//! * [`RobotModel`] — an immutable, `Sync` kinematic tree with a *planning group* (the ordered
//!   active joints; every other joint is held at a fixed value), per-link collision geometry and
//!   the *distance links* (the paper's K links whose distances the stochastic SDF models, §IV-A).
//! * Loading: [`RobotModel::from_urdf_file`] (any URDF; meshes as their convex hull) and
//!   [`RobotModel::fetch`] (the built-in Fetch, no files needed).
//! * [`RobotModel::fk`] — forward kinematics into a reusable [`LinkPoses`] buffer (no allocation).
//! * [`RobotModel::jacobian`] — the 6 × n geometric Jacobian of a point on a link.
//! * [`RobotModel::signed_distance`] / [`RobotModel::signed_distances`] — the exact signed distance
//!   from world points to link geometry (negative inside), the ground truth the paper computed
//!   with PyBullet (§V-A).
//! * [`RobotModel::self_collision`] and joint-limit checks, seeded configuration sampling.
//!
//! All quantities are `f64`, metres and radians; frames are named in identifiers
//! (`world_from_link`, `point_in_world`). "World" is the robot's root (base) frame.

pub mod clearance;
mod error;
pub mod fetch;
mod geometry;
mod model;
mod stl;
mod urdf;

pub use clearance::ClearanceField;
pub use error::RobotError;
pub use geometry::{CollisionShape, ConvexHull, Geometry};
pub use model::{
    unit_axis, Joint, JointKind, JointLimits, JointSummary, Link, LinkPoses, LinkSummary, RobotModel, RobotSummary,
    SelfCollisionReport, MAX_CONTINUOUS_RAD,
};
pub use urdf::UrdfOptions;

/// Re-export of the math types used in the public API.
pub use nalgebra::{Isometry3, Matrix6xX, Point3, Translation3, UnitQuaternion, Vector3};
