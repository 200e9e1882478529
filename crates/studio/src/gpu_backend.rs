//! The engine's GPU backend: the same generation as the stepwise CPU sampler, run as one whole
//! Euler/CFG loop on WebGPU (browser) or Vulkan/GL (native) by `gpu::GpuMft`, with progress per
//! completed step and one read-back at the end.
//!
//! Choosing the backend: [`GpuEngine::open`] asks for an adapter with the limits the kernels
//! need and uploads the weights; any failure (no adapter, a missing limit or feature, a lost
//! device, a kernel error) is returned as text so the caller can record it as the reason and
//! keep the candle CPU path. A device lost while sampling ([`GpuRunError::Failed`]) means the
//! same: fall back and step on the CPU.
//!
//! The device runs the steps of the generation's own `mft::Sampler` (same passes, guidance,
//! conditions and initial noise). Without hint projection all steps are queued at once with one
//! read-back; with it, each step's stacked input ([`mft::Sampler::stacked_input`]) runs on the
//! device and its velocities come back so the estimate is projected every step, as on the CPU.

use mft::MftConfig;
use serde::Serialize;

use crate::engine::{Generation, Model};

/// Backend name of the candle CPU path.
pub const CPU_BACKEND: &str = "CPU (candle)";

/// Which backend runs the generation, and why: what the page's badge shows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BackendInfo {
    /// `"webgpu"` (or the native backend's name, e.g. `"vulkan"`) or `"cpu"`.
    pub kind: String,
    /// The adapter's name, or [`CPU_BACKEND`].
    pub name: String,
    /// Why the CPU path is used (empty on the GPU).
    pub reason: String,
}

impl BackendInfo {
    /// The CPU path, with the reason the GPU is not used.
    pub fn cpu(reason: impl Into<String>) -> BackendInfo {
        BackendInfo { kind: "cpu".into(), name: CPU_BACKEND.into(), reason: reason.into() }
    }
    pub fn is_gpu(&self) -> bool {
        self.kind != "cpu"
    }
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("serialises")
    }
}

/// How a GPU run ended without a result.
#[derive(Debug, thiserror::Error)]
pub enum GpuRunError {
    /// `on_step` returned false.
    #[error("cancelled at step {step} of {steps}")]
    Cancelled { step: usize, steps: usize },
    /// The device failed (lost, out of memory, validation): fall back to the CPU path.
    #[error("the GPU failed while sampling: {0}")]
    Failed(String),
}

/// The MFT in GPU buffers.
pub struct GpuEngine {
    model: gpu::GpuMft,
    info: BackendInfo,
}

impl GpuEngine {
    /// Opens the first adapter of `choice` that has what the kernels need and uploads the
    /// model's weights (`mft.quant.safetensors` of the web model directory, widened to f32).
    /// The error text is the reason to show beside the CPU fallback.
    ///
    /// A software adapter (device type CPU: SwiftShader in a browser without a GPU, lavapipe
    /// natively) is refused unless `allow_software`: in headless Chromium an mft-tiny sample
    /// (196 frames, 10 steps, CFG) took 38.1 s on SwiftShader's WebGPU against 1.2 s on the
    /// wasm CPU path (`crates/gpu/tests/web_model.rs`).
    pub async fn open(
        config: &MftConfig,
        mft_weights: &[u8],
        choice: gpu::BackendChoice,
        allow_software: bool,
    ) -> std::result::Result<GpuEngine, String> {
        // A software adapter is refused before a device is opened and the kernels compiled
        // (measured in headless Chromium: the page's main thread was held 1.8-2.4 s for it).
        let g = gpu::Gpu::new_async_with(choice, allow_software).await.map_err(|e| e.to_string())?;
        let adapter = g.adapter().clone();
        let weights = mft::checkpoint::parse_weights_widened(mft_weights, &candle_core::Device::Cpu)
            .map_err(|e| e.to_string())?;
        let model = gpu::GpuMft::from_tensors(g, config, weights).map_err(|e| format!("{}: {e}", adapter.name))?;
        let kind = match adapter.backend.as_str() {
            "BrowserWebGpu" => "webgpu".to_string(),
            other => other.to_lowercase(),
        };
        Ok(GpuEngine { model, info: BackendInfo { kind, name: adapter.name.clone(), reason: String::new() } })
    }

    /// The adapter (kind and name).
    pub fn info(&self) -> &BackendInfo {
        &self.info
    }

    /// Bytes of the weights on the device.
    pub fn weight_bytes(&self) -> u64 {
        self.model.weight_bytes()
    }

