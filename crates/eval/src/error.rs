//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while training the evaluator or evaluating a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("tensor operation failed: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Generation(#[from] generation::GenerationError),
    #[error(transparent)]
    Dataset(#[from] data::dataset::DatasetError),
    #[error(transparent)]
    Mask(#[from] data::masks::MaskError),
    #[error(transparent)]
    Text(#[from] text::TextError),
    /// The data cannot serve the evaluation (too few clips, missing captions, ...).
    #[error("data: {0}")]
    Data(String),
    /// A text is not in the text embedding table.
    #[error("text {0:?} is not in the text embedding table")]
    MissingText(String),
    /// An evaluator directory is malformed or incomplete.
    #[error("evaluator {path}: {reason}")]
    Evaluator { path: PathBuf, reason: String },
    /// A value the caller supplied is out of range or of the wrong shape.
    #[error("{what}: {message}")]
    Invalid { what: &'static str, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl EvalError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EvalError::Io { path: path.into(), source }
    }
    pub fn evaluator(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        EvalError::Evaluator { path: path.into(), reason: reason.into() }
    }
    pub fn invalid(what: &'static str, message: impl Into<String>) -> Self {
        EvalError::Invalid { what, message: message.into() }
    }
}

pub type Result<T> = std::result::Result<T, EvalError>;
