//! The 3D viewport: the target motion as lit capsules on a floor grid with a soft projected
//! shadow, the source motion translucent beside or under it, and the conditions as markers
//! (sketched pelvis trajectory, pinned keyframes as floor crosses and ghost poses), seen by an
//! orbit/zoom camera. Drawn with wgpu from `shaders/viewport.wgsl`: WebGPU where the browser
//! has it, WebGL2 (wgpu's GL backend) otherwise; natively into an offscreen texture for tests.
//!
//! [`scene`] turns motions into capsules and uniforms (no GPU); [`render`] owns the pipelines;
//! `wasm` (wasm32 only) is the `Viewport` the page's JavaScript drives.
//! Must not know about: the model, sampling, the DOM beyond the canvas it is given.

pub mod render;
pub mod scene;

#[cfg(target_arch = "wasm32")]
pub mod wasm;

pub use render::{Renderer, ViewportError};
pub use scene::{Camera, Capsule, FrameContent, Scene};
