//! Euler sampler from σ = 1 (noise) to σ = 0 (data) with classifier-free guidance.
//!
//! Each of the N uniform steps is `x ← x − (1/N)·v̂(x, σ)`, down to σ = 0 (design D2).
//! Guidance follows the paper: eq. 7 for generation (passes `[∅ | C]`) and eq. 8 for editing
//! (passes `[∅,∅ | S,∅ | S,C]`). All passes of one step are stacked along the batch and run as
//! one forward ([`StackMode::Masked`]: a condition a pass lacks is present but fully masked), or
//! run one by one with only the streams each pass needs ([`StackMode::PerPass`]); both agree.

use candle_core::{DType, Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::{Mft, MftInput};
use crate::{MftError, Result};

/// Anything that predicts the flow velocity for a batch of inputs (the candle model here; a GPU
/// runtime elsewhere).
pub trait VelocityModel {
    /// Predicted velocity (B, T, feature_dim) for `input`.
    fn velocity(&self, input: &MftInput) -> Result<Tensor>;
    /// Per-frame feature size of the target (263).
    fn feature_dim(&self) -> usize;
}

impl VelocityModel for Mft {
    fn velocity(&self, input: &MftInput) -> Result<Tensor> {
        self.forward(input)
    }
    fn feature_dim(&self) -> usize {
        self.config().feature_dim
    }
}

/// Classifier-free guidance of one request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Guidance {
    /// One pass with every condition (masked reconstruction, reconstruction).
    None,
    /// Paper eq. 7: `v = v(∅) + λ_C (v(C) − v(∅))`.
    Generation { lambda_c: f64 },
    /// Paper eq. 8: `v = v(∅,∅) + λ_S (v(S,∅) − v(∅,∅)) + λ_C (v(S,C) − v(S,∅))`.
    Editing { lambda_s: f64, lambda_c: f64 },
}

impl Guidance {
    /// Number of model passes per Euler step.
    pub fn passes(&self) -> usize {
        match self {
            Guidance::None => 1,
            Guidance::Generation { .. } if self.conditional_only() => 1,
            Guidance::Generation { .. } => 2,
            Guidance::Editing { .. } => 3,
        }
    }

    /// Eq. 7 at λ_C = 1 is `v(C)` alone: the unconditional pass would be weighed by zero, so it
    /// is not run (in-betweening's default, `data::Task::default_cfg`).
    fn conditional_only(&self) -> bool {
        matches!(self, Guidance::Generation { lambda_c } if *lambda_c == 1.0)
    }
}

/// How the passes of one step are evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StackMode {
    /// All passes stacked along the batch in one forward; conditions a pass lacks are masked.
    #[default]
    Masked,
    /// One forward per pass, each with only the streams it needs.
    PerPass,
}

/// One sampling request for a batch of B targets of `frames` frames.
///
/// Instruction vectors are inputs: the caller encodes the task instruction, the unconditional
/// (∅) instruction and the reconstruction instruction. Condition tensors carry the batch
/// dimension and masks exactly as in [`MftInput`].
#[derive(Clone, Debug)]
pub struct SampleRequest {
    /// Target length in frames.
    pub frames: usize,
    /// Euler steps N (≥ 1).
    pub steps: usize,
    pub guidance: Guidance,
    /// Seed of the initial noise (item i draws from ChaCha8 stream i of this seed).
    pub seed: u64,
    /// Valid target frames (B, frames); all valid when `None`.
    pub target_mask: Option<Tensor>,
    /// Task instruction of the fully conditioned pass: (B, instruction_dim).
    pub instruction: Tensor,
    /// ∅ instruction of the unconditional pass (eq. 7's ∅, eq. 8's (∅,∅)); needed with guidance.
    pub uncond_instruction: Option<Tensor>,
    /// Instruction of eq. 8's (S,∅) pass (reconstruction); needed for editing.
    pub source_instruction: Option<Tensor>,
    pub source: Option<(Tensor, Tensor)>,
    pub text: Option<(Tensor, Tensor)>,
    pub hint: Option<(Tensor, Tensor)>,
    pub style: Option<(Tensor, Tensor)>,
    pub stack: StackMode,
}

