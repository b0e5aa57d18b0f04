//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong when building or querying a robot model from user input.
///
/// Each variant names the input (file, joint, link, value) and the problem, so the message can be
/// shown to a user as is.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The URDF text is not valid URDF.
    #[error("malformed URDF {path}: {message}")]
    Urdf {
        /// The file (or `<string>`).
        path: String,
        /// What the parser said.
        message: String,
    },
    /// The kinematic structure is invalid (cycle, several roots, dangling link reference, ...).
    #[error("invalid kinematic tree in {source_name}: {message}")]
    Tree {
        /// The URDF file or model name.
        source_name: String,
        /// The problem.
        message: String,
    },
    /// A mesh could not be found or parsed.
    #[error("mesh {path}: {message}")]
    Mesh {
        /// The resolved mesh path (or the URDF filename string when it could not be resolved).
        path: String,
        /// The problem.
        message: String,
    },
    /// A number in the model is not finite or out of its domain (negative radius, lower > upper, ...).
    #[error("bad number in {context}: {message}")]
    BadNumber {
        /// Where the number is (e.g. `link 'x' collision 0 sphere radius`).
        context: String,
        /// The problem.
        message: String,
    },
    /// A joint name was not found.
    #[error("unknown joint '{name}' (known joints: {known})")]
    UnknownJoint {
        /// The name asked for.
        name: String,
        /// Comma-separated list of the known names.
        known: String,
    },
    /// A link name was not found.
    #[error("unknown link '{name}' (known links: {known})")]
    UnknownLink {
        /// The name asked for.
        name: String,
        /// Comma-separated list of the known names.
        known: String,
    },
    /// A configuration vector has the wrong length.
    #[error("configuration has {got} values but the planning group has {expected} joints ({joints})")]
    WrongDof {
        /// Values given.
        got: usize,
        /// Joints in the group.
        expected: usize,
        /// The group's joint names.
        joints: String,
    },
    /// A configuration value is NaN or infinite.
    #[error("configuration value {index} (joint '{joint}') is not a finite number: {value}")]
    NonFinite {
        /// Index in the configuration vector.
        index: usize,
        /// Joint name.
        joint: String,
        /// The value.
        value: f64,
    },
    /// A configuration value lies outside the joint's limits.
    #[error("joint '{joint}' value {value} is outside its limits [{lower}, {upper}]")]
    OutOfLimits {
        /// Joint name.
        joint: String,
        /// The value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A planning-group request is invalid (a fixed joint, a duplicate, an empty group).
    #[error("invalid planning group: {0}")]
    Group(String),
    /// A point is not finite.
    #[error("point {index} is not finite: [{x}, {y}, {z}]")]
    BadPoint {
        /// Index of the point.
        index: usize,
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    },
}
