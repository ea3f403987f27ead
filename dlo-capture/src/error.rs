use std::path::PathBuf;

/// Why a capture folder or spline file could not be read or written. Every variant names the
/// file, and the field where one is at fault.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The file could not be opened, read or written.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said (in the message, not as a `source`, so that an error chain does not
        /// print it twice).
        error: std::io::Error,
    },
    /// The JSON does not parse or a field has the wrong type.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's message (names the field and line).
        message: String,
    },
    /// A field holds an invalid value.
    #[error("{path}: field `{field}`: {reason}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `frames[2].world_from_camera.rotation_xyzw`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file's format version is not one this program reads.
    #[error("{path}: field `version`: is {found}, this program reads version {supported}")]
    Version {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: u64,
        /// The version supported.
        supported: u64,
    },
    /// An image or mask could not be decoded, or has the wrong size.
    #[error("{path}: {reason}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A `.npy` array could not be decoded, or has the wrong dtype or shape.
    #[error("{path}: {reason}")]
    Npy {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl CaptureError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            error: source,
        }
    }

    pub(crate) fn field(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Self::Field {
            path: path.into(),
            field: field.into(),
            reason: reason.into(),
        }
    }
}
