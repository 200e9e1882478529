//! The zero-started condition paths (`MftConfig::{aligned_hint, pooled_text}`): a model that
//! gains them computes exactly what it did before, a checkpoint of the narrower config starts
//! the wider one, and once trained they are dropped with their streams (so classifier-free
//! guidance's unconditional pass and the masked stacking of passes still mean "no condition").

mod common;

use candle_core::Tensor;
use common::*;
use mft::{MftConfig, ALIGNED_HINT_WEIGHT, POOLED_TEXT_WEIGHT};

fn with_paths(cfg: &MftConfig) -> MftConfig {
    MftConfig { aligned_hint: true, pooled_text: true, ..cfg.clone() }
}

#[test]
fn zero_started_paths_change_nothing_until_trained() {
    let cfg = MftConfig { frames_per_token: 2, ..tiny() };
    let wide = with_paths(&cfg);
    assert_eq!(wide.zero_started_parameters(), vec![ALIGNED_HINT_WEIGHT, POOLED_TEXT_WEIGHT]);
    assert_eq!(wide.parameter_count(), cfg.parameter_count() + 66 * 2 * 64 + 384 * 64);
    let (narrow_model, _) = model(&cfg, 3);
    let (wide_model, vm) = model(&wide, 3);
    assert_eq!(vm.all_vars().iter().map(|v| v.elem_count()).sum::<usize>(), wide.parameter_count());
    let inp = full_input(&cfg, 2, 13, 9, 6, 40);
    let a = narrow_model.forward(&inp).unwrap();
    let b = wide_model.forward(&inp).unwrap();
    assert_eq!(max_abs_diff(&a, &b), 0.0, "zero-started paths must not change the output");

    // Each trained (non-zero) path acts on its own.
    let mut last = a;
    for name in wide.zero_started_parameters() {
        {
            let data = vm.data().lock().unwrap();
            data[name].set(&(randn(7, data[name].dims()) * 0.1).unwrap()).unwrap();
        }
        let now = wide_model.forward(&inp).unwrap();
        assert!(max_abs_diff(&last, &now) > 1e-3, "{name} must act once non-zero");
        last = now;
    }
}

#[test]
fn trained_paths_are_dropped_with_their_streams() {
    let wide = with_paths(&MftConfig { frames_per_token: 2, ..tiny() });
    let (m, vm) = model(&wide, 5);
    for name in wide.zero_started_parameters() {
        let data = vm.data().lock().unwrap();
        data[name].set(&(randn(8, data[name].dims()) * 0.1).unwrap()).unwrap();
    }
    let inp = full_input(&wide, 1, 11, 7, 5, 41);
    // A stream present with an all-zero mask (how stacked CFG passes drop a condition) gives
    // what the stream's absence gives.
    let zero = |t: &Tensor| t.zeros_like().unwrap();
    for drop in ["text", "hint"] {
        let (mut masked, mut absent) = (inp.clone(), inp.clone());
        match drop {
            "text" => {
                let (s, mk) = inp.text.clone().unwrap();
                masked.text = Some((s, zero(&mk)));
                absent.text = None;
            }
            _ => {
                let (s, mk) = inp.hint.clone().unwrap();
                masked.hint = Some((s, zero(&mk)));
                absent.hint = None;
            }
        }
        let d = max_abs_diff(&m.forward(&masked).unwrap(), &m.forward(&absent).unwrap());
        assert!(d < 1e-5, "{drop}: masked vs absent differ by {d}");
    }
}

#[test]
fn a_checkpoint_starts_only_a_config_that_adds_zero_started_paths() {
    let s = MftConfig::named("mft-s").unwrap();
    let cond = MftConfig::named("mft-s-cond").unwrap();
    assert!(s.extends_to(&cond) && s.extends_to(&s) && cond.extends_to(&cond));
    assert!(!cond.extends_to(&s), "paths cannot be removed");
    assert!(!s.extends_to(&MftConfig { d_model: 256, n_heads: 4, ..cond.clone() }), "other fields must match");
    // Older config JSON (no such fields) reads as paths off.
    let mut v = serde_json::to_value(&s).unwrap();
    v.as_object_mut().unwrap().remove("aligned_hint");
    v.as_object_mut().unwrap().remove("pooled_text");
    assert_eq!(MftConfig::from_json(&v.to_string()).unwrap(), s);
    // The narrow checkpoint's tensors load into the wide model with the paths kept at zero.
    let (_, narrow_vm) = model(&MftConfig { frames_per_token: 2, ..tiny() }, 1);
    let wide = with_paths(&MftConfig { frames_per_token: 2, ..tiny() });
    let (_, wide_vm) = model(&wide, 2);
    let tensors = narrow_vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    let keep = wide.zero_started_parameters();
    mft::checkpoint::load_into_varmap_keeping(&wide_vm, tensors, &keep).unwrap();
    let data = wide_vm.data().lock().unwrap();
    assert_eq!(max_abs(data[ALIGNED_HINT_WEIGHT].as_tensor()), 0.0);
    let tensors = narrow_vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    drop(data);
    let e = mft::checkpoint::load_into_varmap(&wide_vm, tensors).unwrap_err();
    assert!(e.to_string().contains("align.hint.weight"), "{e}");
}
