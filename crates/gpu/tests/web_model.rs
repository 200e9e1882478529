//! The GPU forward and a few Euler steps of the GPU sampler against candle in the same wasm
//! module, in headless Chromium's WebGPU (SwiftShader where there is no GPU, ~0.2 GFLOP/s: the
//! sizes are small). Also prints the browser GPU vs wasm CPU time of one small sample.
//! `cargo test --release -p gpu --target wasm32-unknown-unknown --test web_model`.
#![cfg(target_arch = "wasm32")]

mod common;

use common::model_cases::*;
use mft::MftConfig;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
async fn forward_matches_candle_all_streams() {
    let cfg = MftConfig::named("mft-tiny").unwrap();
    forward_all_streams(common::web_gpu().await, "mft-tiny", &cfg, 2, 21).await;
    let cfg = MftConfig { aligned_hint: true, pooled_text: true, ..cfg_variant(128, 2, 1, 4) };
    forward_all_streams(common::web_gpu().await, "d128 h2 l1 fpt4, aligned hint, pooled text", &cfg, 2, 18).await;
}

#[wasm_bindgen_test]
async fn forward_matches_candle_target_only_and_batch_one() {
    forward_target_only_and_bad_shape(common::web_gpu().await, 33).await;
}

#[wasm_bindgen_test]
async fn sample_4_steps_generation_matches_candle() {
    let cfg = MftConfig::named("mft-tiny").unwrap();
    sample_generation(common::web_gpu().await, &cfg, 40, 4, 1e-3).await;
}

#[wasm_bindgen_test]
async fn sample_3_steps_editing_with_hint_and_style_matches_candle() {
    sample_editing(common::web_gpu().await, 21, 3).await;
}

#[wasm_bindgen_test]
async fn checkpoint_must_match_the_config() {
    let (g1, g2) = (common::web_gpu().await, common::web_gpu().await);
    common::model_cases::checkpoint_must_match_the_config(g1, g2);
}

/// The figure: one mft-tiny sample (196 frames, 10 Euler steps, CFG with 2 passes, a 9-token
/// text) on the browser's WebGPU vs candle in this wasm module (single-threaded CPU).
#[wasm_bindgen_test]
async fn timing_browser_gpu_vs_wasm_cpu_one_sample() {
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let g = common::web_gpu().await;
    let adapter = g.adapter().to_string();
    let s = sample_generation(g, &cfg, 196, 10, 1e-3).await;
    wasm_bindgen_test::console_log!(
        "FIGURE browser: mft-tiny 196 frames 10 steps CFG: WebGPU [{adapter}] {:.3} s, wasm CPU (candle) {:.3} s, ratio gpu/cpu {:.2}, max abs diff {:.2e}",
        s.gpu_s, s.cpu_s, s.gpu_s / s.cpu_s, s.max_abs_diff
    );
}
