//! The crate's error type.

/// Errors from bad input: settings, files, shapes.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A settings value is invalid.
    #[error("invalid setting {field}: {message}")]
    Settings {
        /// The field.
        field: &'static str,
        /// The problem.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file is not in the expected format (truncated, corrupt, wrong version).
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// The problem.
        message: String,
    },
    /// The robot model rejected something.
    #[error(transparent)]
    Robot(#[from] ssdf_robot::RobotError),
}
