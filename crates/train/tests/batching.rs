//! Batches per task: streams, crops, padding and masks.

mod common;

use candle_core::{Device, Tensor};
use data::task::Task;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use train::batch::{collate, crop_len, proportional_crop, Batcher, CropConfig, Sample};

fn v2(t: &Tensor) -> Vec<Vec<f32>> {
    t.to_vec2::<f32>().unwrap()
}

#[test]
fn every_task_gets_exactly_its_streams_with_consistent_masks() {
    let set = common::tiny_set();
    let texts = common::text_table(&set.all_texts());
    let b = Batcher::new(&set, &texts, &Device::Cpu).unwrap();
    assert_eq!(b.available_tasks().len(), 13, "the fixture serves every task");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for task in Task::ALL {
        for _ in 0..3 {
            let batch = b.batch(task, 4, &mut rng).unwrap();
            let st = task.streams();
            assert_eq!(batch.source.is_some(), st.source, "{task}");
            assert_eq!(batch.text.is_some(), st.text, "{task}");
            assert_eq!(batch.hint.is_some(), st.hint, "{task}");
            assert_eq!(batch.style.is_some(), st.style, "{task}");
            let (bs, t, c) = batch.x0.dims3().unwrap();
            assert_eq!((bs, c), (4, 263));
            assert!(t <= 196 && t % 4 == 0, "{task}: T = {t}");
            let tm = v2(&batch.target_mask);
            let x = batch.x0.to_vec3::<f32>().unwrap();
            for i in 0..4 {
                let n = tm[i].iter().filter(|&&m| m == 1.0).count();
                assert!(n % 4 == 0 && n >= 4, "{task}: crop of {n} frames");
                assert!(tm[i][..n].iter().all(|&m| m == 1.0), "valid frames first");
                for (f, frame) in x[i].iter().enumerate().take(t).skip(n) {
                    assert!(frame.iter().all(|&v| v == 0.0), "{task}: padded frame {f} is zero");
                }
            }
            if let Some((h, hm)) = &batch.hint {
                assert_eq!(h.dims(), &[4, t, 66]);
                let hm = v2(hm);
                let hv = h.to_vec3::<f32>().unwrap();
                for i in 0..4 {
                    assert!(hm[i].contains(&1.0), "{task}: some hint frame");
                    for f in 0..t {
                        if hm[i][f] == 1.0 {
                            assert_eq!(tm[i][f], 1.0, "{task}: hint only on valid frames");
                        } else {
                            assert!(hv[i][f].iter().all(|&v| v == 0.0), "{task}: unhinted frame is zero");
                        }
                    }
                }
                if matches!(task, Task::Inbetween | Task::TextInbetween) {
                    for i in 0..4 {
                        let n = tm[i].iter().filter(|&&m| m == 1.0).count();
                        let k = hm[i].iter().filter(|&&m| m == 1.0).count();
                        assert!(k >= 1 && k < n.div_ceil(2), "{task}: {k} keyframes of {n}");
                    }
                }
            }
            if let Some((s, sm)) = &batch.source {
                let sm = v2(sm);
                let sv = s.to_vec3::<f32>().unwrap();
                for i in 0..4 {
                    let visible = sm[i].iter().filter(|&&m| m == 1.0).count();
                    for (f, row) in sv[i].iter().enumerate() {
                        if sm[i][f] == 0.0 {
                            assert!(row.iter().all(|&v| v == 0.0), "{task}: hidden source frame is zero");
                        }
                    }
                    if task == Task::Reconstruction {
                        assert_eq!(sv[i], x[i], "reconstruction: source = target");
                    }
                    if task == Task::MaskedReconstruction {
                        let n = tm[i].iter().filter(|&&m| m == 1.0).count();
                        assert!(visible < n, "masked: never all frames visible");
                        for f in 0..n {
                            if sm[i][f] == 1.0 {
                                assert_eq!(sv[i][f], x[i][f], "visible source frame equals the target frame");
                            }
                        }
                    }
                }
            }
            if let Some((tx, txm)) = &batch.text {
                let (_, l, d) = tx.dims3().unwrap();
                assert_eq!(d, 384);
                let txm = v2(txm);
                assert!(txm.iter().any(|r| r.iter().filter(|&&m| m == 1.0).count() == l), "longest text fills L");
            }
        }
    }
}

#[test]
fn collate_pads_texts_and_frames() {
    let set = common::tiny_set();
    let texts = common::text_table(&set.all_texts());
    let row = |v: f32| [v; 263];
    let s = |n: usize, text: &str| Sample {
        target: vec![row(1.0); n],
        source: None,
        text: Some(text.into()),
        hint: None,
        style: None,
    };
    let a = "a person walks forward"; // 22 chars: 3 + 2 = 5 tokens
    let c = "do it faster"; // 12 chars: 3 + 2 = 5 tokens
    let d = "someone walks ahead"; // 19 chars: 3 + 4 = 7 tokens
    let batch = collate(Task::Text, &[s(8, a), s(12, d), s(4, c)], &texts, &Device::Cpu).unwrap();
    assert_eq!(batch.x0.dims(), &[3, 12, 263]);
    let tm = v2(&batch.target_mask);
    assert_eq!(tm[0], [vec![1.0; 8], vec![0.0; 4]].concat());
    assert_eq!(tm[2], [vec![1.0; 4], vec![0.0; 8]].concat());
    let (tx, txm) = batch.text.as_ref().unwrap();
    assert_eq!(tx.dims(), &[3, 7, 384]);
    let txm = v2(txm);
    assert_eq!(txm[0], vec![1., 1., 1., 1., 1., 0., 0.]);
    assert_eq!(txm[1], vec![1.0; 7]);
    let txv = tx.to_vec3::<f32>().unwrap();
    let (tok_a, _) = common::fake_tokens(a);
    assert_eq!(&txv[0][4][..], &tok_a[4 * 384..5 * 384]);
    assert!(txv[0][5].iter().all(|&v| v == 0.0));
    let instr = v2(&batch.instruction);
    assert_eq!(&instr[1][..], &common::fake_tokens(Task::Text.instruction()).1[..]);
    // A sample lacking the task's stream, or an unknown text, is an error.
    assert!(collate(Task::TextEdit, &[s(8, a)], &texts, &Device::Cpu).is_err());
    assert!(collate(Task::Text, &[s(8, "never encoded")], &texts, &Device::Cpu)
        .unwrap_err()
        .to_string()
        .contains("never encoded"));
}

#[test]
fn crops_are_units_of_four_at_most_196() {
    let cfg = CropConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut shorter = 0;
    for _ in 0..3000 {
        let l = crop_len(250, cfg, &mut rng);
        assert!(l == 196 || l == 192, "{l}");
        shorter += (l == 192) as usize;
        let l = crop_len(41, cfg, &mut rng);
        assert!(l == 40 || l == 36);
        let ((s0, sl), (t0, tl)) = proportional_crop(120, 60, cfg, &mut rng);
        assert!(s0 + sl <= 120 && t0 + tl <= 60 && sl % 4 == 0 && tl % 4 == 0 && sl >= 4 && tl >= 4);
        // Same relative start (up to rounding) keeps retimed/mirrored pairs aligned.
        assert!((s0 as f64 / 120.0 - t0 as f64 / 60.0).abs() < 0.05, "{s0} {t0}");
    }
    assert!((shorter as f64 / 3000.0 - 1.0 / 3.0).abs() < 0.04);
}
