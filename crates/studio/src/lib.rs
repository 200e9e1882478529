//! The browser studio: the page's recipe as a `generation` request ([`engine`]), the WebGPU
//! backend that runs a generation's sampler on the device ([`gpu_backend`]), the style library,
//! flat joint arrays for the page, the viewport, the web export, and
//! (wasm32 only) the `wasm-bindgen` API that the page's JavaScript calls.
//!
//! Owns: what the page needs from the model and the motion core. Must not know about: the DOM
//! beyond the exported API (drawing and controls live in `web/`), training, datasets; the model
//! bundle and the generation itself are `generation`'s.

pub mod engine;
pub mod flat;
pub mod gpu_backend;
/// The share-link codec (its own crate, so that a fuzz target builds it without the model).
pub use ::share;
pub mod viewport;

#[cfg(not(target_arch = "wasm32"))]
pub mod export;

#[cfg(target_arch = "wasm32")]
pub mod web;

pub use engine::{start, Generation, Inputs, Manifest, Model, Recipe, StudioError};
