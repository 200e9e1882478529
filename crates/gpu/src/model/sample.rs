//! The sampler replayed on the device: the passes of a request stacked into one batch, the
//! recorded forward plus the fused CFG + Euler kernel queued once per step, and the per-kernel
//! profile of one step.

use candle_core::{DType, Device, Tensor};
use mft::{Guidance, SampleRequest, TIMESTEP_DIM};

use super::plan::Plan;
use super::prepare::{pad_frames, strip_padding, Prepared};
use super::{from_candle, from_mft, model_err, tensor_vec, GpuMft};
use crate::kernels::{Dispatch, Op};
use crate::{Gpu, GpuError, GpuTensor, Result};

/// Per-step buffers a sampling plan reads: the state x_σ and the current σ.
pub(super) struct StepState<'a> {
    pub(super) x: &'a GpuTensor,
    pub(super) sigma: &'a GpuTensor,
}

/// Timing and memory of one GPU sample.
#[derive(Clone, Debug, Default)]
pub struct SampleStats {
    /// Seconds to build the graph (buffers, bind groups) and upload the inputs.
    pub setup_s: f64,
    /// Seconds from the first submission to the read-back of the result.
    pub run_s: f64,
    /// Bytes of activation buffers of this sample.
    pub activation_bytes: u64,
}

impl GpuMft {
    /// The body of [`GpuMft::sample_from_async`].
    pub(super) async fn replay(
        &self,
        req: &SampleRequest,
        initial: Option<&Tensor>,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        let t0 = web_time::Instant::now();
        let g = &self.gpu;
        let cfg = &self.cfg;
        let (p, b, lambdas) = self.prepare_request(req)?;
        let fpt = cfg.frames_per_token;
        let cols = cfg.feature_dim;
        let item = p.ntok * fpt * cols;
        let len = b * item;
        let passes = req.guidance.passes();
        let noise = initial_noise(req, initial, b, p.ntok * fpt, cols)?;
        let x = g.upload(&noise, "x_state")?;
        let sigma_cur = g.zeros(1, "sigma")?;
        let plan = self.plan(&p, Some(&StepState { x: &x, sigma: &sigma_cur }))?;
        let mut x0_in = Vec::with_capacity(passes * len);
        for _ in 0..passes {
            x0_in.extend(noise.iter().enumerate().map(|(i, v)| v * p.frame_mask[i / cols]));
        }
        g.write(&plan.x_in, &x0_in)?;
        let fmask = g.upload(&p.frame_mask[..len / cols], "frame_mask")?;
        let steps = req.steps;
        let dt = (1.0 / steps as f64) as f32;
        let euler = g.cfg_euler(&plan.v, &fmask, &x, &plan.x_in, len, cols, passes, lambdas.0, lambdas.1, dt)?;
        let tables = StepTables::new(g, steps)?;
        let setup_s = t0.elapsed().as_secs_f64();
        let t1 = web_time::Instant::now();
        let mut subs = Vec::with_capacity(steps);
        for i in 0..steps {
            subs.push(g.submit_tracked(tables.encode(g, i, &plan, &sigma_cur, &euler)));
        }
        for (i, s) in subs.into_iter().enumerate() {
            g.wait(s, &format!("Euler step {}", i + 1)).await?;
            if !on_step(i + 1, steps) && i + 1 < steps {
                return Err(model_err(format!("sampling cancelled before step {} of {steps}", i + 1)));
            }
        }
        let out = g.read_async(&x).await?;
        let run_s = t1.elapsed().as_secs_f64();
        let out = strip_padding(&out, b, p.ntok * fpt, req.frames, cols);
        let t = Tensor::from_vec(out, (b, req.frames, cols), &Device::Cpu).map_err(from_candle)?;
        let activation_bytes =
            plan.bytes + (tables.phi.len() + tables.sigma.len() + x.len() + fmask.len() + 1) as u64 * 4;
        Ok((t, SampleStats { setup_s, run_s, activation_bytes }))
    }

    /// The body of [`GpuMft::profile_step_async`].
    pub(super) async fn profile(&self, req: &SampleRequest, reps: usize) -> Result<Vec<(Op, usize, f64)>> {
        let g = &self.gpu;
        let (p, b, lambdas) = self.prepare_request(req)?;
        let cols = self.cfg.feature_dim;
        let len = b * p.ntok * self.cfg.frames_per_token * cols;
        let x = g.zeros(len, "x_state")?;
        let sigma_cur = g.upload(&[0.5], "sigma")?;
        let plan = self.plan(&p, Some(&StepState { x: &x, sigma: &sigma_cur }))?;
        let fmask = g.upload(&p.frame_mask[..len / cols], "frame_mask")?;
        let euler =
            g.cfg_euler(&plan.v, &fmask, &x, &plan.x_in, len, cols, req.guidance.passes(), lambdas.0, lambdas.1, 0.1)?;
        let mut all: Vec<&Dispatch> = plan.dispatches.iter().collect();
        all.push(&euler);
        let mut out = Vec::new();
        for op in Op::ALL {
            let group: Vec<&Dispatch> = all.iter().copied().filter(|d| d.op() == op).collect();
            if group.is_empty() {
                continue;
            }
            g.run_async(&group).await?; // warm-up
            let t0 = web_time::Instant::now();
            for _ in 0..reps.max(1) {
                g.run_async(&group).await?;
            }
            out.push((op, group.len(), t0.elapsed().as_secs_f64() / reps.max(1) as f64));
        }
        Ok(out)
    }

