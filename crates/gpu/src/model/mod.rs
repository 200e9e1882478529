//! The MotionFlow Transformer on the GPU: weights loaded once from the `mft` safetensors
//! checkpoint, a forward pass recorded as one list of dispatches, and the whole Euler/CFG
//! sampler replayed on the device with a single read-back at the end.
//!
//! The computation follows `mft::Mft::forward` op for op (same parameter names, same chunk
//! order of the modulations, same masks, joint sequence in `Stream::ALL` order).
//!
//! Every entry point is async (`forward_async`, `sample_async`): in the browser, read-back and
//! completion are promises the page's event loop resolves. Natively the blocking `forward` and
//! `sample` wrap them with `pollster`.
//!
//! Submodules: `weights` (the parameters and their loading), `prepare` (inputs in the GPU
//! layout), `plan` (the recorded forward) and `sample` (the sampler replay and profiling).

mod plan;
mod prepare;
mod sample;
mod weights;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use mft::{MftConfig, MftInput, SampleRequest};

use crate::kernels::{Dispatch, Op};
use crate::{Gpu, GpuError, GpuTensor, Result};
use prepare::strip_padding;
pub use sample::SampleStats;
use weights::{Block, Lin};

fn model_err(m: impl Into<String>) -> GpuError {
    GpuError::Model(m.into())
}

fn from_mft(e: mft::MftError) -> GpuError {
    GpuError::Model(e.to_string())
}

fn from_candle(e: candle_core::Error) -> GpuError {
    GpuError::Model(format!("tensor conversion: {e}"))
}

/// The MFT's parameters in GPU buffers plus the device they live on.
pub struct GpuMft {
    gpu: Gpu,
    cfg: MftConfig,
    time_l1: Lin,
    time_l2: Lin,
    instr_l1: Lin,
    instr_l2: Lin,
    embed: Vec<Lin>,
    blocks: Vec<Block>,
    head_mod: Lin,
    head_out: Lin,
    /// Zero-started condition paths (weights without bias): time-aligned hint (d, hint_dim·fpt)
    /// and pooled text (d, text_dim); see `MftConfig::{aligned_hint, pooled_text}`.
    align_hint: Option<GpuTensor>,
    pool_text: Option<GpuTensor>,
    /// Bytes of all parameters on the device.
    weight_bytes: u64,
}

fn tensor_vec(t: &Tensor) -> Result<Vec<f32>> {
    t.to_dtype(DType::F32).and_then(|t| t.flatten_all()).and_then(|t| t.to_vec1()).map_err(from_candle)
}

impl GpuMft {
    /// Loads `dir/config.json` and `dir/model.safetensors` into GPU buffers.
    pub fn load(gpu: Gpu, dir: &Path) -> Result<GpuMft> {
        let cfg = mft::checkpoint::read_config(dir).map_err(from_mft)?;
        let wpath = dir.join(mft::checkpoint::WEIGHTS_FILE);
        let bytes = std::fs::read(&wpath).map_err(|e| model_err(format!("reading {}: {e}", wpath.display())))?;
        Self::from_bytes(gpu, &cfg, &bytes)
    }

    /// Loads safetensors bytes (the `mft` checkpoint format) for `cfg`.
    pub fn from_bytes(gpu: Gpu, cfg: &MftConfig, weights: &[u8]) -> Result<GpuMft> {
        let tensors = mft::checkpoint::parse_weights(weights, &Device::Cpu).map_err(from_mft)?;
        Self::from_tensors(gpu, cfg, tensors)
    }

    /// Uploads the parameters of a model with config `cfg` from named tensors; every parameter
    /// must be present with its shape, and nothing else may be there.
    pub fn from_tensors(gpu: Gpu, cfg: &MftConfig, tensors: HashMap<String, Tensor>) -> Result<GpuMft> {
        weights::upload(gpu, cfg, tensors)
    }

    /// The config of the loaded model.
    pub fn config(&self) -> &MftConfig {
        &self.cfg
    }

    /// The device.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Bytes of the parameters on the device.
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    /// One forward pass: the predicted velocity (B, T, feature_dim) as a flat row-major vector
    /// (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn forward(&self, inp: &MftInput) -> Result<Vec<f32>> {
        pollster::block_on(self.forward_async(inp))
    }

    /// One forward pass: the predicted velocity (B, T, feature_dim) as a flat row-major vector.
    pub async fn forward_async(&self, inp: &MftInput) -> Result<Vec<f32>> {
        let p = self.prepare_input(inp)?;
        let plan = self.plan(&p, None)?;
        let refs: Vec<&Dispatch> = plan.dispatches.iter().collect();
        self.gpu.run_async(&refs).await?;
        let v = self.gpu.read_async(&plan.v).await?;
        Ok(strip_padding(&v, p.nb, p.ntok * self.cfg.frames_per_token, p.frames, self.cfg.feature_dim))
    }

    /// The whole sampler (blocking; native only); see [`GpuMft::sample_async`].
    #[cfg(not(target_arch = "wasm32"))]
    pub fn sample(
        &self,
        req: &SampleRequest,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        pollster::block_on(self.sample_async(req, on_step))
    }

    /// The whole Euler/CFG sampler on the device, with the semantics of `mft::sample` (same
    /// noise, passes, guidance and step rule). Every step is one command buffer (the φ row copy
    /// plus the recorded forward of all stacked passes plus the fused CFG + Euler kernel);
    /// all steps are queued without waiting and the result (B, frames, C) is read back once.
    /// `on_step(done, total)` is called as the device completes steps (the queue runs ahead:
    /// nothing waits for the callback); returning `false` cancels.
    pub async fn sample_async(
        &self,
        req: &SampleRequest,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        self.sample_from_async(req, None, on_step).await
    }

    /// [`GpuMft::sample_async`] from a given initial noise x_1 (B, frames, C) instead of the
    /// one `req.seed` draws (a caller that already drew it, e.g. a stepwise CPU sampler).
    pub async fn sample_from_async(
        &self,
        req: &SampleRequest,
        initial: Option<&Tensor>,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        self.replay(req, initial, on_step).await
    }

    /// Where the device time of one Euler step goes: the step's recorded dispatches grouped
    /// by kernel kind, each group submitted on its own `reps` times and waited for. Returns
    /// (kernel, dispatches per step, seconds per step) in [`Op::ALL`] order, kinds the step does
    /// not use left out. The values computed are meaningless (kinds run out of order); only
    /// the times are.
    pub async fn profile_step_async(&self, req: &SampleRequest, reps: usize) -> Result<Vec<(Op, usize, f64)>> {
        self.profile(req, reps).await
    }
}

/// The GPU model as an `mft` velocity model (one forward per call, read back each time; the
/// whole-loop path is [`GpuMft::sample`]).
#[cfg(not(target_arch = "wasm32"))]
impl mft::VelocityModel for GpuMft {
    fn velocity(&self, input: &MftInput) -> mft::Result<Tensor> {
        let (b, t, c) = input.target.dims3()?;
        let v =
            self.forward(input).map_err(|e| mft::MftError::Input { what: "gpu runtime", message: e.to_string() })?;
        Ok(Tensor::from_vec(v, (b, t, c), input.target.device())?)
    }
    fn feature_dim(&self) -> usize {
        self.cfg.feature_dim
    }
}
