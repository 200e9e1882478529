//! Parameter counts of the named configs, training throughput and sampling time on this CPU.
//!
//! `cargo run --release -p mft --example bench [-- FPT...]`: the small config (`mft-s`) is
//! measured with its own frames-per-token and with every extra FPT given on the command line.
//! Training: batch 32, 196-frame targets, a 16-token text stream, AdamW. Sampling: one
//! 196-frame text-to-motion sample, 50 Euler steps, 2 CFG passes stacked in one forward.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use mft::{flow_loss, sample, FlowBatch, Guidance, Mft, MftConfig, SampleRequest, StackMode};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn randn(rng: &mut ChaCha8Rng, shape: &[usize]) -> Tensor {
    let n = shape.iter().product();
    Tensor::from_vec(mft::sampler::standard_normals(rng, n), shape, &Device::Cpu).unwrap()
}

fn main() -> mft::Result<()> {
    let dev = Device::Cpu;
    for name in MftConfig::NAMES {
        let cfg = MftConfig::named(name)?;
        println!(
            "{name}: d {} × {} layers × {} heads, {} frames/token, {:?} head: {} parameters ({:.1} M)",
            cfg.d_model,
            cfg.n_layers,
            cfg.n_heads,
            cfg.frames_per_token,
            cfg.prediction,
            cfg.parameter_count(),
            cfg.parameter_count() as f64 / 1e6
        );
    }
    let mut fpts = vec![MftConfig::named("mft-s")?.frames_per_token];
    fpts.extend(std::env::args().skip(1).filter_map(|a| a.parse::<usize>().ok()));
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for fpt in fpts {
        let mut cfg = MftConfig::named("mft-s")?;
        cfg.frames_per_token = fpt;
        let varmap = VarMap::new();
        let model = Mft::init_seeded(&varmap, &cfg, 0, &dev)?;
        let (b, t, l) = (32, 196, 16);
        let batch = FlowBatch {
            x0: randn(&mut rng, &[b, t, 263]),
            target_mask: Tensor::ones((b, t), DType::F32, &dev)?,
            instruction: randn(&mut rng, &[b, 384]),
            source: None,
            text: Some((randn(&mut rng, &[b, l, 384]), Tensor::ones((b, l), DType::F32, &dev)?)),
            hint: None,
            style: None,
        };
        let mut opt = AdamW::new(varmap.all_vars(), ParamsAdamW { lr: 1e-4, ..Default::default() })?;
        let loss = flow_loss(&model, &batch, &mut rng)?;
        opt.backward_step(&loss)?; // warm-up
        let steps = 3;
        let start = Instant::now();
        for _ in 0..steps {
            let loss = flow_loss(&model, &batch, &mut rng)?;
            opt.backward_step(&loss)?;
        }
        let secs = start.elapsed().as_secs_f64();
        println!(
            "mft-s fpt {fpt}: training {:.2} samples/s (batch {b}, {t} frames, {l} text tokens, {:.2} s/step)",
            (b * steps) as f64 / secs,
            secs / steps as f64
        );

        let req = SampleRequest {
            frames: 196,
            steps: 50,
            guidance: Guidance::Generation { lambda_c: 5.75 },
            seed: 1,
            target_mask: None,
            instruction: randn(&mut rng, &[1, 384]),
            uncond_instruction: Some(randn(&mut rng, &[1, 384])),
            source_instruction: None,
            source: None,
            text: Some((randn(&mut rng, &[1, l, 384]), Tensor::ones((1, l), DType::F32, &dev)?)),
            hint: None,
            style: None,
            stack: StackMode::Masked,
        };
        let start = Instant::now();
        let out = sample(&model, &req, &mut |_, _| true)?;
        let secs = start.elapsed().as_secs_f64();
        assert_eq!(out.dims(), [1, 196, 263]);
        println!("mft-s fpt {fpt}: sampling {secs:.2} s per 196-frame sample (50 steps, CFG 2 passes in one forward)");
    }
    Ok(())
}