/// Eq. 7: `v(∅) + λ_C (v(C) − v(∅))`.
pub fn cfg_generation(v_uncond: &Tensor, v_cond: &Tensor, lambda_c: f64) -> Result<Tensor> {
    Ok((v_uncond + ((v_cond - v_uncond)? * lambda_c)?)?)
}

/// Eq. 8: `v(∅,∅) + λ_S (v(S,∅) − v(∅,∅)) + λ_C (v(S,C) − v(S,∅))`.
pub fn cfg_editing(v_00: &Tensor, v_s0: &Tensor, v_sc: &Tensor, lambda_s: f64, lambda_c: f64) -> Result<Tensor> {
    let a = ((v_s0 - v_00)? * lambda_s)?;
    let b = ((v_sc - v_s0)? * lambda_c)?;
    Ok(((v_00 + a)? + b)?)
}

/// `n` standard normal samples (Box–Muller in f64) from `rng`.
pub fn standard_normals<R: Rng + ?Sized>(rng: &mut R, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        // u1 ∈ (0, 1] so that ln(u1) is finite.
        let u1 = 1.0 - rng.random::<f64>();
        let u2 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        out.push((r * c) as f32);
        if out.len() < n {
            out.push((r * s) as f32);
        }
    }
    out
}

/// Initial noise (B, frames, dim): item i is drawn from ChaCha8Rng(seed) stream i, row-major
/// over (frame, channel), so an item's noise does not depend on the batch size or the device.
pub fn initial_noise(seed: u64, batch: usize, frames: usize, dim: usize, device: &Device) -> Result<Tensor> {
    let mut all = Vec::with_capacity(batch * frames * dim);
    for i in 0..batch {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(i as u64);
        all.extend(standard_normals(&mut rng, frames * dim));
    }
    Ok(Tensor::from_vec(all, (batch, frames, dim), device)?)
}

/// Which conditions a pass sees.
#[derive(Clone, Debug)]
pub struct Pass {
    pub instruction: Tensor,
    /// The pass sees the source stream.
    pub with_source: bool,
    /// The pass sees text, hint and style.
    pub with_conditions: bool,
}

/// The guidance passes of a request, in the order [`Guidance::combine`] reads them: `[C]`
/// (no guidance, or eq. 7 at λ_C = 1), `[∅ | C]` (eq. 7) or `[∅,∅ | S,∅ | S,C]` (eq. 8).
pub fn passes(req: &SampleRequest) -> Result<Vec<Pass>> {
    let bad = |what: &'static str, message: String| MftError::Input { what, message };
    let uncond = || {
        req.uncond_instruction
            .clone()
            .ok_or_else(|| bad("uncond_instruction", "guidance needs the unconditional instruction".into()))
    };
    let conditional = || Pass { instruction: req.instruction.clone(), with_source: true, with_conditions: true };
    Ok(match req.guidance {
        Guidance::None => vec![conditional()],
        Guidance::Generation { .. } if req.guidance.conditional_only() => vec![conditional()],
        Guidance::Generation { .. } => {
            vec![Pass { instruction: uncond()?, with_source: false, with_conditions: false }, conditional()]
        }
        Guidance::Editing { .. } => {
            if req.source.is_none() {
                return Err(bad("source", "editing guidance needs a source motion".into()));
            }
            let s_instr = req.source_instruction.clone().ok_or_else(|| {
                bad("source_instruction", "editing guidance needs the reconstruction instruction".into())
            })?;
            vec![
                Pass { instruction: uncond()?, with_source: false, with_conditions: false },
                Pass { instruction: s_instr, with_source: true, with_conditions: false },
                conditional(),
            ]
        }
    })
}

impl Guidance {
    /// Combines the velocities of [`passes`] (same order) into the guided velocity.
    pub fn combine(&self, v: &[Tensor]) -> Result<Tensor> {
        if v.len() != self.passes() {
            return Err(MftError::Input {
                what: "guidance",
                message: format!("{} pass velocities for {} passes", v.len(), self.passes()),
            });
        }
        match *self {
            Guidance::None => Ok(v[0].clone()),
            Guidance::Generation { .. } if self.conditional_only() => Ok(v[0].clone()),
            Guidance::Generation { lambda_c } => cfg_generation(&v[0], &v[1], lambda_c),
            Guidance::Editing { lambda_s, lambda_c } => cfg_editing(&v[0], &v[1], &v[2], lambda_s, lambda_c),
        }
    }
}

