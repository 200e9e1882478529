//! Embeddings of many strings (captions, edit texts, instruction strings), computed once and
//! kept in one safetensors file.
//!
//! File layout (`N` distinct strings, `T` = sum of their token counts):
//!
//! | tensor | dtype | shape | what |
//! | --- | --- | --- | --- |
//! | `sentence` | F32 | `(N, 384)` | normalised sentence embeddings |
//! | `tokens` | F16 | `(T, 384)` | token states of every string, one after another |
//! | `lengths` | U32 | `(N)` | token count of each string, `1..=MAX_TOKENS` |
//!
//! The header metadata holds `format` (= [`FORMAT`]), `strings` (a JSON array of the `N`
//! strings, in the row order), `encoder` (the encoder's fingerprint, or empty) and
//! `max_tokens`. Strings are keys as they are: no trimming or case folding.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::error::{Result, TextError};
use crate::{TextEncoder, HIDDEN, MAX_TOKENS};

/// Value of the `format` metadata key.
pub const FORMAT: &str = "motionlab-text-cache/1";

/// How many strings go through the encoder in one forward pass while building.
const BUILD_BATCH: usize = 16;

/// Token states and sentence embeddings of a fixed set of strings.
#[derive(Clone, Debug)]
pub struct EmbeddingCache {
    strings: Vec<String>,
    index: HashMap<String, usize>,
    /// Row offsets into `tokens`: string `i` has rows `offsets[i]..offsets[i + 1]`. Length N+1.
    offsets: Vec<usize>,
    /// `N * 384` sentence embeddings.
    sentences: Vec<f32>,
    /// `T * 384` token states.
    tokens: Vec<half::f16>,
    encoder: Option<String>,
}

