//! Differentiable building blocks composed from candle primitives.
//!
//! candle-nn 0.11.1's fused `softmax_last_dim`, `rms_norm`, `layer_norm` and `rope` have no
//! backward pass, so training through them silently drops gradients. Everything here is built
//! from ops that candle can differentiate.

use candle_core::{DType, Device, Tensor, D};

use crate::Result;

/// LayerNorm over the last dimension without affine parameters.
pub fn layer_norm(x: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    Ok(xc.broadcast_div(&(var + eps)?.sqrt()?)?)
}

/// RMSNorm over the last dimension with a learnable weight of that size.
pub fn rms_norm(x: &Tensor, weight: &Tensor, eps: f64) -> Result<Tensor> {
    let ms = x.sqr()?.mean_keepdim(D::Minus1)?;
    Ok(x.broadcast_div(&(ms + eps)?.sqrt()?)?.broadcast_mul(weight)?)
}

/// Softmax over the last dimension (max-subtracted; the max is a constant for the gradient,
/// which leaves the softmax and its gradient unchanged).
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let e = x.broadcast_sub(&max)?.exp()?;
    let s = e.sum_keepdim(D::Minus1)?;
    Ok(e.broadcast_div(&s)?)
}

/// GELU with the tanh approximation (diffusers' `GELU(approximate="tanh")`).
pub fn gelu_tanh(x: &Tensor) -> Result<Tensor> {
    Ok(x.gelu()?)
}

/// SiLU, `x·sigmoid(x)`.
pub fn silu(x: &Tensor) -> Result<Tensor> {
    Ok(x.silu()?)
}

/// Rotates interleaved channel pairs: `(x0, x1, x2, x3, …) → (−x1, x0, −x3, x2, …)`.
/// `x`: (…, C) with C even.
pub fn rotate_pairs(x: &Tensor) -> Result<Tensor> {
    let dims = x.dims().to_vec();
    let c = *dims.last().expect("rank ≥ 1");
    let mut pair_shape = dims.clone();
    *pair_shape.last_mut().unwrap() = c / 2;
    pair_shape.push(2);
    let xp = x.reshape(pair_shape)?;
    let last = xp.rank() - 1;
    let a = xp.narrow(last, 0, 1)?;
    let b = xp.narrow(last, 1, 1)?;
    Ok(Tensor::cat(&[&b.neg()?, &a], last)?.reshape(dims)?)
}

/// Sinusoidal timestep features φ(τ) = [cos(τω_k), sin(τω_k)]_{k<dim/2}, ω_k = 10000^(−k/(dim/2)).
/// `tau`: (B) → (B, dim).
pub fn timestep_features(tau: &Tensor, dim: usize) -> Result<Tensor> {
    let half = dim / 2;
    let freqs: Vec<f32> = (0..half).map(|k| (-(10000f64.ln()) * k as f64 / half as f64).exp() as f32).collect();
    let freqs = Tensor::from_vec(freqs, (1, half), tau.device())?;
    let args = tau.to_dtype(DType::F32)?.unsqueeze(1)?.broadcast_mul(&freqs)?;
    Ok(Tensor::cat(&[&args.cos()?, &args.sin()?], 1)?)
}

/// Rotary + xPos tables for `n` token positions 0..n (rotary-embedding-torch 0.8.5 with
/// `use_xpos=True`, 64 channels, interleaved pairs, scale base 512, fixed centre).
#[derive(Clone, Debug)]
pub struct RotaryTables {
    /// cos(pθ_i)·ζ_i^{(p−c)/512}, interleaved-repeated: (n, 64)
    pub cos_q: Tensor,
    pub sin_q: Tensor,
    /// cos(pθ_i)·ζ_i^{−(p−c)/512}: (n, 64)
    pub cos_k: Tensor,
    pub sin_k: Tensor,
}

impl RotaryTables {
    /// Tables for positions `offset .. offset + n` with xPos centre `centre`.
    pub fn new(n: usize, offset: f64, centre: f64, head_dim: usize, device: &Device) -> Result<Self> {
        let half = head_dim / 2;
        let mut cq = Vec::with_capacity(n * head_dim);
        let mut sq = Vec::with_capacity(n * head_dim);
        let mut ck = Vec::with_capacity(n * head_dim);
        let mut sk = Vec::with_capacity(n * head_dim);
        for p in 0..n {
            let pos = offset + p as f64;
            for i in 0..half {
                let theta = 10000f64.powf(-2.0 * i as f64 / head_dim as f64);
                let zeta = (2.0 * i as f64 + 0.4 * head_dim as f64) / (1.4 * head_dim as f64);
                let scale = zeta.powf((pos - centre) / 512.0);
                let (s, c) = (pos * theta).sin_cos();
                for _ in 0..2 {
                    cq.push((c * scale) as f32);
                    sq.push((s * scale) as f32);
                    ck.push((c / scale) as f32);
                    sk.push((s / scale) as f32);
                }
            }
        }
        let t = |v: Vec<f32>| Tensor::from_vec(v, (n, head_dim), device);
        Ok(RotaryTables { cos_q: t(cq)?, sin_q: t(sq)?, cos_k: t(ck)?, sin_k: t(sk)? })
    }

    /// Applies the query rotation to `x`: (B, H, n, 64).
    pub fn apply_q(&self, x: &Tensor) -> Result<Tensor> {
        Ok((x.broadcast_mul(&self.cos_q)? + rotate_pairs(x)?.broadcast_mul(&self.sin_q)?)?)
    }

    /// Applies the key rotation to `x`: (B, H, n, 64).
    pub fn apply_k(&self, x: &Tensor) -> Result<Tensor> {
        Ok((x.broadcast_mul(&self.cos_k)? + rotate_pairs(x)?.broadcast_mul(&self.sin_k)?)?)
    }
}