fn zero_mask(m: &Tensor) -> Result<Tensor> {
    Ok(m.zeros_like()?)
}

/// Stacks optional (data, mask) pairs of several passes along the batch; a pass that lacks the
/// stream gets the same data with a zero mask.
fn stack_stream(s: &Option<(Tensor, Tensor)>, present: &[bool]) -> Result<Option<(Tensor, Tensor)>> {
    let Some((x, m)) = s else { return Ok(None) };
    if !present.iter().any(|&p| p) {
        return Ok(None);
    }
    let m = m.to_dtype(DType::F32)?;
    let xs: Vec<&Tensor> = present.iter().map(|_| x).collect();
    let zm = zero_mask(&m)?;
    let ms: Vec<&Tensor> = present.iter().map(|&p| if p { &m } else { &zm }).collect();
    Ok(Some((Tensor::cat(&xs, 0)?, Tensor::cat(&ms, 0)?)))
}

/// The model input of one pass alone, with only the streams it sees ([`StackMode::PerPass`]).
fn pass_input(req: &SampleRequest, p: &Pass, x: &Tensor, target_mask: &Tensor, sigma: f64) -> Result<MftInput> {
    Ok(MftInput {
        target: x.clone(),
        target_mask: target_mask.clone(),
        sigma: Tensor::full(sigma as f32, x.dim(0)?, x.device())?,
        instruction: p.instruction.clone(),
        source: if p.with_source { req.source.clone() } else { None },
        text: if p.with_conditions { req.text.clone() } else { None },
        hint: if p.with_conditions { req.hint.clone() } else { None },
        style: if p.with_conditions { req.style.clone() } else { None },
    })
}

/// All passes stacked along the batch ([`StackMode::Masked`]): pass i is rows `i·B..(i+1)·B`.
/// The model input of `req`'s passes stacked along the batch at state `x` and noise level `sigma`
/// (pass i is rows `i·B..(i+1)·B`; a condition a pass lacks is present with a zero mask): what
/// [`Sampler::stacked_input`] gives each step, and what the GPU runtime lays out once to replay
/// every step on the device.
pub fn stacked_input(
    req: &SampleRequest,
    passes: &[Pass],
    x: &Tensor,
    target_mask: &Tensor,
    sigma: f64,
) -> Result<MftInput> {
    let np = passes.len();
    let b = x.dim(0)?;
    let xs: Vec<&Tensor> = (0..np).map(|_| x).collect();
    let tm: Vec<&Tensor> = (0..np).map(|_| target_mask).collect();
    let instr: Vec<&Tensor> = passes.iter().map(|p| &p.instruction).collect();
    let src: Vec<bool> = passes.iter().map(|p| p.with_source).collect();
    let cond: Vec<bool> = passes.iter().map(|p| p.with_conditions).collect();
    Ok(MftInput {
        target: Tensor::cat(&xs, 0)?,
        target_mask: Tensor::cat(&tm, 0)?,
        sigma: Tensor::full(sigma as f32, np * b, x.device())?,
        instruction: Tensor::cat(&instr, 0)?,
        source: stack_stream(&req.source, &src)?,
        text: stack_stream(&req.text, &cond)?,
        hint: stack_stream(&req.hint, &cond)?,
        style: stack_stream(&req.style, &cond)?,
    })
}

/// A correction of the denoised estimate, applied after every Euler step's guidance: gets
/// `x̂₀ = x_σ − σ·v` (B, frames, C) and σ, returns the corrected `x̂₀` (same shape), e.g. its
/// projection onto hard constraints. The step then follows the corrected estimate.
pub type Correction<'a> = dyn FnMut(&Tensor, f64) -> Result<Tensor> + 'a;

