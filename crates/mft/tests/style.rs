//! The style encoder: output shape and norm, padding invariance, gradients, strict loading.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use mft::style::{STATS_MEAN, STATS_STD};
use mft::{MftError, StyleEncoder, StyleEncoderConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn values(seed: u64, n: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect()
}

fn encoder(cfg: &StyleEncoderConfig, seed: u64) -> (StyleEncoder, VarMap) {
    let vm = VarMap::new();
    let e = StyleEncoder::init_seeded(&vm, cfg, seed, &Device::Cpu).unwrap();
    (e, vm)
}

fn tiny() -> StyleEncoderConfig {
    StyleEncoderConfig { n_layers: 2, ..StyleEncoderConfig::tiny() }
}

fn to_vec(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn output_has_embed_dim_and_unit_norm() {
    for cfg in [tiny(), StyleEncoderConfig::small()] {
        let (e, _) = encoder(&cfg, 1);
        let (b, t) = (3, 37);
        let x = Tensor::from_vec(values(2, b * t * 263), (b, t, 263), &Device::Cpu).unwrap();
        let lens = [37usize, 20, 5];
        let m: Vec<f32> = lens.iter().flat_map(|&l| (0..t).map(move |i| if i < l { 1.0 } else { 0.0 })).collect();
        let m = Tensor::from_vec(m, (b, t), &Device::Cpu).unwrap();
        let y = e.forward(&x, &m).unwrap();
        assert_eq!(y.dims(), &[b, 256]);
        let v = to_vec(&y);
        for i in 0..b {
            let n: f32 = v[i * 256..(i + 1) * 256].iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((n - 1.0).abs() < 1e-5, "item {i} has norm {n}");
        }
        // Different clips give different embeddings.
        assert!(v[..256].iter().zip(&v[256..512]).any(|(a, b)| (a - b).abs() > 1e-3));
    }
}

#[test]
fn padding_frames_do_not_change_the_embedding() {
    for fpt in [1, 2, 3] {
        let cfg = StyleEncoderConfig { frames_per_token: fpt, ..tiny() };
        let (e, _) = encoder(&cfg, 3);
        let len = 31; // odd: a partial last token when fpt > 1
        let clip = values(4, len * 263);
        let alone = e
            .forward(
                &Tensor::from_vec(clip.clone(), (1, len, 263), &Device::Cpu).unwrap(),
                &Tensor::ones((1, len), DType::F32, &Device::Cpu).unwrap(),
            )
            .unwrap();
        // The same clip padded to 50 frames with garbage, next to another clip.
        let t = 50;
        let mut data = clip.clone();
        data.extend(values(5, (t - len) * 263).iter().map(|v| v * 100.0));
        data.extend(values(6, t * 263));
        let mut m: Vec<f32> = (0..t).map(|i| if i < len { 1.0 } else { 0.0 }).collect();
        m.extend(std::iter::repeat_n(1.0, t));
        let padded = e
            .forward(
                &Tensor::from_vec(data, (2, t, 263), &Device::Cpu).unwrap(),
                &Tensor::from_vec(m, (2, t), &Device::Cpu).unwrap(),
            )
            .unwrap();
        let a = to_vec(&alone);
        let b = to_vec(&padded.narrow(0, 0, 1).unwrap());
        let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(diff < 1e-5, "fpt {fpt}: padding changed the embedding by {diff}");
        // And the valid frames do matter.
        let mut other = clip.clone();
        other[10 * 263 + 100] += 3.0;
        let c = to_vec(
            &e.forward(
                &Tensor::from_vec(other, (1, len, 263), &Device::Cpu).unwrap(),
                &Tensor::ones((1, len), DType::F32, &Device::Cpu).unwrap(),
            )
            .unwrap(),
        );
        assert!(a.iter().zip(&c).any(|(x, y)| (x - y).abs() > 1e-5), "fpt {fpt}: a valid frame had no effect");
    }
}

#[test]
fn zeroed_columns_are_ignored() {
    let (e, _) = encoder(&tiny(), 7);
    let len = 24;
    let clip = values(8, len * 263);
    let mut moved = clip.clone();
    for f in 0..len {
        for c in 0..3 {
            moved[f * 263 + c] += 5.0 + f as f32;
        }
    }
    let one = Tensor::ones((1, len), DType::F32, &Device::Cpu).unwrap();
    let a = to_vec(&e.forward(&Tensor::from_vec(clip, (1, len, 263), &Device::Cpu).unwrap(), &one).unwrap());
    let b = to_vec(&e.forward(&Tensor::from_vec(moved, (1, len, 263), &Device::Cpu).unwrap(), &one).unwrap());
    assert_eq!(a, b);
}

#[test]
fn every_trainable_tensor_gets_a_gradient() {
    let cfg = tiny();
    let (e, vm) = encoder(&cfg, 9);
    let (b, t) = (4, 12);
    let x = Tensor::from_vec(values(10, b * t * 263), (b, t, 263), &Device::Cpu).unwrap();
    let m = Tensor::ones((b, t), DType::F32, &Device::Cpu).unwrap();
    let y = e.forward(&x, &m).unwrap();
    let target = Tensor::from_vec(values(11, b * 256), (b, 256), &Device::Cpu).unwrap();
    let loss = (y - target).unwrap().sqr().unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let data = vm.data().lock().unwrap();
    let mut n = 0;
    for (name, var) in data.iter() {
        if name.starts_with("stats.") {
            continue;
        }
        let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("no gradient for {name}"));
        let s = g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(s > 0.0, "zero gradient for {name}");
        n += 1;
    }
    let params: usize = data.iter().filter(|(k, _)| !k.starts_with("stats.")).map(|(_, v)| v.elem_count()).sum();
    assert_eq!(params, cfg.parameter_count());
    assert!(n > 10);
}

#[test]
fn safetensors_round_trip_is_bit_identical_and_strict() {
    let cfg = tiny();
    let (e, vm) = encoder(&cfg, 12);
    // Non-trivial statistics.
    {
        let data = vm.data().lock().unwrap();
        data[STATS_MEAN].set(&Tensor::from_vec(values(13, 263), 263, &Device::Cpu).unwrap()).unwrap();
        let std: Vec<f32> = values(14, 263).iter().map(|v| v.abs() + 0.5).collect();
        data[STATS_STD].set(&Tensor::from_vec(std, 263, &Device::Cpu).unwrap()).unwrap();
    }
    let bytes = mft::checkpoint::weights_to_bytes(&vm).unwrap();
    let loaded = StyleEncoder::from_safetensors(&cfg, &bytes, &Device::Cpu).unwrap();
    let rows = values(15, 40 * 263);
    let a = e.embed_rows(&rows).unwrap();
    let b = loaded.embed_rows(&rows).unwrap();
    assert_eq!(a.len(), 256);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "embeddings differ after reload");
    assert_eq!(e.stats().unwrap(), loaded.stats().unwrap());

    // Truncated bytes name a tensor.
    match StyleEncoder::from_safetensors(&cfg, &bytes[..bytes.len() - 100], &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, reason }) => {
            assert!(reason.contains("truncated"), "{tensor}: {reason}")
        }
        Err(other) => panic!("unexpected error {other}"),
        Ok(_) => panic!("truncated weights loaded"),
    }
    // Another config names the first mismatching tensor.
    let wider = StyleEncoderConfig { d_model: 64, ..cfg.clone() };
    match StyleEncoder::from_safetensors(&wider, &bytes, &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, .. }) => assert!(!tensor.is_empty()),
        Err(other) => panic!("unexpected error {other}"),
        Ok(_) => panic!("weights of another config loaded"),
    }
    let deeper = StyleEncoderConfig { n_layers: 3, ..cfg.clone() };
    match StyleEncoder::from_safetensors(&deeper, &bytes, &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, reason }) => {
            assert!(tensor.starts_with("layers.2") && reason.contains("missing"), "{tensor}: {reason}")
        }
        Err(other) => panic!("unexpected error {other}"),
        Ok(_) => panic!("weights of another config loaded"),
    }

    // f16 weights load and agree to f16 precision.
    let half: std::collections::BTreeMap<String, Tensor> = vm
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().to_dtype(DType::F16).unwrap()))
        .collect();
    let hbytes = safetensors::tensor::serialize(&half, None).unwrap();
    let h = StyleEncoder::from_safetensors(&cfg, &hbytes, &Device::Cpu).unwrap().embed_rows(&rows).unwrap();
    let cos: f32 = a.iter().zip(&h).map(|(x, y)| x * y).sum();
    assert!(cos > 0.999, "f16 weights give cosine {cos}");
}

