//! Foot losses on the network's clean estimate x̂_0: where the real motion has a foot on the
//! floor (its contact labels), the predicted foot must not move (the contact term); and, on every
//! frame, the predicted foot moves as the real one does (the foot-velocity term).
//!
//! The flow loss alone lets a small model slide its planted feet (ABLATIONS.md §4: every
//! fine-tune at our budget broke the gait the path warp relies on). Like MDM's foot-contact
//! term, this adds the squared velocity of the ankle and toe joints of the *predicted* motion on
//! the frames where the *real* one's foot joints are in contact.
//!
//! The velocity comes from the features alone, without integrating the root: with `R_t` the
//! facing rotation of frame t, a joint's global position is `P_t = R_t⁻¹·ric_t + r_t` and
//! `r_{t+1} − r_t = R_{t+1}⁻¹·v_t` (`motion::features::recover_joints`), so
//!
//! `|P_{t+1} − P_t| = |ric_{t+1} + v_t − Rot_y(−ω_t)·ric_t|`,
//!
//! where ω_t is row t's yaw velocity (a half angle, so the rotation is by 2ω_t). Every term is
//! local to rows t and t+1, so the loss is cheap and differentiable.
//!
//! The displacement inside the bars is expressed in the facing frame of row t+1, so the
//! foot-velocity term compares the predicted and the real displacement vectors directly,
//! whatever either motion's heading. Why both: the contact term asks x̂_0, which at a large σ
//! is the mean over the gaits the noise allows, to hold still where *this* clip's foot is planted,
//! and that mean is not still: the term biases the estimate towards feet that never lift
//! (ABLATIONS.md §5). The displacement is nearly linear in the features (exactly so but for the
//! small yaw rotation), so the mean of the real displacements is the displacement of the mean:
//! the velocity term has the same minimiser as the flow loss and only weighs the feet's motion
//! more, planted and swinging alike.

use candle_core::{DType, Device, Tensor};
use motion::features::{Stats, CONTACTS, RIC};
use motion::skeleton::{FEET_LEFT, FEET_RIGHT};

use crate::Result;

/// The loss and the data it needs: the feature statistics (to leave normalised space) and its
/// weight next to the flow loss.
pub struct FootContactLoss {
    /// (1, 1, feature_dim) each.
    mean: Tensor,
    std: Tensor,
    /// Feature columns of the ric (x, y, z) of the four contact joints, in the order of the
    /// contact labels: left ankle, left toe, right ankle, right toe.
    ric_columns: Tensor,
    fps: f64,
    pub weight: f64,
    /// Only items with a flow time σ below this count, weighted `(1 − σ/limit)²` (None: every
    /// item, weight 1). At a large σ the estimate is the mean over the gaits the noise allows;
    /// holding that mean's feet still teaches feet that never leave the floor (ABLATIONS.md §5).
    pub below_sigma: Option<f64>,
    /// Weight of the foot-velocity term ([`FootContactLoss::velocity_err_sq`]; 0: not computed).
    pub velocity_weight: f64,
}

/// The joints of the four contact labels (`CONTACTS`), in their order.
pub const CONTACT_JOINTS: [usize; 4] = [FEET_LEFT[0], FEET_LEFT[1], FEET_RIGHT[0], FEET_RIGHT[1]];

impl FootContactLoss {
    pub fn new(
        stats: &Stats,
        weight: f64,
        below_sigma: Option<f64>,
        velocity_weight: f64,
        fps: f64,
        device: &Device,
    ) -> Result<Self> {
        let dim = stats.mean.len();
        let mean = Tensor::from_vec(stats.mean.clone(), (1, 1, dim), device)?;
        let std = Tensor::from_vec(stats.std.clone(), (1, 1, dim), device)?;
        let cols: Vec<u32> =
            CONTACT_JOINTS.iter().flat_map(|&j| (0..3).map(move |a| (RIC.start + 3 * (j - 1) + a) as u32)).collect();
        let ric_columns = Tensor::from_vec(cols, 12, device)?;
        Ok(FootContactLoss { mean, std, ric_columns, fps, weight, below_sigma, velocity_weight })
    }

