//! Rectified-flow training objective.
//!
//! `x_σ = σ·ε + (1 − σ)·x_0`, target velocity `v = ε − x_0`, loss = squared error summed over the
//! valid target frames' entries divided by their count. σ ~ U(0, 1) per item, network input 1000σ.

use candle_core::{DType, Tensor};
use rand::Rng;

use crate::model::MftInput;
use crate::sampler::{standard_normals, VelocityModel};
use crate::{MftError, Result};

/// One training batch: clean target features plus the conditions of its task. Absent streams
/// are `None` and cost nothing.
#[derive(Clone, Debug)]
pub struct FlowBatch {
    /// Clean normalised target features x_0: (B, T, feature_dim).
    pub x0: Tensor,
    /// Valid target frames: (B, T), any numeric dtype, non-zero = valid.
    pub target_mask: Tensor,
    /// Task instruction vectors: (B, instruction_dim).
    pub instruction: Tensor,
    pub source: Option<(Tensor, Tensor)>,
    pub text: Option<(Tensor, Tensor)>,
    pub hint: Option<(Tensor, Tensor)>,
    pub style: Option<(Tensor, Tensor)>,
}

/// Flow-matching loss with σ ~ U(0, 1) and ε ~ N(0, I) drawn from `rng`. Returns a scalar.
pub fn flow_loss<M, R>(model: &M, batch: &FlowBatch, rng: &mut R) -> Result<Tensor>
where
    M: VelocityModel + ?Sized,
    R: Rng + ?Sized,
{
    let (b, t, c) = batch.x0.dims3()?;
    let dev = batch.x0.device();
    let sigma: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
    let sigma = Tensor::from_vec(sigma, b, dev)?;
    let eps = Tensor::from_vec(standard_normals(rng, b * t * c), (b, t, c), dev)?;
    flow_loss_with(model, batch, &sigma, &eps)
}

/// Flow-matching loss for given σ (B) and noise ε (B, T, feature_dim). Returns a scalar.
pub fn flow_loss_with<M: VelocityModel + ?Sized>(
    model: &M,
    batch: &FlowBatch,
    sigma: &Tensor,
    eps: &Tensor,
) -> Result<Tensor> {
    let (b, t, c) = batch.x0.dims3()?;
    if eps.dims() != [b, t, c] {
        return Err(MftError::Shape { what: "eps", expected: format!("({b}, {t}, {c})"), got: format!("{:?}", eps.dims()) });
    }
    if sigma.dims() != [b] {
        return Err(MftError::Shape { what: "sigma", expected: format!("({b})"), got: format!("{:?}", sigma.dims()) });
    }
    if batch.target_mask.dims() != [b, t] {
        return Err(MftError::Shape {
            what: "target_mask",
            expected: format!("({b}, {t})"),
            got: format!("{:?}", batch.target_mask.dims()),
        });
    }
    let s = sigma.reshape((b, 1, 1))?;
    let x_sigma = (s.broadcast_mul(eps)? + (1.0 - &s)?.broadcast_mul(&batch.x0)?)?;
    let v = (eps - &batch.x0)?;
    let input = MftInput {
        target: x_sigma,
        target_mask: batch.target_mask.clone(),
        sigma: sigma.clone(),
        instruction: batch.instruction.clone(),
        source: batch.source.clone(),
        text: batch.text.clone(),
        hint: batch.hint.clone(),
        style: batch.style.clone(),
    };
    let pred = model.velocity(&input)?;
    let mask = batch.target_mask.ne(0f64)?.to_dtype(DType::F32)?;
    let valid = mask.sum_all()?.to_scalar::<f32>()?;
    if valid < 0.5 {
        return Err(MftError::Input { what: "target_mask", message: "no valid target frame in the batch".into() });
    }
    let err = (pred - v)?.sqr()?.broadcast_mul(&mask.unsqueeze(2)?)?;
    Ok((err.sum_all()? / (valid as f64 * c as f64))?)
}
