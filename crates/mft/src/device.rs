//! Which candle device a verb runs on: `--device cpu` (the default) or `--device cuda[:N]`.
//!
//! One parser and one opener for `motionlab train`, `eval` and `bench`, so every verb says the
//! same thing when the GPU is not there: a binary built without the `cuda` feature
//! ([`DeviceError::NotBuilt`]), or a CUDA build on a machine where the driver finds no GPU
//! ([`DeviceError::Unavailable`]). A CUDA build needs the NVIDIA driver's `libcuda.so.1` to start
//! at all (candle links it), so "no driver" reaches the user as the loader's message before
//! `main`; `scripts/gpu-run.sh` checks for it first.

use std::fmt;
use std::str::FromStr;

use candle_core::Device;

/// A device named on the command line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeviceChoice {
    /// candle's CPU backend (rayon threads, `RAYON_NUM_THREADS`).
    #[default]
    Cpu,
    /// candle's CUDA backend on the GPU of this ordinal.
    Cuda(usize),
}

/// Why a device could not be opened or named.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DeviceError {
    /// The text is not a device name.
    #[error("unknown device {0:?}: expected cpu, cuda or cuda:N")]
    Unknown(String),
    /// The binary was built without candle's CUDA backend.
    #[error(
        "--device {0}: this motionlab was built without the `cuda` feature; build it with \
         `bash scripts/build-cuda.sh` (cargo build --release -p cli --features cuda, docs/GPU.md) or use --device cpu"
    )]
    NotBuilt(DeviceChoice),
    /// A CUDA build, but the driver gives no usable GPU of that ordinal.
    #[error(
        "--device {choice}: no usable NVIDIA GPU ({reason}); use --device cpu, or check `nvidia-smi` and the driver"
    )]
    Unavailable { choice: DeviceChoice, reason: String },
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceChoice::Cpu => f.write_str("cpu"),
            DeviceChoice::Cuda(0) => f.write_str("cuda"),
            DeviceChoice::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl FromStr for DeviceChoice {
    type Err = DeviceError;
    fn from_str(s: &str) -> Result<Self, DeviceError> {
        let t = s.trim().to_ascii_lowercase();
        match t.as_str() {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" | "gpu" => Ok(DeviceChoice::Cuda(0)),
            _ => match t.strip_prefix("cuda:").map(str::parse::<usize>) {
                Some(Ok(n)) => Ok(DeviceChoice::Cuda(n)),
                _ => Err(DeviceError::Unknown(s.to_string())),
            },
        }
    }
}

/// Whether this binary carries candle's CUDA backend (the `cuda` cargo feature).
pub const fn cuda_built() -> bool {
    cfg!(feature = "cuda")
}

impl DeviceChoice {
    /// Opens the device: the CPU always; CUDA only in a `cuda` build with a GPU of that ordinal.
    pub fn open(self) -> Result<Device, DeviceError> {
        match self {
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Cuda(_) if !cuda_built() => Err(DeviceError::NotBuilt(self)),
            DeviceChoice::Cuda(n) => {
                // cudarc reports a missing device as an error; guard against a panic in a
                // driver-version corner all the same, so the user gets one typed message.
                match std::panic::catch_unwind(|| Device::new_cuda(n)) {
                    Ok(Ok(d)) => Ok(d),
                    Ok(Err(e)) => Err(DeviceError::Unavailable { choice: self, reason: first_line(&e.to_string()) }),
                    Err(p) => {
                        let reason = p
                            .downcast_ref::<String>()
                            .cloned()
                            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
                        Err(DeviceError::Unavailable {
                            choice: self,
                            reason: reason.unwrap_or_else(|| "the CUDA driver panicked".into()),
                        })
                    }
                }
            }
        }
    }

    pub fn is_cuda(self) -> bool {
        matches!(self, DeviceChoice::Cuda(_))
    }
}

/// Parses and opens in one go: the helper the verbs call with their `--device` text.
pub fn open(name: &str) -> Result<(DeviceChoice, Device), DeviceError> {
    let choice: DeviceChoice = name.parse()?;
    Ok((choice, choice.open()?))
}

/// A short name of an opened device for logs: `cpu`, `cuda:0`.
pub fn describe(device: &Device) -> String {
    match device.location() {
        candle_core::DeviceLocation::Cpu => "cpu".into(),
        candle_core::DeviceLocation::Cuda { gpu_id } => format!("cuda:{gpu_id}"),
        candle_core::DeviceLocation::Metal { gpu_id } => format!("metal:{gpu_id}"),
    }
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or(s).trim().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse() {
        assert_eq!("cpu".parse(), Ok(DeviceChoice::Cpu));
        assert_eq!("CUDA".parse(), Ok(DeviceChoice::Cuda(0)));
        assert_eq!("cuda:1".parse(), Ok(DeviceChoice::Cuda(1)));
        assert!(matches!("cuda:x".parse::<DeviceChoice>(), Err(DeviceError::Unknown(_))));
        assert!(matches!("tpu".parse::<DeviceChoice>(), Err(DeviceError::Unknown(_))));
        assert_eq!(DeviceChoice::Cuda(0).to_string(), "cuda");
        assert_eq!(DeviceChoice::Cuda(2).to_string(), "cuda:2");
        assert_eq!(DeviceChoice::default(), DeviceChoice::Cpu);
    }

    #[test]
    fn cpu_always_opens() {
        let (c, d) = open("cpu").unwrap();
        assert_eq!(c, DeviceChoice::Cpu);
        assert!(d.is_cpu());
        assert_eq!(describe(&d), "cpu");
    }

    /// `--device cuda` where there is no GPU (CI, this crate's default build) is a typed error
    /// that says what to do, never a panic.
    #[test]
    fn cuda_without_gpu_or_feature_is_a_clear_error() {
        match open("cuda") {
            // A CUDA build on a machine with a GPU: nothing to check here.
            Ok((_, d)) => assert!(d.is_cuda()),
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with("--device cuda:"), "{msg}");
                if cuda_built() {
                    assert!(matches!(e, DeviceError::Unavailable { .. }), "{e:?}");
                    assert!(msg.contains("--device cpu"), "{msg}");
                } else {
                    assert_eq!(e, DeviceError::NotBuilt(DeviceChoice::Cuda(0)));
                    assert!(msg.contains("`cuda` feature") && msg.contains("scripts/build-cuda.sh"), "{msg}");
                }
            }
        }
    }
}
