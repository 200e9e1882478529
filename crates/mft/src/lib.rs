//! The MotionFlow Transformer (MFT) of MotionLab on candle.
//!
//! Owns: the model config ([`MftConfig`]), the network ([`Mft`]: one modality path per stream —
//! target, source, text, hint, style — joint attention with a padding mask, Aligned RoPE + xPos,
//! Task Instruction Modulation), the rectified-flow loss ([`flow`]), the Euler sampler with
//! classifier-free guidance ([`sampler`], paper eq. 7 and 8), safetensors checkpoints
//! ([`checkpoint`]), the style encoder whose embedding feeds the style stream ([`style`]), and the
//! `--device cpu|cuda` choice the training, evaluation and benchmark verbs share ([`device`]; CUDA
//! with the `cuda` feature).
//!
//! Knows nothing of motion file formats, the dataset, text tokenisation or browsers: every input
//! is a tensor (normalised features, MiniLM token states, instruction vectors) supplied by the
//! caller. Builds for `wasm32-unknown-unknown`.

pub mod checkpoint;
pub mod config;
pub mod device;
mod error;
pub mod flow;
pub mod model;
pub mod ops;
pub mod sampler;
pub mod style;

pub use config::{
    MftConfig, Prediction, ResidualMode, ALIGNED_HINT_WEIGHT, DATA_SIGMA_MIN, HEAD_DIM, POOLED_TEXT_WEIGHT,
    TIMESTEP_DIM,
};
pub use device::{DeviceChoice, DeviceError};
pub use error::{MftError, Result};
pub use flow::{
    flow_loss, flow_loss_and_estimate, flow_loss_weighted, flow_loss_with, flow_loss_with_weighted, FlowBatch,
    LossWeight,
};
pub use model::{Mft, MftInput, Stream};
pub use sampler::{
    sample, sample_corrected, Correction, Guidance, Pass, SampleRequest, Sampler, StackMode, VelocityModel,
};
pub use style::{StyleEncoder, StyleEncoderConfig};
