//! Model structure: parameter count, Aligned RoPE, stream order, padding, absent streams,
//! gradients, input validation.

mod common;

use candle_core::{DType, Device, Tensor, D};
use common::*;
use mft::ops::RotaryTables;
use mft::{MftConfig, MftError, ResidualMode, Stream, HEAD_DIM};

#[test]
fn parameter_count_matches_the_built_model() {
    for (name, fpt, residual) in [
        ("mft-tiny", 1, ResidualMode::Standard),
        ("mft-tiny", 3, ResidualMode::Official),
        ("mft-s", 4, ResidualMode::Standard),
    ] {
        let mut cfg = MftConfig::named(name).unwrap();
        cfg.frames_per_token = fpt;
        cfg.residual = residual;
        let (_, vm) = model(&cfg, 0);
        let n: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
        assert_eq!(n, cfg.parameter_count(), "{name} fpt {fpt}");
    }
}

#[test]
fn seeded_init_is_reproducible() {
    let cfg = tiny();
    let (m1, _) = model(&cfg, 7);
    let (m2, _) = model(&cfg, 7);
    let (m3, _) = model(&cfg, 8);
    let inp = full_input(&cfg, 2, 9, 5, 4, 1);
    let a = m1.forward(&inp).unwrap();
    assert_eq!(max_abs_diff(&a, &m2.forward(&inp).unwrap()), 0.0);
    assert!(max_abs_diff(&a, &m3.forward(&inp).unwrap()) > 1e-3);
}

/// q·k of rotated vectors at positions (m, n).
fn rotated_score(rt: &RotaryTables, q: &Tensor, k: &Tensor, m: usize, n: usize) -> f32 {
    // q, k: (1, 1, N, 64)
    let qr = rt.apply_q(q).unwrap().narrow(2, m, 1).unwrap();
    let kr = rt.apply_k(k).unwrap().narrow(2, n, 1).unwrap();
    (qr * kr).unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap()
}

#[test]
fn aligned_rope_same_frame_gets_the_same_rotation() {
    // A target query and a source/hint key of the same frame i: rotation and xPos cancel
    // exactly, so their score is the unrotated dot product at every frame.
    let n = 60;
    let rt = RotaryTables::new(n, 0.0, 98.0, HEAD_DIM, &Device::Cpu).unwrap();
    let q = randn(1, &[1, 1, n, HEAD_DIM]);
    let k = randn(2, &[1, 1, n, HEAD_DIM]);
    for i in [0, 1, 17, 59] {
        let plain = (q.narrow(2, i, 1).unwrap() * k.narrow(2, i, 1).unwrap())
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let rot = rotated_score(&rt, &q, &k, i, i);
        assert!((plain - rot).abs() < 1e-4 * plain.abs().max(1.0), "frame {i}: {plain} vs {rot}");
        // ... while different frames are rotated differently.
        let other = rotated_score(&rt, &q, &k.narrow(2, i, 1).unwrap().repeat((1, 1, n, 1)).unwrap(), i, (i + 5) % n);
        assert!((other - plain).abs() > 1e-3, "frame {i} vs {}: no relative rotation", (i + 5) % n);
    }
}

#[test]
fn aligned_rope_scores_are_shift_invariant() {
    let n = 40;
    let a = RotaryTables::new(n, 0.0, 98.0, HEAD_DIM, &Device::Cpu).unwrap();
    let b = RotaryTables::new(n, 37.0, 98.0, HEAD_DIM, &Device::Cpu).unwrap();
    let q = randn(3, &[1, 1, n, HEAD_DIM]);
    let k = randn(4, &[1, 1, n, HEAD_DIM]);
    let scores =
        |rt: &RotaryTables| rt.apply_q(&q).unwrap().matmul(&rt.apply_k(&k).unwrap().transpose(2, 3).unwrap()).unwrap();
    let (sa, sb) = (scores(&a), scores(&b));
    let rel = max_abs_diff(&sa, &sb) / max_abs(&sa);
    assert!(rel < 1e-5, "relative score change {rel}");
    // A shift relative to only one side does change scores (the test can fail).
    let mixed = a.apply_q(&q).unwrap().matmul(&b.apply_k(&k).unwrap().transpose(2, 3).unwrap()).unwrap();
    assert!(max_abs_diff(&sa, &mixed) / max_abs(&sa) > 1e-2);
}

