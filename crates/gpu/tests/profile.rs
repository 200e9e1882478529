//! Where the time of one Euler step goes on this machine's adapter: each kernel kind of an
//! mft-tiny step (196 frames, CFG with 2 passes, a 9-token text) submitted on its own.
//! Ignored (a measurement, ~20 s on lavapipe): `cargo test --release -p gpu --test profile -- --ignored --nocapture`.
#![cfg(not(target_arch = "wasm32"))]

mod common;

use common::model_cases::*;
use gpu::GpuMft;
use mft::{Guidance, MftConfig};

#[test]
#[ignore]
fn time_per_kernel_kind_of_one_step() {
    let Some(g) = common::gpu() else { return };
    let adapter = g.adapter().to_string();
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let (_, bytes) = model(&cfg, 21);
    let gm = GpuMft::from_bytes(g, &cfg, &bytes).unwrap();
    let req = request(&cfg, 196, 10, Guidance::Generation { lambda_c: 2.5 }, 1234);
    let rows = pollster::block_on(gm.profile_step_async(&req, 5)).unwrap();
    let total: f64 = rows.iter().map(|r| r.2).sum();
    eprintln!("adapter {adapter}: one mft-tiny step (196 frames, 2 passes), kernel kinds submitted separately");
    for (op, n, s) in &rows {
        eprintln!("  {:<16} {:>4} dispatches  {:>8.2} ms  {:>5.1} %", format!("{op:?}"), n, s * 1e3, 100.0 * s / total);
    }
    eprintln!("  sum {:.2} ms per step", total * 1e3);
    assert!(rows.iter().any(|r| r.0 == gpu::Op::Matmul) && rows.iter().any(|r| r.0 == gpu::Op::Attention));
    assert!(total > 0.0);
}
