//! A tiny model overfits one clip and then reproduces it from noise.

mod common;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use common::*;
use mft::{flow_loss, sample, FlowBatch, Guidance, SampleRequest, StackMode};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A smooth synthetic clip: every channel is a sinusoid of its own frequency and phase.
fn clip(frames: usize, dim: usize) -> Tensor {
    let mut v = Vec::with_capacity(frames * dim);
    for t in 0..frames {
        for c in 0..dim {
            let f = 0.05 + 0.01 * (c % 13) as f32;
            v.push((f * t as f32 * std::f32::consts::TAU + c as f32).sin());
        }
    }
    Tensor::from_vec(v, (1, frames, dim), &Device::Cpu).unwrap()
}

/// Trains `cfg` on one clip for `steps` AdamW steps, then samples it from noise.
/// Returns (mean loss of the first 10 steps, of the last 20, sample MSE, clip mean square).
fn overfit(cfg: &mft::MftConfig, steps: usize, frames: usize, b: usize) -> (f32, f32, f32, f32) {
    let (m, vm) = model(cfg, 1);
    let x0 = clip(frames, cfg.feature_dim);
    let instruction = randn(5, &[1, 384]);
    let text = randn(6, &[1, 3, 384]);
    let batch = FlowBatch {
        x0: x0.repeat((b, 1, 1)).unwrap(),
        target_mask: ones(&[b, frames]),
        instruction: instruction.repeat((b, 1)).unwrap(),
        source: None,
        text: Some((text.repeat((b, 1, 1)).unwrap(), ones(&[b, 3]))),
        hint: None,
        style: None,
    };
    let mut opt = AdamW::new(vm.all_vars(), ParamsAdamW { lr: 3e-3, weight_decay: 0.0, ..Default::default() }).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut first = 0.0;
    let mut last = Vec::new();
    for step in 0..steps {
        let loss = flow_loss(&m, &batch, &mut rng).unwrap();
        let l = loss.to_scalar::<f32>().unwrap();
        if step < 10 {
            first += l / 10.0;
        }
        if step >= steps - 20 {
            last.push(l);
        }
        opt.backward_step(&loss).unwrap();
    }
    let last = last.iter().sum::<f32>() / last.len() as f32;

    let req = SampleRequest {
        frames,
        steps: 50,
        guidance: Guidance::None,
        seed: 123,
        target_mask: None,
        instruction,
        uncond_instruction: None,
        source_instruction: None,
        source: None,
        text: Some((text, ones(&[1, 3]))),
        hint: None,
        style: None,
        stack: StackMode::Masked,
    };
    // Denoising error of the trained model at a few noise levels (diagnostic output).
    for s in [0.9f32, 0.5, 0.1, 0.03] {
        let eps = randn(77, &[1, frames, cfg.feature_dim]);
        let xs = ((&eps * s as f64).unwrap() + (&x0 * (1.0 - s as f64)).unwrap()).unwrap();
        let inp = mft::MftInput {
            target: xs.clone(),
            target_mask: ones(&[1, frames]),
            sigma: Tensor::new(&[s], &Device::Cpu).unwrap(),
            instruction: req.instruction.clone(),
            source: None,
            text: req.text.clone(),
            hint: None,
            style: None,
        };
        let v = m.forward(&inp).unwrap();
        let x0_hat = (&xs - (v * s as f64).unwrap()).unwrap();
        let e = (&x0_hat - &x0).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
        eprintln!("  σ = {s}: x̂0 MSE {e:.4}");
    }
    let out = sample(&m, &req, &mut |_, _| true).unwrap();
    let mse = (&out - &x0).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
    let var = x0.sqr().unwrap().mean_all().unwrap().to_scalar::<f32>().unwrap();
    eprintln!(
        "{:?} fpt {}: loss first {first:.4} last {last:.4}; sample MSE {mse:.4} (clip mean square {var:.4})",
        cfg.prediction, cfg.frames_per_token
    );
    (first, last, mse, var)
}

/// About 28 s on the shared 2-core machine (600 AdamW steps), hence ignored by default:
/// `cargo test -p mft --test overfit -- --include-ignored --nocapture`.
#[test]
#[ignore]
fn tiny_model_overfits_one_clip_and_reproduces_it() {
    let mut cfg = tiny();
    cfg.frames_per_token = 2;
    let (first, last, mse, var) = overfit(&cfg, 600, 16, 4);
    assert!(last < first / 8.0, "loss fell only from {first} to {last}");
    assert!(mse < 0.25 * var, "sample MSE {mse} vs clip power {var}");
}

/// Evidence for the `Data` parametrisation of small configs: with 263·fpt input channels per
/// token and only 64 model channels, a velocity head cannot see (and so cannot remove) most of
/// the noise. Slow (~40 s), hence ignored by default.
#[test]
#[ignore]
fn velocity_head_cannot_denoise_through_a_narrow_token() {
    let mut cfg = tiny();
    cfg.frames_per_token = 2;
    cfg.prediction = mft::Prediction::Velocity;
    let (_, _, mse_v, var) = overfit(&cfg, 250, 16, 8);
    cfg.prediction = mft::Prediction::Data;
    let (_, _, mse_d, _) = overfit(&cfg, 250, 16, 8);
    assert!(mse_v > 0.3 * var && mse_d < 0.05 * var, "velocity {mse_v}, data {mse_d}, clip {var}");
}