#[test]
fn stream_order_does_not_change_the_output() {
    let cfg = tiny();
    let (m, _) = model(&cfg, 3);
    let mut inp = full_input(&cfg, 2, 11, 8, 5, 9);
    inp.target_mask = length_mask(&[11, 7], 11);
    let a = m.forward(&inp).unwrap();
    let order = [Stream::Style, Stream::Hint, Stream::Target, Stream::Text, Stream::Source];
    let b = m.forward_ordered(&inp, &order).unwrap();
    let d = max_abs_diff(&a.narrow(0, 0, 1).unwrap(), &b.narrow(0, 0, 1).unwrap());
    assert!(d < 1e-5, "order changed output by {d}");
    assert!(max_abs(&a) > 1e-2);
}

/// Valid outputs must not depend on padded frames (values or count), for fpt 1 and 3.
#[test]
fn padding_frames_change_neither_valid_outputs_nor_loss() {
    for fpt in [1, 3] {
        let mut cfg = tiny();
        cfg.frames_per_token = fpt;
        let (m, _) = model(&cfg, 5);
        let t = 10; // valid frames; 3 padding frames are appended below
        let base = full_input(&cfg, 1, t, 6, 4, 21);
        let pad = |x: &Tensor, seed: u64| {
            let extra = randn(seed, &[1, 3, x.dim(2).unwrap()]);
            Tensor::cat(&[x, &(extra * 50.0).unwrap()], 1).unwrap()
        };
        let mut padded = base.clone();
        padded.target = pad(&base.target, 100);
        padded.target_mask = length_mask(&[t], t + 3);
        let (h, _) = base.hint.clone().unwrap();
        padded.hint = Some((pad(&h, 101), length_mask(&[t], t + 3)));
        // Pad the source too, with its own mask.
        let (s, _) = base.source.clone().unwrap();
        padded.source = Some((pad(&s, 102), length_mask(&[6], 9)));
        let a = m.forward(&base).unwrap();
        let b = m.forward(&padded).unwrap().narrow(1, 0, t).unwrap();
        let d = max_abs_diff(&a, &b);
        assert!(d < 1e-5, "fpt {fpt}: valid outputs changed by {d}");

        // The loss with the same noise on valid frames and anything on padding is the same.
        let x0 = randn(200, &[1, t, cfg.feature_dim]);
        let eps = randn(201, &[1, t, cfg.feature_dim]);
        let sigma = Tensor::new(&[0.4f32], &Device::Cpu).unwrap();
        let batch = |x0: Tensor, mask: Tensor, inp: &mft::MftInput| mft::FlowBatch {
            x0,
            target_mask: mask,
            instruction: inp.instruction.clone(),
            source: inp.source.clone(),
            text: inp.text.clone(),
            hint: inp.hint.clone(),
            style: inp.style.clone(),
        };
        let l1 = mft::flow_loss_with(&m, &batch(x0.clone(), base.target_mask.clone(), &base), &sigma, &eps).unwrap();
        let l2 = mft::flow_loss_with(
            &m,
            &batch(pad(&x0, 300), padded.target_mask.clone(), &padded),
            &sigma,
            &pad(&eps, 301),
        )
        .unwrap();
        let (l1, l2) = (l1.to_scalar::<f32>().unwrap(), l2.to_scalar::<f32>().unwrap());
        assert!((l1 - l2).abs() < 1e-5 * l1.abs(), "fpt {fpt}: loss {l1} vs {l2}");
    }
}

