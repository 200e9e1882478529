//! Weight-space interpolation of two checkpoints of one model (as WiSE-FT mixes a fine-tune with
//! the model it started from): `w·A + (1 − w)·B` per tensor, in f32. The result is a checkpoint
//! directory with A's config, statistics, instructions, style encoder and run state (its step and
//! the tasks it excluded) and the mixed weights, and no optimizer state: a model to evaluate or
//! export (`motionlab eval`, `export-web`, `--init`), not a run to resume.
//!
//! A and B must be the same model up to zero-started parts: a tensor of A that B lacks (the
//! condition paths `mft-s-cond` adds to `mft-s`, which start at zero) mixes with zero, because a
//! model without that path computes what the same model with the path at zero computes. Every
//! other difference (a tensor of B that A lacks, another shape) is an error.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use crate::{Result, TrainError};

/// What [`average`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Averaged {
    /// Tensors found in both and mixed.
    pub mixed: usize,
    /// Tensors of A that B lacks, mixed with zero (their names).
    pub zero_started: Vec<String>,
}

/// The MFT weights of a checkpoint directory: a run's `model.safetensors` (f32) or a web model's
/// f16 weights, widened.
fn weights(dir: &Path) -> Result<HashMap<String, Tensor>> {
    let run = dir.join(mft::checkpoint::WEIGHTS_FILE);
    let web = dir.join(generation::bundle::WEB_WEIGHTS);
    let (path, wide) = if run.is_file() { (run, false) } else { (web, true) };
    let bytes = std::fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
    let parsed = if wide {
        mft::checkpoint::parse_weights_widened(&bytes, &Device::Cpu)?
    } else {
        mft::checkpoint::parse_weights(&bytes, &Device::Cpu)?
    };
    Ok(parsed)
}

/// Writes `w·A + (1 − w)·B` into `out` (see the module documentation); `0 ≤ w ≤ 1`.
pub fn average(a: &Path, b: &Path, w: f64, out: &Path) -> Result<Averaged> {
    if !(0.0..=1.0).contains(&w) {
        return Err(TrainError::invalid("weight", format!("{w}: the weight of A must be between 0 and 1")));
    }
    let config = mft::checkpoint::read_config(a)?;
    let wa = weights(a)?;
    let wb = weights(b)?;
    if let Some(extra) = wb.keys().filter(|k| !wa.contains_key(*k)).min() {
        return Err(TrainError::checkpoint(b, format!("tensor {extra} is not in {}", a.display())));
    }
    let mut mixed = HashMap::with_capacity(wa.len());
    let mut zero_started = Vec::new();
    for (name, ta) in &wa {
        let t = match wb.get(name) {
            Some(tb) if tb.dims() == ta.dims() => ((ta * w)? + (tb * (1.0 - w))?)?,
            Some(tb) => {
                return Err(TrainError::checkpoint(
                    b,
                    format!("tensor {name} is {:?} here and {:?} in {}", tb.dims(), ta.dims(), a.display()),
                ))
            }
            None => {
                zero_started.push(name.clone());
                (ta * w)?
            }
        };
        mixed.insert(name.clone(), t);
    }
    zero_started.sort();
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    // A's companions (statistics, instructions, style encoder and centroids), then the weights.
    use generation::bundle::{
        INSTRUCTIONS_FILE, STATE_FILE, STATS_FILE, STYLE_CENTROIDS_FILE, STYLE_ENCODER_CONFIG, STYLE_ENCODER_FILE,
    };
    for name in
        [STATS_FILE, INSTRUCTIONS_FILE, STYLE_ENCODER_FILE, STYLE_ENCODER_CONFIG, STYLE_CENTROIDS_FILE, STATE_FILE]
    {
        let from = a.join(name);
        if from.is_file() {
            std::fs::copy(&from, out.join(name)).map_err(|e| TrainError::io(&from, e))?;
        }
    }
    let cfg = serde_json::to_string_pretty(&config).expect("config serialises");
    let cpath = out.join(mft::checkpoint::CONFIG_FILE);
    std::fs::write(&cpath, cfg).map_err(|e| TrainError::io(&cpath, e))?;
    let wpath = out.join(mft::checkpoint::WEIGHTS_FILE);
    candle_core::safetensors::save(&mixed, &wpath)?;
    Ok(Averaged { mixed: wa.len() - zero_started.len(), zero_started })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("motionlab-average-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write(dir: &Path, tensors: &[(&str, Vec<f32>)]) {
        let cfg = mft::MftConfig::named("mft-tiny").unwrap();
        std::fs::write(dir.join(mft::checkpoint::CONFIG_FILE), serde_json::to_string(&cfg).unwrap()).unwrap();
        let map: HashMap<String, Tensor> = tensors
            .iter()
            .map(|(n, v)| (n.to_string(), Tensor::from_vec(v.clone(), v.len(), &Device::Cpu).unwrap()))
            .collect();
        candle_core::safetensors::save(&map, dir.join(mft::checkpoint::WEIGHTS_FILE)).unwrap();
    }

    #[test]
    fn mixes_shared_tensors_and_scales_zero_started_ones() {
        let (a, b, out) = (tmp("a"), tmp("b"), tmp("out"));
        write(&a, &[("x", vec![1.0, 3.0]), ("path", vec![2.0])]);
        write(&b, &[("x", vec![3.0, -1.0])]);
        let r = average(&a, &b, 0.25, &out).unwrap();
        assert_eq!(r, Averaged { mixed: 1, zero_started: vec!["path".into()] });
        let got = candle_core::safetensors::load(out.join(mft::checkpoint::WEIGHTS_FILE), &Device::Cpu).unwrap();
        assert_eq!(got["x"].to_vec1::<f32>().unwrap(), vec![2.5, 0.0]);
        assert_eq!(got["path"].to_vec1::<f32>().unwrap(), vec![0.5]);
        // B with a tensor A lacks, another shape, or a weight out of range: errors.
        write(&b, &[("x", vec![3.0, -1.0]), ("other", vec![1.0])]);
        assert!(average(&a, &b, 0.5, &out).unwrap_err().to_string().contains("other"));
        write(&b, &[("x", vec![3.0])]);
        assert!(average(&a, &b, 0.5, &out).unwrap_err().to_string().contains("[1]"));
        assert!(average(&a, &a, 1.5, &out).is_err());
    }
}
