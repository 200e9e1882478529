//! The browser studio: the web model directory (manifest, shards, sha256 checks), a stepwise
//! Euler sampler over the candle CPU path (and its WebGPU backend, `engine::gpu_backend`), the share-link codec, flat joint arrays for the page,
//! and (wasm32 only) the `wasm-bindgen` API that the page's JavaScript calls.
//!
//! Owns: what the page needs from the model and the motion core. Must not know about: the DOM
//! beyond the exported API (drawing and controls live in `web/`), training, datasets.

pub mod engine;
pub mod flat;
pub mod share;
pub mod viewport;

#[cfg(not(target_arch = "wasm32"))]
pub mod export;

#[cfg(target_arch = "wasm32")]
pub mod web;

pub use engine::{Generation, Inputs, Manifest, Recipe, StudioError, WebModel};
