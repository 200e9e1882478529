//! The GPU forward and the GPU sampler against the candle model on the same randomly
//! initialised checkpoint (safetensors bytes), seed and inputs, as async functions shared by
//! the native tests (`tests/model.rs`) and the browser tests (`tests/web_model.rs`).

use super::*;
use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use gpu::{Gpu, GpuMft};
use mft::{Guidance, Mft, MftConfig, MftInput, SampleRequest, StackMode};

pub fn model(cfg: &MftConfig, seed: u64) -> (Mft, Vec<u8>) {
    let varmap = VarMap::new();
    let m = Mft::init_seeded(&varmap, cfg, seed, &Device::Cpu).unwrap();
    // The zero-started condition paths start at zero; give them values so that the GPU's copy
    // of them is compared with something.
    let mut r = rng(seed ^ 0x5eed);
    for name in cfg.zero_started_parameters() {
        let data = varmap.data().lock().unwrap();
        let var = &data[name];
        var.set(&t(randn(&mut r, var.elem_count(), 0.05), var.dims())).unwrap();
    }
    let bytes = mft::checkpoint::weights_to_bytes(&varmap).unwrap();
    (m, bytes)
}

pub fn t(v: Vec<f32>, shape: &[usize]) -> Tensor {
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

pub fn mask(bits: impl Fn(usize) -> bool, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    t((0..n).map(|i| bits(i) as u8 as f32).collect(), shape)
}

pub fn cfg_variant(d: usize, heads: usize, layers: usize, fpt: usize) -> MftConfig {
    let mut c = MftConfig::named("mft-tiny").unwrap();
    c.d_model = d;
    c.n_heads = heads;
    c.n_layers = layers;
    c.frames_per_token = fpt;
    c
}

/// A batch with every stream present and partly masked.
pub fn full_input(cfg: &MftConfig, b: usize, frames: usize, seed: u64) -> MftInput {
    let mut r = rng(seed);
    let (ts, l) = (23, 7);
    MftInput {
        target: t(randn(&mut r, b * frames * cfg.feature_dim, 1.0), &[b, frames, cfg.feature_dim]),
        target_mask: mask(|i| i % frames < frames - 3 || i / frames == 0, &[b, frames]),
        sigma: t((0..b).map(|i| 0.9 - 0.3 * i as f32).collect(), &[b]),
        instruction: t(randn(&mut r, b * cfg.instruction_dim, 1.0), &[b, cfg.instruction_dim]),
        source: Some((
            t(randn(&mut r, b * ts * cfg.feature_dim, 1.0), &[b, ts, cfg.feature_dim]),
            mask(|i| i % ts < ts - 2 * (i / ts), &[b, ts]),
        )),
        text: Some((
            t(randn(&mut r, b * l * cfg.text_dim, 1.0), &[b, l, cfg.text_dim]),
            mask(|i| i % l < 5 + (i / l) % 3, &[b, l]),
        )),
        hint: Some((
            t(randn(&mut r, b * frames * cfg.hint_dim, 1.0), &[b, frames, cfg.hint_dim]),
            mask(|i| i % 3 == 0, &[b, frames]),
        )),
        style: Some((t(randn(&mut r, b * cfg.style_dim, 1.0), &[b, cfg.style_dim]), mask(|i| i == 0, &[b]))),
    }
}

pub fn flat(x: &Tensor) -> Vec<f32> {
    x.flatten_all().unwrap().to_vec1().unwrap()
}

/// One forward with all streams (batch `b`) on the GPU vs candle; returns the max abs diff.
pub async fn forward_all_streams(g: Gpu, name: &str, cfg: &MftConfig, b: usize, frames: usize) -> f32 {
    let (m, bytes) = model(cfg, 7);
    let gm = GpuMft::from_bytes(g, cfg, &bytes).unwrap();
    let inp = full_input(cfg, b, frames, 11);
    let want = flat(&m.forward(&inp).unwrap());
    let got = gm.forward_async(&inp).await.unwrap();
    let d = max_diff(&got, &want);
    let scale = want.iter().fold(0f32, |a, v| a.max(v.abs()));
    note!("forward {name} (batch {b}, {frames} frames): max abs diff vs candle {d:.3e} (max |v| {scale:.3})");
    assert!(d < 1e-4, "{name}: forward max abs diff {d}");
    d
}

/// Target only, batch 1, plus a typed error for a wrong instruction width.
pub async fn forward_target_only_and_bad_shape(g: Gpu, frames: usize) {
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (m, bytes) = model(&cfg, 3);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let mut r = rng(5);
    let inp = MftInput {
        target: t(randn(&mut r, frames * 263, 1.0), &[1, frames, 263]),
        target_mask: mask(|_| true, &[1, frames]),
        sigma: t(vec![0.37], &[1]),
        instruction: t(randn(&mut r, 384, 1.0), &[1, 384]),
        source: None,
        text: None,
        hint: None,
        style: None,
    };
    let d = max_diff(&gm.forward_async(&inp).await.unwrap(), &flat(&m.forward(&inp).unwrap()));
    note!("forward target only ({frames} frames): max abs diff {d:.3e}");
    assert!(d < 1e-4, "{d}");
    // Wrong shapes are typed errors, not panics.
    let mut bad = inp.clone();
    bad.instruction = t(vec![0.0; 100], &[1, 100]);
    assert!(gm.forward_async(&bad).await.is_err());
}

/// A sampling request with a partly masked text (and a source for editing).
pub fn request(cfg: &MftConfig, frames: usize, steps: usize, guidance: Guidance, seed: u64) -> SampleRequest {
    let mut r = rng(seed ^ 0xabc);
    let l = 9;
    let ts = 31;
    SampleRequest {
        frames,
        steps,
        guidance,
        seed,
        target_mask: None,
        instruction: t(randn(&mut r, cfg.instruction_dim, 1.0), &[1, cfg.instruction_dim]),
        uncond_instruction: Some(t(randn(&mut r, cfg.instruction_dim, 1.0), &[1, cfg.instruction_dim])),
        source_instruction: Some(t(randn(&mut r, cfg.instruction_dim, 1.0), &[1, cfg.instruction_dim])),
        source: match guidance {
            Guidance::Editing { .. } => {
                Some((t(randn(&mut r, ts * cfg.feature_dim, 1.0), &[1, ts, cfg.feature_dim]), mask(|_| true, &[1, ts])))
            }
            _ => None,
        },
        text: Some((t(randn(&mut r, l * cfg.text_dim, 1.0), &[1, l, cfg.text_dim]), mask(|i| i < 6, &[1, l]))),
        hint: None,
        style: None,
        stack: StackMode::Masked,
    }
}

/// What one GPU-vs-candle sample measured.
pub struct SampleDiff {
    pub max_abs_diff: f32,
    /// Seconds of the GPU sample (setup + run, read-back included) and of candle's.
    pub gpu_s: f64,
    pub cpu_s: f64,
}

/// A generation sample (CFG, 2 passes) on the GPU vs `mft::sample` on candle, with progress
/// reported once per step in order.
pub async fn sample_generation(g: Gpu, cfg: &MftConfig, frames: usize, steps: usize, tol: f32) -> SampleDiff {
    let (m, bytes) = model(cfg, 21);
    let gm = GpuMft::from_bytes(g, cfg, &bytes).unwrap();
    let req = request(cfg, frames, steps, Guidance::Generation { lambda_c: 2.5 }, 1234);
    let c0 = web_time::Instant::now();
    let want = flat(&mft::sample(&m, &req, &mut |_, _| true).unwrap());
    let cpu_s = c0.elapsed().as_secs_f64();
    let mut seen = Vec::new();
    let g0 = web_time::Instant::now();
    let (got, stats) = gm
        .sample_async(&req, &mut |i, n| {
            seen.push((i, n));
            true
        })
        .await
        .unwrap();
    let gpu_s = g0.elapsed().as_secs_f64();
    assert_eq!(got.dims(), &[1, frames, 263]);
    assert_eq!(seen, (1..=steps).map(|i| (i, steps)).collect::<Vec<_>>(), "progress once per step, in order");
    let d = max_diff(&flat(&got), &want);
    note!(
        "sample {steps} steps generation ({frames} frames, d{} l{}): max abs diff vs candle {d:.3e}; gpu {gpu_s:.3} s (setup {:.3} s, run {:.3} s), candle {cpu_s:.3} s",
        cfg.d_model, cfg.n_layers, stats.setup_s, stats.run_s
    );
    assert!(d < tol, "{steps}-step sample max abs diff {d}");
    SampleDiff { max_abs_diff: d, gpu_s, cpu_s }
}

/// Editing (3 passes) with hint and style streams and 2 frames per token; cancelling stops
/// with an error.
pub async fn sample_editing(g: Gpu, frames: usize, steps: usize) {
    // With the zero-started condition paths: the pooled text and the aligned hint are dropped
    // with their streams in the unconditional passes.
    let cfg = MftConfig { aligned_hint: true, pooled_text: true, ..cfg_variant(128, 2, 2, 2) };
    let (m, bytes) = model(&cfg, 22);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let mut req = request(&cfg, frames, steps, Guidance::Editing { lambda_s: 1.5, lambda_c: 2.0 }, 99);
    let mut r = rng(4);
    req.hint = Some((t(randn(&mut r, frames * 66, 1.0), &[1, frames, 66]), mask(|i| i % 5 == 0, &[1, frames])));
    req.style = Some((t(randn(&mut r, 256, 1.0), &[1, 256]), mask(|_| true, &[1])));
    let want = flat(&mft::sample(&m, &req, &mut |_, _| true).unwrap());
    let (got, _) = gm.sample_async(&req, &mut |_, _| true).await.unwrap();
    let d = max_diff(&flat(&got), &want);
    note!("sample {steps} steps editing (d128 h2 fpt2, aligned hint, pooled text, {frames} frames): max abs diff vs candle {d:.3e}");
    assert!(d < 1e-3, "{d}");
    assert!(gm.sample_async(&req, &mut |i, _| i < 2).await.is_err(), "cancelling must be an error");
}

/// A checkpoint of another config, and a truncated one, are refused.
pub fn checkpoint_must_match_the_config(g1: Gpu, g2: Gpu) {
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (_, bytes) = model(&cfg, 1);
    let mut other = cfg.clone();
    other.n_layers = 3;
    let e = GpuMft::from_bytes(g1, &other, &bytes).err().expect("a 3-layer config cannot load a 2-layer checkpoint");
    assert!(e.to_string().contains("blocks."), "{e}");
    assert!(GpuMft::from_bytes(g2, &cfg, &bytes[..bytes.len() / 2]).is_err(), "truncated checkpoint");
}
