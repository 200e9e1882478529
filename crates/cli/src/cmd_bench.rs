//! `motionlab bench`: time per sample (frames, steps, CFG) of every backend present — candle on
//! each `--device` (the CPU; CUDA in a `cuda` build) and the wgpu runtime — with model load time,
//! time per Euler step, GPU memory (sum of buffer sizes) and the adapter's name, all on the same
//! weights, and the ratios between them. Needs only the binary, a checkpoint (or a config name
//! for random weights) and, for wgpu, a Vulkan/GL driver.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use clap::Args;
use mft::{Guidance, Mft, MftConfig, SampleRequest, StackMode};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Named config (mft-l, mft-s, mft-tiny); random seeded weights unless --checkpoint is given.
    #[arg(long, default_value = "mft-s")]
    pub config: String,
    /// Checkpoint directory (config.json + model.safetensors); its config must equal --config.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Target frames per sample.
    #[arg(long, default_value_t = 196)]
    pub frames: usize,
    /// Euler steps.
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    /// Text tokens of the conditioned pass.
    #[arg(long, default_value_t = 24)]
    pub text_tokens: usize,
    /// Guidance scale λ_C (text-to-motion, eq. 7: 2 passes per step).
    #[arg(long, default_value_t = 2.5)]
    pub lambda: f64,
    /// Backends to run: all, candle, wgpu.
    #[arg(long, default_value = "all")]
    pub backend: String,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Devices of the candle runs, comma-separated: cpu, cuda, cuda:N (e.g. `cuda,cpu`). Ratios
    /// are given against the first.
    #[arg(long, default_value = "cpu", value_delimiter = ',')]
    pub device: Vec<String>,
}

fn randn(seed: u64, n: usize) -> Vec<f32> {
    use rand::SeedableRng;
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    mft::sampler::standard_normals(&mut r, n)
}

