//! `--device cuda` where there is no GPU, or in a binary built without the `cuda` feature, is one
//! clear error from every verb that takes it, said before any data is read.

use std::process::Command;

fn motionlab(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_motionlab")).args(args).output().expect("motionlab runs");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn expect_device_error(args: &[&str]) {
    let (ok, err) = motionlab(args);
    if ok {
        // A CUDA build on a machine with a GPU: the verb ran.
        let cuda_build = cfg!(feature = "cuda");
        assert!(cuda_build, "{args:?} succeeded without the cuda feature");
        return;
    }
    if cfg!(feature = "cuda") {
        assert!(err.contains("no usable NVIDIA GPU") || err.contains("--device cuda"), "{args:?}: {err}");
    } else {
        assert!(err.contains("--device cuda: this motionlab was built without the `cuda` feature"), "{args:?}: {err}");
        assert!(err.contains("scripts/build-cuda.sh"), "{args:?}: {err}");
    }
}

#[test]
fn device_cuda_without_gpu_or_feature_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("motionlab-device-{}", std::process::id()));
    let out = dir.join("run");
    let out = out.to_str().unwrap();
    // The data directory does not exist: the device error must come first.
    expect_device_error(&[
        "train",
        "--data",
        "/nonexistent",
        "--config",
        "mft-tiny",
        "--steps",
        "1",
        "-o",
        out,
        "--device",
        "cuda",
        "--no-malloc-tuning",
    ]);
    expect_device_error(&[
        "bench",
        "--config",
        "mft-tiny",
        "--backend",
        "candle",
        "--frames",
        "8",
        "--steps",
        "1",
        "--device",
        "cuda",
    ]);
    expect_device_error(&["eval", "--checkpoint", "/nonexistent", "--device", "cuda"]);
    assert!(!dir.join("run").exists(), "nothing is written before the device is open");
    // An unknown name is refused as such.
    let (ok, err) = motionlab(&["bench", "--config", "mft-tiny", "--device", "tpu"]);
    assert!(!ok && err.contains("unknown device \"tpu\""), "{err}");
}