    /// Stacks the passes of a request along the batch exactly as `mft::sample` does in
    /// `StackMode::Masked` (a condition a pass lacks is present with a zero mask).
    fn prepare_request(&self, req: &SampleRequest) -> Result<(Prepared, usize, (f32, f32))> {
        let cfg = &self.cfg;
        let bad = |m: String| GpuError::Shape { op: "sample", message: m };
        if req.steps == 0 || req.steps > 10_000 {
            return Err(bad(format!("{} steps; 1 to 10000 allowed", req.steps)));
        }
        if req.frames == 0 || req.frames > 100_000 {
            return Err(bad(format!("{} frames; 1 to 100000 allowed", req.frames)));
        }
        let idims = req.instruction.dims();
        if idims.len() != 2 || idims[1] != cfg.instruction_dim || idims[0] == 0 {
            return Err(bad(format!("instruction {:?}, expected (B, {})", idims, cfg.instruction_dim)));
        }
        let b = idims[0];
        // The sampler's own passes and stacking; the target and σ are placeholders the replay
        // overwrites on the device every step.
        let passes = mft::sampler::passes(req).map_err(from_mft)?;
        let lambdas: (f32, f32) = match req.guidance {
            Guidance::None => (0.0, 0.0),
            Guidance::Generation { lambda_c } => (0.0, lambda_c as f32),
            Guidance::Editing { lambda_s, lambda_c } => (lambda_s as f32, lambda_c as f32),
        };
        let dev = Device::Cpu;
        let tmask = match &req.target_mask {
            Some(m) => m.to_dtype(DType::F32).map_err(from_candle)?,
            None => Tensor::ones((b, req.frames), DType::F32, &dev).map_err(from_candle)?,
        };
        let x = Tensor::zeros((b, req.frames, cfg.feature_dim), DType::F32, &dev).map_err(from_candle)?;
        let input = mft::sampler::stacked_input(req, &passes, &x, &tmask, 1.0).map_err(from_mft)?;
        Ok((self.prepare_input(&input)?, b, lambdas))
    }
}

/// The initial state x_1 (b, frames, C) padded to `padded` frames: `initial` (checked) or the
/// noise of `mft::sampler::initial_noise` for `req.seed`.
fn initial_noise(
    req: &SampleRequest,
    initial: Option<&Tensor>,
    b: usize,
    padded: usize,
    cols: usize,
) -> Result<Vec<f32>> {
    let noise = match initial {
        Some(x) => {
            if x.dims() != [b, req.frames, cols] {
                return Err(GpuError::Shape {
                    op: "sample",
                    message: format!("initial noise {:?}, expected [{b}, {}, {cols}]", x.dims(), req.frames),
                });
            }
            x.clone()
        }
        None => mft::sampler::initial_noise(req.seed, b, req.frames, cols, &Device::Cpu).map_err(from_mft)?,
    };
    Ok(pad_frames(&tensor_vec(&noise)?, b, req.frames, padded, cols))
}

/// φ(1000σ_i) (steps, 256) and σ_i (steps) of every step on the device, computed exactly as
/// the candle model does.
struct StepTables {
    phi: GpuTensor,
    sigma: GpuTensor,
}

impl StepTables {
    fn new(g: &Gpu, steps: usize) -> Result<StepTables> {
        let sig: Vec<f32> = (0..steps).map(|i| (1.0 - i as f64 / steps as f64) as f32).collect();
        let sig_t = Tensor::from_vec(sig, steps, &Device::Cpu).map_err(from_candle)?;
        let tau = (&sig_t * 1000.0).map_err(from_candle)?;
        let phi_all = tensor_vec(&mft::ops::timestep_features(&tau, TIMESTEP_DIM).map_err(from_mft)?)?;
        let phi = g.upload(&phi_all, "phi_table")?;
        let sigma = g.upload(&tensor_vec(&sig_t)?, "sigma_table")?;
        Ok(StepTables { phi, sigma })
    }

    /// Step `i` as one command buffer: its φ row and σ copied into the plan's inputs, then the
    /// recorded forward and the fused CFG + Euler kernel.
    fn encode(&self, g: &Gpu, i: usize, plan: &Plan, sigma_cur: &GpuTensor, euler: &Dispatch) -> wgpu::CommandBuffer {
        let mut enc = g.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("euler step") });
        let row = (TIMESTEP_DIM * 4) as u64;
        enc.copy_buffer_to_buffer(&self.phi.buffer, i as u64 * row, &plan.phi.buffer, 0, row);
        enc.copy_buffer_to_buffer(&self.sigma.buffer, (i * 4) as u64, &sigma_cur.buffer, 0, 4);
        {
            let mut pass = enc
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("mft step"), timestamp_writes: None });
            for d in &plan.dispatches {
                d.encode(g, &mut pass);
            }
            euler.encode(g, &mut pass);
        }
        enc.finish()
    }
}
