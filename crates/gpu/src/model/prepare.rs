//! Forward inputs in the GPU layout: checked, masked, frame-grouped and padded to whole tokens,
//! one row per batch item (CFG passes stacked), plus the padding and mask helpers.

use candle_core::Tensor;
use mft::model::Stream;
use mft::MftInput;

use super::{from_candle, tensor_vec, GpuMft};
use crate::{GpuError, Result};

/// The prepared (stacked, masked, frame-grouped) inputs of one forward batch.
pub(super) struct Prepared {
    /// Batch rows (CFG passes × items).
    pub(super) nb: usize,
    /// Target frames T and tokens ⌈T/fpt⌉.
    pub(super) frames: usize,
    pub(super) ntok: usize,
    /// Target input (nb, ntok·fpt, C), zero at invalid and padding frames.
    pub(super) target: Vec<f32>,
    /// The same without the frame mask (the x_σ a data head's velocity is taken from).
    pub(super) target_raw: Vec<f32>,
    /// (nb, ntok·fpt): 1 for valid target frames.
    pub(super) frame_mask: Vec<f32>,
    /// The condition streams present, in `Stream::ALL` order.
    pub(super) streams: Vec<StreamInput>,
    pub(super) instruction: Vec<f32>,
    /// Masked mean of the text tokens per batch row (nb, text_dim), when the model pools text
    /// and the text stream is present (zero rows where a pass drops the text).
    pub(super) pooled_text: Option<Vec<f32>>,
    /// Flow time per batch row (forward only).
    pub(super) sigma: Vec<f32>,
}

/// One stream's input to its embedding Linear.
pub(super) struct StreamInput {
    pub(super) kind: Stream,
    /// Tokens per batch row.
    pub(super) tokens: usize,
    /// (nb, tokens, width) with the embedding's input width, zero at invalid frames.
    pub(super) values: Vec<f32>,
    /// (nb, tokens): 1 for valid tokens.
    pub(super) valid: Vec<f32>,
}

impl StreamInput {
    /// Masks and groups `fpt` frames per token: (nb, t, c) → (nb, ⌈t/fpt⌉, fpt·c).
    fn grouped(kind: Stream, fpt: usize, nb: usize, t: usize, c: usize, x: &[f32], mask: &[f32]) -> StreamInput {
        let n = t.div_ceil(fpt);
        let mut data = vec![0f32; nb * n * fpt * c];
        let mut valid = vec![0f32; nb * n];
        for b in 0..nb {
            for f in 0..t {
                let m = mask[b * t + f];
                if m != 0.0 {
                    valid[b * n + f / fpt] = 1.0;
                }
                let src = &x[(b * t + f) * c..(b * t + f + 1) * c];
                let dst = &mut data[(b * n * fpt + f) * c..(b * n * fpt + f + 1) * c];
                for (o, i) in dst.iter_mut().zip(src) {
                    *o = i * m;
                }
            }
        }
        StreamInput { kind, tokens: n, values: data, valid }
    }

    /// Masks a non-grouped stream (text, style): (nb, n, c) · mask.
    fn plain(kind: Stream, n: usize, c: usize, x: &[f32], mask: &[f32]) -> StreamInput {
        let values = x.iter().enumerate().map(|(i, v)| v * mask[i / c]).collect();
        let valid = mask.iter().map(|&m| (m != 0.0) as u8 as f32).collect();
        StreamInput { kind, tokens: n, values, valid }
    }
}

impl GpuMft {
    /// Converts a forward input to the GPU layout, with the same checks as the candle model.
    pub(super) fn prepare_input(&self, inp: &MftInput) -> Result<Prepared> {
        let cfg = &self.cfg;
        let fpt = cfg.frames_per_token;
        let (nb, t, c) = inp.target.dims3().map_err(from_candle)?;
        if c != cfg.feature_dim || nb == 0 || t == 0 {
            return Err(GpuError::Shape {
                op: "forward",
                message: format!("target {:?}, expected (B ≥ 1, T ≥ 1, {})", inp.target.dims(), cfg.feature_dim),
            });
        }
        check_dims("target_mask", &inp.target_mask, &[nb, t])?;
        check_dims("sigma", &inp.sigma, &[nb])?;
        check_dims("instruction", &inp.instruction, &[nb, cfg.instruction_dim])?;
        let target = tensor_vec(&inp.target)?;
        let tmask = mask_vec(&inp.target_mask)?;
        let streams = self.condition_streams(inp, nb, t)?;
        let pooled_text = match streams.iter().find(|s| s.kind == Stream::Text) {
            Some(s) if cfg.pooled_text => Some(masked_mean(&s.values, &s.valid, nb, s.tokens, cfg.text_dim)),
            _ => None,
        };
        let ntok = t.div_ceil(fpt);
        Ok(Prepared {
            nb,
            frames: t,
            ntok,
            target: StreamInput::grouped(Stream::Target, fpt, nb, t, c, &target, &tmask).values,
            target_raw: pad_frames(&target, nb, t, ntok * fpt, c),
            frame_mask: expand_frame_mask(&tmask, nb, t, ntok * fpt),
            streams,
            instruction: tensor_vec(&inp.instruction)?,
            pooled_text,
            sigma: tensor_vec(&inp.sigma)?,
        })
    }

