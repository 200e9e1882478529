//! Model configuration: plain serde structs, named sizes and the parameter count.

use serde::{Deserialize, Serialize};

use crate::{MftError, Result};

/// Channels of one attention head (fixed by the design: RoPE/xPos is defined for 64 channels).
pub const HEAD_DIM: usize = 64;
/// Channels of the sinusoidal timestep features φ(1000σ).
pub const TIMESTEP_DIM: usize = 256;
/// Parameter of the time-aligned hint path: (d_model, hint_dim · frames_per_token).
pub const ALIGNED_HINT_WEIGHT: &str = "align.hint.weight";
/// Parameter of the pooled-text path: (d_model, text_dim).
pub const POOLED_TEXT_WEIGHT: &str = "pool.text.weight";

/// How a block adds the attention output to its residual stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualMode {
    /// Standard MM-DiT: `M += g1·O; M += g2·FF(mod(LN(M)))` (design D3, the default).
    Standard,
    /// The official denoiser: `H = M + g1·O` feeds only the FFN, `M += g2·FF(mod(LN(H)))`.
    Official,
}

/// What the output head predicts. The model always returns a velocity; with `Data` the head
/// predicts the clean features x̂_0 and the velocity is `(x_σ − x̂_0) / max(σ, DATA_SIGMA_MIN)`.
///
/// `Data` matters when a token has more input channels than the model width
/// (`feature_dim · frames_per_token > d_model`): the input embedding then discards the noise in
/// its null space, a velocity head cannot remove that noise and samples keep it, while a data head
/// only needs the (low-dimensional) motion itself and the division uses the full x_σ.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The head outputs v̂ directly (the paper and official code).
    #[default]
    Velocity,
    /// The head outputs x̂_0; v̂ = (x_σ − x̂_0) / max(σ, DATA_SIGMA_MIN).
    Data,
}

/// Smallest σ used in the `Data` parametrisation's division (Euler steps of N ≤ 50 never go
/// below it, so their last step lands exactly on x̂_0).
pub const DATA_SIGMA_MIN: f64 = 0.02;

/// Configuration of the MotionFlow Transformer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MftConfig {
    /// Model width d.
    pub d_model: usize,
    /// Number of blocks (the last one is `context_pre_only`).
    pub n_layers: usize,
    /// Attention heads; `d_model == n_heads * 64`.
    pub n_heads: usize,
    /// FFN inner width = `ff_mult * d_model`.
    pub ff_mult: usize,
    /// Per-frame motion feature size (263).
    pub feature_dim: usize,
    /// Per-token text feature size (MiniLM: 384).
    pub text_dim: usize,
    /// Per-frame hint size (22 joints × 3 = 66).
    pub hint_dim: usize,
    /// Style embedding size (256).
    pub style_dim: usize,
    /// Task instruction vector size (MiniLM sentence embedding: 384).
    pub instruction_dim: usize,
    /// Most text tokens the learned text position table covers (incl. [CLS]/[SEP]).
    pub max_text_tokens: usize,
    /// Consecutive frames grouped into one token (target, source and hint streams).
    pub frames_per_token: usize,
    /// Residual wiring of the blocks.
    pub residual: ResidualMode,
    /// Fixed xPos centre c (in tokens).
    pub xpos_centre: usize,
    /// Output parametrisation (absent in older configs: velocity).
    #[serde(default)]
    pub prediction: Prediction,
    /// Time-aligned hint (ControlNet-style): each target token also receives its own frames'
    /// hint through a zero-initialised Linear without bias (`align.hint`), next to the separate
    /// hint stream of the paper. Absent in older configs: off.
    #[serde(default)]
    pub aligned_hint: bool,
    /// Pooled text: the masked mean of the text token states through a zero-initialised Linear
    /// without bias (`pool.text`) is added to the conditioning c that drives every adaLN, next
    /// to σ and the instruction. Absent in older configs: off.
    #[serde(default)]
    pub pooled_text: bool,
}

impl MftConfig {
    /// Defaults shared by every named size.
    fn base(d_model: usize, n_layers: usize, frames_per_token: usize) -> Self {
        MftConfig {
            d_model,
            n_layers,
            n_heads: d_model / HEAD_DIM,
            ff_mult: 4,
            feature_dim: 263,
            text_dim: 384,
            hint_dim: 66,
            style_dim: 256,
            instruction_dim: 384,
            max_text_tokens: 64,
            frames_per_token,
            residual: ResidualMode::Standard,
            xpos_centre: 98,
            prediction: Prediction::Velocity,
            aligned_hint: false,
            pooled_text: false,
        }
    }

