//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while building batches, training or checkpointing.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Mft(#[from] mft::MftError),
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Mask(#[from] data::masks::MaskError),
    #[error(transparent)]
    Curriculum(#[from] data::curriculum::CurriculumError),
    #[error(transparent)]
    Text(#[from] text::TextError),
    #[error(transparent)]
    Generation(#[from] generation::GenerationError),
    /// The training set cannot serve a task (no clips, no pairs of its kinds, no captions...).
    #[error("training set: {0}")]
    Data(String),
    /// A text (caption, edit text or instruction) is not in the embedding table.
    #[error("text {0:?} is not in the text embedding table")]
    MissingText(String),
    /// A checkpoint directory is malformed, incomplete or of another kind.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    /// A value the caller supplied is out of range.
    #[error("{what}: {message}")]
    Invalid { what: &'static str, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("plot {path}: {reason}")]
    Plot { path: PathBuf, reason: String },
}

impl TrainError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        TrainError::Io { path: path.into(), source }
    }
    pub fn checkpoint(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        TrainError::Checkpoint { path: path.into(), reason: reason.into() }
    }
    pub fn invalid(what: &'static str, message: impl Into<String>) -> Self {
        TrainError::Invalid { what, message: message.into() }
    }
}

pub type Result<T> = std::result::Result<T, TrainError>;