pub fn run(a: BenchArgs) -> Result<()> {
    let expected = MftConfig::named(&a.config)?;
    let (run_candle, run_wgpu) = match a.backend.as_str() {
        "all" => (true, true),
        "candle" => (true, false),
        "wgpu" => (false, true),
        o => bail!("unknown backend {o:?} (all, candle, wgpu)"),
    };
    let t0 = Instant::now();
    let (cfg, bytes) = match &a.checkpoint {
        Some(dir) => {
            let cfg = mft::checkpoint::read_config(dir)?;
            mft::checkpoint::check_config(&cfg, &expected)?;
            let p = dir.join(mft::checkpoint::WEIGHTS_FILE);
            (cfg, std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?)
        }
        None => {
            let vm = VarMap::new();
            Mft::init_seeded(&vm, &expected, 1, &Device::Cpu)?;
            (expected.clone(), mft::checkpoint::weights_to_bytes(&vm)?)
        }
    };
    let read_s = t0.elapsed().as_secs_f64();
    // Every device is opened before anything is timed: a GPU that is not there is said at once.
    let mut devices = Vec::new();
    if run_candle {
        for name in &a.device {
            devices.push(mft::device::open(name)?.1);
        }
    }
    let l = a.text_tokens.clamp(1, cfg.max_text_tokens);
    let request = |dev: &Device, steps: usize| -> Result<SampleRequest> {
        let t = |v: Vec<f32>, s: &[usize]| Tensor::from_vec(v, s, dev);
        Ok(SampleRequest {
            frames: a.frames,
            steps,
            guidance: Guidance::Generation { lambda_c: a.lambda },
            seed: a.seed,
            target_mask: None,
            instruction: t(randn(11, cfg.instruction_dim), &[1, cfg.instruction_dim])?,
            uncond_instruction: Some(t(randn(12, cfg.instruction_dim), &[1, cfg.instruction_dim])?),
            source_instruction: None,
            source: None,
            text: Some((
                t(randn(13, l * cfg.text_dim), &[1, l, cfg.text_dim])?,
                Tensor::ones((1, l), candle_core::DType::F32, dev)?,
            )),
            hint: None,
            style: None,
            stack: StackMode::Masked,
        })
    };
    let req = request(&Device::Cpu, a.steps)?;
    println!(
        "bench: config {} (d {}, {} layers, {} frames/token, {:.1} M parameters), {} frames, {} Euler steps, CFG 2 passes, {} text tokens; weights {} ({:.1} MB read in {:.3} s)",
        a.config,
        cfg.d_model,
        cfg.n_layers,
        cfg.frames_per_token,
        cfg.parameter_count() as f64 / 1e6,
        a.frames,
        a.steps,
        l,
        a.checkpoint.as_ref().map_or("random (seed 1)".to_string(), |p| p.display().to_string()),
        bytes.len() as f64 / 1e6,
        read_s
    );
    // (label, seconds per sample, the sample on the CPU)
    let mut timed: Vec<(String, f64, Tensor)> = Vec::new();
    for dev in &devices {
        let label = format!("candle {}", mft::device::describe(dev));
        let t1 = Instant::now();
        let model = mft::checkpoint::inference_model(&cfg, &bytes, dev)?;
        dev.synchronize()?;
        let load = t1.elapsed().as_secs_f64();
        let mut warm = String::new();
        if dev.is_cuda() {
            // The first launches load the PTX modules and create the cuBLAS handles: time them apart.
            let t = Instant::now();
            mft::sample(&model, &request(dev, 1)?, &mut |_, _| true)?;
            dev.synchronize()?;
            warm = format!(" | warm-up (1 step) {:.3} s", t.elapsed().as_secs_f64());
        }
        let req_dev = request(dev, a.steps)?;
        let t2 = Instant::now();
        let out = mft::sample(&model, &req_dev, &mut |_, _| true)?;
        dev.synchronize()?;
        let s = t2.elapsed().as_secs_f64();
        println!(
            "{label:<11}: load {load:.3} s{warm} | sample {s:.3} s | per Euler step {:.1} ms",
            1e3 * s / a.steps as f64
        );
        timed.push((label, s, out.to_device(&Device::Cpu)?));
    }
    if run_wgpu {
        let t1 = Instant::now();
        match gpu::Gpu::new(gpu::BackendChoice::Auto) {
            Err(e) => println!("wgpu       : not available: {e} (the CPU path is the fallback)"),
            Ok(g) => {
                let adapter = g.adapter().clone();
                let init = t1.elapsed().as_secs_f64();
                let t2 = Instant::now();
                let model = gpu::GpuMft::from_bytes(g, &cfg, &bytes)?;
                let load = t2.elapsed().as_secs_f64();
                let (out, stats) = model.sample(&req, &mut |_, _| true)?;
                let s = stats.setup_s + stats.run_s;
                println!("wgpu       : adapter {adapter}");
                println!(
                    "wgpu       : device {init:.3} s | load {load:.3} s | sample {s:.3} s (record {:.3} s + run {:.3} s) | per Euler step {:.1} ms",
                    stats.setup_s,
                    stats.run_s,
                    1e3 * stats.run_s / a.steps as f64
                );
                println!(
                    "wgpu       : GPU memory {:.1} MB (weights {:.1} MB + activations {:.1} MB; sum of buffer sizes)",
                    model.gpu().allocated_bytes() as f64 / 1e6,
                    model.weight_bytes() as f64 / 1e6,
                    stats.activation_bytes as f64 / 1e6
                );
                let out = out.to_device(&Device::Cpu)?;
                timed.push(("wgpu".to_string(), s, out));
            }
        }
    }
    if let Some((first, s0, out0)) = timed.first() {
        for (label, s, out) in timed.iter().skip(1) {
            let d = (out - out0)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?;
            println!("ratio      : {label} / {first} = {:.3} (time per sample; {:.2}x the speed) | max |difference| over the sample {d:.3e}", s / s0, s0 / s);
        }
    }
    Ok(())
}
