//! The MiniLM encoder: text -> per-token last hidden states and the sentence embedding.
//!
//! The wheel's `tokenizer.json` pads every input to 128 tokens and truncates at 128; both are
//! replaced here (padding off, truncation at [`MAX_TOKENS`] with `[CLS]`/`[SEP]` kept), so the
//! states are those of the real tokens only. Batches are padded to their longest member and
//! the padding is masked out of attention and pooling, giving the same result as one at a time.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::bert::{BertModel, Config};
use safetensors::tensor::{Dtype, SafeTensors};
use tokenizers::{Tokenizer, TruncationParams};

use crate::error::{Result, TextError};
use crate::weights::{self, CONFIG, MODEL_F16, MODEL_F32, TOKENIZER};
use crate::{HIDDEN, MAX_TOKENS};

/// The encoding of one text.
#[derive(Clone, Debug)]
pub struct Encoded {
    /// Token ids, `[CLS]` (101) first and `[SEP]` (102) last; `L = ids.len() <= MAX_TOKENS`.
    pub ids: Vec<u32>,
    /// Last hidden states, `(L, 384)` f32 on the CPU, `[CLS]` and `[SEP]` included.
    pub tokens: Tensor,
    /// Mean of the `L` token states, L2-normalised: 384 values.
    pub sentence: Vec<f32>,
    /// L2 norm of the mean before normalisation.
    pub pooled_norm: f32,
    /// Whether the text was longer than `MAX_TOKENS` tokens and cut.
    pub truncated: bool,
}

/// all-MiniLM-L6-v2 on candle (CPU, computing in f32), with its tokenizer.
pub struct TextEncoder {
    model: BertModel,
    tokenizer: Tokenizer,
    device: Device,
    fingerprint: Option<String>,
}

impl TextEncoder {
    /// Loads the f32 weights of an installed folder (see [`crate::weights`]).
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_weights_file(dir, MODEL_F32)
    }

    /// Loads the f16 weights of an installed folder (computing in f32, as the browser does).
    pub fn load_f16(dir: &Path) -> Result<Self> {
        Self::load_weights_file(dir, MODEL_F16)
    }

    /// Loads an installed folder using the weights file `weights_file` in it. The fingerprint is
    /// that file's sha256 from `manifest.json` when the manifest lists it.
    pub fn load_weights_file(dir: &Path, weights_file: &str) -> Result<Self> {
        let read = |name: &str| -> Result<Vec<u8>> {
            let path = dir.join(name);
            if !path.is_file() {
                return Err(TextError::NotInstalled { dir: dir.to_path_buf(), missing: name.to_string() });
            }
            std::fs::read(&path).map_err(|e| TextError::io(&path, e))
        };
        let weights_bytes = read(weights_file)?;
        let tokenizer_json = read(TOKENIZER)?;
        let config_json = read(CONFIG)?;
        let fingerprint = weights::read_manifest(dir).ok().and_then(|m| m.sha256_of(weights_file).map(str::to_string));
        let what = dir.join(weights_file).display().to_string();
        let mut enc = Self::build(weights_bytes, &tokenizer_json, &config_json, &what)?;
        enc.fingerprint = fingerprint;
        Ok(enc)
    }

    /// Builds the encoder from the contents of a weights file (F32, F16 or compact safetensors),
    /// `tokenizer.json` and `config.json` (the browser's path: bytes from `fetch`).
    pub fn from_bytes(weights: Vec<u8>, tokenizer_json: &[u8], config_json: &[u8]) -> Result<Self> {
        Self::build(weights, tokenizer_json, config_json, "text encoder weights")
    }

    fn build(weights: Vec<u8>, tokenizer_json: &[u8], config_json: &[u8], what: &str) -> Result<Self> {
        // Compact weights (`model.quant.safetensors`) widen to f16 first; other files pass as they are.
        let weights = if quant::is_quantized(&weights) {
            quant::widen(weights, safetensors::Dtype::F16, what).map_err(|e| TextError::Quant(e.to_string()))?
        } else {
            weights
        };
        check_weights(&weights, what)?;
        let config: Config = serde_json::from_slice(config_json)
            .map_err(|source| TextError::Json { what: CONFIG.to_string(), source })?;
        check_config(config_json)?;

        let device = Device::Cpu;
        let vb = VarBuilder::from_buffered_safetensors(weights, DType::F32, &device)
            .map_err(TextError::candle(what.to_string()))?;
        let model = BertModel::load(vb, &config).map_err(TextError::candle(format!("{what}: loading BERT")))?;

        let mut tokenizer =
            Tokenizer::from_bytes(tokenizer_json).map_err(|e| TextError::Tokenizer(format!("{TOKENIZER}: {e}")))?;
        tokenizer.with_padding(None);
        tokenizer
            .with_truncation(Some(TruncationParams { max_length: MAX_TOKENS, ..Default::default() }))
            .map_err(|e| TextError::Tokenizer(format!("setting truncation: {e}")))?;
        Ok(Self { model, tokenizer, device, fingerprint: None })
    }

    /// sha256 of the weights this encoder was loaded from, when known (from the manifest).
    pub fn fingerprint(&self) -> Option<&str> {
        self.fingerprint.as_deref()
    }

    /// Sets the fingerprint (e.g. for an encoder built with [`TextEncoder::from_bytes`]).
    pub fn with_fingerprint(mut self, fingerprint: impl Into<String>) -> Self {
        self.fingerprint = Some(fingerprint.into());
        self
    }

    /// Token ids of `text` with `[CLS]`/`[SEP]`, truncated to `MAX_TOKENS`; and whether it was cut.
    pub fn tokenize(&self, text: &str) -> Result<(Vec<u32>, bool)> {
        let enc = self
            .tokenizer
            .encode(text, true)
            .map_err(|e| TextError::Tokenizer(format!("encoding {:?}: {e}", preview(text))))?;
        Ok((enc.get_ids().to_vec(), !enc.get_overflowing().is_empty()))
    }

    /// Encodes one text.
    pub fn encode(&self, text: &str) -> Result<Encoded> {
        let (ids, truncated) = self.tokenize(text)?;
        let what = || format!("encoding {:?}", preview(text));
        let n = ids.len();
        let input = Tensor::from_vec(ids.clone(), (1, n), &self.device).map_err(TextError::candle(what()))?;
        let types = input.zeros_like().map_err(TextError::candle(what()))?;
        let mask = input.ones_like().map_err(TextError::candle(what()))?;
        let hidden = self.model.forward(&input, &types, Some(&mask)).map_err(TextError::candle(what()))?; // (1, L, 384)
        let tokens = hidden.squeeze(0).map_err(TextError::candle(what()))?; // (L, 384)
        finish(ids, tokens, truncated).map_err(TextError::candle(what()))
    }

    /// Encodes several texts in one forward pass (padded to the longest, padding masked);
    /// gives the same results as [`TextEncoder::encode`] on each, to float rounding.
    pub fn encode_batch(&self, texts: &[&str]) -> Result<Vec<Encoded>> {
        if texts.is_empty() {
            return Ok(Vec::new());
        }
        let mut all = Vec::with_capacity(texts.len());
        for t in texts {
            all.push(self.tokenize(t)?);
        }
        let b = texts.len();
        let l = all.iter().map(|(ids, _)| ids.len()).max().unwrap_or(0);
        let mut ids_flat = vec![0u32; b * l];
        let mut mask_flat = vec![0u32; b * l];
        for (i, (ids, _)) in all.iter().enumerate() {
            ids_flat[i * l..i * l + ids.len()].copy_from_slice(ids);
            mask_flat[i * l..i * l + ids.len()].fill(1);
        }
        let what = || format!("encoding a batch of {b} texts");
        let input = Tensor::from_vec(ids_flat, (b, l), &self.device).map_err(TextError::candle(what()))?;
        let mask = Tensor::from_vec(mask_flat, (b, l), &self.device).map_err(TextError::candle(what()))?;
        let types = input.zeros_like().map_err(TextError::candle(what()))?;
        let hidden = self.model.forward(&input, &types, Some(&mask)).map_err(TextError::candle(what()))?; // (B, L, 384)
        let mut out = Vec::with_capacity(b);
        for (i, (ids, truncated)) in all.into_iter().enumerate() {
            let n = ids.len();
            let tokens = hidden
                .get(i)
                .and_then(|h| h.narrow(0, 0, n))
                .and_then(|h| h.copy()) // own storage, not a view of the whole batch
                .map_err(TextError::candle(what()))?;
            out.push(finish(ids, tokens, truncated).map_err(TextError::candle(what()))?);
        }
        Ok(out)
    }
}

