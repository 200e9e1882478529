//! One generation, for the CLI, the evaluator and the page alike.
//!
//! Owns: the model bundle ([`bundle`]: the training checkpoint directory and the web model
//! directory as two encodings of one [`Model`], their file names, the web manifest and its
//! sha256 checks), what to generate ([`Request`]: one type, checked once by
//! [`Generation::new`]), and the generation itself ([`Generation`]: the `mft` stepwise sampler
//! with hint projection every step, then foot locking and recovery of joints).
//!
//! Must not know about: training, datasets, the evaluator, browsers (it builds for
//! `wasm32-unknown-unknown`; reading directories is native only), text encoding (token states
//! are inputs).

pub mod bundle;
mod error;
pub mod frame;
pub mod generation;
pub mod request;

pub use bundle::{Manifest, ManifestFile, Model};
pub use error::{GenerationError, Result};
pub use frame::TrackFrame;
pub use generation::Generation;
pub use generation::{Finished, Shown};
pub use request::{
    parse_guidance, parse_hint_json, parse_keyframes, parse_range, HintPoint, PathMode, Placement, Request, MAX_FRAMES,
    MIN_FRAMES, PATH_WALK_TEXT,
};