    /// Named configurations:
    /// - `mft-l`: the paper's size, 9 blocks × 512 wide × 8 heads, one frame per token,
    ///   velocity head (official parametrisation).
    /// - `mft-s`: the small CPU/browser size and the default checkpoint's, 4 blocks × 128 wide ×
    ///   2 heads, 4 frames per token, data head. Measured on this project's 2-core CPU (the mft
    ///   crate's bench example, 2 threads, batch 32, 196 frames): 33.5 training samples/s and
    ///   0.99 s per 50-step CFG sample, against 5.0 samples/s and 6.5 s for `mft-m`, so a few
    ///   CPU hours give about 7x more training; 5.7 M parameters (11 MB as f16) load in a browser
    ///   in seconds. A token then carries 1052 channels for 128 model channels, so the head
    ///   predicts x̂_0 ([`Prediction::Data`]).
    /// - `mft-m`: 6 blocks × 256 wide × 4 heads, 2 frames per token, data head (32.9 M
    ///   parameters): the next point of the size grid, for machines with more compute.
    /// - `mft-s-cond`: `mft-s` with the two zero-started condition paths ([`MftConfig::aligned_hint`],
    ///   [`MftConfig::pooled_text`]); an `mft-s` checkpoint fine-tunes into it (`train --init`).
    /// - `mft-tiny`: 2 blocks × 64 wide × 1 head, data head, for tests.
    pub fn named(name: &str) -> Result<Self> {
        match name {
            "mft-s-cond" => Ok(MftConfig { aligned_hint: true, pooled_text: true, ..Self::named("mft-s")? }),
            "mft-l" => Ok(Self::base(512, 9, 1)),
            "mft-s" => Ok(MftConfig { prediction: Prediction::Data, ..Self::base(128, 4, 4) }),
            "mft-m" => Ok(MftConfig { prediction: Prediction::Data, ..Self::base(256, 6, 2) }),
            "mft-tiny" => Ok(MftConfig { prediction: Prediction::Data, ..Self::base(64, 2, 1) }),
            other => {
                Err(MftError::Config(format!("unknown config name {other:?} (known: {})", Self::NAMES.join(", "))))
            }
        }
    }

    /// Names accepted by [`MftConfig::named`].
    pub const NAMES: [&'static str; 5] = ["mft-l", "mft-m", "mft-s", "mft-s-cond", "mft-tiny"];

    /// Reads a config from JSON and validates it.
    pub fn from_json(s: &str) -> Result<Self> {
        let cfg: MftConfig = serde_json::from_str(s).map_err(|e| MftError::Config(format!("config JSON: {e}")))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the invariants the model relies on.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(MftError::Config(m));
        if self.d_model == 0 || self.n_heads == 0 || self.d_model != self.n_heads * HEAD_DIM {
            return bad(format!("d_model ({}) must equal n_heads ({}) × {HEAD_DIM}", self.d_model, self.n_heads));
        }
        if self.n_layers == 0 {
            return bad("n_layers must be at least 1".into());
        }
        for (name, v) in [
            ("ff_mult", self.ff_mult),
            ("feature_dim", self.feature_dim),
            ("text_dim", self.text_dim),
            ("hint_dim", self.hint_dim),
            ("style_dim", self.style_dim),
            ("instruction_dim", self.instruction_dim),
            ("max_text_tokens", self.max_text_tokens),
            ("frames_per_token", self.frames_per_token),
        ] {
            if v == 0 {
                return bad(format!("{name} must be positive"));
            }
        }
        if self.frames_per_token > 16 {
            return bad(format!("frames_per_token {} is above 16", self.frames_per_token));
        }
        if self.d_model > 8192 || self.n_layers > 128 || self.ff_mult > 16 || self.max_text_tokens > 4096 {
            return bad(
                "config sizes out of range (d_model ≤ 8192, n_layers ≤ 128, ff_mult ≤ 16, max_text_tokens ≤ 4096)"
                    .into(),
            );
        }
        Ok(())
    }

    /// Number of trainable scalars of a model built from this config.
    pub fn parameter_count(&self) -> usize {
        let d = self.d_model;
        let fpt = self.frames_per_token;
        let lin = |i: usize, o: usize| i * o + o;
        let ff = self.ff_mult * d;
        // Conditioning MLPs.
        let mut n = lin(TIMESTEP_DIM, d) + lin(d, d) + lin(self.instruction_dim, d) + lin(d, d);
        // Input embeddings.
        n += lin(self.feature_dim * fpt, d) * 2 // target, source
            + lin(self.text_dim, d)
            + lin(self.hint_dim * fpt, d)
            + lin(self.style_dim, d);
        // A full stream path: modulation, q/k/v, QK norm weights, output projection, FFN.
        let full = lin(d, 6 * d) + 3 * lin(d, d) + 2 * HEAD_DIM + lin(d, d) + lin(d, ff) + lin(ff, d);
        // A context stream in the last block: modulation (scale, shift), k/v, K norm weight.
        let pre_only = lin(d, 2 * d) + 2 * lin(d, d) + HEAD_DIM;
        let pos = (self.max_text_tokens + 1) * HEAD_DIM * 2; // text + style tables, q and k
        n += (self.n_layers - 1) * (5 * full + pos);
        // Last block: context queries are never used, so only the key tables exist there.
        n += full + 4 * pre_only + pos / 2;
        // Output head.
        n += lin(d, 2 * d) + lin(d, self.feature_dim * fpt);
        // Zero-started condition paths (weights only).
        if self.aligned_hint {
            n += self.hint_dim * fpt * d;
        }
        if self.pooled_text {
            n += self.text_dim * d;
        }
        n
    }

    /// Whether a checkpoint of config `self` can start a model of config `wider`: equal except
    /// for zero-started condition paths that `wider` adds (they start at zero, so the wider
    /// model computes exactly what the checkpoint did).
    pub fn extends_to(&self, wider: &MftConfig) -> bool {
        let adds = |a: bool, b: bool| a == b || (!a && b);
        adds(self.aligned_hint, wider.aligned_hint)
            && adds(self.pooled_text, wider.pooled_text)
            && MftConfig { aligned_hint: wider.aligned_hint, pooled_text: wider.pooled_text, ..self.clone() } == *wider
    }

    /// Parameter names of the zero-started condition paths this config has.
    pub fn zero_started_parameters(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.aligned_hint {
            v.push(ALIGNED_HINT_WEIGHT);
        }
        if self.pooled_text {
            v.push(POOLED_TEXT_WEIGHT);
        }
        v
    }
}
