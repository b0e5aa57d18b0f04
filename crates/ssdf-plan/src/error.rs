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
}

pub(crate) fn check(ok: bool, field: &'static str, message: impl FnOnce() -> String) -> Result<(), PlanError> {
    if ok {
        Ok(())
    } else {
        Err(PlanError::Settings { field, message: message() })
    }
}