    /// Runs all remaining steps of `generation` on the device (it must not have stepped yet)
    /// and stores the result in it, so [`Generation::finish`] works as after CPU steps.
    /// `on_step(done, total)` is called as steps complete; returning false cancels.
    pub async fn run(
        &self,
        m: &Model,
        generation: &mut Generation,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> std::result::Result<(), GpuRunError> {
        if generation.progress().0 == 0 && generation.projects() {
            return self.run_projected(m, generation, on_step).await;
        }
        let sampler = generation.sampler();
        if sampler.done() != 0 {
            return Err(GpuRunError::Failed(format!("the generation already ran {} CPU steps", sampler.done())));
        }
        let (req, x0) = (sampler.request().clone(), sampler.x().clone());
        let steps = req.steps;
        let mut cancelled = None;
        let mut cb = |i: usize, n: usize| {
            let go = on_step(i, n);
            if !go {
                cancelled = Some(i);
            }
            go
        };
        let r = self.model.sample_from_async(&req, Some(&x0), &mut cb).await;
        match (r, cancelled) {
            (Ok((x, _)), _) => generation.complete_with(x).map_err(|e| GpuRunError::Failed(e.to_string())),
            (Err(_), Some(step)) => Err(GpuRunError::Cancelled { step, steps }),
            (Err(e), None) => Err(GpuRunError::Failed(e.to_string())),
        }
    }

    /// The steps one at a time: the stacked passes on the device, the velocities read back,
    /// guidance, hint projection and the Euler step by the generation itself.
    async fn run_projected(
        &self,
        m: &Model,
        generation: &mut Generation,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> std::result::Result<(), GpuRunError> {
        let fail = |e: &dyn std::fmt::Display| GpuRunError::Failed(e.to_string());
        loop {
            let s = generation.sampler();
            let input = s.stacked_input().map_err(|e| fail(&e))?;
            let (nb, frames, cols) = input.target.dims3().map_err(|e| fail(&e))?;
            let np = s.passes().len();
            let v = self.model.forward_async(&input).await.map_err(|e| fail(&e))?;
            let v = candle_core::Tensor::from_vec(v, (nb, frames, cols), &candle_core::Device::Cpu)
                .map_err(|e| fail(&e))?;
            let b = nb / np;
            let vs = (0..np)
                .map(|i| v.narrow(0, i * b, b))
                .collect::<candle_core::Result<Vec<_>>>()
                .map_err(|e| fail(&e))?;
            let done = generation.advance_with(m, &vs).map_err(|e| fail(&e))?;
            let (i, n) = generation.progress();
            if !on_step(i, n) && !done {
                return Err(GpuRunError::Cancelled { step: i, steps: n });
            }
            if done {
                return Ok(());
            }
        }
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use std::collections::HashMap;

    use candle_core::{DType, Device};
    use data::task::Task;
    use generation::GenerationError;
    use motion::features::{JointStats, Stats, FEATURE_DIM};
    use motion::NUM_JOINTS;

    use super::*;
    use crate::engine::{convert_safetensors, start, Inputs, Model, Recipe, TEXT_DIM};

    /// A random mft-tiny as the page loads it (f16 shard → f32), identity statistics, and
    /// the f16 shard for the GPU.
    fn web_model() -> (Model, Vec<u8>) {
        let cfg = MftConfig::named("mft-tiny").unwrap();
        let varmap = candle_nn::VarMap::new();
        mft::Mft::init_seeded(&varmap, &cfg, 5, &Device::Cpu).unwrap();
        let f16 = convert_safetensors(&mft::checkpoint::weights_to_bytes(&varmap).unwrap(), DType::F16).unwrap();
        let model =
            mft::checkpoint::inference_model(&cfg, &convert_safetensors(&f16, DType::F32).unwrap(), &Device::Cpu)
                .unwrap();
        let mut instructions = HashMap::new();
        for (i, t) in Task::ALL.into_iter().enumerate() {
            instructions.insert(t, (0..TEXT_DIM).map(|j| ((i * 31 + j * 7) % 17) as f32 / 8.0 - 1.0).collect());
        }
        let m = Model::new(
            cfg,
            model,
            Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] },
            JointStats { mean: [[0.0; 3]; NUM_JOINTS], std: [[1.0; 3]; NUM_JOINTS] },
            instructions,
        );
        (m, f16)
    }

    fn text_inputs() -> Inputs {
        let l = 5;
        Inputs {
            text_tokens: Some(((0..l * TEXT_DIM).map(|i| ((i * 13) % 23) as f32 / 11.0 - 1.0).collect(), l)),
            source: None,
            style: Some((0..256).map(|i| ((i * 7) % 13) as f32 / 40.0 - 0.15).collect()),
            ..Default::default()
        }
    }

    fn engine(m: &Model, f16: &[u8]) -> Option<GpuEngine> {
        if std::env::var("MOTIONLAB_GPU_TESTS").as_deref() == Ok("skip") {
            return None;
        }
        Some(
            pollster::block_on(GpuEngine::open(&m.config, f16, gpu::BackendChoice::Auto, true))
                .expect("a GPU adapter (lavapipe in CI)"),
        )
    }

    #[test]
    fn gpu_generation_matches_the_stepwise_cpu_sampler() {
        let (m, f16) = web_model();
        let Some(e) = engine(&m, &f16) else { return };
        assert!(e.info().is_gpu() && !e.info().name.is_empty() && e.info().reason.is_empty(), "{:?}", e.info());
        assert!(e.weight_bytes() > 0);
        // `style` checks that the whole-loop request carries the style stream.
        // `trajectory` projects its path every step: the device runs each step's stacked passes.
        let path: Vec<(usize, f32, f32)> = (0..43).step_by(7).map(|f| (f, 0.02 * f as f32, 0.0)).collect();
        for task in ["text", "unconditional", "style", "trajectory"] {
            let path = if task == "trajectory" { path.clone() } else { Vec::new() };
            let recipe = Recipe { task: task.into(), frames: 43, steps: 4, seed: 9, path, ..Default::default() };
            let mut cpu = start(&m, &recipe, &text_inputs()).unwrap();
            while !cpu.step(&m).unwrap() {}
            let mut g = start(&m, &recipe, &text_inputs()).unwrap();
            let mut seen = Vec::new();
            pollster::block_on(e.run(&m, &mut g, &mut |i, n| {
                seen.push((i, n));
                true
            }))
            .unwrap();
            assert_eq!(seen, vec![(1, 4), (2, 4), (3, 4), (4, 4)]);
            assert_eq!(g.progress(), (4, 4));
            let a = cpu.sample().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let b = g.sample().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let d = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
            eprintln!(
                "studio {task}: GPU [{}] vs stepwise CPU, 4 steps, 43 frames: max abs diff {d:.3e}",
                e.info().name
            );
            assert!(d < 1e-3, "{task}: max abs diff {d}");
            assert_eq!(g.finish(&m).unwrap().poses.len(), cpu.finish(&m).unwrap().poses.len());
            // A generation that already stepped on the CPU cannot be handed to the GPU.
            let mut h = start(&m, &recipe, &text_inputs()).unwrap();
            h.step(&m).unwrap();
            assert!(matches!(pollster::block_on(e.run(&m, &mut h, &mut |_, _| true)), Err(GpuRunError::Failed(_))));
        }
    }

    #[test]
    fn cancelling_a_gpu_run_leaves_the_generation_unfinished() {
        let (m, f16) = web_model();
        let Some(e) = engine(&m, &f16) else { return };
        let recipe = Recipe { task: "text".into(), frames: 40, steps: 5, seed: 1, ..Default::default() };
        let mut g = start(&m, &recipe, &text_inputs()).unwrap();
        let r = pollster::block_on(e.run(&m, &mut g, &mut |i, _| i < 2));
        assert!(matches!(r, Err(GpuRunError::Cancelled { step: 2, steps: 5 })), "{r:?}");
        assert!(matches!(g.finish(&m), Err(GenerationError::Cancelled { step: 0, steps: 5 })));
    }

    #[test]
    fn no_adapter_is_a_reason_for_the_cpu_path() {
        let (m, f16) = web_model();
        let r = pollster::block_on(GpuEngine::open(
            &m.config,
            &f16,
            gpu::BackendChoice::Only(gpu::wgpu::Backends::empty()),
            true,
        ));
        let reason = r.err().expect("no backend, no adapter");
        assert!(reason.contains("no GPU adapter"), "{reason}");
        let info = BackendInfo::cpu(reason);
        assert!(!info.is_gpu());
        assert!(info.to_json().contains("\"name\":\"CPU (candle)\""), "{}", info.to_json());
        // A damaged shard is a reason too, not a panic; a software adapter is refused unless allowed.
        if std::env::var("MOTIONLAB_GPU_TESTS").as_deref() != Ok("skip") {
            let soft = gpu::Gpu::new(gpu::BackendChoice::Auto).unwrap().adapter().device_type == "Cpu";
            let r = pollster::block_on(GpuEngine::open(&m.config, &f16, gpu::BackendChoice::Auto, false));
            if soft {
                let reason = r.err().expect("software adapters are refused by default");
                assert!(reason.contains("software adapter"), "{reason}");
            } else {
                assert!(r.is_ok());
            }
            let r =
                pollster::block_on(GpuEngine::open(&m.config, &f16[..f16.len() / 2], gpu::BackendChoice::Auto, true));
            assert!(r.is_err());
        }
    }
}
