//! The metrics of DESIGN.md "Evaluation / Definitions" as plain functions over embeddings
//! (rows of `f32`) and joint positions (metres, Y up, 20 fps). Nothing here knows about models
//! or files; every random draw takes the caller's generator, so one seed gives one figure.

use motion::{Pose, NUM_JOINTS};
use rand::seq::index::sample;
use rand::seq::SliceRandom;
use rand::Rng;

use crate::{EvalError, Result};

/// Feet of the foot-skating ratio (left and right foot joints).
pub const SKATE_FEET: [usize; 2] = [10, 11];
/// Contact height (m) of the foot-skating ratio.
pub const SKATE_HEIGHT: f32 = 0.05;
/// Speed threshold (m/s) of the foot-skating ratio.
pub const SKATE_SPEED: f32 = 0.5;

fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt()
}

fn check_rows(what: &'static str, rows: &[Vec<f32>]) -> Result<usize> {
    let d = rows.first().map(|r| r.len()).ok_or_else(|| EvalError::invalid(what, "no embeddings"))?;
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != d) {
        return Err(EvalError::invalid(what, format!("row {i} has {} values, row 0 has {d}", r.len())));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(EvalError::invalid(what, "non-finite value"));
    }
    Ok(d)
}

// ---------------------------------------------------------------------------------------------
// Symmetric eigendecomposition and FID.

/// Eigenvalues and eigenvectors of a symmetric `n × n` matrix (row-major), by cyclic Jacobi
/// rotations in f64. Returns `(values, vectors)` with eigenvector `k` in column `k` of `vectors`.
pub fn symmetric_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    assert_eq!(a.len(), n * n, "symmetric_eigen: matrix size");
    let mut m = a.to_vec();
    // Symmetrise against round-off in the input.
    for i in 0..n {
        for j in i + 1..n {
            let s = 0.5 * (m[i * n + j] + m[j * n + i]);
            m[i * n + j] = s;
            m[j * n + i] = s;
        }
    }
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let scale: f64 = m.iter().map(|x| x * x).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * n + j].powi(2))
            .sum();
        if off.sqrt() <= 1e-15 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                let app = m[p * n + p];
                let aqq = m[q * n + q];
                let theta = (aqq - app) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // Rotate rows/columns p and q of m.
                for k in 0..n {
                    let mkp = m[k * n + p];
                    let mkq = m[k * n + q];
                    m[k * n + p] = c * mkp - s * mkq;
                    m[k * n + q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let mpk = m[p * n + k];
                    let mqk = m[q * n + k];
                    m[p * n + k] = c * mpk - s * mqk;
                    m[q * n + k] = s * mpk + c * mqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| m[i * n + i]).collect(), v)
}

/// Mean and unbiased covariance (`d × d`, row-major) of `rows` (at least two).
pub fn mean_cov(rows: &[Vec<f32>]) -> Result<(Vec<f64>, Vec<f64>)> {
    let d = check_rows("embeddings", rows)?;
    let n = rows.len();
    if n < 2 {
        return Err(EvalError::invalid("embeddings", format!("a covariance needs at least 2 rows, got {n}")));
    }
    let mut mu = vec![0.0; d];
    for r in rows {
        for (m, &x) in mu.iter_mut().zip(r) {
            *m += x as f64;
        }
    }
    mu.iter_mut().for_each(|m| *m /= n as f64);
    let mut cov = vec![0.0; d * d];
    for r in rows {
        let c: Vec<f64> = r.iter().zip(&mu).map(|(&x, m)| x as f64 - m).collect();
        for i in 0..d {
            let ci = c[i];
            for j in i..d {
                cov[i * d + j] += ci * c[j];
            }
        }
    }
    for i in 0..d {
        for j in i..d {
            let v = cov[i * d + j] / (n - 1) as f64;
            cov[i * d + j] = v;
            cov[j * d + i] = v;
        }
    }
    Ok((mu, cov))
}

fn matmul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
    let mut out = vec![0.0; n * n];
    for i in 0..n {
        for k in 0..n {
            let aik = a[i * n + k];
            if aik == 0.0 {
                continue;
            }
            for j in 0..n {
                out[i * n + j] += aik * b[k * n + j];
            }
        }
    }
    out
}

/// The real side of FID, decomposed once: mean, covariance and its eigendecomposition, so that
/// many generated sets can be scored against it at the cost of one decomposition each.
#[derive(Clone, Debug)]
pub struct FidReference {
    mu: Vec<f64>,
    cov: Vec<f64>,
    eig_values: Vec<f64>,
    eig_vectors: Vec<f64>,
    /// Whether Σ_r is singular (fewer rows than dimensions + 1, or a zero eigenvalue).
    singular: bool,
}

