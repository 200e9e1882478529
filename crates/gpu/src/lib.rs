//! WebGPU inference runtime of the MotionFlow Transformer.
//!
//! Owns: device creation (native wgpu: Vulkan, then GL; browser: WebGPU) with typed errors, GPU
//! buffers, the WGSL compute kernels of `shaders/kernels/` (one op per file) and typed builders
//! for their dispatches, and `GpuMft`: the MFT forward and the whole Euler/CFG sampler on the
//! device. Every device round trip is async (`*_async`), so it runs in the browser; natively
//! blocking wrappers (`Gpu::new`, `run`, `read`, `GpuMft::forward`, `sample`) use `pollster`.
//!
//! Knows nothing of motion files, text encoding or the user interface: inputs are normalised
//! features, token states and instruction vectors prepared by the caller.

mod context;
mod error;
pub mod kernels;
mod model;

pub use context::{AdapterSummary, BackendChoice, Gpu, GpuTensor};
pub use error::{GpuError, Result};
pub use kernels::{rope_table, Activation, Dispatch, MatmulArgs, Op, RowMap};
pub use model::{GpuMft, SampleStats};
/// The wgpu this runtime is built on (for [`BackendChoice::Only`]).
pub use wgpu;
