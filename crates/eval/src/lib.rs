//! `eval`: the evaluator of MotionLab and the benchmark protocol (DESIGN.md "Evaluation").
//!
//! Owns the evaluator models trained once on the train split and then frozen ([`models`],
//! [`evaluator`]): a motion encoder `E_m` and a text head `E_t` over the frozen MiniLM sentence
//! vector in one 256-d space (symmetric InfoNCE, τ = 0.07, clips with the same (content, style,
//! mirrored) key removed from each other's negatives), and a style and a content classifier;
//! the metrics as plain functions ([`metrics`]); the clips it scores ([`set`]); and the run that
//! generates with a checkpoint and writes the results table ([`bench`]).
//!
//! `E_m` is a 1D-convolution network (three ReLU convolutions 259→256→256→256, kernels 5/3/3,
//! strides 2/2/1, masked mean pooling, a linear projection to 256, L2 normalisation) instead of
//! DESIGN's 4-layer transformer: on one shared CPU thread it trains to useful retrieval within
//! minutes, where the transformer would not (docs/EVAL.md gives the measured figures). The
//! classifiers are lighter convolution stacks with other kernels and seeds, independent of the
//! model's style encoder.
//!
//! It must not know about the MFT's internals or training: checkpoints are used only through
//! `generation::Model` (either encoding of the model bundle), and the evaluator never sees the validation or test split while
//! it trains.

pub mod bench;
mod error;
pub mod evaluator;
pub mod following;
pub mod metrics;
pub mod models;
pub mod set;

pub use error::{EvalError, Result};
pub use evaluator::{Evaluator, FitOptions, Quality};
pub use set::{EvalClip, EvalPair, EvalSet};
