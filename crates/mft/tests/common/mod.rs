//! Helpers shared by the integration tests.
#![allow(dead_code)]

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use mft::{Mft, MftConfig, MftInput};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub fn tiny() -> MftConfig {
    MftConfig::named("mft-tiny").unwrap()
}

pub fn model(cfg: &MftConfig, seed: u64) -> (Mft, VarMap) {
    let vm = VarMap::new();
    let m = Mft::init_seeded(&vm, cfg, seed, &Device::Cpu).unwrap();
    (m, vm)
}

/// Deterministic standard normal tensor.
pub fn randn(seed: u64, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Tensor::from_vec(mft::sampler::standard_normals(&mut rng, n), shape, &Device::Cpu).unwrap()
}

pub fn ones(shape: &[usize]) -> Tensor {
    Tensor::ones(shape, DType::F32, &Device::Cpu).unwrap()
}

/// Frame mask (B, T) with `valid[b]` leading valid frames.
pub fn length_mask(valid: &[usize], t: usize) -> Tensor {
    let mut v = Vec::new();
    for &n in valid {
        for i in 0..t {
            v.push(if i < n { 1f32 } else { 0.0 });
        }
    }
    Tensor::from_vec(v, (valid.len(), t), &Device::Cpu).unwrap()
}

/// An input with every stream present: target T frames, source Ts, text L tokens.
pub fn full_input(cfg: &MftConfig, b: usize, t: usize, ts: usize, l: usize, seed: u64) -> MftInput {
    MftInput {
        target: randn(seed, &[b, t, cfg.feature_dim]),
        target_mask: ones(&[b, t]),
        sigma: Tensor::from_vec((0..b).map(|i| 0.2 + 0.6 * i as f32 / b.max(1) as f32).collect(), b, &Device::Cpu)
            .unwrap(),
        instruction: randn(seed + 1, &[b, cfg.instruction_dim]),
        source: Some((randn(seed + 2, &[b, ts, cfg.feature_dim]), ones(&[b, ts]))),
        text: Some((randn(seed + 3, &[b, l, cfg.text_dim]), ones(&[b, l]))),
        hint: Some((randn(seed + 4, &[b, t, cfg.hint_dim]), ones(&[b, t]))),
        style: Some((randn(seed + 5, &[b, cfg.style_dim]), ones(&[b]))),
    }
}

pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}

pub fn max_abs(a: &Tensor) -> f32 {
    a.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}