impl EmbeddingCache {
    /// Encodes every distinct string of `strings` (first occurrence order), writes the cache to
    /// `path` and returns it. `progress(done, total)` is called after each batch.
    pub fn build<S: AsRef<str>>(
        encoder: &TextEncoder,
        strings: &[S],
        path: &Path,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        let mut unique: Vec<String> = Vec::new();
        let mut index: HashMap<String, usize> = HashMap::new();
        for s in strings {
            let s = s.as_ref();
            if !index.contains_key(s) {
                index.insert(s.to_string(), unique.len());
                unique.push(s.to_string());
            }
        }
        let n = unique.len();
        // Batch strings of similar length together so little padding is computed.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| unique[i].len());

        let mut per_string: Vec<Option<(Vec<half::f16>, Vec<f32>)>> = vec![None; n];
        let mut done = 0;
        progress(0, n);
        for chunk in order.chunks(BUILD_BATCH) {
            let texts: Vec<&str> = chunk.iter().map(|&i| unique[i].as_str()).collect();
            let encoded = encoder.encode_batch(&texts)?;
            for (&i, e) in chunk.iter().zip(encoded) {
                let states = e
                    .tokens
                    .flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .map_err(TextError::candle(format!("reading token states of {:?}", unique[i])))?;
                per_string[i] = Some((states.into_iter().map(half::f16::from_f32).collect(), e.sentence));
            }
            done += chunk.len();
            progress(done, n);
        }

        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0);
        let mut tokens = Vec::new();
        let mut sentences = Vec::with_capacity(n * HIDDEN);
        for entry in per_string {
            // Every index was in exactly one chunk.
            let (states, sentence) = entry.ok_or_else(|| TextError::Cache {
                path: path.to_path_buf(),
                message: "internal: a string was not encoded".to_string(),
            })?;
            tokens.extend_from_slice(&states);
            offsets.push(tokens.len() / HIDDEN);
            sentences.extend_from_slice(&sentence);
        }
        let cache = Self {
            strings: unique,
            index,
            offsets,
            sentences,
            tokens,
            encoder: encoder.fingerprint().map(str::to_string),
        };
        cache.save(path)?;
        Ok(cache)
    }

    /// The cache at `path` when it holds every string of `strings`; otherwise (missing or
    /// incomplete) built with the encoder installed in `encoder_dir` and written to `path`.
    /// `log` hears what is done.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn load_or_build<S: AsRef<str>>(
        path: &Path,
        strings: &[S],
        encoder_dir: &Path,
        log: &mut dyn FnMut(String),
    ) -> Result<Self> {
        if path.exists() {
            let cache = Self::load(path)?;
            let missing = strings.iter().filter(|t| !cache.contains(t.as_ref())).count();
            if missing == 0 {
                return Ok(cache);
            }
            log(format!("text cache {} lacks {missing} of {} strings: rebuilding", path.display(), strings.len()));
        }
        let encoder = TextEncoder::load(encoder_dir)?;
        log(format!("encoding {} strings into {}", strings.len(), path.display()));
        let t0 = std::time::Instant::now();
        let cache = Self::build(&encoder, strings, path, |_, _| {})?;
        log(format!("text cache built in {:.1} s", t0.elapsed().as_secs_f64()));
        Ok(cache)
    }

    /// Writes the cache to `path` (via a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<()> {
        let err = |message: String| TextError::Cache { path: path.to_path_buf(), message };
        let n = self.strings.len();
        let t = self.tokens.len() / HIDDEN;
        let sentence_bytes: Vec<u8> = self.sentences.iter().flat_map(|v| v.to_le_bytes()).collect();
        let token_bytes: Vec<u8> = self.tokens.iter().flat_map(|v| v.to_le_bytes()).collect();
        let length_bytes: Vec<u8> =
            self.offsets.windows(2).flat_map(|w| ((w[1] - w[0]) as u32).to_le_bytes()).collect();
        fn view(dtype: Dtype, shape: Vec<usize>, data: &[u8]) -> std::result::Result<TensorView<'_>, String> {
            TensorView::new(dtype, shape, data).map_err(|e| format!("building tensor: {e}"))
        }
        let views = vec![
            ("sentence", view(Dtype::F32, vec![n, HIDDEN], &sentence_bytes).map_err(err)?),
            ("tokens", view(Dtype::F16, vec![t, HIDDEN], &token_bytes).map_err(err)?),
            ("lengths", view(Dtype::U32, vec![n], &length_bytes).map_err(err)?),
        ];
        let strings_json = serde_json::to_string(&self.strings).map_err(|e| err(format!("strings: {e}")))?;
        let metadata = HashMap::from([
            ("format".to_string(), FORMAT.to_string()),
            ("strings".to_string(), strings_json),
            ("encoder".to_string(), self.encoder.clone().unwrap_or_default()),
            ("max_tokens".to_string(), MAX_TOKENS.to_string()),
        ]);
        let bytes = safetensors::serialize(views, Some(metadata)).map_err(|e| err(format!("serialising: {e}")))?;
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| TextError::io(parent, e))?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".partial");
        let tmp = PathBuf::from(tmp);
        std::fs::write(&tmp, &bytes).map_err(|e| TextError::io(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| TextError::io(path, e))
    }

    /// Reads a cache written by [`EmbeddingCache::build`] / [`EmbeddingCache::save`], checking
    /// that every tensor, length and string agrees with the others.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| TextError::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses the bytes of a cache file; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let err = |message: String| TextError::Cache { path: path.to_path_buf(), message };
        let (_, meta) =
            SafeTensors::read_metadata(bytes).map_err(|e| err(format!("not a valid safetensors file: {e}")))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| err(format!("not a valid safetensors file: {e}")))?;
        let md = meta.metadata().clone().unwrap_or_default();
        match md.get("format") {
            Some(f) if f == FORMAT => {}
            other => return Err(err(format!("metadata format is {other:?}, expected {FORMAT:?}"))),
        }
        let strings: Vec<String> =
            serde_json::from_str(md.get("strings").ok_or_else(|| err("no `strings` metadata".into()))?)
                .map_err(|e| err(format!("`strings` metadata is not a JSON list of strings: {e}")))?;
        let n = strings.len();
        let mut index = HashMap::with_capacity(n);
        for (i, s) in strings.iter().enumerate() {
            if index.insert(s.clone(), i).is_some() {
                return Err(err(format!("string {s:?} appears twice")));
            }
        }

        let tensor = |name: &str, dtype: Dtype| -> Result<TensorView<'_>> {
            let v = st.tensor(name).map_err(|e| err(format!("tensor {name}: {e}")))?;
            if v.dtype() != dtype {
                return Err(err(format!("tensor {name} has dtype {:?}, expected {dtype:?}", v.dtype())));
            }
            Ok(v)
        };
        let sentence = tensor("sentence", Dtype::F32)?;
        if sentence.shape() != [n, HIDDEN] {
            return Err(err(format!("tensor sentence has shape {:?}, expected [{n}, {HIDDEN}]", sentence.shape())));
        }
        let lengths = tensor("lengths", Dtype::U32)?;
        if lengths.shape() != [n] {
            return Err(err(format!("tensor lengths has shape {:?}, expected [{n}]", lengths.shape())));
        }
        let tokens = tensor("tokens", Dtype::F16)?;
        let t = match tokens.shape() {
            [t, h] if *h == HIDDEN => *t,
            s => return Err(err(format!("tensor tokens has shape {s:?}, expected [T, {HIDDEN}]"))),
        };

        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0usize);
        for (i, c) in lengths.data().chunks_exact(4).enumerate() {
            let len = u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as usize;
            if len == 0 || len > MAX_TOKENS {
                return Err(err(format!("string {:?} has {len} tokens, expected 1..={MAX_TOKENS}", strings[i])));
            }
            offsets.push(offsets[i] + len);
        }
        if offsets[n] != t {
            return Err(err(format!("lengths add up to {} token rows but tensor tokens has {t}", offsets[n])));
        }
        let sentences = sentence.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        let tokens = tokens.data().chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]])).collect();
        let encoder = md.get("encoder").filter(|e| !e.is_empty()).cloned();
        Ok(Self { strings, index, offsets, sentences, tokens, encoder })
    }

    /// The cache of the given strings only (those it holds), in their order: what a shard of the
    /// prepared data carries instead of the whole cache.
    pub fn subset<S: AsRef<str>>(&self, keep: &[S]) -> Self {
        let mut out = EmbeddingCache {
            strings: Vec::new(),
            index: HashMap::new(),
            offsets: vec![0],
            sentences: Vec::new(),
            tokens: Vec::new(),
            encoder: self.encoder.clone(),
        };
        for s in keep {
            let s = s.as_ref();
            let Some(&i) = self.index.get(s) else { continue };
            if out.index.contains_key(s) {
                continue;
            }
            out.index.insert(s.to_string(), out.strings.len());
            out.strings.push(s.to_string());
            out.sentences.extend_from_slice(&self.sentences[i * HIDDEN..(i + 1) * HIDDEN]);
            out.tokens.extend_from_slice(&self.tokens[self.offsets[i] * HIDDEN..self.offsets[i + 1] * HIDDEN]);
            out.offsets.push(out.tokens.len() / HIDDEN);
        }
        out
    }

    /// Number of strings.
    pub fn len(&self) -> usize {
        self.strings.len()
    }

    /// Whether the cache holds no string.
    pub fn is_empty(&self) -> bool {
        self.strings.is_empty()
    }

    /// The strings, in row order.
    pub fn strings(&self) -> &[String] {
        &self.strings
    }

    /// Whether `text` is cached.
    pub fn contains(&self, text: &str) -> bool {
        self.index.contains_key(text)
    }

    /// Fingerprint of the encoder that built the cache (its weights' sha256), if it had one.
    pub fn encoder_fingerprint(&self) -> Option<&str> {
        self.encoder.as_deref()
    }

    /// Errors if the cache was built by an encoder with another known fingerprint.
    pub fn check_encoder(&self, encoder: &TextEncoder, path: &Path) -> Result<()> {
        match (self.encoder.as_deref(), encoder.fingerprint()) {
            (Some(a), Some(b)) if a != b => Err(TextError::Cache {
                path: path.to_path_buf(),
                message: format!("built with encoder weights {a}, but the loaded encoder is {b}: rebuild the cache"),
            }),
            _ => Ok(()),
        }
    }

    /// Token count `L` of `text`.
    pub fn token_len(&self, text: &str) -> Option<usize> {
        let &i = self.index.get(text)?;
        Some(self.offsets[i + 1] - self.offsets[i])
    }

    /// The sentence embedding of `text`.
    pub fn sentence(&self, text: &str) -> Option<[f32; HIDDEN]> {
        let &i = self.index.get(text)?;
        let mut out = [0f32; HIDDEN];
        out.copy_from_slice(&self.sentences[i * HIDDEN..(i + 1) * HIDDEN]);
        Some(out)
    }

    /// Token states of `text` (`L * 384`, row-major, converted from f16) and its sentence embedding.
    pub fn get(&self, text: &str) -> Option<(Vec<f32>, [f32; HIDDEN])> {
        let &i = self.index.get(text)?;
        let states =
            self.tokens[self.offsets[i] * HIDDEN..self.offsets[i + 1] * HIDDEN].iter().map(|v| v.to_f32()).collect();
        Some((states, self.sentence(text)?))
    }

    /// Like [`EmbeddingCache::get`] with the token states as an `(L, 384)` f32 tensor.
    pub fn get_tensor(&self, text: &str, device: &Device) -> Option<(Tensor, [f32; HIDDEN])> {
        let (states, sentence) = self.get(text)?;
        let l = states.len() / HIDDEN;
        let t = Tensor::from_vec(states, (l, HIDDEN), device).ok()?;
        Some((t, sentence))
    }
}
