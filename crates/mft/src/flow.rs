//! Rectified-flow training objective.
//!
//! `x_σ = σ·ε + (1 − σ)·x_0`, target velocity `v = ε − x_0`, loss = squared error summed over the
//! valid target frames' entries divided by their count. σ ~ U(0, 1) per item, network input 1000σ.
//!
//! [`LossWeight`] optionally reweights each item by its σ. For a data head (x̂_0) the velocity
//! error is `(x_0 − x̂_0)/σ`, so the plain velocity loss weights the clean-feature error by 1/σ²
//! (up to 1/0.02² = 2500 at the smallest σ): a few small-σ items then dominate every batch's
//! gradient. `SigmaFloor(f)` multiplies the squared velocity error by `σ²/max(σ, f)²`, i.e. the
//! velocity loss for σ ≥ f and the x̂_0 error scaled by 1/f² below it.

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

/// Per-item weighting of the squared velocity error.
#[derive(Clone, Copy, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossWeight {
    /// Every item weighs 1 (the paper's velocity MSE).
    #[default]
    Uniform,
    /// Weight `σ²/max(σ, floor)²` (see the module doc); `floor` in (0, 1].
    SigmaFloor(f64),
}

impl LossWeight {
    /// The weight of an item at flow time σ.
    pub fn at(self, sigma: f64) -> f64 {
        match self {
            LossWeight::Uniform => 1.0,
            LossWeight::SigmaFloor(f) => {
                let m = sigma.max(f);
                if m <= 0.0 {
                    1.0
                } else {
                    (sigma / m).powi(2)
                }
            }
        }
    }

    /// Checks the floor lies in (0, 1].
    pub fn validate(self) -> Result<()> {
        match self {
            LossWeight::SigmaFloor(f) if !(f > 0.0 && f <= 1.0) => {
                Err(MftError::Config(format!("loss weight σ floor {f} must lie in (0, 1]")))
            }
            _ => Ok(()),
        }
    }
}

/// Flow-matching loss with σ ~ U(0, 1) and ε ~ N(0, I) drawn from `rng`. Returns a scalar.
pub fn flow_loss<M, R>(model: &M, batch: &FlowBatch, rng: &mut R) -> Result<Tensor>
where
    M: VelocityModel + ?Sized,
    R: Rng + ?Sized,
{
    flow_loss_weighted(model, batch, rng, LossWeight::Uniform)
}

/// [`flow_loss`] with a per-item weighting.
pub fn flow_loss_weighted<M, R>(model: &M, batch: &FlowBatch, rng: &mut R, weight: LossWeight) -> Result<Tensor>
where
    M: VelocityModel + ?Sized,
    R: Rng + ?Sized,
{
    Ok(flow_loss_and_estimate(model, batch, rng, weight)?.0)
}

/// Flow-matching loss for given σ (B) and noise ε (B, T, feature_dim). Returns a scalar.
pub fn flow_loss_with<M: VelocityModel + ?Sized>(
    model: &M,
    batch: &FlowBatch,
    sigma: &Tensor,
    eps: &Tensor,
) -> Result<Tensor> {
    flow_loss_with_weighted(model, batch, sigma, eps, LossWeight::Uniform)
}

/// [`flow_loss_with`] with a per-item weighting. The result is the weighted sum of squared
/// errors over valid entries divided by their (unweighted) count.
pub fn flow_loss_with_weighted<M: VelocityModel + ?Sized>(
    model: &M,
    batch: &FlowBatch,
    sigma: &Tensor,
    eps: &Tensor,
    weight: LossWeight,
) -> Result<Tensor> {
    Ok(flow_loss_terms(model, batch, sigma, eps, weight)?.0)
}

/// [`flow_loss_weighted`] that also returns the network's clean estimate `x̂_0 = x_σ − σ·v̂`
/// (B, T, feature_dim, normalised features), for losses on the predicted motion itself, and the
/// items' flow times σ (B).
pub fn flow_loss_and_estimate<M, R>(
    model: &M,
    batch: &FlowBatch,
    rng: &mut R,
    weight: LossWeight,
) -> Result<(Tensor, Tensor, Tensor)>
where
    M: VelocityModel + ?Sized,
    R: Rng + ?Sized,
{
    let (b, t, c) = batch.x0.dims3()?;
    let dev = batch.x0.device();
    let sigma: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
    let sigma = Tensor::from_vec(sigma, b, dev)?;
    let eps = Tensor::from_vec(standard_normals(rng, b * t * c), (b, t, c), dev)?;
    let (loss, x0_hat) = flow_loss_terms(model, batch, &sigma, &eps, weight)?;
    Ok((loss, x0_hat, sigma))
}

/// The weighted flow loss (a scalar) and the clean estimate x̂_0 (B, T, feature_dim).
fn flow_loss_terms<M: VelocityModel + ?Sized>(
    model: &M,
    batch: &FlowBatch,
    sigma: &Tensor,
    eps: &Tensor,
    weight: LossWeight,
) -> Result<(Tensor, Tensor)> {
    weight.validate()?;
    let (b, t, c) = batch.x0.dims3()?;
    if eps.dims() != [b, t, c] {
        return Err(MftError::Shape {
            what: "eps",
            expected: format!("({b}, {t}, {c})"),
            got: format!("{:?}", eps.dims()),
        });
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
    // Per-item weights folded into the mask: (B, T).
    let mask = if weight == LossWeight::Uniform {
        mask
    } else {
        let w: Vec<f32> =
            sigma.to_dtype(DType::F32)?.to_vec1::<f32>()?.into_iter().map(|s| weight.at(s as f64) as f32).collect();
        mask.broadcast_mul(&Tensor::from_vec(w, (b, 1), mask.device())?)?
    };
    if valid < 0.5 {
        return Err(MftError::Input { what: "target_mask", message: "no valid target frame in the batch".into() });
    }
    // x_σ = σ·ε + (1 − σ)·x_0 and v = ε − x_0 give x_0 = x_σ − σ·v.
    let x0_hat = (&input.target - s.broadcast_mul(&pred)?)?;
    let err = (pred - v)?.sqr()?.broadcast_mul(&mask.unsqueeze(2)?)?;
    Ok(((err.sum_all()? / (valid as f64 * c as f64))?, x0_hat))
}