    /// The condition streams of `inp` present, checked against the target's `nb` rows and `t`
    /// frames, in `Stream::ALL` order.
    fn condition_streams(&self, inp: &MftInput, nb: usize, t: usize) -> Result<Vec<StreamInput>> {
        let cfg = &self.cfg;
        let fpt = cfg.frames_per_token;
        let mut streams = Vec::new();
        if let Some((s, m)) = &inp.source {
            let ts = s.dim(1).map_err(from_candle)?;
            check_dims("source", s, &[nb, ts, cfg.feature_dim])?;
            check_dims("source mask", m, &[nb, ts])?;
            let (x, m) = (tensor_vec(s)?, mask_vec(m)?);
            streams.push(StreamInput::grouped(Stream::Source, fpt, nb, ts, cfg.feature_dim, &x, &m));
        }
        if let Some((s, m)) = &inp.text {
            let l = s.dim(1).map_err(from_candle)?;
            check_dims("text", s, &[nb, l, cfg.text_dim])?;
            check_dims("text mask", m, &[nb, l])?;
            if l == 0 || l > cfg.max_text_tokens {
                return Err(GpuError::Shape {
                    op: "forward",
                    message: format!("{l} text tokens; 1 to {} allowed", cfg.max_text_tokens),
                });
            }
            streams.push(StreamInput::plain(Stream::Text, l, cfg.text_dim, &tensor_vec(s)?, &mask_vec(m)?));
        }
        if let Some((s, m)) = &inp.hint {
            check_dims("hint", s, &[nb, t, cfg.hint_dim])?;
            check_dims("hint mask", m, &[nb, t])?;
            let (x, m) = (tensor_vec(s)?, mask_vec(m)?);
            streams.push(StreamInput::grouped(Stream::Hint, fpt, nb, t, cfg.hint_dim, &x, &m));
        }
        if let Some((s, m)) = &inp.style {
            check_dims("style", s, &[nb, cfg.style_dim])?;
            check_dims("style mask", m, &[nb])?;
            streams.push(StreamInput::plain(Stream::Style, 1, cfg.style_dim, &tensor_vec(s)?, &mask_vec(m)?));
        }
        Ok(streams)
    }
}

/// A forward input's shape error unless `t` is `want`.
fn check_dims(what: &str, t: &Tensor, want: &[usize]) -> Result<()> {
    if t.dims() != want {
        return Err(GpuError::Shape { op: "forward", message: format!("{what} is {:?}, expected {want:?}", t.dims()) });
    }
    Ok(())
}

/// Mean over the valid tokens of (nb, n, c) already-masked rows; zero where none is valid.
fn masked_mean(x: &[f32], valid: &[f32], nb: usize, n: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * c];
    for b in 0..nb {
        let count = valid[b * n..(b + 1) * n].iter().sum::<f32>().max(1.0);
        for t in 0..n {
            for (o, v) in out[b * c..(b + 1) * c].iter_mut().zip(&x[(b * n + t) * c..(b * n + t + 1) * c]) {
                *o += v;
            }
        }
        out[b * c..(b + 1) * c].iter_mut().for_each(|o| *o /= count);
    }
    out
}

/// A mask tensor as 0/1 values.
fn mask_vec(m: &Tensor) -> Result<Vec<f32>> {
    let v: Vec<f32> = tensor_vec(m)?;
    Ok(v.into_iter().map(|x| (x != 0.0) as u8 as f32).collect())
}

/// (nb, t) frame mask → (nb, padded) with zeros for the padding frames.
fn expand_frame_mask(m: &[f32], nb: usize, t: usize, padded: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * padded];
    for b in 0..nb {
        out[b * padded..b * padded + t].copy_from_slice(&m[b * t..(b + 1) * t]);
    }
    out
}

/// (nb, t, c) → (nb, padded, c) with zero frames appended.
pub(super) fn pad_frames(x: &[f32], nb: usize, t: usize, padded: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * padded * c];
    for b in 0..nb {
        out[b * padded * c..(b * padded + t) * c].copy_from_slice(&x[b * t * c..(b + 1) * t * c]);
    }
    out
}

/// (nb, padded, c) → (nb, t, c).
pub(super) fn strip_padding(x: &[f32], nb: usize, padded: usize, t: usize, c: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(nb * t * c);
    for b in 0..nb {
        out.extend_from_slice(&x[b * padded * c..(b * padded + t) * c]);
    }
    out
}
