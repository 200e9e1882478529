//! Euler sampler and classifier-free guidance.

mod common;

use candle_core::{DType, Device, Tensor};
use common::*;
use mft::sampler::{cfg_editing, cfg_generation, initial_noise, passes};
use mft::{sample, sample_corrected, Guidance, MftError, MftInput, SampleRequest, StackMode, VelocityModel};

/// A velocity field defined by a closure on the state and σ.
struct Field<F: Fn(&Tensor, f32) -> Tensor>(F);

impl<F: Fn(&Tensor, f32) -> Tensor> VelocityModel for Field<F> {
    fn velocity(&self, input: &MftInput) -> mft::Result<Tensor> {
        let sigma = input.sigma.to_vec1::<f32>().unwrap()[0];
        Ok((self.0)(&input.target, sigma))
    }
    fn feature_dim(&self) -> usize {
        263
    }
}

fn request(frames: usize, steps: usize, guidance: Guidance, seed: u64) -> SampleRequest {
    SampleRequest {
        frames,
        steps,
        guidance,
        seed,
        target_mask: None,
        instruction: Tensor::zeros((1, 384), DType::F32, &Device::Cpu).unwrap(),
        uncond_instruction: None,
        source_instruction: None,
        source: None,
        text: None,
        hint: None,
        style: None,
        stack: StackMode::Masked,
    }
}

#[test]
fn euler_with_the_exact_velocity_of_one_data_point_reproduces_it() {
    // For data x0 the exact flow velocity is v(x, σ) = (x − x0)/σ.
    let x0 = randn(5, &[1, 20, 263]);
    let field = Field(|x: &Tensor, s: f32| ((x - &x0).unwrap() / s as f64).unwrap());
    let out = sample(&field, &request(20, 50, Guidance::None, 3), &mut |_, _| true).unwrap();
    let d = max_abs_diff(&out, &x0);
    assert!(d < 1e-4, "landed {d} away from x0");
}

#[test]
fn euler_follows_the_exact_flow_of_a_linear_field() {
    // v = a·x gives dx/dσ = a·x, so integrating σ from 1 down to 0 lands at x(1)·e^{−a}.
    let a = 0.7f64;
    let field = Field(|x: &Tensor, _s: f32| (x * a).unwrap());
    let req = request(4, 2000, Guidance::None, 11);
    let out = sample(&field, &req, &mut |_, _| true).unwrap();
    let x1 = initial_noise(11, 1, 4, 263, &Device::Cpu).unwrap();
    let exact = (x1 * (-a).exp()).unwrap();
    let rel = max_abs_diff(&out, &exact) / max_abs(&exact);
    assert!(rel < 1e-3, "relative error {rel}");
}

#[test]
fn a_correction_of_the_estimate_steers_the_sample_onto_it() {
    // The field pulls toward x0, the correction replaces channel 3 of the estimate with 2.5:
    // the sample is x0 everywhere else and exactly 2.5 on channel 3.
    let x0 = randn(9, &[1, 12, 263]);
    let field = Field(|x: &Tensor, s: f32| ((x - &x0).unwrap() / s as f64).unwrap());
    let req = request(12, 20, Guidance::None, 4);
    let mut seen = Vec::new();
    let mut fix = |est: &Tensor, sigma: f64| -> mft::Result<Tensor> {
        seen.push(sigma);
        let mut v = est.flatten_all()?.to_vec1::<f32>()?;
        for row in v.chunks_exact_mut(263) {
            row[3] = 2.5;
        }
        Ok(Tensor::from_vec(v, est.dims(), est.device())?)
    };
    let out = sample_corrected(&field, &req, &mut |_, _| true, Some(&mut fix)).unwrap();
    assert_eq!(seen.len(), 20, "called once per Euler step");
    assert!((seen[0] - 1.0).abs() < 1e-12 && (seen[19] - 0.05).abs() < 1e-9, "{seen:?}");
    let o = out.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let e = x0.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    for (k, (a, b)) in o.iter().zip(&e).enumerate() {
        let want = if k % 263 == 3 { 2.5 } else { *b };
        assert!((a - want).abs() < 1e-4, "entry {k}: {a} vs {want}");
    }
    // An identity correction changes nothing.
    let plain = sample(&field, &req, &mut |_, _| true).unwrap();
    let mut same = |est: &Tensor, _s: f64| -> mft::Result<Tensor> { Ok(est.clone()) };
    let ident = sample_corrected(&field, &req, &mut |_, _| true, Some(&mut same)).unwrap();
    assert!(max_abs_diff(&plain, &ident) < 1e-5);
    // A correction of the wrong shape is an error, not a panic.
    let mut bad = |est: &Tensor, _s: f64| -> mft::Result<Tensor> { Ok(est.narrow(1, 0, 2)?) };
    assert!(sample_corrected(&field, &req, &mut |_, _| true, Some(&mut bad)).is_err());
}