#[test]
fn a_fully_masked_stream_equals_an_absent_one() {
    let cfg = tiny();
    let (m, _) = model(&cfg, 11);
    let full = full_input(&cfg, 1, 12, 7, 5, 40);
    let mut masked = full.clone();
    let mut absent = full.clone();
    for (opt_m, opt_a) in [(&mut masked.text, &mut absent.text), (&mut masked.source, &mut absent.source)] {
        let (x, mk) = opt_m.clone().unwrap();
        *opt_m = Some((x, mk.zeros_like().unwrap()));
        *opt_a = None;
    }
    let (a, b, c) = (m.forward(&masked).unwrap(), m.forward(&absent).unwrap(), m.forward(&full).unwrap());
    assert!(max_abs_diff(&a, &b) < 1e-5, "masked vs absent: {}", max_abs_diff(&a, &b));
    assert!(max_abs_diff(&b, &c) > 1e-3, "conditions had no effect");
}

#[test]
fn every_trainable_tensor_receives_a_gradient() {
    for residual in [ResidualMode::Standard, ResidualMode::Official] {
        let mut cfg = tiny();
        cfg.residual = residual;
        cfg.frames_per_token = 2;
        let (m, vm) = model(&cfg, 13);
        let inp = full_input(&cfg, 2, 9, 6, 5, 50);
        let loss = m.forward(&inp).unwrap().sqr().unwrap().mean_all().unwrap();
        let grads = loss.backward().unwrap();
        let data = vm.data().lock().unwrap();
        let mut names: Vec<_> = data.keys().cloned().collect();
        names.sort();
        let mut missing = Vec::new();
        for name in &names {
            let v = &data[name];
            match grads.get(v.as_tensor()) {
                Some(g) if max_abs(g) > 0.0 => {}
                _ => missing.push(name.clone()),
            }
        }
        assert!(
            missing.is_empty(),
            "{residual:?}: {} of {} tensors without gradient: {missing:?}",
            missing.len(),
            names.len()
        );
    }
}

#[test]
fn residual_modes_differ() {
    let mut cfg = tiny();
    let (m1, vm) = model(&cfg, 17);
    cfg.residual = ResidualMode::Official;
    let m2 = mft::Mft::new(candle_nn::VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), &cfg).unwrap();
    let inp = full_input(&cfg, 1, 8, 4, 3, 60);
    assert!(max_abs_diff(&m1.forward(&inp).unwrap(), &m2.forward(&inp).unwrap()) > 1e-3);
}

#[test]
fn bad_inputs_give_typed_errors() {
    let cfg = tiny();
    let (m, _) = model(&cfg, 1);
    let good = full_input(&cfg, 2, 8, 4, 3, 70);
    let mut bad = good.clone();
    bad.target = randn(1, &[2, 8, 262]);
    assert!(matches!(m.forward(&bad), Err(MftError::Shape { what: "target", .. })));
    let mut bad = good.clone();
    bad.hint = Some((randn(1, &[2, 7, 66]), ones(&[2, 7])));
    assert!(matches!(m.forward(&bad), Err(MftError::Shape { what: "hint", .. })));
    let mut bad = good.clone();
    bad.text = Some((randn(1, &[2, 65, 384]), ones(&[2, 65])));
    assert!(matches!(m.forward(&bad), Err(MftError::Input { what: "text", .. })));
    let mut bad = good.clone();
    bad.sigma = ones(&[3]);
    assert!(matches!(m.forward(&bad), Err(MftError::Shape { what: "sigma", .. })));
    let mut bad = good;
    bad.style = Some((randn(1, &[2, 256]), ones(&[2, 1])));
    assert!(matches!(m.forward(&bad), Err(MftError::Shape { what: "style mask", .. })));
    assert!(MftConfig::named("mft-xl").is_err());
    let mut c = tiny();
    c.n_heads = 3;
    assert!(matches!(c.validate(), Err(MftError::Config(_))));
}

