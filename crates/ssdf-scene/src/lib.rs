//! # ssdf-scene
//!
//! The world the robot plans in (§V-B): obstacles (noise-free ones such as the table, and sensed
//! ones seen only through noisy spheres), the sensing model, problems and their files, the
//! MotionBenchMaker loader, point clouds, collision checking, IK and the tabletop generator.

pub mod cloud;
pub mod collision;
pub mod covering;
mod error;
pub mod generator;
pub mod ik;
pub mod mbm;
pub mod primitives;
pub mod problem;

pub use cloud::{
    parse_cloud, read_cloud, sample_cloud, sense_cloud, write_ply, Cloud, CloudFormat, CloudSettings, CloudStats,
};
pub use collision::{densify, segment_steps, CollisionWorld, Contact, MOTION_RESOLUTION};
pub use covering::{cover, Covering, CoveringSettings};
pub use error::SceneError;
pub use generator::{
    from_mbm, generate, least_risky_goal, link_clearance, nominal_scene, sense, state_risk_estimate,
    state_sphere_risks, GenerateOutcome, GeneratorSettings, GoalChoice, GoalSearch, StartKind,
};
pub use ik::{nearest_equivalent, solve_ik, IkOutcome, IkSettings, IkStatus};
pub use primitives::{Obstacle, Pose, Primitive};
pub use problem::{GoalPose, Problem, RobotSpec, SensedSphere, SensingModel};