fn is_singular(e: &[f64]) -> bool {
    let max = e.iter().cloned().fold(0.0f64, f64::max);
    e.iter().any(|&x| x <= 1e-12 * max.max(1e-300))
}

impl FidReference {
    pub fn new(real: &[Vec<f32>]) -> Result<Self> {
        let (mu, cov) = mean_cov(real)?;
        Ok(Self::from_moments(mu, cov, real.len()))
    }

    /// From a mean and covariance of `n` rows.
    pub fn from_moments(mu: Vec<f64>, cov: Vec<f64>, n: usize) -> Self {
        let d = mu.len();
        let (eig_values, eig_vectors) = symmetric_eigen(&cov, d);
        let singular = n <= d || is_singular(&eig_values);
        FidReference { mu, cov, eig_values, eig_vectors, singular }
    }

    /// Fréchet distance to a Gaussian `(μ_g, Σ_g)` fitted to `n_g` rows (see [`frechet_distance`]).
    pub fn distance(&self, mu_g: &[f64], cov_g: &[f64], n_g: usize) -> f64 {
        let d = self.mu.len();
        let mean_term: f64 = self.mu.iter().zip(mu_g).map(|(a, b)| (a - b).powi(2)).sum();
        // Σ_g's singularity: too few rows, or a zero diagonal (a constant coordinate) — a
        // numerically singular but full-rank-sized Σ_g is harmless here since the square roots
        // come from eigendecompositions with negative round-off clipped.
        let g_singular = n_g <= d || (0..d).any(|i| cov_g[i * d + i] <= 0.0);
        let eps = if self.singular || g_singular { 1e-6 } else { 0.0 };
        let mut cg = cov_g.to_vec();
        for i in 0..d {
            cg[i * d + i] += eps;
        }
        // S = (Σ_r + εI)^{1/2} = V diag(√(λ + ε)) Vᵀ: the same eigenvectors.
        let (er, vr) = (&self.eig_values, &self.eig_vectors);
        let mut s = vec![0.0; d * d];
        for k in 0..d {
            let r = (er[k] + eps).max(0.0).sqrt();
            if r == 0.0 {
                continue;
            }
            for i in 0..d {
                let vik = vr[i * d + k] * r;
                if vik == 0.0 {
                    continue;
                }
                for j in 0..d {
                    s[i * d + j] += vik * vr[j * d + k];
                }
            }
        }
        let m = matmul(&matmul(&s, &cg, d), &s, d);
        let (em, _) = symmetric_eigen(&m, d);
        let tr_sqrt: f64 = em.iter().map(|&x| x.max(0.0).sqrt()).sum();
        let tr_r: f64 = (0..d).map(|i| self.cov[i * d + i] + eps).sum();
        let tr_g: f64 = (0..d).map(|i| cg[i * d + i]).sum();
        (mean_term + tr_r + tr_g - 2.0 * tr_sqrt).max(0.0)
    }

    /// FID of generated embeddings against this reference.
    pub fn fid(&self, generated: &[Vec<f32>]) -> Result<f64> {
        let (mg, cg) = mean_cov(generated)?;
        if mg.len() != self.mu.len() {
            return Err(EvalError::invalid(
                "fid",
                format!("real embeddings have {} values, generated {}", self.mu.len(), mg.len()),
            ));
        }
        Ok(self.distance(&mg, &cg, generated.len()))
    }
}

/// Fréchet distance between two Gaussians `(μ, Σ)` of dimension `d`:
/// `|μ_r − μ_g|² + tr(Σ_r + Σ_g − 2 (Σ_r^{1/2} Σ_g Σ_r^{1/2})^{1/2})`, with the square roots from
/// symmetric eigendecompositions (negative round-off eigenvalues clipped to 0) and `1e-6·I`
/// added to both covariances when either is singular. `n_r`, `n_g`: rows each was fitted to.
pub fn frechet_distance(mu_r: &[f64], cov_r: &[f64], n_r: usize, mu_g: &[f64], cov_g: &[f64], n_g: usize) -> f64 {
    FidReference::from_moments(mu_r.to_vec(), cov_r.to_vec(), n_r).distance(mu_g, cov_g, n_g)
}

/// FID between real and generated embeddings (rows of equal width, at least two of each).
pub fn fid(real: &[Vec<f32>], generated: &[Vec<f32>]) -> Result<f64> {
    FidReference::new(real)?.fid(generated)
}

