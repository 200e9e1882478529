//! Checkpoints: safetensors weights (`model.safetensors`) plus the JSON config (`config.json`).
//!
//! Loading is strict: every parameter the config implies must be present with its shape and
//! dtype, nothing else may be there, and a truncated file names the first tensor whose bytes are
//! missing. Weights round-trip bit-exactly (f32 stored as f32).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

use crate::model::Mft;
use crate::{MftConfig, MftError, Result};

/// File name of the weights inside a checkpoint directory.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the config inside a checkpoint directory.
pub const CONFIG_FILE: &str = "config.json";

fn io_err(path: &Path, source: std::io::Error) -> MftError {
    MftError::Io { path: path.display().to_string(), source }
}

/// Serialises every variable of `varmap` (sorted by name) to safetensors bytes.
pub fn weights_to_bytes(varmap: &VarMap) -> Result<Vec<u8>> {
    let data = varmap.data().lock().expect("varmap lock");
    let sorted: BTreeMap<&String, &Tensor> = data.iter().map(|(k, v)| (k, v.as_tensor())).collect();
    safetensors::tensor::serialize(sorted, None)
        .map_err(|e| MftError::Checkpoint { path: "<memory>".into(), reason: e.to_string() })
}

/// Writes `dir/config.json` and `dir/model.safetensors` (creating `dir`).
pub fn save(dir: &Path, cfg: &MftConfig, varmap: &VarMap) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let json = serde_json::to_string_pretty(cfg).expect("config serialises");
    let cpath = dir.join(CONFIG_FILE);
    std::fs::write(&cpath, json).map_err(|e| io_err(&cpath, e))?;
    let wpath = dir.join(WEIGHTS_FILE);
    let bytes = weights_to_bytes(varmap)?;
    // Write to a temporary name first so an interrupted save never leaves a truncated file.
    let tmp = dir.join(format!("{WEIGHTS_FILE}.tmp"));
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, &wpath).map_err(|e| io_err(&wpath, e))?;
    Ok(())
}

/// Reads and validates `dir/config.json`.
pub fn read_config(dir: &Path) -> Result<MftConfig> {
    let cpath = dir.join(CONFIG_FILE);
    let s = std::fs::read_to_string(&cpath).map_err(|e| io_err(&cpath, e))?;
    MftConfig::from_json(&s)
        .map_err(|e| MftError::Checkpoint { path: cpath.display().to_string(), reason: e.to_string() })
}

/// Compares two configs field by field; the first differing field is reported.
pub fn check_config(found: &MftConfig, expected: &MftConfig) -> Result<()> {
    let a = serde_json::to_value(found).expect("config serialises");
    let b = serde_json::to_value(expected).expect("config serialises");
    if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
        for (k, va) in a {
            let vb = b.get(k).cloned().unwrap_or(serde_json::Value::Null);
            if *va != vb {
                return Err(MftError::ConfigMismatch {
                    field: k.clone(),
                    found: va.to_string(),
                    expected: vb.to_string(),
                });
            }
        }
    }
    Ok(())
}

/// Parses a safetensors buffer, checking the header and that every tensor's bytes are present
/// before anything is decoded. Errors name the offending tensor.
pub fn parse_weights(bytes: &[u8], device: &Device) -> Result<HashMap<String, Tensor>> {
    let whole = |reason: String| MftError::Checkpoint { path: WEIGHTS_FILE.into(), reason };
    if bytes.len() < 8 {
        return Err(whole(format!("{} bytes: too short for a safetensors header", bytes.len())));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    if n > 100_000_000 || 8 + n as usize > bytes.len() {
        return Err(whole(format!("header of {n} bytes does not fit in a file of {} bytes (truncated?)", bytes.len())));
    }
    let header: serde_json::Value =
        serde_json::from_slice(&bytes[8..8 + n as usize]).map_err(|e| whole(format!("header is not JSON: {e}")))?;
    let obj = header.as_object().ok_or_else(|| whole("header is not a JSON object".into()))?;
    let data_len = bytes.len() - 8 - n as usize;
    for (name, info) in obj {
        if name == "__metadata__" {
            continue;
        }
        let end = info.get("data_offsets").and_then(|o| o.get(1)).and_then(|e| e.as_u64()).ok_or_else(|| {
            MftError::CheckpointTensor { tensor: name.clone(), reason: "header entry has no data_offsets".into() }
        })?;
        if end as usize > data_len {
            return Err(MftError::CheckpointTensor {
                tensor: name.clone(),
                reason: format!("data truncated: needs {end} data bytes, the file has {data_len}"),
            });
        }
    }
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| whole(e.to_string()))?;
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        let t = candle_core::safetensors::Load::load(&view, device)
            .map_err(|e| MftError::CheckpointTensor { tensor: name.clone(), reason: e.to_string() })?;
        out.insert(name, t);
    }
    Ok(out)
}

/// The page's copy of MFT weights (f32 or f16 safetensors): every matrix of 16,384 values or more
/// as int8 rows with f16 scales, the rest as f16 (`quant`); [`parse_weights_widened`] reads it
/// back. 5.7 M parameters: 11.5 MB as f16, 5.9 MB compact.
pub fn compact_weights(bytes: &[u8]) -> Result<Vec<u8>> {
    quant::quantize(bytes, "MFT weights", |_, shape| {
        (shape.len() == 2 && shape.iter().product::<usize>() >= 16_384).then_some(quant::Scheme::Int8)
    })
    .map_err(|e| MftError::CheckpointTensor { tensor: "-".into(), reason: e.to_string() })
}