#[test]
fn output_depends_on_sigma_and_instruction() {
    let cfg = tiny();
    let (m, _) = model(&cfg, 2);
    let inp = full_input(&cfg, 1, 6, 3, 2, 80);
    let a = m.forward(&inp).unwrap();
    let mut other = inp.clone();
    other.sigma = Tensor::new(&[0.9f32], &Device::Cpu).unwrap();
    assert!(max_abs_diff(&a, &m.forward(&other).unwrap()) > 1e-4);
    let mut other = inp.clone();
    other.instruction = randn(99, &[1, 384]);
    assert!(max_abs_diff(&a, &m.forward(&other).unwrap()) > 1e-4);
    let _ = a.sum(D::Minus1).unwrap();
}

#[test]
fn sigma_floor_weighting_scales_only_items_below_the_floor() {
    use mft::LossWeight;
    let cfg = tiny();
    let (m, _) = model(&cfg, 21);
    let inp = full_input(&cfg, 2, 8, 5, 4, 22);
    let x0 = randn(23, &[2, 8, cfg.feature_dim]);
    let eps = randn(24, &[2, 8, cfg.feature_dim]);
    let item = |i: usize| mft::FlowBatch {
        x0: x0.narrow(0, i, 1).unwrap(),
        target_mask: inp.target_mask.narrow(0, i, 1).unwrap(),
        instruction: inp.instruction.narrow(0, i, 1).unwrap(),
        source: inp.source.as_ref().map(|(x, k)| (x.narrow(0, i, 1).unwrap(), k.narrow(0, i, 1).unwrap())),
        text: inp.text.as_ref().map(|(x, k)| (x.narrow(0, i, 1).unwrap(), k.narrow(0, i, 1).unwrap())),
        hint: inp.hint.as_ref().map(|(x, k)| (x.narrow(0, i, 1).unwrap(), k.narrow(0, i, 1).unwrap())),
        style: inp.style.as_ref().map(|(x, k)| (x.narrow(0, i, 1).unwrap(), k.narrow(0, i, 1).unwrap())),
    };
    let both = mft::FlowBatch {
        x0: x0.clone(),
        target_mask: inp.target_mask.clone(),
        instruction: inp.instruction.clone(),
        source: inp.source.clone(),
        text: inp.text.clone(),
        hint: inp.hint.clone(),
        style: inp.style.clone(),
    };
    let sig = [0.05f32, 0.5];
    let sigma = Tensor::new(&sig, &Device::Cpu).unwrap();
    let per_item: Vec<f32> = (0..2)
        .map(|i| {
            let s = Tensor::new(&sig[i..i + 1], &Device::Cpu).unwrap();
            mft::flow_loss_with(&m, &item(i), &s, &eps.narrow(0, i, 1).unwrap()).unwrap().to_scalar::<f32>().unwrap()
        })
        .collect();
    let uniform = mft::flow_loss_with(&m, &both, &sigma, &eps).unwrap().to_scalar::<f32>().unwrap();
    let weighted = mft::flow_loss_with_weighted(&m, &both, &sigma, &eps, LossWeight::SigmaFloor(0.2))
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    // Both items have 8 valid frames: the batch loss is the mean of the item losses.
    let expect_uniform = (per_item[0] + per_item[1]) / 2.0;
    let expect_weighted = (per_item[0] * (0.05f32 / 0.2).powi(2) + per_item[1]) / 2.0;
    assert!((uniform - expect_uniform).abs() < 1e-4 * expect_uniform, "{uniform} vs {expect_uniform}");
    assert!((weighted - expect_weighted).abs() < 1e-4 * expect_weighted, "{weighted} vs {expect_weighted}");
    assert!(weighted < uniform);
    assert!(mft::flow_loss_with_weighted(&m, &both, &sigma, &eps, LossWeight::SigmaFloor(0.0)).is_err());
}