// ---------------------------------------------------------------------------------------------
// Text-motion metrics.

/// Groups of `size` indices of `0..keys.len()` in a random order such that the keys within a
/// group are distinct; indices that cannot complete a group are dropped.
pub fn distinct_key_groups<R: Rng + ?Sized>(keys: &[String], size: usize, rng: &mut R) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..keys.len()).collect();
    order.shuffle(rng);
    let mut groups = Vec::new();
    let mut pool = order;
    loop {
        let mut group: Vec<usize> = Vec::with_capacity(size);
        let mut rest = Vec::with_capacity(pool.len());
        for i in pool {
            if group.len() < size && !group.iter().any(|&g| keys[g] == keys[i]) {
                group.push(i);
            } else {
                rest.push(i);
            }
        }
        if group.len() < size {
            break;
        }
        groups.push(group);
        pool = rest;
    }
    groups
}

/// R-precision top-1/2/3: over groups of `size` (text, motion) pairs with distinct `keys`, the
/// fraction of rows whose own motion is among the k nearest motions (Euclidean) of the text.
/// Returns the three fractions and the number of rows scored.
pub fn r_precision<R: Rng + ?Sized>(
    text: &[Vec<f32>],
    motion: &[Vec<f32>],
    keys: &[String],
    size: usize,
    rng: &mut R,
) -> Result<([f64; 3], usize)> {
    if text.len() != motion.len() || text.len() != keys.len() {
        return Err(EvalError::invalid(
            "r_precision",
            format!("{} texts, {} motions, {} keys", text.len(), motion.len(), keys.len()),
        ));
    }
    check_rows("texts", text)?;
    check_rows("motions", motion)?;
    let groups = distinct_key_groups(keys, size, rng);
    if groups.is_empty() {
        return Err(EvalError::invalid(
            "r_precision",
            format!("{} pairs with distinct keys do not fill a group of {size}", text.len()),
        ));
    }
    let mut hits = [0usize; 3];
    let mut rows = 0;
    for g in &groups {
        for &i in g {
            let own = dist(&text[i], &motion[i]);
            // Rank: how many motions of the group are strictly closer than the own one.
            let closer = g.iter().filter(|&&j| j != i && dist(&text[i], &motion[j]) < own).count();
            for (k, h) in hits.iter_mut().enumerate() {
                if closer <= k {
                    *h += 1;
                }
            }
            rows += 1;
        }
    }
    Ok((hits.map(|h| h as f64 / rows as f64), rows))
}

/// MM-Dist: mean distance between each text embedding and its motion's embedding.
pub fn mm_dist(text: &[Vec<f32>], motion: &[Vec<f32>]) -> Result<f64> {
    if text.len() != motion.len() || text.is_empty() {
        return Err(EvalError::invalid("mm_dist", format!("{} texts, {} motions", text.len(), motion.len())));
    }
    Ok(text.iter().zip(motion).map(|(t, m)| dist(t, m)).sum::<f64>() / text.len() as f64)
}

/// Diversity: two independent draws of `min(pairs, n)` indices without replacement; mean
/// distance between the paired embeddings.
pub fn diversity<R: Rng + ?Sized>(emb: &[Vec<f32>], pairs: usize, rng: &mut R) -> Result<f64> {
    let n = emb.len();
    if n < 2 {
        return Err(EvalError::invalid("diversity", format!("needs at least 2 motions, got {n}")));
    }
    let k = pairs.min(n);
    let a = sample(rng, n, k).into_vec();
    let b = sample(rng, n, k).into_vec();
    Ok(a.iter().zip(&b).map(|(&i, &j)| dist(&emb[i], &emb[j])).sum::<f64>() / k as f64)
}

/// MultiModality: per text, two independent draws of `min(draws, gens)` indices among its
/// generations; mean distance between the paired embeddings, averaged over texts.
pub fn multimodality<R: Rng + ?Sized>(per_text: &[Vec<Vec<f32>>], draws: usize, rng: &mut R) -> Result<f64> {
    if per_text.is_empty() {
        return Err(EvalError::invalid("multimodality", "no texts"));
    }
    let mut total = 0.0;
    for (t, g) in per_text.iter().enumerate() {
        if g.len() < 2 {
            return Err(EvalError::invalid(
                "multimodality",
                format!("text {t} has {} generations, at least 2 needed", g.len()),
            ));
        }
        let k = draws.min(g.len());
        let a = sample(rng, g.len(), k).into_vec();
        let b = sample(rng, g.len(), k).into_vec();
        total += a.iter().zip(&b).map(|(&i, &j)| dist(&g[i], &g[j])).sum::<f64>() / k as f64;
    }
    Ok(total / per_text.len() as f64)
}