#[test]
fn bad_inputs_are_refused() {
    let (e, _) = encoder(&tiny(), 16);
    assert!(matches!(e.embed_rows(&[0.0; 262]), Err(MftError::Input { .. })));
    assert!(matches!(e.embed_rows(&vec![0.0; 3 * 263]), Err(MftError::Input { .. })));
    let mut nan = vec![0.0; 10 * 263];
    nan[5] = f32::NAN;
    assert!(matches!(e.embed_rows(&nan), Err(MftError::Input { .. })));
    let x = Tensor::zeros((2, 10, 263), DType::F32, &Device::Cpu).unwrap();
    let m = Tensor::from_vec([vec![1f32; 10], vec![0f32; 10]].concat(), (2, 10), &Device::Cpu).unwrap();
    assert!(matches!(e.forward(&x, &m), Err(MftError::Input { what: "style mask", .. })));
    let x = Tensor::zeros((1, 10, 200), DType::F32, &Device::Cpu).unwrap();
    assert!(matches!(
        e.forward(&x, &Tensor::ones((1, 10), DType::F32, &Device::Cpu).unwrap()),
        Err(MftError::Shape { .. })
    ));
    // A long clip is embedded by its central window.
    let long = values(17, 300 * 263);
    let central = long[52 * 263..248 * 263].to_vec();
    assert_eq!(e.embed_rows(&long).unwrap(), e.embed_rows(&central).unwrap());
    assert!(StyleEncoderConfig::from_json(r#"{"feature_dim": 263}"#).is_err());
    let json = serde_json::to_string(&StyleEncoderConfig::small()).unwrap();
    assert_eq!(StyleEncoderConfig::from_json(&json).unwrap(), StyleEncoderConfig::small());
}
