//! The GPU forward and the whole GPU sampler against the candle model, on the same randomly
//! initialised checkpoint (safetensors bytes), seed and inputs.

mod common;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use common::*;
use gpu::GpuMft;
use mft::{Guidance, Mft, MftConfig, MftInput, SampleRequest, StackMode};

fn model(cfg: &MftConfig, seed: u64) -> (Mft, Vec<u8>) {
    let varmap = VarMap::new();
    let m = Mft::init_seeded(&varmap, cfg, seed, &Device::Cpu).unwrap();
    let bytes = mft::checkpoint::weights_to_bytes(&varmap).unwrap();
    (m, bytes)
}

fn t(v: Vec<f32>, shape: &[usize]) -> Tensor {
    Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
}

fn mask(bits: impl Fn(usize) -> bool, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    t((0..n).map(|i| bits(i) as u8 as f32).collect(), shape)
}

fn cfg_variant(d: usize, heads: usize, layers: usize, fpt: usize) -> MftConfig {
    let mut c = MftConfig::named("mft-tiny").unwrap();
    c.d_model = d;
    c.n_heads = heads;
    c.n_layers = layers;
    c.frames_per_token = fpt;
    c
}

fn full_input(cfg: &MftConfig, b: usize, frames: usize, seed: u64) -> MftInput {
    let mut r = rng(seed);
    let (ts, l) = (23, 7);
    MftInput {
        target: t(randn(&mut r, b * frames * cfg.feature_dim, 1.0), &[b, frames, cfg.feature_dim]),
        target_mask: mask(|i| i % frames < frames - 3 || i / frames == 0, &[b, frames]),
        sigma: t((0..b).map(|i| 0.9 - 0.3 * i as f32).collect(), &[b]),
        instruction: t(randn(&mut r, b * cfg.instruction_dim, 1.0), &[b, cfg.instruction_dim]),
        source: Some((t(randn(&mut r, b * ts * cfg.feature_dim, 1.0), &[b, ts, cfg.feature_dim]), mask(|i| i % ts < ts - 2 * (i / ts), &[b, ts]))),
        text: Some((t(randn(&mut r, b * l * cfg.text_dim, 1.0), &[b, l, cfg.text_dim]), mask(|i| i % l < 5 + (i / l) % 3, &[b, l]))),
        hint: Some((t(randn(&mut r, b * frames * cfg.hint_dim, 1.0), &[b, frames, cfg.hint_dim]), mask(|i| i % 3 == 0, &[b, frames]))),
        style: Some((t(randn(&mut r, b * cfg.style_dim, 1.0), &[b, cfg.style_dim]), mask(|i| i == 0, &[b]))),
    }
}

fn flat(x: &Tensor) -> Vec<f32> {
    x.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn forward_matches_candle_all_streams() {
    for (name, cfg, frames) in [
        ("mft-tiny", MftConfig::named("mft-tiny").unwrap(), 37usize),
        ("d128 h2 l3 fpt4", cfg_variant(128, 2, 3, 4), 38),
        ("velocity head d128 h2", MftConfig { prediction: mft::Prediction::Velocity, ..cfg_variant(128, 2, 2, 1) }, 29),
    ] {
        let Some(g) = gpu() else { return };
        let (m, bytes) = model(&cfg, 7);
        let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
        let inp = full_input(&cfg, 3, frames, 11);
        let want = flat(&m.forward(&inp).unwrap());
        let got = gm.forward(&inp).unwrap();
        let d = max_diff(&got, &want);
        let scale = want.iter().fold(0f32, |a, v| a.max(v.abs()));
        eprintln!("forward {name}: max abs diff vs candle {d:.3e} (max |v| {scale:.3})");
        assert!(d < 1e-4, "{name}: forward max abs diff {d}");
    }
}

#[test]
fn forward_matches_candle_target_only_and_batch_one() {
    let Some(g) = gpu() else { return };
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (m, bytes) = model(&cfg, 3);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let mut r = rng(5);
    let frames = 65;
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
    let d = max_diff(&gm.forward(&inp).unwrap(), &flat(&m.forward(&inp).unwrap()));
    eprintln!("forward target only: max abs diff {d:.3e}");
    assert!(d < 1e-4, "{d}");
    // Wrong shapes are typed errors, not panics.
    let mut bad = inp.clone();
    bad.instruction = t(vec![0.0; 100], &[1, 100]);
    assert!(gm.forward(&bad).is_err());
}

fn request(cfg: &MftConfig, frames: usize, steps: usize, guidance: Guidance, seed: u64) -> SampleRequest {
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
            Guidance::Editing { .. } => Some((t(randn(&mut r, ts * cfg.feature_dim, 1.0), &[1, ts, cfg.feature_dim]), mask(|_| true, &[1, ts]))),
            _ => None,
        },
        text: Some((t(randn(&mut r, l * cfg.text_dim, 1.0), &[1, l, cfg.text_dim]), mask(|i| i < 6, &[1, l]))),
        hint: None,
        style: None,
        stack: StackMode::Masked,
    }
}

