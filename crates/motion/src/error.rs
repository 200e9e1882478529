//! One typed error for everything the motion core reads, checks or computes.

/// What went wrong, and where. Parsers fill in `line` (1-based) wherever a line exists.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// Malformed input at a known place.
    #[error("{format}, line {line}: expected {expected}, found {found}")]
    Parse { format: &'static str, line: usize, expected: String, found: String },
    /// Well-formed but unacceptable input (limits, inconsistent counts, non-finite values...).
    #[error("{format}: {message}")]
    Invalid { format: &'static str, message: String },
    /// A source skeleton could not be mapped onto the 22 joints.
    #[error("cannot map skeleton: {0}")]
    Mapping(String),
    /// A motion with too few frames for the requested operation.
    #[error("motion too short: {frames} frames, at least {min} needed")]
    TooShort { frames: usize, min: usize },
    /// A motion with more frames than a format or an operation allows.
    #[error("motion too long: {frames} frames, at most {max} allowed")]
    TooLong { frames: usize, max: usize },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

impl MotionError {
    pub fn parse(format: &'static str, line: usize, expected: impl Into<String>, found: impl Into<String>) -> Self {
        MotionError::Parse { format, line, expected: expected.into(), found: found.into() }
    }
    pub fn invalid(format: &'static str, message: impl Into<String>) -> Self {
        MotionError::Invalid { format, message: message.into() }
    }
    pub fn io(path: impl Into<String>, source: std::io::Error) -> Self {
        MotionError::Io { path: path.into(), source }
    }
}

/// Shortens a token of untrusted input for an error message (at most 40 characters).
pub(crate) fn shown(s: &str) -> String {
    const MAX: usize = 40;
    if s.chars().count() <= MAX {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(MAX).collect();
        t.push('…');
        t
    }
}

pub type Result<T> = std::result::Result<T, MotionError>;