/// [`parse_weights`], with every f16/bf16 tensor widened to f32 (the web export's weights).
pub fn parse_weights_widened(bytes: &[u8], device: &Device) -> Result<HashMap<String, Tensor>> {
    // Compact weights ([`compact_weights`]) widen to f16 first; other buffers pass as they are.
    let mut tensors = if quant::is_quantized(bytes) {
        let wide = quant::widen(bytes.to_vec(), safetensors::Dtype::F16, "MFT weights")
            .map_err(|e| MftError::CheckpointTensor { tensor: "-".into(), reason: e.to_string() })?;
        parse_weights(&wide, device)?
    } else {
        parse_weights(bytes, device)?
    };
    for (name, t) in tensors.iter_mut() {
        if matches!(t.dtype(), DType::F16 | DType::BF16) {
            *t = t
                .to_dtype(DType::F32)
                .map_err(|e| MftError::CheckpointTensor { tensor: name.clone(), reason: e.to_string() })?;
        }
    }
    Ok(tensors)
}

/// Copies `tensors` into the variables of `varmap`, requiring an exact match of names, shapes
/// and dtypes in both directions.
pub fn load_into_varmap(varmap: &VarMap, tensors: HashMap<String, Tensor>) -> Result<()> {
    load_into_varmap_keeping(varmap, tensors, &[])
}

/// [`load_into_varmap`] where the parameters named in `keep` may be absent from the checkpoint:
/// they keep the value they have in `varmap` (the zero-started condition paths of
/// [`MftConfig::zero_started_parameters`] when a checkpoint starts a wider model).
pub fn load_into_varmap_keeping(varmap: &VarMap, mut tensors: HashMap<String, Tensor>, keep: &[&str]) -> Result<()> {
    let data = varmap.data().lock().expect("varmap lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        if keep.contains(&name.as_str()) && !tensors.contains_key(name) {
            continue;
        }
        let t = tensors.remove(name).ok_or_else(|| MftError::CheckpointTensor {
            tensor: name.clone(),
            reason: "missing from the checkpoint (does the checkpoint's config match?)".into(),
        })?;
        if t.dims() != var.dims() || t.dtype() != var.dtype() {
            return Err(MftError::CheckpointTensor {
                tensor: name.clone(),
                reason: format!(
                    "checkpoint has {:?} {:?}, the model expects {:?} {:?} (does the checkpoint's config match?)",
                    t.dtype(),
                    t.dims(),
                    var.dtype(),
                    var.dims()
                ),
            });
        }
        // Checkpoints are read on the CPU; a model on another device takes a copy there.
        let t = if t.device().same_device(var.device()) { t } else { t.to_device(var.device())? };
        var.set(&t)?;
    }
    if let Some(extra) = tensors.keys().min() {
        return Err(MftError::CheckpointTensor {
            tensor: extra.clone(),
            reason: "not a parameter of a model with this config".into(),
        });
    }
    Ok(())
}

/// A model loaded for training or inference, with its variables.
pub struct Loaded {
    pub config: MftConfig,
    pub varmap: VarMap,
    pub model: Mft,
}

/// Builds a model from `config` and loads `weights` (safetensors bytes) into it strictly.
pub fn from_bytes(config: &MftConfig, weights: &[u8], device: &Device) -> Result<Loaded> {
    config.validate()?;
    let tensors = parse_weights(weights, device)?;
    let varmap = VarMap::new();
    let model = Mft::init_zeros(&varmap, config, device)?;
    load_into_varmap(&varmap, tensors)?;
    Ok(Loaded { config: config.clone(), varmap, model })
}

/// Loads `dir/config.json` and `dir/model.safetensors`.
pub fn load(dir: &Path, device: &Device) -> Result<Loaded> {
    let config = read_config(dir)?;
    let wpath = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&wpath).map_err(|e| io_err(&wpath, e))?;
    from_bytes(&config, &bytes, device)
}

/// Loads a checkpoint, first requiring its config to equal `expected`.
pub fn load_expecting(dir: &Path, expected: &MftConfig, device: &Device) -> Result<Loaded> {
    let config = read_config(dir)?;
    check_config(&config, expected)?;
    load(dir, device)
}

/// An inference-only model straight from safetensors bytes (no `VarMap`), validated strictly.
pub fn inference_model(config: &MftConfig, weights: &[u8], device: &Device) -> Result<Mft> {
    let loaded = from_bytes(config, weights, device)?;
    detached_model(&loaded.varmap, config, device)
}

/// Rebuilds a model on plain tensors copied out of `varmap`, so it holds no trainable variables.
fn detached_model(varmap: &VarMap, config: &MftConfig, device: &Device) -> Result<Mft> {
    let tensors: HashMap<String, Tensor> =
        varmap.data().lock().expect("varmap lock").iter().map(|(k, v)| (k.clone(), v.as_tensor().detach())).collect();
    Mft::new(VarBuilder::from_tensors(tensors, DType::F32, device), config)
}

/// [`inference_model`] for weights stored in a narrower float type (the web export's f16): every
/// f16/bf16 tensor is widened to f32, then loaded as strictly as [`inference_model`] does.
pub fn inference_model_widened(config: &MftConfig, weights: &[u8], device: &Device) -> Result<Mft> {
    config.validate()?;
    let tensors = parse_weights_widened(weights, device)?;
    let varmap = VarMap::new();
    Mft::init_zeros(&varmap, config, device)?;
    load_into_varmap(&varmap, tensors)?;
    detached_model(&varmap, config, device)
}
