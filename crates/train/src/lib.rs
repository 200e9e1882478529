//! `train`: training of the MotionFlow Transformer. Owns the in-memory training set built from
//! prepared data ([`set`]), batching per task with crops, padding, masks and hints ([`batch`]),
//! the text table that feeds token states and instruction vectors ([`texts`]), AdamW with
//! savable state ([`optim`]), the training loop driven by the Motion Curriculum ([`trainer`]),
//! the foot-contact loss on the predicted motion ([`footloss`]), loss curves ([`plot`]), weight-space averages of two checkpoints ([`average`]), checkpoints ([`checkpoint`], written under the file names of
//! `generation::bundle`, which reads them), and the style encoder's training, files and
//! centroids ([`style`]): a run
//! given style embeddings ([`set::TrainSet::style_embeddings`]) trains the style tasks, one
//! without excludes them.
//!
//! It must not know about browsers or GPUs beyond candle's device, nor about generation
//! (the `generation` crate) or evaluation metrics: validation here is the cheap per-task flow loss that steers replay weights.

pub mod average;
pub mod batch;
pub mod checkpoint;
mod error;
pub mod footloss;
pub mod optim;
pub mod plot;
pub mod set;
pub mod style;
pub mod texts;
pub mod trainer;

pub use error::{Result, TrainError};
