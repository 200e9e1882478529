//! Parameter counts of the named configs, training throughput and sampling time on this CPU.
//!
//! `cargo run --release -p mft --example bench [-- SPEC...]`: the small config (`mft-s`) is
//! measured as it is and with every extra SPEC given on the command line: a number is a
//! frames-per-token for mft-s, `DxLxF` a data-head config of width D, L blocks and F frames per
//! token (e.g. `128x4x4`). `--sample-only` skips the training measurement (for wasm runtimes:
//! `cargo build --release -p mft --example bench --target wasm32-wasip1`, then run the `.wasm`
//! under Node's WASI, see `web/bench-wasi.mjs`).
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
    let mut specs =
        vec![("mft-s".to_string(), MftConfig::named("mft-s")?), ("mft-m".to_string(), MftConfig::named("mft-m")?)];
    let sample_only = std::env::args().any(|a| a == "--sample-only");
    for a in std::env::args().skip(1).filter(|a| a != "--sample-only") {
        let mut cfg = MftConfig::named("mft-s")?;
        let dims: Vec<usize> = a.split('x').filter_map(|v| v.parse().ok()).collect();
        match dims[..] {
            [fpt] => cfg.frames_per_token = fpt,
            [d, l, fpt] => {
                cfg.d_model = d;
                cfg.n_heads = d / mft::config::HEAD_DIM;
                cfg.n_layers = l;
                cfg.frames_per_token = fpt;
            }
            _ => {
                eprintln!("ignoring {a:?}: expected FPT or DxLxF");
                continue;
            }
        }
        cfg.validate()?;
        specs.push((format!("{}x{}x{}", cfg.d_model, cfg.n_layers, cfg.frames_per_token), cfg));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for (name, cfg) in specs {
        let fpt = cfg.frames_per_token;
        println!("{name}: {} parameters", cfg.parameter_count());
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
        if !sample_only {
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
                "{name} (fpt {fpt}): training {:.2} samples/s (batch {b}, {t} frames, {l} text tokens, {:.2} s/step)",
                (b * steps) as f64 / secs,
                secs / steps as f64
            );
        }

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
        println!(
            "{name} (fpt {fpt}): sampling {secs:.2} s per 196-frame sample (50 steps, CFG 2 passes in one forward)"
        );
    }
    Ok(())
}
