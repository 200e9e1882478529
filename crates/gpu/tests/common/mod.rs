//! Shared test helpers: the device (a missing adapter FAILS unless `MOTIONLAB_GPU_TESTS=skip`),
//! seeded random data, comparisons, and the test cases shared by the native and browser tests.
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Prints a line: stderr natively, the browser console (shown by the test runner) in wasm.
macro_rules! note {
    ($($t:tt)*) => {{
        #[cfg(target_arch = "wasm32")]
        wasm_bindgen_test::console_log!($($t)*);
        #[cfg(not(target_arch = "wasm32"))]
        eprintln!($($t)*);
    }};
}

pub mod kernel_cases;
pub mod model_cases;

/// The device for a test, or `None` when GPU tests are explicitly skipped.
#[cfg(not(target_arch = "wasm32"))]
pub fn gpu() -> Option<gpu::Gpu> {
    if std::env::var("MOTIONLAB_GPU_TESTS").as_deref() == Ok("skip") {
        eprintln!("MOTIONLAB_GPU_TESTS=skip: GPU test skipped");
        return None;
    }
    match gpu::Gpu::new(gpu::BackendChoice::Auto) {
        Ok(g) => Some(g),
        Err(e) => panic!("no usable GPU adapter ({e}); install mesa-vulkan-drivers or set MOTIONLAB_GPU_TESTS=skip"),
    }
}

/// The browser's WebGPU device; a missing adapter fails the test (the runner must start
/// Chromium with `--enable-unsafe-webgpu`, see `webdriver.json`).
#[cfg(target_arch = "wasm32")]
pub async fn web_gpu() -> gpu::Gpu {
    match gpu::Gpu::new_async(gpu::BackendChoice::Auto).await {
        Ok(g) => g,
        Err(e) => panic!("no usable WebGPU adapter ({e}); start Chromium with --enable-unsafe-webgpu (webdriver.json)"),
    }
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn randn(r: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| (r.random::<f32>() * 2.0 - 1.0) * scale).collect()
}

/// Max |a − b|, asserting equal lengths and finite values.
pub fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let mut m = 0f32;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(x.is_finite(), "GPU value {i} is not finite: {x}");
        m = m.max((x - y).abs());
    }
    m
}

pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    let d = max_diff(got, want);
    assert!(d <= tol, "{what}: max abs diff {d} > {tol}");
}
