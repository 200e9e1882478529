//! Checkpoint round trip and strict loading.

mod common;

use candle_core::Device;
use common::*;
use mft::checkpoint::{self, CONFIG_FILE, WEIGHTS_FILE};
use mft::MftError;

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("mft-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn round_trip_gives_bit_identical_outputs() {
    let mut cfg = tiny();
    cfg.frames_per_token = 2;
    let (m, vm) = model(&cfg, 31);
    let dir = tmpdir("roundtrip");
    checkpoint::save(&dir, &cfg, &vm).unwrap();
    let loaded = checkpoint::load(&dir, &Device::Cpu).unwrap();
    assert_eq!(loaded.config, cfg);
    let inp = full_input(&cfg, 2, 9, 5, 4, 3);
    let a = m.forward(&inp).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = loaded.model.forward(&inp).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "outputs differ after reload");
    let inf = checkpoint::inference_model(&cfg, &std::fs::read(dir.join(WEIGHTS_FILE)).unwrap(), &Device::Cpu).unwrap();
    let c = inf.forward(&inp).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    // Saving twice gives the same bytes (sorted names).
    let bytes1 = std::fs::read(dir.join(WEIGHTS_FILE)).unwrap();
    checkpoint::save(&dir, &cfg, &loaded.varmap).unwrap();
    assert_eq!(bytes1, std::fs::read(dir.join(WEIGHTS_FILE)).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn truncated_checkpoint_names_the_tensor() {
    let cfg = tiny();
    let (_, vm) = model(&cfg, 1);
    let bytes = checkpoint::weights_to_bytes(&vm).unwrap();
    let cut = &bytes[..bytes.len() - 100];
    match checkpoint::from_bytes(&cfg, cut, &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, reason }) => {
            assert!(!tensor.is_empty() && reason.contains("truncated"), "{tensor}: {reason}");
            assert!(vm.data().lock().unwrap().contains_key(&tensor), "named tensor {tensor} is not a parameter");
        }
        other => panic!("expected a tensor error, got {:?}", other.map(|_| ())),
    }
    assert!(matches!(checkpoint::from_bytes(&cfg, &bytes[..20], &Device::Cpu), Err(MftError::Checkpoint { .. })));
    assert!(matches!(checkpoint::from_bytes(&cfg, &bytes[..4], &Device::Cpu), Err(MftError::Checkpoint { .. })));
}

#[test]
fn mismatched_checkpoints_name_the_tensor_or_field() {
    let cfg = tiny();
    let (_, vm) = model(&cfg, 1);
    let bytes = checkpoint::weights_to_bytes(&vm).unwrap();
    // Another frames_per_token: the target embedding has another shape.
    let mut other = cfg.clone();
    other.frames_per_token = 2;
    match checkpoint::from_bytes(&other, &bytes, &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, reason }) => {
            assert!(tensor.starts_with("embed.") || tensor.starts_with("head.out"), "{tensor}: {reason}");
            assert!(reason.contains("expects"), "{reason}");
        }
        other => panic!("expected a tensor error, got {:?}", other.map(|_| ())),
    }
    // A deeper config: a block is missing.
    let mut deeper = cfg.clone();
    deeper.n_layers = 3;
    match checkpoint::from_bytes(&deeper, &bytes, &Device::Cpu) {
        Err(MftError::CheckpointTensor { tensor, .. }) => assert!(tensor.starts_with("blocks."), "{tensor}"),
        other => panic!("expected a tensor error, got {:?}", other.map(|_| ())),
    }
    // A shallower config: extra tensors.
    let mut mft_s = cfg.clone();
    mft_s.n_layers = 1;
    assert!(matches!(checkpoint::from_bytes(&mft_s, &bytes, &Device::Cpu), Err(MftError::CheckpointTensor { .. })));
    // Config comparison on a saved checkpoint.
    let dir = tmpdir("mismatch");
    checkpoint::save(&dir, &cfg, &vm).unwrap();
    match checkpoint::load_expecting(&dir, &other, &Device::Cpu) {
        Err(MftError::ConfigMismatch { field, .. }) => assert_eq!(field, "frames_per_token"),
        other => panic!("expected a config mismatch, got {:?}", other.map(|_| ())),
    }
    assert!(checkpoint::load_expecting(&dir, &cfg, &Device::Cpu).is_ok());
    // A config file edited to disagree with the weights.
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string(&other).unwrap()).unwrap();
    assert!(matches!(checkpoint::load(&dir, &Device::Cpu), Err(MftError::CheckpointTensor { .. })));
    std::fs::write(dir.join(CONFIG_FILE), "{\"d_model\": 64}").unwrap();
    assert!(matches!(checkpoint::load(&dir, &Device::Cpu), Err(MftError::Checkpoint { .. })));
    let _ = std::fs::remove_dir_all(&dir);
}