/// Mean-pools `(L, 384)` states (every row is a real token) and normalises.
fn finish(ids: Vec<u32>, tokens: Tensor, truncated: bool) -> candle_core::Result<Encoded> {
    let n = ids.len();
    let rows = tokens.to_vec2::<f32>()?;
    let mut pooled = vec![0f64; HIDDEN];
    for row in &rows {
        for (p, v) in pooled.iter_mut().zip(row) {
            *p += *v as f64;
        }
    }
    let n_f = n.max(1) as f64;
    pooled.iter_mut().for_each(|p| *p /= n_f);
    let norm = pooled.iter().map(|p| p * p).sum::<f64>().sqrt();
    let denom = norm.max(1e-12);
    let sentence = pooled.iter().map(|p| (p / denom) as f32).collect();
    Ok(Encoded { ids, tokens, sentence, pooled_norm: norm as f32, truncated })
}

/// Parses the safetensors header and checks the float tensors are F32 or F16, so a truncated
/// or foreign file fails here with a clear message rather than inside the model.
fn check_weights(bytes: &[u8], what: &str) -> Result<()> {
    let st =
        SafeTensors::deserialize(bytes).map_err(|source| TextError::Safetensors { what: what.to_string(), source })?;
    for (name, view) in st.tensors() {
        match view.dtype() {
            Dtype::F32 | Dtype::F16 | Dtype::BF16 => {}
            Dtype::I64 if name.ends_with("position_ids") => {}
            other => {
                return Err(TextError::Tensor {
                    what: what.to_string(),
                    tensor: name,
                    message: format!("dtype {other:?}, expected F32 or F16"),
                })
            }
        }
    }
    Ok(())
}

/// The config must describe the model this crate's constants assume.
fn check_config(config_json: &[u8]) -> Result<()> {
    let v: serde_json::Value =
        serde_json::from_slice(config_json).map_err(|source| TextError::Json { what: CONFIG.to_string(), source })?;
    let get = |k: &str| v.get(k).and_then(|x| x.as_u64());
    if get("hidden_size") != Some(HIDDEN as u64) {
        return Err(TextError::Config {
            what: CONFIG.to_string(),
            message: format!("hidden_size is {:?}, expected {HIDDEN}", v.get("hidden_size")),
        });
    }
    match get("max_position_embeddings") {
        Some(p) if p >= MAX_TOKENS as u64 => Ok(()),
        other => Err(TextError::Config {
            what: CONFIG.to_string(),
            message: format!("max_position_embeddings is {other:?}, need at least {MAX_TOKENS}"),
        }),
    }
}

/// The start of a text for error messages.
fn preview(text: &str) -> String {
    let mut s: String = text.chars().take(60).collect();
    if s.len() < text.len() {
        s.push('…');
    }
    s
}