/// Runs the Euler sampler. `on_step(done, total)` is called after every step; returning `false`
/// stops sampling with [`MftError::Cancelled`]. Returns the sample at σ = 0: (B, frames, C).
pub fn sample<M: VelocityModel + ?Sized>(
    model: &M,
    req: &SampleRequest,
    on_step: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<Tensor> {
    sample_corrected(model, req, on_step, None)
}

/// [`sample`] with an optional [`Correction`] of the denoised estimate: with it, each Euler step
/// is `x ← x − Δσ·(x − c(x̂₀))/σ`, so the last step (σ = Δσ) lands on the corrected estimate.
pub fn sample_corrected<M: VelocityModel + ?Sized>(
    model: &M,
    req: &SampleRequest,
    on_step: &mut dyn FnMut(usize, usize) -> bool,
    mut correct: Option<&mut Correction<'_>>,
) -> Result<Tensor> {
    let mut s = Sampler::new(req.clone(), model.feature_dim())?;
    let n = s.steps();
    while !s.is_done() {
        s.step(model, correct.as_deref_mut())?;
        let i = s.done();
        if !on_step(i, n) && i < n {
            return Err(MftError::Cancelled { step: i, steps: n });
        }
    }
    Ok(s.into_sample())
}

/// The stepwise Euler/CFG sampler: owns the request's passes, the state `x` and the step index.
/// [`Sampler::step`] runs the model on every pass (stacked or one by one, [`StackMode`]),
/// combines them ([`Guidance::combine`]) and takes one scheduler step
/// ([`Sampler::advance`]) with an optional per-step [`Correction`]. A runtime that evaluates the
/// model elsewhere (the GPU) builds the same input with [`Sampler::stacked_input`] and hands its
/// velocities to [`Sampler::advance_with`].
pub struct Sampler {
    req: SampleRequest,
    passes: Vec<Pass>,
    target_mask: Tensor,
    x: Tensor,
    done: usize,
}

impl Sampler {
    /// Checks the request and draws its seeded initial noise (B, frames, `feature_dim`).
    pub fn new(req: SampleRequest, feature_dim: usize) -> Result<Sampler> {
        let b = Self::check(&req)?;
        let x = initial_noise(req.seed, b, req.frames, feature_dim, req.instruction.device())?;
        Self::with_noise(req, x)
    }

    /// A sampler starting from the given noise (B, frames, C) instead of the seeded one.
    pub fn with_noise(req: SampleRequest, x: Tensor) -> Result<Sampler> {
        let b = Self::check(&req)?;
        if x.rank() != 3 || x.dim(0)? != b || x.dim(1)? != req.frames {
            return Err(MftError::Shape {
                what: "initial noise",
                expected: format!("({b}, {}, C)", req.frames),
                got: format!("{:?}", x.dims()),
            });
        }
        let target_mask = match &req.target_mask {
            Some(m) => m.clone(),
            None => Tensor::ones((b, req.frames), DType::F32, x.device())?,
        };
        let passes = passes(&req)?;
        Ok(Sampler { req, passes, target_mask, x, done: 0 })
    }

    fn check(req: &SampleRequest) -> Result<usize> {
        let bad = |what: &'static str, message: String| MftError::Input { what, message };
        if req.steps == 0 || req.steps > 10_000 {
            return Err(bad("steps", format!("{} steps; 1 to 10000 allowed", req.steps)));
        }
        if req.frames == 0 || req.frames > 100_000 {
            return Err(bad("frames", format!("{} frames; 1 to 100000 allowed", req.frames)));
        }
        if req.instruction.rank() != 2 {
            return Err(MftError::Shape {
                what: "instruction",
                expected: "(B, instruction_dim)".into(),
                got: format!("{:?}", req.instruction.dims()),
            });
        }
        Ok(req.instruction.dim(0)?)
    }

    pub fn request(&self) -> &SampleRequest {
        &self.req
    }
    /// The guidance passes of every step.
    pub fn passes(&self) -> &[Pass] {
        &self.passes
    }
    pub fn target_mask(&self) -> &Tensor {
        &self.target_mask
    }
    /// Steps in all.
    pub fn steps(&self) -> usize {
        self.req.steps
    }
    /// Steps done.
    pub fn done(&self) -> usize {
        self.done
    }
    pub fn is_done(&self) -> bool {
        self.done >= self.req.steps
    }
    /// Flow time σ of the next step (1 at the start, 0 when done).
    pub fn sigma(&self) -> f64 {
        1.0 - self.done as f64 * (1.0 / self.req.steps as f64)
    }
    /// The current state (B, frames, C); the sample at σ = 0 once done.
    pub fn x(&self) -> &Tensor {
        &self.x
    }
    pub fn into_sample(self) -> Tensor {
        self.x
    }

    /// The model input of the next step with every pass stacked along the batch (pass i is rows
    /// `i·B..(i+1)·B`; a condition a pass lacks is present with a zero mask).
    pub fn stacked_input(&self) -> Result<MftInput> {
        stacked_input(&self.req, &self.passes, &self.x, &self.target_mask, self.sigma())
    }

    /// Velocity of every pass at the current state, one tensor per pass.
    pub fn pass_velocities<M: VelocityModel + ?Sized>(&self, model: &M) -> Result<Vec<Tensor>> {
        let sigma = self.sigma();
        match self.req.stack {
            StackMode::PerPass => self
                .passes
                .iter()
                .map(|p| model.velocity(&pass_input(&self.req, p, &self.x, &self.target_mask, sigma)?))
                .collect(),
            StackMode::Masked => {
                let b = self.x.dim(0)?;
                let v = model.velocity(&self.stacked_input()?)?;
                (0..self.passes.len()).map(|i| Ok(v.narrow(0, i * b, b)?)).collect()
            }
        }
    }

    /// One Euler step with `model`; returns true when the last step is done.
    pub fn step<M: VelocityModel + ?Sized>(&mut self, model: &M, correct: Option<&mut Correction<'_>>) -> Result<bool> {
        if self.is_done() {
            return Ok(true);
        }
        let v = self.pass_velocities(model)?;
        self.advance_with(&v, correct)?;
        Ok(self.is_done())
    }

    /// The scheduler step from the pass velocities (one tensor per pass, or the stacked
    /// velocity of [`Sampler::stacked_input`] split by pass): guidance, then
    /// [`Sampler::advance`].
    pub fn advance_with(&mut self, pass_velocities: &[Tensor], correct: Option<&mut Correction<'_>>) -> Result<()> {
        let v = self.req.guidance.combine(pass_velocities)?;
        self.advance(&v, correct)
    }

    /// The scheduler step from the guided velocity `v`: `x ← x − Δσ·v`, or with a correction of
    /// the denoised estimate `x̂₀ = x − σ·v`, `x ← x − Δσ·(x − c(x̂₀))/σ`.
    pub fn advance(&mut self, v: &Tensor, correct: Option<&mut Correction<'_>>) -> Result<()> {
        if self.is_done() {
            return Err(MftError::Input { what: "step", message: format!("all {} steps are done", self.req.steps) });
        }
        let sigma = self.sigma();
        let dt = 1.0 / self.req.steps as f64;
        let v = match correct {
            Some(c) => {
                let x0 = (&self.x - (v * sigma)?)?;
                let x0 = c(&x0, sigma)?;
                if x0.dims() != self.x.dims() {
                    return Err(MftError::Shape {
                        what: "corrected estimate",
                        expected: format!("{:?}", self.x.dims()),
                        got: format!("{:?}", x0.dims()),
                    });
                }
                ((&self.x - x0)? / sigma)?
            }
            None => v.clone(),
        };
        self.x = (&self.x - (v * dt)?)?;
        self.done += 1;
        Ok(())
    }

    /// Replaces the state with a finished sample computed elsewhere (a whole-loop runtime), so
    /// the sampler reads as done.
    pub fn complete_with(&mut self, x: Tensor) -> Result<()> {
        if x.dims() != self.x.dims() {
            return Err(MftError::Shape {
                what: "sample",
                expected: format!("{:?}", self.x.dims()),
                got: format!("{:?}", x.dims()),
            });
        }
        self.x = x.to_device(self.x.device())?;
        self.done = self.req.steps;
        Ok(())
    }
}