#[test]
fn noise_is_seeded_and_per_item() {
    let a = initial_noise(42, 3, 10, 263, &Device::Cpu).unwrap();
    let b = initial_noise(42, 1, 10, 263, &Device::Cpu).unwrap();
    assert_eq!(max_abs_diff(&a.narrow(0, 0, 1).unwrap(), &b), 0.0);
    assert!(max_abs_diff(&a.narrow(0, 0, 1).unwrap(), &a.narrow(0, 1, 1).unwrap()) > 0.1);
    let c = initial_noise(43, 1, 10, 263, &Device::Cpu).unwrap();
    assert!(max_abs_diff(&b, &c) > 0.1);
    let v = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mean = v.iter().sum::<f32>() / v.len() as f32;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / v.len() as f32;
    assert!(mean.abs() < 0.05 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
}

/// A synthetic model whose velocity encodes which conditions each batch item sees:
/// v = ι[0] + 10·(any valid source frame) + 100·(any valid text token) + 1000·(hint valid),
/// constant over frames and channels. It honours masks, like the real model.
struct Probe;

fn any_valid(m: &Tensor) -> Tensor {
    let b = m.dim(0).unwrap();
    m.reshape((b, ())).unwrap().ne(0f64).unwrap().to_dtype(DType::F32).unwrap().max(1).unwrap()
}

impl VelocityModel for Probe {
    fn velocity(&self, inp: &MftInput) -> mft::Result<Tensor> {
        let (b, t, c) = inp.target.dims3().unwrap();
        let mut v = inp.instruction.narrow(1, 0, 1).unwrap().squeeze(1).unwrap();
        for (s, w) in [(&inp.source, 10.0), (&inp.text, 100.0), (&inp.hint, 1000.0)] {
            if let Some((_, m)) = s {
                v = (v + (any_valid(m) * w).unwrap()).unwrap();
            }
        }
        Ok(v.reshape((b, 1, 1)).unwrap().broadcast_as((b, t, c)).unwrap().contiguous().unwrap())
    }
    fn feature_dim(&self) -> usize {
        263
    }
}

fn instr(v: f32) -> Tensor {
    let mut x = vec![0f32; 384];
    x[0] = v;
    Tensor::from_vec(x, (1, 384), &Device::Cpu).unwrap()
}

fn conditioned(guidance: Guidance, stack: StackMode) -> SampleRequest {
    let mut r = request(6, 1, guidance, 9);
    r.instruction = instr(3.0);
    r.uncond_instruction = Some(instr(1.0));
    r.source_instruction = Some(instr(2.0));
    r.source = Some((randn(1, &[1, 5, 263]), ones(&[1, 5])));
    r.text = Some((randn(2, &[1, 4, 384]), ones(&[1, 4])));
    r.stack = stack;
    r
}

#[test]
fn cfg_combines_as_paper_equations_7_and_8() {
    let x1 = initial_noise(9, 1, 6, 263, &Device::Cpu).unwrap();
    for stack in [StackMode::Masked, StackMode::PerPass] {
        // Eq. 7: v(∅) = 1 (∅ instruction, no conditions), v(C) = 3 + 10 + 100.
        let lc = 2.5;
        let out = sample(&Probe, &conditioned(Guidance::Generation { lambda_c: lc }, stack), &mut |_, _| true).unwrap();
        let expect = 1.0 + lc * (113.0 - 1.0);
        let d = max_abs_diff(&out, &(&x1 - expect).unwrap());
        assert!(d < 1e-3, "{stack:?} eq. 7 off by {d}");
        // Eq. 8: v(∅,∅) = 1, v(S,∅) = 2 + 10, v(S,C) = 3 + 10 + 100.
        let (ls, lc) = (1.5, 2.25);
        let out =
            sample(&Probe, &conditioned(Guidance::Editing { lambda_s: ls, lambda_c: lc }, stack), &mut |_, _| true)
                .unwrap();
        let expect = 1.0 + ls * (12.0 - 1.0) + lc * (113.0 - 12.0);
        let d = max_abs_diff(&out, &(&x1 - expect).unwrap());
        assert!(d < 1e-3, "{stack:?} eq. 8 off by {d}");
    }
    // The combine functions on arbitrary tensors.
    let (a, b, c) = (randn(1, &[2, 3]), randn(2, &[2, 3]), randn(3, &[2, 3]));
    let g = cfg_generation(&a, &b, 4.0).unwrap();
    let want = ((&a * -3.0).unwrap() + (&b * 4.0).unwrap()).unwrap();
    assert!(max_abs_diff(&g, &want) < 1e-5);
    let e = cfg_editing(&a, &b, &c, 2.0, 3.0).unwrap();
    let want = (((&a * -1.0).unwrap() + (&b * -1.0).unwrap()).unwrap() + (&c * 3.0).unwrap()).unwrap();
    assert!(max_abs_diff(&e, &want) < 1e-5);
}

#[test]
fn guidance_at_one_is_the_conditional_pass_alone() {
    // Eq. 7 at λ_C = 1 weighs v(∅) by zero: one pass, v(C) = 3 + 10 + 100 on the probe.
    let one = Guidance::Generation { lambda_c: 1.0 };
    assert_eq!(one.passes(), 1);
    let req = conditioned(one, StackMode::Masked);
    assert_eq!(passes(&req).unwrap().len(), 1);
    let x1 = initial_noise(9, 1, 6, 263, &Device::Cpu).unwrap();
    let out = sample(&Probe, &req, &mut |_, _| true).unwrap();
    assert!(max_abs_diff(&out, &(&x1 - 113.0).unwrap()) < 1e-3);
    // On the real model: the same motion as the two passes at a λ_C a hair above 1.
    let (m, _) = model(&tiny(), 22);
    let mk = |guidance| {
        let mut r = request(8, 3, guidance, 4);
        r.instruction = randn(10, &[1, 384]);
        r.uncond_instruction = Some(randn(11, &[1, 384]));
        r.text = Some((randn(14, &[1, 5, 384]), ones(&[1, 5])));
        r.hint = Some((randn(15, &[1, 8, 66]), ones(&[1, 8])));
        r
    };
    let a = sample(&m, &mk(one), &mut |_, _| true).unwrap();
    let b = sample(&m, &mk(Guidance::Generation { lambda_c: 1.0 + 1e-9 }), &mut |_, _| true).unwrap();
    let c = sample(&m, &mk(Guidance::Generation { lambda_c: 1.5 }), &mut |_, _| true).unwrap();
    assert!(max_abs_diff(&a, &b) < 1e-4, "one pass against two at λ_C 1: {}", max_abs_diff(&a, &b));
    assert!(max_abs_diff(&a, &c) > 1e-3, "λ_C 1.5 should differ from λ_C 1");
}

#[test]
fn masked_stacked_cfg_equals_per_pass_cfg_on_the_real_model() {
    let mut cfg = tiny();
    cfg.frames_per_token = 2;
    let (m, _) = model(&cfg, 21);
    let mk = |guidance, stack| {
        let mut r = request(9, 3, guidance, 5);
        r.instruction = randn(10, &[2, 384]);
        r.uncond_instruction = Some(randn(11, &[2, 384]));
        r.source_instruction = Some(randn(12, &[2, 384]));
        r.target_mask = Some(length_mask(&[9, 6], 9));
        r.source = Some((randn(13, &[2, 7, 263]), length_mask(&[7, 4], 7)));
        r.text = Some((randn(14, &[2, 5, 384]), length_mask(&[5, 3], 5)));
        r.hint = Some((randn(15, &[2, 9, 66]), length_mask(&[9, 2], 9)));
        r.style = Some((randn(16, &[2, 256]), ones(&[2])));
        r.stack = stack;
        r
    };
    for g in
        [Guidance::None, Guidance::Generation { lambda_c: 2.0 }, Guidance::Editing { lambda_s: 1.5, lambda_c: 2.0 }]
    {
        let a = sample(&m, &mk(g, StackMode::Masked), &mut |_, _| true).unwrap();
        let b = sample(&m, &mk(g, StackMode::PerPass), &mut |_, _| true).unwrap();
        // Compare valid frames only.
        let d0 = max_abs_diff(&a.narrow(0, 0, 1).unwrap(), &b.narrow(0, 0, 1).unwrap());
        let d1 = max_abs_diff(
            &a.narrow(0, 1, 1).unwrap().narrow(1, 0, 6).unwrap(),
            &b.narrow(0, 1, 1).unwrap().narrow(1, 0, 6).unwrap(),
        );
        assert!(d0 < 1e-5 && d1 < 1e-5, "{g:?}: masked vs per-pass {d0} {d1}");
    }
}

#[test]
fn progress_is_reported_and_cancellation_stops() {
    let field = Field(|x: &Tensor, _| x.zeros_like().unwrap());
    let mut seen = Vec::new();
    sample(&field, &request(3, 5, Guidance::None, 1), &mut |i, n| {
        seen.push((i, n));
        true
    })
    .unwrap();
    assert_eq!(seen, (1..=5).map(|i| (i, 5)).collect::<Vec<_>>());
    let r = sample(&field, &request(3, 5, Guidance::None, 1), &mut |i, _| i < 2);
    assert!(matches!(r, Err(MftError::Cancelled { step: 2, steps: 5 })));
}

#[test]
fn guidance_without_its_inputs_is_an_error() {
    let field = Field(|x: &Tensor, _| x.clone());
    let r = sample(&field, &request(3, 2, Guidance::Generation { lambda_c: 2.0 }, 1), &mut |_, _| true);
    assert!(matches!(r, Err(MftError::Input { what: "uncond_instruction", .. })));
    let mut req = request(3, 2, Guidance::Editing { lambda_s: 2.0, lambda_c: 2.0 }, 1);
    req.uncond_instruction = Some(instr(0.0));
    let r = sample(&field, &req, &mut |_, _| true);
    assert!(matches!(r, Err(MftError::Input { what: "source", .. })));
    let r = sample(&field, &request(3, 0, Guidance::None, 1), &mut |_, _| true);
    assert!(matches!(r, Err(MftError::Input { what: "steps", .. })));
}
