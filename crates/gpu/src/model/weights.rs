//! The MFT's parameters on the device: one Linear per layer, the per-stream paths of every
//! block, and the checkpoint loader that uploads them with their shapes checked.

use std::collections::HashMap;

use candle_core::{DType, Tensor};
use mft::model::Stream;
use mft::{MftConfig, ResidualMode, HEAD_DIM, TIMESTEP_DIM};

use super::{from_candle, from_mft, model_err, GpuMft};
use crate::{Gpu, GpuTensor, Result};

/// A Linear layer on the device: weight (out, in), bias (out).
pub(super) struct Lin {
    pub(super) w: GpuTensor,
    pub(super) b: GpuTensor,
    pub(super) inp: usize,
    pub(super) out: usize,
}

/// One stream's path through a block: its modulation, q/k/v with their per-head RMS norms and,
/// except for a context stream in the last block (pre-only: no queries, no output), the
/// attention output and the MLP (out, ff1, ff2).
pub(super) struct StreamPath {
    pub(super) modulation: Lin,
    pub(super) q: Option<Lin>,
    pub(super) k: Lin,
    pub(super) v: Lin,
    pub(super) norm_q: Option<GpuTensor>,
    pub(super) norm_k: GpuTensor,
    pub(super) post: Option<(Lin, Lin, Lin)>,
}

/// One transformer block: a path per stream in `Stream::ALL` order and the learned query/key
/// position tables of the text and style streams (no query tables in the last block).
pub(super) struct Block {
    pub(super) paths: Vec<StreamPath>,
    pub(super) text_q: Option<GpuTensor>,
    pub(super) text_k: GpuTensor,
    pub(super) style_q: Option<GpuTensor>,
    pub(super) style_k: GpuTensor,
}

/// Takes named f32 tensors out of a checkpoint's map, checking shapes.
struct Loader<'a> {
    gpu: &'a Gpu,
    tensors: HashMap<String, Tensor>,
}

impl Loader<'_> {
    /// Uploads tensor `name`, which must be F32 with shape `dims`.
    fn take(&mut self, name: &str, dims: &[usize]) -> Result<GpuTensor> {
        let t = self.tensors.remove(name).ok_or_else(|| {
            model_err(format!("checkpoint tensor `{name}` is missing (does the checkpoint's config match?)"))
        })?;
        if t.dims() != dims || t.dtype() != DType::F32 {
            return Err(model_err(format!(
                "checkpoint tensor `{name}` is {:?} {:?}, expected F32 {dims:?}",
                t.dtype(),
                t.dims()
            )));
        }
        let v: Vec<f32> = t.flatten_all().and_then(|t| t.to_vec1()).map_err(from_candle)?;
        self.gpu.upload(&v, name)
    }
    /// Uploads the Linear `name` (`name.weight` (out, inp), `name.bias` (out)).
    fn lin(&mut self, name: &str, inp: usize, out: usize) -> Result<Lin> {
        Ok(Lin {
            w: self.take(&format!("{name}.weight"), &[out, inp])?,
            b: self.take(&format!("{name}.bias"), &[out])?,
            inp,
            out,
        })
    }

    /// Block `i`: the stream paths in `Stream::ALL` order, then the position tables.
    fn block(&mut self, cfg: &MftConfig, i: usize) -> Result<Block> {
        let last = i + 1 == cfg.n_layers;
        let mut paths = Vec::new();
        for s in Stream::ALL {
            paths.push(self.path(cfg, &format!("blocks.{i}.{}", s.name()), last && s != Stream::Target)?);
        }
        let pp = format!("blocks.{i}.pos");
        let rows = cfg.max_text_tokens;
        Ok(Block {
            paths,
            text_q: if last { None } else { Some(self.take(&format!("{pp}.text.q"), &[rows, HEAD_DIM])?) },
            text_k: self.take(&format!("{pp}.text.k"), &[rows, HEAD_DIM])?,
            style_q: if last { None } else { Some(self.take(&format!("{pp}.style.q"), &[1, HEAD_DIM])?) },
            style_k: self.take(&format!("{pp}.style.k"), &[1, HEAD_DIM])?,
        })
    }

    /// The path named `p` (`blocks.{i}.{stream}`), full or pre-only.
    fn path(&mut self, cfg: &MftConfig, p: &str, pre_only: bool) -> Result<StreamPath> {
        let d = cfg.d_model;
        let ff = cfg.ff_mult * d;
        Ok(if pre_only {
            StreamPath {
                modulation: self.lin(&format!("{p}.mod"), d, 2 * d)?,
                q: None,
                k: self.lin(&format!("{p}.k"), d, d)?,
                v: self.lin(&format!("{p}.v"), d, d)?,
                norm_q: None,
                norm_k: self.take(&format!("{p}.norm_k"), &[HEAD_DIM])?,
                post: None,
            }
        } else {
            StreamPath {
                modulation: self.lin(&format!("{p}.mod"), d, 6 * d)?,
                q: Some(self.lin(&format!("{p}.q"), d, d)?),
                k: self.lin(&format!("{p}.k"), d, d)?,
                v: self.lin(&format!("{p}.v"), d, d)?,
                norm_q: Some(self.take(&format!("{p}.norm_q"), &[HEAD_DIM])?),
                norm_k: self.take(&format!("{p}.norm_k"), &[HEAD_DIM])?,
                post: Some((
                    self.lin(&format!("{p}.out"), d, d)?,
                    self.lin(&format!("{p}.ff1"), d, ff)?,
                    self.lin(&format!("{p}.ff2"), ff, d)?,
                )),
            }
        })
    }
}