// About 70 s on lavapipe with 2 busy cores: run with `--ignored`.
#[test]
#[ignore]
fn sample_50_steps_generation_matches_candle() {
    let Some(g) = gpu() else { return };
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (m, bytes) = model(&cfg, 21);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let req = request(&cfg, 196, 50, Guidance::Generation { lambda_c: 2.5 }, 1234);
    let want = flat(&mft::sample(&m, &req, &mut |_, _| true).unwrap());
    let mut seen = Vec::new();
    let (got, stats) = gm.sample(&req, &mut |i, n| {
        seen.push((i, n));
        true
    })
    .unwrap();
    assert_eq!(got.dims(), &[1, 196, 263]);
    assert_eq!(seen, (1..=50).map(|i| (i, 50)).collect::<Vec<_>>(), "progress once per step, in order");
    let d = max_diff(&flat(&got), &want);
    eprintln!("sample 50 steps generation (mft-tiny, 196 frames): max abs diff vs candle {d:.3e}; gpu run {:.3}s", stats.run_s);
    assert!(d < 1e-3, "50-step sample max abs diff {d}");
}

#[test]
fn sample_editing_three_passes_with_hint_and_fpt2_matches_candle() {
    let Some(g) = gpu() else { return };
    let cfg = cfg_variant(128, 2, 2, 2);
    let (m, bytes) = model(&cfg, 22);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let frames = 61;
    let mut req = request(&cfg, frames, 12, Guidance::Editing { lambda_s: 1.5, lambda_c: 2.0 }, 99);
    let mut r = rng(4);
    req.hint = Some((t(randn(&mut r, frames * 66, 1.0), &[1, frames, 66]), mask(|i| i % 5 == 0, &[1, frames])));
    req.style = Some((t(randn(&mut r, 256, 1.0), &[1, 256]), mask(|_| true, &[1])));
    let want = flat(&mft::sample(&m, &req, &mut |_, _| true).unwrap());
    let (got, _) = gm.sample(&req, &mut |_, _| true).unwrap();
    let d = max_diff(&flat(&got), &want);
    eprintln!("sample 12 steps editing (d128 h2 fpt2, 61 frames): max abs diff vs candle {d:.3e}");
    assert!(d < 1e-3, "{d}");
    // Cancelling stops with an error.
    assert!(gm.sample(&req, &mut |i, _| i < 3).is_err());
}

#[test]
fn checkpoint_must_match_the_config() {
    let Some(g) = gpu() else { return };
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (_, bytes) = model(&cfg, 1);
    let mut other = cfg.clone();
    other.n_layers = 3;
    let e = GpuMft::from_bytes(g, &other, &bytes).err().expect("a 3-layer config cannot load a 2-layer checkpoint");
    assert!(e.to_string().contains("blocks."), "{e}");
    let g = gpu().unwrap();
    assert!(GpuMft::from_bytes(g, &cfg, &bytes[..bytes.len() / 2]).is_err(), "truncated checkpoint");
}
