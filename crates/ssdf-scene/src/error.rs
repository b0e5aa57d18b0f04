//! The crate's error type.

/// Bad input: files, fields, values.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file does not parse.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// Parser message (with line/column where known).
        message: String,
    },
    /// A field has an invalid value.
    #[error("{context}: field '{field}': {message}")]
    Field {
        /// Where (file and object).
        context: String,
        /// The field.
        field: String,
        /// The problem.
        message: String,
    },
    /// The robot model rejected something.
    #[error(transparent)]
    Robot(#[from] ssdf_robot::RobotError),
}

pub(crate) fn field_err(context: &str, field: &str, message: impl Into<String>) -> SceneError {
    SceneError::Field { context: context.to_string(), field: field.to_string(), message: message.into() }
}