/// Uploads the parameters of a model with config `cfg` (see [`GpuMft::from_tensors`]).
pub(super) fn upload(gpu: Gpu, cfg: &MftConfig, tensors: HashMap<String, Tensor>) -> Result<GpuMft> {
    cfg.validate().map_err(from_mft)?;
    if cfg.residual != ResidualMode::Standard {
        return Err(model_err(format!(
            "residual mode {:?} is not implemented on the GPU (standard only)",
            cfg.residual
        )));
    }
    let before = gpu.allocated_bytes();
    let d = cfg.d_model;
    let fpt = cfg.frames_per_token;
    let mut l = Loader { gpu: &gpu, tensors };
    let time_l1 = l.lin("time.l1", TIMESTEP_DIM, d)?;
    let time_l2 = l.lin("time.l2", d, d)?;
    let instr_l1 = l.lin("instr.l1", cfg.instruction_dim, d)?;
    let instr_l2 = l.lin("instr.l2", d, d)?;
    let mut embed = Vec::new();
    for s in Stream::ALL {
        embed.push(l.lin(&format!("embed.{}", s.name()), in_dim(cfg, s), d)?);
    }
    let mut blocks = Vec::new();
    for i in 0..cfg.n_layers {
        blocks.push(l.block(cfg, i)?);
    }
    let head_mod = l.lin("head.mod", d, 2 * d)?;
    let head_out = l.lin("head.out", d, cfg.feature_dim * fpt)?;
    let align_hint =
        if cfg.aligned_hint { Some(l.take(mft::ALIGNED_HINT_WEIGHT, &[d, cfg.hint_dim * fpt])?) } else { None };
    let pool_text = if cfg.pooled_text { Some(l.take(mft::POOLED_TEXT_WEIGHT, &[d, cfg.text_dim])?) } else { None };
    if let Some(extra) = l.tensors.keys().min() {
        return Err(model_err(format!("checkpoint tensor `{extra}` is not a parameter of a model with this config")));
    }
    let weight_bytes = gpu.allocated_bytes() - before;
    gpu.check("uploading the weights")?;
    Ok(GpuMft {
        gpu,
        cfg: cfg.clone(),
        time_l1,
        time_l2,
        instr_l1,
        instr_l2,
        embed,
        blocks,
        head_mod,
        head_out,
        align_hint,
        pool_text,
        weight_bytes,
    })
}

/// The input width of stream `s`'s embedding.
fn in_dim(cfg: &MftConfig, s: Stream) -> usize {
    let fpt = cfg.frames_per_token;
    match s {
        Stream::Target | Stream::Source => cfg.feature_dim * fpt,
        Stream::Text => cfg.text_dim,
        Stream::Hint => cfg.hint_dim * fpt,
        Stream::Style => cfg.style_dim,
    }
}
