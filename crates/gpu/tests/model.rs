//! The GPU forward and the whole GPU sampler against the candle model, on the same randomly
//! initialised checkpoint (safetensors bytes), seed and inputs. The same cases run in headless
//! Chromium's WebGPU from `tests/web_model.rs` (smaller sizes).
#![cfg(not(target_arch = "wasm32"))]

mod common;

use common::model_cases::*;
use mft::MftConfig;
use pollster::block_on;

#[test]
fn forward_matches_candle_all_streams() {
    for (name, cfg, frames) in [
        ("mft-tiny", MftConfig::named("mft-tiny").unwrap(), 37usize),
        ("d128 h2 l3 fpt4", cfg_variant(128, 2, 3, 4), 38),
        ("velocity head d128 h2", MftConfig { prediction: mft::Prediction::Velocity, ..cfg_variant(128, 2, 2, 1) }, 29),
        ("mft-s-cond", MftConfig::named("mft-s-cond").unwrap(), 41),
    ] {
        let Some(g) = common::gpu() else { return };
        block_on(forward_all_streams(g, name, &cfg, 3, frames));
    }
}

#[test]
fn forward_matches_candle_target_only_and_batch_one() {
    let Some(g) = common::gpu() else { return };
    block_on(forward_target_only_and_bad_shape(g, 65));
}

// About 70 s on lavapipe with 2 busy cores: run with `--ignored`.
#[test]
#[ignore]
fn sample_50_steps_generation_matches_candle() {
    let Some(g) = common::gpu() else { return };
    block_on(sample_generation(g, &MftConfig::named("mft-tiny").unwrap(), 196, 50, 1e-3));
}

#[test]
fn sample_editing_three_passes_with_hint_and_fpt2_matches_candle() {
    let Some(g) = common::gpu() else { return };
    block_on(sample_editing(g, 61, 12));
}

#[test]
fn checkpoint_must_match_the_config() {
    let Some(g) = common::gpu() else { return };
    common::model_cases::checkpoint_must_match_the_config(g, common::gpu().unwrap());
}
