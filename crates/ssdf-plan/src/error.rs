//! The planning crate's error type: only bad input (settings) is an error; planning outcomes
//! are statuses.

/// Bad planner input.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A settings field is out of range.
    #[error("setting {field}: {message}")]
    Settings {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The distance model cannot plan this robot or problem (wrong robot, joints, links or σ,
    /// an inaccurate network), or it returned an error while planning.
    #[error("distance model: {0}")]
    Model(String),
    /// The problem does not fit the robot (joint counts, values out of range, no tip link).
    #[error("problem: {0}")]
    Problem(String),
    /// A kinematics call failed.
    #[error(transparent)]
    Robot(#[from] ssdf_robot::RobotError),
}

impl From<ssdf_model::ModelError> for PlanError {
    fn from(e: ssdf_model::ModelError) -> Self {
        PlanError::Model(e.to_string())
    }
}

impl From<ssdf_scene::SceneError> for PlanError {
    fn from(e: ssdf_scene::SceneError) -> Self {
        PlanError::Problem(e.to_string())
    }
}

pub(crate) fn check(ok: bool, field: &'static str, message: impl FnOnce() -> String) -> Result<(), PlanError> {
    if ok {
        Ok(())
    } else {
        Err(PlanError::Settings { field, message: message() })
    }
}