// ---------------------------------------------------------------------------------------------
// Positional metrics.

/// Foot-skating ratio of one motion (GMD/OmniControl, DESIGN.md): feet 10 and 11, horizontal
/// speed `v_t = 20·|p_{t+1}.xz − p_t.xz|`, a 5-tap moving average with zero padding, contact
/// when the foot is below 5 cm in frames t and t+1; frame t skates when some foot in contact has
/// `v_t > 0.5` and `v̄_t > 0.5`. Returns skating frames / (T − 1); 0 for T < 2.
pub fn foot_skating_ratio(joints: &[Pose], fps: f32) -> f64 {
    let t = joints.len();
    if t < 2 {
        return 0.0;
    }
    let n = t - 1;
    let mut skating = vec![false; n];
    for &f in &SKATE_FEET {
        let v: Vec<f32> = (0..n)
            .map(|i| {
                let (a, b) = (joints[i][f], joints[i + 1][f]);
                fps * ((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
            })
            .collect();
        for i in 0..n {
            let lo = i.saturating_sub(2);
            let hi = (i + 2).min(n - 1);
            let avg = v[lo..=hi].iter().sum::<f32>() / 5.0;
            let contact = joints[i][f][1] < SKATE_HEIGHT && joints[i + 1][f][1] < SKATE_HEIGHT;
            if contact && v[i] > SKATE_SPEED && avg > SKATE_SPEED {
                skating[i] = true;
            }
        }
    }
    skating.iter().filter(|&&s| s).count() as f64 / n as f64
}

/// Control errors over the controlled (frame, joint) points of many samples (OmniControl).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ControlErrors {
    /// Σe / |C| over all controlled points (m).
    pub avg_error: f64,
    /// Fraction of samples with any point above 0.2 m / 0.5 m ("strict" trajectory fail rate).
    pub traj_fail_20cm: f64,
    pub traj_fail_50cm: f64,
    /// Fraction of controlled points above 0.2 m / 0.5 m.
    pub loc_fail_20cm: f64,
    pub loc_fail_50cm: f64,
    /// Number of controlled points and samples.
    pub points: usize,
    pub samples: usize,
}

/// One sample of a control metric: generated joints, the hint positions and the mask
/// (`mask[t][j]` = controlled); frames beyond the generated length are ignored.
pub struct ControlSample<'a> {
    pub generated: &'a [Pose],
    pub hint: &'a [Pose],
    pub mask: &'a [[bool; NUM_JOINTS]],
}

/// Control errors of `samples` (see [`ControlErrors`]); samples without controlled points count
/// for the fail rates as passing.
pub fn control_errors(samples: &[ControlSample]) -> Result<ControlErrors> {
    if samples.is_empty() {
        return Err(EvalError::invalid("control_errors", "no samples"));
    }
    let (mut sum, mut points, mut loc20, mut loc50, mut tr20, mut tr50) =
        (0.0f64, 0usize, 0usize, 0usize, 0usize, 0usize);
    for (s_i, s) in samples.iter().enumerate() {
        if s.hint.len() < s.mask.len().min(s.generated.len()) {
            return Err(EvalError::invalid(
                "control_errors",
                format!("sample {s_i}: the hint has {} frames, the mask {}", s.hint.len(), s.mask.len()),
            ));
        }
        let mut worst = 0.0f64;
        for t in 0..s.mask.len().min(s.generated.len()) {
            for j in 0..NUM_JOINTS {
                if !s.mask[t][j] {
                    continue;
                }
                let e = dist(&s.generated[t][j], &s.hint[t][j]);
                sum += e;
                points += 1;
                loc20 += (e > 0.2) as usize;
                loc50 += (e > 0.5) as usize;
                worst = worst.max(e);
            }
        }
        tr20 += (worst > 0.2) as usize;
        tr50 += (worst > 0.5) as usize;
    }
    if points == 0 {
        return Err(EvalError::invalid("control_errors", "no controlled points"));
    }
    let n = samples.len() as f64;
    Ok(ControlErrors {
        avg_error: sum / points as f64,
        traj_fail_20cm: tr20 as f64 / n,
        traj_fail_50cm: tr50 as f64 / n,
        loc_fail_20cm: loc20 as f64 / points as f64,
        loc_fail_50cm: loc50 as f64 / points as f64,
        points,
        samples: samples.len(),
    })
}

