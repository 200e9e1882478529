//! `data`: everything between motion files and the trainer. Owns the task table (instructions,
//! CFG defaults, streams), masks, curriculum, the pair builders (S, ES, EM, ER, EC, TS, GS), the
//! captions composed from labels, the train/val/test splits, and the prepared-dataset format
//! (`motionlab prepare` writes it, [`dataset::PreparedSet`] reads it).
//!
//! It must not know about models, tensors or devices: it depends on `motion` only for motion
//! math and file formats.
pub mod captions;
pub mod curriculum;
pub mod dataset;
pub mod hml3d_dir;
pub mod masks;
pub mod pairs;
pub mod prepare;
pub mod shard;
pub mod splits;
pub mod task;