    /// Squared speed of the predicted foot joints, in (m/s)², on the transitions t → t+1 where
    /// the real motion's joint is in contact and both frames are valid, averaged over them
    /// (0 where there is none); not yet multiplied by `weight`.
    /// `x0_hat`, `x0`: (B, T, feature_dim) normalised; `target_mask`: (B, T); `sigma`: (B), the
    /// items' flow times (see [`FootContactLoss::below_sigma`]).
    pub fn speed_sq(&self, x0_hat: &Tensor, x0: &Tensor, target_mask: &Tensor, sigma: &Tensor) -> Result<Tensor> {
        let (b, t, _) = x0.dims3()?;
        if t < 2 {
            return Ok(Tensor::zeros((), DType::F32, x0.device())?);
        }
        let pred = x0_hat.broadcast_mul(&self.std)?.broadcast_add(&self.mean)?;
        let real = x0.broadcast_mul(&self.std)?.broadcast_add(&self.mean)?;
        // Real contact labels of row t: (B, T − 1, 4).
        let contact = real.narrow(2, CONTACTS.start, 4)?.narrow(1, 0, t - 1)?.gt(0.5)?.to_dtype(DType::F32)?;
        let valid = target_mask.ne(0f64)?.to_dtype(DType::F32)?;
        let both = (valid.narrow(1, 0, t - 1)? * valid.narrow(1, 1, t - 1)?)?.unsqueeze(2)?;
        let w = contact.broadcast_mul(&both)?;
        let w = match self.below_sigma {
            None => w,
            Some(limit) => {
                let per_item: Vec<f32> = sigma
                    .to_dtype(DType::F32)?
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(|s| (1.0 - s as f64 / limit).max(0.0).powi(2) as f32)
                    .collect();
                w.broadcast_mul(&Tensor::from_vec(per_item, (b, 1, 1), x0.device())?)?
            }
        };

        let d = self.displacement(&pred)?; // (B, T−1, 4, 3), m/frame
        let sq = d.sqr()?.sum(3)?; // (B, T−1, 4), m²/frame²
                                   // Normalised by the contact transitions, not by their weights: a batch of noisy items
                                   // adds little.
        let count = (contact.broadcast_mul(&both)?).sum_all()?.to_scalar::<f32>()?;
        if count < 0.5 {
            return Ok(Tensor::zeros((), DType::F32, x0.device())?);
        }
        Ok(((sq * w)?.sum_all()? * (self.fps * self.fps / count as f64))?)
    }

    /// Squared error of the predicted foot joints' velocity against the real ones', in (m/s)²,
    /// averaged over the four joints and every transition t → t+1 whose two frames are valid,
    /// at every flow time (0 where there is none); not yet multiplied by `velocity_weight`.
    /// Shapes as in [`FootContactLoss::speed_sq`].
    pub fn velocity_err_sq(&self, x0_hat: &Tensor, x0: &Tensor, target_mask: &Tensor) -> Result<Tensor> {
        let (_, t, _) = x0.dims3()?;
        if t < 2 {
            return Ok(Tensor::zeros((), DType::F32, x0.device())?);
        }
        let pred = x0_hat.broadcast_mul(&self.std)?.broadcast_add(&self.mean)?;
        let real = x0.broadcast_mul(&self.std)?.broadcast_add(&self.mean)?;
        let valid = target_mask.ne(0f64)?.to_dtype(DType::F32)?;
        let both = (valid.narrow(1, 0, t - 1)? * valid.narrow(1, 1, t - 1)?)?; // (B, T−1)
        let count = both.sum_all()?.to_scalar::<f32>()? as f64 * 4.0;
        if count < 0.5 {
            return Ok(Tensor::zeros((), DType::F32, x0.device())?);
        }
        let diff = (self.displacement(&pred)? - self.displacement(&real)?.detach())?;
        let sq = diff.sqr()?.sum(3)?.sum(2)?; // (B, T−1)
        Ok(((sq * both)?.sum_all()? * (self.fps * self.fps / count))?)
    }

