//! The crate's error type.

use thiserror::Error;

/// Everything that can go wrong in the MFT crate.
#[derive(Debug, Error)]
pub enum MftError {
    /// A tensor operation failed inside candle.
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    /// An input tensor has the wrong rank, size or dtype.
    #[error("input `{what}`: expected {expected}, got {got}")]
    Shape { what: &'static str, expected: String, got: String },
    /// An input value is out of its allowed range.
    #[error("input `{what}`: {message}")]
    Input { what: &'static str, message: String },
    /// A configuration is invalid or unknown.
    #[error("config: {0}")]
    Config(String),
    /// A checkpoint's tensor is missing, truncated, of the wrong shape/dtype, or unexpected.
    #[error("checkpoint tensor `{tensor}`: {reason}")]
    CheckpointTensor { tensor: String, reason: String },
    /// A checkpoint file is unreadable or malformed as a whole.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: String, reason: String },
    /// A checkpoint's config differs from the one the caller expects.
    #[error("checkpoint config does not match: field `{field}` is {found} in the checkpoint, expected {expected}")]
    ConfigMismatch { field: String, found: String, expected: String },
    /// File system error.
    #[error("i/o error on {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Sampling was stopped by the progress callback.
    #[error("sampling cancelled before step {step} of {steps}")]
    Cancelled { step: usize, steps: usize },
}

/// Result with [`MftError`].
pub type Result<T> = std::result::Result<T, MftError>;
