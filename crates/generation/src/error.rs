//! The crate's error type.

/// Everything that can go wrong loading a model bundle or generating.
#[derive(Debug, thiserror::Error)]
pub enum GenerationError {
    /// A web model manifest is malformed, of another format or incomplete.
    #[error("manifest.json: {0}")]
    Manifest(String),
    /// A file of a model bundle is damaged, malformed or missing.
    #[error("{file}: {reason}")]
    File { file: String, reason: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A request's value is missing, not used by its task, or out of range.
    #[error("{what}: {message}")]
    Input { what: &'static str, message: String },
    /// The generation was stopped before its last step.
    #[error("cancelled after step {step} of {steps}")]
    Cancelled { step: usize, steps: usize },
    #[error(transparent)]
    Model(#[from] mft::MftError),
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("motion: {0}")]
    Motion(#[from] motion::MotionError),
    #[error("hint: {0}")]
    Mask(#[from] data::masks::MaskError),
}

impl GenerationError {
    pub fn input(what: &'static str, message: impl Into<String>) -> Self {
        GenerationError::Input { what, message: message.into() }
    }
    pub fn file(file: impl Into<String>, reason: impl Into<String>) -> Self {
        GenerationError::File { file: file.into(), reason: reason.into() }
    }
}

pub type Result<T> = std::result::Result<T, GenerationError>;