    /// The displacement `P_{t+1} − P_t` of the four contact joints, in the facing frame of row
    /// t+1, from denormalised features (B, T, feature_dim): (B, T−1, 4, 3), metres per frame.
    fn displacement(&self, pred: &Tensor) -> Result<Tensor> {
        let (b, t, _) = pred.dims3()?;
        let ric = pred.index_select(&self.ric_columns, 2)?.reshape((b, t, 4, 3))?;
        let now = ric.narrow(1, 0, t - 1)?; // (B, T−1, 4, 3)
        let next = ric.narrow(1, 1, t - 1)?;
        let omega2 = (pred.narrow(2, 0, 1)?.narrow(1, 0, t - 1)? * 2.0)?; // (B, T−1, 1)
        let (c, s) = (omega2.cos()?.unsqueeze(3)?, omega2.sin()?.unsqueeze(3)?); // (B, T−1, 1, 1)
        let v = pred.narrow(2, 1, 2)?.narrow(1, 0, t - 1)?.unsqueeze(2)?; // (B, T−1, 1, 2)
        let (nx, ny, nz) = (now.narrow(3, 0, 1)?, now.narrow(3, 1, 1)?, now.narrow(3, 2, 1)?);
        // Rot_y(−ω)·ric_t as `yaw_inv_rotate(−ω, ·)` computes it.
        let rx = (nx.broadcast_mul(&c)? + nz.broadcast_mul(&s)?)?;
        let rz = (nz.broadcast_mul(&c)? - nx.broadcast_mul(&s)?)?;
        let dx = ((next.narrow(3, 0, 1)? + v.narrow(3, 0, 1)?.broadcast_as((b, t - 1, 4, 1))?)? - rx)?;
        let dz = ((next.narrow(3, 2, 1)? + v.narrow(3, 1, 1)?.broadcast_as((b, t - 1, 4, 1))?)? - rz)?;
        let dy = (next.narrow(3, 1, 1)? - ny)?;
        Ok(Tensor::cat(&[dx, dy, dz], 3)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion::features::{recover_joints, FeatureRow, FEATURE_DIM};
    use rand::{Rng, SeedableRng};

    /// The feature-space velocity equals the velocity of the joints `recover_joints` gives, for
    /// arbitrary rows (the identity holds for any features, not only consistent ones).
    #[test]
    fn feature_velocity_matches_recovered_joints() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let t = 9;
        let rows: Vec<FeatureRow> = (0..t)
            .map(|_| {
                let mut r = [0f32; FEATURE_DIM];
                for x in r.iter_mut() {
                    *x = rng.random_range(-0.5..0.5);
                }
                // Every foot joint in contact on every row.
                for c in CONTACTS {
                    r[c] = 1.0;
                }
                r
            })
            .collect();
        let poses = recover_joints(&rows);
        // Identity statistics: the rows are their own normalised features.
        let stats = Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] };
        let loss = FootContactLoss::new(&stats, 1.0, None, 0.0, 1.0, &Device::Cpu).unwrap();
        let sigma = Tensor::zeros(1, DType::F32, &Device::Cpu).unwrap();
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let x = Tensor::from_vec(flat, (1, t, FEATURE_DIM), &Device::Cpu).unwrap();
        let mask = Tensor::ones((1, t), DType::F32, &Device::Cpu).unwrap();
        let got = loss.speed_sq(&x, &x, &mask, &sigma).unwrap().to_scalar::<f32>().unwrap() as f64;
        let mut want = 0f64;
        for f in 0..t - 1 {
            for j in CONTACT_JOINTS {
                let (a, b) = (poses[f][j], poses[f + 1][j]);
                want += (0..3).map(|k| ((b[k] - a[k]) as f64).powi(2)).sum::<f64>();
            }
        }
        want /= ((t - 1) * 4) as f64;
        assert!((got - want).abs() < 1e-4 * want.max(1e-3), "feature-space {got}, recovered joints {want}");
    }

    /// Only frames whose real contact label is on count; a motion with no contact costs 0.
    #[test]
    fn only_real_contacts_count() {
        let t = 5;
        let stats = Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] };
        let loss = FootContactLoss::new(&stats, 1.0, Some(0.5), 0.0, 20.0, &Device::Cpu).unwrap();
        let sigma = Tensor::zeros(1, DType::F32, &Device::Cpu).unwrap();
        let mut rows = vec![[0f32; FEATURE_DIM]; t];
        // The predicted root moves 0.1 m per frame: every foot joint moves with it.
        for r in rows.iter_mut() {
            r[1] = 0.1;
        }
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        let pred = Tensor::from_vec(flat.clone(), (1, t, FEATURE_DIM), &Device::Cpu).unwrap();
        let mask = Tensor::ones((1, t), DType::F32, &Device::Cpu).unwrap();
        let none = loss.speed_sq(&pred, &pred, &mask, &sigma).unwrap().to_scalar::<f32>().unwrap();
        assert_eq!(none, 0.0);
        let mut real = flat;
        real[CONTACTS.start] = 1.0; // the left ankle of row 0
        let real = Tensor::from_vec(real, (1, t, FEATURE_DIM), &Device::Cpu).unwrap();
        let one = loss.speed_sq(&pred, &real, &mask, &sigma).unwrap().to_scalar::<f32>().unwrap();
        // 0.1 m/frame at 20 fps = 2 m/s: 4 (m/s)².
        assert!((one - 4.0).abs() < 1e-4, "{one}");
        // At σ = 0.25 with the limit 0.5 the item weighs (1 − 0.5)² = 0.25; at σ ≥ 0.5 nothing.
        let at = |s: f32| {
            let sigma = Tensor::from_vec(vec![s], 1, &Device::Cpu).unwrap();
            loss.speed_sq(&pred, &real, &mask, &sigma).unwrap().to_scalar::<f32>().unwrap()
        };
        assert!((at(0.25) - 1.0).abs() < 1e-4 && at(0.6) == 0.0, "{} {}", at(0.25), at(0.6));
    }

    /// The velocity term is 0 when the prediction is the real motion, and a root moving 0.1 m
    /// per frame more than the real one costs (2 m/s)² at 20 fps on every joint and transition,
    /// whatever the contact labels; masked frames do not count.
    #[test]
    fn velocity_term_compares_displacements() {
        let t = 6;
        let stats = Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] };
        let loss = FootContactLoss::new(&stats, 0.0, None, 1.0, 20.0, &Device::Cpu).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let real: Vec<f32> = (0..t * FEATURE_DIM).map(|_| rng.random_range(-0.5..0.5)).collect();
        let mut pred = real.clone();
        for f in 0..t {
            pred[f * FEATURE_DIM + 1] += 0.1;
        }
        let x = |v: Vec<f32>| Tensor::from_vec(v, (1, t, FEATURE_DIM), &Device::Cpu).unwrap();
        let mask = Tensor::ones((1, t), DType::F32, &Device::Cpu).unwrap();
        let same = loss.velocity_err_sq(&x(real.clone()), &x(real.clone()), &mask).unwrap().to_scalar::<f32>().unwrap();
        assert!(same.abs() < 1e-9, "{same}");
        let off = loss.velocity_err_sq(&x(pred.clone()), &x(real.clone()), &mask).unwrap().to_scalar::<f32>().unwrap();
        assert!((off - 4.0).abs() < 1e-3, "{off}");
        // Only frames 0..2 valid: two transitions, the same mean.
        let part = Tensor::from_vec(vec![1f32, 1., 1., 0., 0., 0.], (1, t), &Device::Cpu).unwrap();
        let off = loss.velocity_err_sq(&x(pred), &x(real), &part).unwrap().to_scalar::<f32>().unwrap();
        assert!((off - 4.0).abs() < 1e-3, "{off}");
    }
}