// ---------------------------------------------------------------------------------------------
// Editing retrieval.

/// Editing retrieval (MotionFix/TMR) of one batch layout.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct EditRetrieval {
    /// R@1/2/3 in percent.
    pub r_at: [f64; 3],
    /// Mean 1-based rank of the true target (ties averaged).
    pub avg_rank: f64,
    /// Batch size used and number of batches.
    pub batch: usize,
    pub batches: usize,
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| (*x as f64) * (*y as f64)).sum();
    let na = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb).max(1e-12)
}

/// Generated → target retrieval: the pairs in random batches of `batch` (the remainder dropped;
/// one batch of all pairs when there are fewer), cosine similarity between each generated
/// embedding and every target of its batch, the rank of its own target (1-based, ties
/// averaged), R@k = 100·fraction with rank ≤ k, AvgR = mean rank; averaged over batches.
pub fn edit_retrieval<R: Rng + ?Sized>(
    generated: &[Vec<f32>],
    target: &[Vec<f32>],
    batch: usize,
    rng: &mut R,
) -> Result<EditRetrieval> {
    let n = generated.len();
    if n != target.len() || n < 2 {
        return Err(EvalError::invalid(
            "edit_retrieval",
            format!("{n} generated and {} targets; at least 2 pairs needed", target.len()),
        ));
    }
    check_rows("generated", generated)?;
    check_rows("targets", target)?;
    let b = batch.min(n).max(2);
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let (mut r_sum, mut rank_sum, mut batches) = ([0.0f64; 3], 0.0, 0usize);
    for chunk in order.chunks_exact(b) {
        let (mut hits, mut ranks) = ([0.0f64; 3], 0.0);
        for &i in chunk {
            let own = cosine(&generated[i], &target[i]);
            let mut better = 0usize;
            let mut ties = 0usize;
            for &j in chunk {
                if j == i {
                    continue;
                }
                let s = cosine(&generated[i], &target[j]);
                if s > own {
                    better += 1;
                } else if s == own {
                    ties += 1;
                }
            }
            // Ties share the ranks better+1 .. better+1+ties: their average.
            let rank = better as f64 + 1.0 + ties as f64 / 2.0;
            ranks += rank;
            for (k, h) in hits.iter_mut().enumerate() {
                if rank <= (k + 1) as f64 {
                    *h += 1.0;
                }
            }
        }
        for k in 0..3 {
            r_sum[k] += 100.0 * hits[k] / b as f64;
        }
        rank_sum += ranks / b as f64;
        batches += 1;
    }
    Ok(EditRetrieval {
        r_at: r_sum.map(|r| r / batches as f64),
        avg_rank: rank_sum / batches as f64,
        batch: b,
        batches,
    })
}

// ---------------------------------------------------------------------------------------------
// Style transfer.

/// Top-1 accuracy (%) of `predicted` against `expected` labels.
pub fn accuracy(predicted: &[usize], expected: &[usize]) -> Result<f64> {
    if predicted.len() != expected.len() || predicted.is_empty() {
        return Err(EvalError::invalid(
            "accuracy",
            format!("{} predictions, {} labels", predicted.len(), expected.len()),
        ));
    }
    Ok(100.0 * predicted.iter().zip(expected).filter(|(a, b)| a == b).count() as f64 / predicted.len() as f64)
}

/// The root (pelvis) xz track canonicalised: starts at the origin, facing +Z (the initial facing
/// from the hips and shoulders; a pose whose facing cannot be determined keeps its yaw).
pub fn canonical_root_xz(joints: &[Pose]) -> Vec<[f32; 2]> {
    let Some(first) = joints.first() else { return Vec::new() };
    let o = first[0];
    // Rotation about Y taking the facing (fx, fz) to (0, 1).
    let (c, s) = match motion::features::facing_direction(first) {
        Some(f) => {
            let n = (f[0] * f[0] + f[2] * f[2]).sqrt();
            if n > 1e-6 {
                (f[2] / n, f[0] / n)
            } else {
                (1.0, 0.0)
            }
        }
        None => (1.0, 0.0),
    };
    joints
        .iter()
        .map(|p| {
            let (x, z) = (p[0][0] - o[0], p[0][2] - o[2]);
            // Rotate by −θ where (sin θ, cos θ) = (fx, fz): x' = x cos θ − z sin θ, z' = x sin θ + z cos θ.
            [x * c - z * s, x * s + z * c]
        })
        .collect()
}

/// TSI: mean distance (m) between the canonicalised root xz tracks of the generated and the
/// content clip, over the shorter length.
pub fn tsi(generated: &[Pose], content: &[Pose]) -> Result<f64> {
    let (a, b) = (canonical_root_xz(generated), canonical_root_xz(content));
    let n = a.len().min(b.len());
    if n == 0 {
        return Err(EvalError::invalid("tsi", "an empty motion"));
    }
    Ok((0..n).map(|i| (((a[i][0] - b[i][0]).powi(2) + (a[i][1] - b[i][1]).powi(2)) as f64).sqrt()).sum::<f64>()
        / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn gaussian(rng: &mut ChaCha8Rng, n: usize, d: usize, scale: &[f32], shift: &[f32]) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let z = mft::sampler::standard_normals(rng, d);
                (0..d).map(|k| z[k] * scale[k] + shift[k]).collect()
            })
            .collect()
    }

    #[test]
    fn eigen_reconstructs_a_symmetric_matrix() {
        let n = 6;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let a: Vec<f64> = (0..n * n)
            .map(|k| {
                let (i, j) = (k / n, k % n);
                b[i * n + j] + b[j * n + i]
            })
            .collect();
        let (e, v) = symmetric_eigen(&a, n);
        for i in 0..n {
            for j in 0..n {
                let r: f64 = (0..n).map(|k| v[i * n + k] * e[k] * v[j * n + k]).sum();
                assert!((r - a[i * n + j]).abs() < 1e-9, "({i},{j}) {r} vs {}", a[i * n + j]);
            }
        }
        // Diagonal input: eigenvalues are the diagonal.
        let d = [3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0];
        let (mut e, _) = symmetric_eigen(&d, 3);
        e.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(e, vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn fid_of_identical_sets_is_zero_and_of_shifted_sets_is_the_squared_shift() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = 8;
        let a = gaussian(&mut rng, 400, d, &[1.0; 8], &[0.0; 8]);
        assert!(fid(&a, &a).unwrap() < 1e-6, "identical: {}", fid(&a, &a).unwrap());
        let shift = [0.5f32, -1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let b: Vec<Vec<f32>> = a.iter().map(|r| r.iter().zip(&shift).map(|(x, s)| x + s).collect()).collect();
        let want: f64 = shift.iter().map(|s| (*s as f64).powi(2)).sum();
        let got = fid(&a, &b).unwrap();
        assert!((got - want).abs() < 1e-6, "shifted: {got} vs {want}");
    }

    #[test]
    fn frechet_distance_matches_the_closed_form_for_diagonal_covariances() {
        // Diagonal: FID = |Δμ|² + Σ (σ_r − σ_g)².
        let mu_r = [0.0, 1.0, 0.0];
        let mu_g = [1.0, 1.0, 0.0];
        let cov_r = [1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 9.0];
        let cov_g = [4.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 1.0];
        let want = 1.0 + (1.0f64 - 2.0).powi(2) + 0.0 + (3.0f64 - 1.0).powi(2);
        let got = frechet_distance(&mu_r, &cov_r, 1000, &mu_g, &cov_g, 1000);
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        // A rotated (non-diagonal) pair with equal spectra and means: distance 0 only if equal.
        let c = [2.0, 1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0];
        assert!(frechet_distance(&mu_r, &c, 1000, &mu_r, &c, 1000) < 1e-9);
        assert!(frechet_distance(&mu_r, &c, 1000, &mu_r, &cov_r, 1000) > 0.1);
        // The reference scores many sets like the one-off function.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let a = gaussian(&mut rng, 50, 3, &[1.0; 3], &[0.0; 3]);
        let b = gaussian(&mut rng, 50, 3, &[1.5; 3], &[0.2; 3]);
        let r = FidReference::new(&a).unwrap();
        assert_eq!(r.fid(&b).unwrap(), fid(&a, &b).unwrap());
    }

    #[test]
    fn fid_grows_with_a_scale_change_and_handles_singular_sets() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let a = gaussian(&mut rng, 500, 4, &[1.0; 4], &[0.0; 4]);
        let b = gaussian(&mut rng, 500, 4, &[2.0; 4], &[0.0; 4]);
        // Expected ≈ 4 · (2 − 1)² = 4.
        let f = fid(&a, &b).unwrap();
        assert!((f - 4.0).abs() < 0.8, "{f}");
        // Fewer rows than dimensions: singular covariances still give a finite figure.
        let few = gaussian(&mut rng, 3, 4, &[1.0; 4], &[0.0; 4]);
        assert!(fid(&few, &a).unwrap().is_finite());
        assert!(fid(&few[..1], &a).is_err());
    }

    #[test]
    fn r_precision_is_perfect_for_matching_embeddings_and_near_chance_for_random_ones() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 320;
        let text = gaussian(&mut rng, n, 16, &[1.0; 16], &[0.0; 16]);
        let keys: Vec<String> = (0..n).map(|i| format!("k{i}")).collect();
        let (r, rows) = r_precision(&text, &text, &keys, 32, &mut rng).unwrap();
        assert_eq!(rows, 320);
        assert_eq!(r, [1.0, 1.0, 1.0]);
        let other = gaussian(&mut rng, n, 16, &[1.0; 16], &[0.0; 16]);
        let (r, _) = r_precision(&text, &other, &keys, 32, &mut rng).unwrap();
        assert!(r[0] < 0.1 && r[2] < 0.2 && r[0] <= r[1] && r[1] <= r[2], "{r:?}");
    }

    #[test]
    fn groups_have_distinct_keys_and_drop_what_cannot_fill_a_group() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // 40 items with 8 keys (5 each): groups of 8 distinct keys, at most 5 of them.
        let keys: Vec<String> = (0..40).map(|i| format!("k{}", i % 8)).collect();
        let g = distinct_key_groups(&keys, 8, &mut rng);
        assert_eq!(g.len(), 5);
        for grp in &g {
            let mut k: Vec<&String> = grp.iter().map(|&i| &keys[i]).collect();
            k.sort();
            k.dedup();
            assert_eq!(k.len(), 8);
        }
        // Only 7 distinct keys: no group of 8.
        let keys7: Vec<String> = (0..40).map(|i| format!("k{}", i % 7)).collect();
        assert!(distinct_key_groups(&keys7, 8, &mut rng).is_empty());
    }

    #[test]
    fn mm_dist_diversity_and_multimodality() {
        let t = vec![vec![0.0, 0.0], vec![1.0, 0.0]];
        let m = vec![vec![3.0, 4.0], vec![1.0, 2.0]];
        assert!((mm_dist(&t, &m).unwrap() - 3.5).abs() < 1e-12);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        // All embeddings equal: zero diversity; two far clusters: diversity ≈ half the distance.
        let same = vec![vec![1.0f32, 1.0]; 50];
        assert_eq!(diversity(&same, 300, &mut rng).unwrap(), 0.0);
        let two: Vec<Vec<f32>> = (0..400).map(|i| vec![if i % 2 == 0 { 0.0 } else { 10.0 }, 0.0]).collect();
        let d = diversity(&two, 300, &mut rng).unwrap();
        assert!((d - 5.0).abs() < 1.0, "{d}");
        // Multimodality: identical generations per text give 0; spread ones do not.
        let mm0 = multimodality(&[vec![vec![1.0f32, 0.0]; 30]], 10, &mut rng).unwrap();
        assert_eq!(mm0, 0.0);
        let spread: Vec<Vec<f32>> = (0..30).map(|i| vec![i as f32, 0.0]).collect();
        assert!(multimodality(&[spread], 10, &mut rng).unwrap() > 1.0);
        assert!(multimodality(&[vec![vec![0.0f32]]], 10, &mut rng).is_err());
    }

    fn standing(t: usize) -> Vec<Pose> {
        (0..t).map(|_| [[0.0, 0.9, 0.0]; NUM_JOINTS]).collect()
    }

    #[test]
    fn foot_skating_counts_sliding_feet_in_contact_only() {
        let mut still = standing(40);
        for p in still.iter_mut() {
            p[10] = [0.1, 0.02, 0.0];
            p[11] = [-0.1, 0.02, 0.0];
        }
        assert_eq!(foot_skating_ratio(&still, 20.0), 0.0);
        // Left foot slides along the floor at 1 m/s: every frame but the edges of the average.
        let mut slide = still.clone();
        for (t, p) in slide.iter_mut().enumerate() {
            p[10][2] = t as f32 / 20.0;
        }
        let r = foot_skating_ratio(&slide, 20.0);
        // v̄ at the first/last frames sees zero padding: 3/5 and 4/5 of 1 m/s, still > 0.5.
        assert!((r - 1.0).abs() < 1e-9, "{r}");
        // The same speed 10 cm above the floor is not skating.
        let mut air = slide.clone();
        for p in air.iter_mut() {
            p[10][1] = 0.10;
        }
        assert_eq!(foot_skating_ratio(&air, 20.0), 0.0);
        // Slow sliding (0.3 m/s) is not skating.
        let mut slow = still.clone();
        for (t, p) in slow.iter_mut().enumerate() {
            p[11][0] = 0.3 * t as f32 / 20.0;
        }
        assert_eq!(foot_skating_ratio(&slow, 20.0), 0.0);
        assert_eq!(foot_skating_ratio(&standing(1), 20.0), 0.0);
    }

    #[test]
    fn control_errors_average_over_controlled_points_and_count_fails() {
        let hint = standing(10);
        let mut gen = standing(10);
        gen[0][0][0] += 0.3; // one point 0.3 m off
        let mut mask = vec![[false; NUM_JOINTS]; 10];
        for row in mask.iter_mut() {
            row[0] = true;
        }
        let c = control_errors(&[
            ControlSample { generated: &gen, hint: &hint, mask: &mask },
            ControlSample { generated: &hint, hint: &hint, mask: &mask },
        ])
        .unwrap();
        assert_eq!(c.points, 20);
        assert!((c.avg_error - 0.3 / 20.0).abs() < 1e-6, "{}", c.avg_error);
        assert_eq!(c.traj_fail_20cm, 0.5);
        assert_eq!(c.traj_fail_50cm, 0.0);
        assert!((c.loc_fail_20cm - 0.05).abs() < 1e-12);
        // Uncontrolled errors do not count.
        let mut gen2 = hint.clone();
        gen2[3][5][1] += 5.0;
        let c2 = control_errors(&[ControlSample { generated: &gen2, hint: &hint, mask: &mask }]).unwrap();
        assert_eq!(c2.avg_error, 0.0);
        let empty = vec![[false; NUM_JOINTS]; 10];
        assert!(control_errors(&[ControlSample { generated: &gen2, hint: &hint, mask: &empty }]).is_err());
    }

    #[test]
    fn edit_retrieval_ranks_and_ties() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let t = gaussian(&mut rng, 64, 8, &[1.0; 8], &[0.0; 8]);
        let r = edit_retrieval(&t, &t, 32, &mut rng).unwrap();
        assert_eq!((r.r_at, r.avg_rank, r.batch, r.batches), ([100.0; 3], 1.0, 32, 2));
        // Every target identical: all tie, rank (n+1)/2.
        let same = vec![vec![1.0f32, 0.0]; 32];
        let r = edit_retrieval(&t[..32], &same, 32, &mut rng).unwrap();
        assert!((r.avg_rank - 16.5).abs() < 1e-12, "{}", r.avg_rank);
        assert_eq!(r.r_at, [0.0; 3]);
        // Generated = target of the next pair: never rank 1.
        let shifted: Vec<Vec<f32>> = (0..64).map(|i| t[(i + 1) % 64].clone()).collect();
        let r = edit_retrieval(&shifted, &t, 64, &mut rng).unwrap();
        assert_eq!(r.r_at[0], 0.0);
    }

    #[test]
    fn accuracy_and_tsi() {
        assert_eq!(accuracy(&[1, 2, 3, 4], &[1, 2, 0, 0]).unwrap(), 50.0);
        assert!(accuracy(&[1], &[]).is_err());
        // A walk along +Z and the same walk rotated and moved: TSI 0; a walk along +X: not 0.
        let walk = |dir: [f32; 2], start: [f32; 2]| -> Vec<Pose> {
            (0..30)
                .map(|t| {
                    let mut p = [[0.0f32; 3]; NUM_JOINTS];
                    let s = t as f32 * 0.05;
                    let (x, z) = (start[0] + dir[0] * s, start[1] + dir[1] * s);
                    p[0] = [x, 0.9, z];
                    // Hips and shoulders across the facing direction (left = +X when facing +Z).
                    let across = [dir[1], -dir[0]];
                    for (j, sign) in [(1usize, 1.0f32), (2, -1.0), (16, 1.0), (17, -1.0)] {
                        p[j] = [x + sign * 0.1 * across[0], 0.9, z + sign * 0.1 * across[1]];
                    }
                    p
                })
                .collect()
        };
        let a = walk([0.0, 1.0], [0.0, 0.0]);
        let b = walk([1.0, 0.0], [3.0, -2.0]);
        let t = tsi(&a, &b).unwrap();
        assert!(t < 1e-4, "rotated copy: {t}");
        let mut c = walk([0.0, 1.0], [0.0, 0.0]);
        for (i, p) in c.iter_mut().enumerate() {
            p[0][0] += i as f32 * 0.05; // drifts sideways
        }
        assert!(tsi(&a, &c).unwrap() > 0.2);
    }
}
