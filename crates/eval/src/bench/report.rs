//! The report of a run: its tables ([`Section`] of [`Row`]s), the floor checks of issue 6 read
//! from them, the provenance fields (weights' sha256, UTC date), and the Markdown rendering
//! (RESULTS.md).

use std::collections::BTreeMap;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::BenchOptions;
use crate::evaluator::Quality;
use crate::{EvalError, Result};

/// One row of a section: a method and its figures (NaN-free; a figure that does not apply is
/// absent).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Row {
    pub method: String,
    pub samples: usize,
    pub metrics: BTreeMap<String, f64>,
    pub note: Option<String>,
}

/// One table.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Section {
    pub name: String,
    pub task: String,
    pub protocol: String,
    /// Column order.
    pub columns: Vec<String>,
    pub rows: Vec<Row>,
}

/// One floor check (issue 6: the paper's protocol; issue 14: what a user sees).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FloorCheck {
    pub check: String,
    pub pass: bool,
    pub detail: String,
}

/// Everything `motionlab eval` writes to results.json.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Report {
    pub checkpoint: String,
    /// sha256 of the checkpoint's weights (model.safetensors, or the MFT weights file of a web model directory).
    pub checkpoint_sha256: String,
    pub checkpoint_step: Option<u64>,
    pub evaluator: String,
    pub evaluator_sha256: String,
    pub evaluator_quality: Option<Quality>,
    pub data_hash: String,
    /// UTC, ISO 8601.
    pub date: String,
    pub options: BenchOptions,
    pub sections: Vec<Section>,
    /// Sampling wall time per sample (s), batch 1, per task.
    pub aits: BTreeMap<String, f64>,
    pub floor: Vec<FloorCheck>,
    pub seconds: f64,
    pub threads: String,
    /// How far the rigid skeleton a BVH or GLB export holds is from the generated motions (the
    /// joint-level figures are taken on the motions as generated; absent in older reports).
    #[serde(default)]
    pub rigid_fit: Option<RigidFitSummary>,
}

/// The rigid fit's residual over a run's generated motions, millimetres.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RigidFitSummary {
    pub motions: usize,
    /// Mean over motions, joints and frames.
    pub mean_mm: f64,
    /// Largest over motions, joints and frames.
    pub worst_mm: f64,
    /// `(group, mean, worst)` per joint group of `motion::rigid::JOINT_GROUPS`.
    pub groups: Vec<(String, f64, f64)>,
}

pub(super) fn row(method: &str, samples: usize, metrics: BTreeMap<String, f64>, note: Option<String>) -> Row {
    Row { method: method.to_string(), samples, metrics, note }
}

/// sha256 (hex) of a file.
pub fn file_sha256(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| EvalError::io(path, e))?;
    Ok(Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

/// `YYYY-MM-DDTHH:MM:SSZ` of a UNIX time.
pub fn utc_date(unix: u64) -> String {
    let days = (unix / 86_400) as i64;
    let s = unix % 86_400;
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", s / 3600, s / 60 % 60, s % 60)
}

fn figure(s: &Section, method: &str, key: &str) -> Option<f64> {
    s.rows.iter().find(|r| r.method == method).and_then(|r| r.metrics.get(key).copied())
}

/// The floors of issue 6 (the paper's protocol) and issue 14 (what a user sees), checked on the
/// table.
pub fn floor_checks(sections: &[Section]) -> Vec<FloorCheck> {
    let find = |name: &str| sections.iter().find(|s| s.name == name);
    let mut out = Vec::new();
    let fmt = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "n/a".into());
    if let Some(s) = find("Text generation") {
        let (fm, fr) = (figure(s, "model", "FID"), figure(s, "nearest-neighbour retrieval", "FID"));
        let (dm, dr) = (figure(s, "model", "Diversity"), figure(s, "nearest-neighbour retrieval", "Diversity"));
        let (mm, mr) = (figure(s, "model", "MultiModality"), figure(s, "nearest-neighbour retrieval", "MultiModality"));
        let (r3, r3g) = (figure(s, "model", "R@3"), figure(s, "ground truth", "R@3"));
        let a = matches!((fm, fr), (Some(m), Some(r)) if m < r);
        let b = matches!((dm, dr, mm, mr, r3, r3g), (Some(dm), Some(dr), Some(mm), Some(mr), Some(r3), Some(g)) if dm > dr && mm > mr && (g - r3).abs() <= 0.1);
        out.push(FloorCheck {
            check: "text generation: FID below retrieval's, or higher Diversity and MultiModality than retrieval with R@3 within 0.1 of ground truth".into(),
            pass: a || b,
            detail: format!("FID {} vs {}; Diversity {} vs {}; MultiModality {} vs {}; R@3 {} vs ground truth {}", fmt(fm), fmt(fr), fmt(dm), fmt(dr), fmt(mm), fmt(mr), fmt(r3), fmt(r3g)),
        });
    }
    // The hinted floors are checked on the plain model and, separately, with hint projection.
    for (method, suffix) in [
        ("model", ""),
        ("model + hint projection", ", with hint projection"),
        ("model + hint projection + foot lock", ", with hint projection and foot lock"),
    ] {
        if let Some(s) = find("Trajectory generation (pelvis)") {
            let e = figure(s, method, "error");
            let (sk, skg) = (figure(s, method, "foot skating"), figure(s, "ground truth", "foot skating"));
            if e.is_some() || method == "model" {
                out.push(FloorCheck {
                    check: format!(
                        "trajectory (pelvis){suffix}: average error <= 0.05 m and foot skating <= ground truth + 0.05"
                    ),
                    pass: matches!((e, sk, skg), (Some(e), Some(s), Some(g)) if e <= 0.05 && s <= g + 0.05),
                    detail: format!("error {} m; foot skating {} vs ground truth {}", fmt(e), fmt(sk), fmt(skg)),
                });
            }
        }
        if let Some(s) = find("In-betweening (5 keyframes)") {
            let e = figure(s, method, "keyframe error");
            if e.is_some() || method == "model" {
                out.push(FloorCheck {
                    check: format!("in-betweening, 5 keyframes{suffix}: keyframe error <= 0.05 m"),
                    pass: e.is_some_and(|e| e <= 0.05),
                    detail: format!("keyframe error {} m", fmt(e)),
                });
            }
        }
    }
    if let Some(s) = find("Style transfer") {
        let (sra, cra) = (figure(s, "model", "SRA"), figure(s, "model", "CRA"));
        let why = s.rows.iter().find(|r| r.method == "model").and_then(|r| r.note.clone()).unwrap_or_default();
        out.push(FloorCheck {
            check: "style transfer: SRA and CRA above 50 %".into(),
            pass: matches!((sra, cra), (Some(a), Some(b)) if a > 50.0 && b > 50.0),
            detail: if sra.is_some() { format!("SRA {} %, CRA {} %", fmt(sra), fmt(cra)) } else { why },
        });
    }
    // Issue 14: the model does what it is asked.
    if let Some(s) = find("Text following: content") {
        let t = "model, training templates";
        let (mean, min) = (figure(s, t, "≥15 takes mean %"), figure(s, t, "≥15 takes min %"));
        out.push(FloorCheck {
            check: "text following, contents with 15 or more takes, training templates: mean >= 80 % and no content below 40 %".into(),
            pass: matches!((mean, min), (Some(m), Some(n)) if m >= 80.0 && n >= 40.0),
            detail: format!("mean {} %, min {} %", fmt(mean), fmt(min)),
        });
        let para = figure(s, "model, held-out paraphrases", "mean %");
        out.push(FloorCheck {
            check: "text following, contents, held-out paraphrases: mean >= 70 %".into(),
            pass: para.is_some_and(|m| m >= 70.0),
            detail: format!("mean {} %", fmt(para)),
        });
    }
    if let Some(s) = find("Text following: style") {
        let m = figure(s, "model, training templates", "mean %");
        out.push(FloorCheck {
            check: "text following, styles, training templates: mean >= 60 %".into(),
            pass: m.is_some_and(|m| m >= 60.0),
            detail: format!("mean {} %", fmt(m)),
        });
    }
    if let Some(s) = find("Sketched paths") {
        for (method, what) in [
            ("root warp, walking paths", "sketched walking paths with the defaults (the root warp + foot lock)"),
            ("text alone + foot lock", "text-generated walks and runs with the defaults' foot lock"),
        ] {
            let (toe, steps) = (figure(s, method, "planted toe m/s"), figure(s, method, "steps /foot/s"));
            out.push(FloorCheck {
                check: format!("{what}: planted toe <= 0.15 m/s and at least 0.5 contact runs per foot per second"),
                pass: matches!((toe, steps), (Some(t), Some(n)) if t <= 0.15 && n >= 0.5),
                detail: format!("planted toe {} m/s, {} steps per foot per second", fmt(toe), fmt(steps)),
            });
        }
        let e = figure(s, "model alone", "pelvis error");
        out.push(FloorCheck {
            check: "sketched paths, the model alone (no projection): pelvis error <= 0.3 m".into(),
            pass: e.is_some_and(|e| e <= 0.3),
            detail: format!("pelvis error {} m", fmt(e)),
        });
    }
    for name in ["Text editing", "Trajectory editing"] {
        if let Some(s) = find(name) {
            let (m, b) = (figure(s, "model", "->target R@1"), figure(s, "source itself", "->target R@1"));
            out.push(FloorCheck {
                check: format!("{}: generated-to-target R@1 above the source-itself baseline", name.to_lowercase()),
                pass: matches!((m, b), (Some(m), Some(b)) if m > b),
                detail: format!("R@1 {} vs source itself {}", fmt(m), fmt(b)),
            });
        }
    }
    out
}

fn cell(v: Option<f64>) -> String {
    match v {
        None => "–".into(),
        Some(x) if x.abs() >= 100.0 => format!("{x:.1}"),
        Some(x) => format!("{x:.3}"),
    }
}

/// The report as Markdown (RESULTS.md).
pub fn markdown(r: &Report) -> String {
    let mut s = String::new();
    let o = &r.options;
    s.push_str("# Results\n\n");
    s.push_str("Generated by `motionlab eval`; do not edit by hand. Embedding metrics live in our own evaluator's space (docs/EVAL.md): absolute values are not comparable with the paper's tables; compare rows within a table.\n\n");
    s.push_str(&format!(
        "- checkpoint: `{}` (step {}), weights sha256 `{}`\n",
        r.checkpoint,
        r.checkpoint_step.map(|s| s.to_string()).unwrap_or_else(|| "?".into()),
        r.checkpoint_sha256
    ));
    s.push_str(&format!("- evaluator: `{}`, evaluator.safetensors sha256 `{}`\n", r.evaluator, r.evaluator_sha256));
    if let Some(q) = &r.evaluator_quality {
        let rp = q.r_precision.map(|r| format!("{:.3}/{:.3}/{:.3}", r[0], r[1], r[2])).unwrap_or_else(|| "n/a".into());
        s.push_str(&format!(
            "- evaluator quality on the test split: ground-truth text→motion R@1/2/3 {rp} ({} rows, groups of 32); style classifier {:.1} %, content classifier {:.1} % ({} labelled clips)\n",
            q.r_precision_rows, q.style_accuracy, q.content_accuracy, q.labelled_test_clips
        ));
    }
    s.push_str(&format!("- data: manifest sha256 `{}`\n", r.data_hash));
    if let Some(f) = &r.rigid_fit {
        let g: Vec<String> = f.groups.iter().map(|(n, m, w)| format!("{n} {m:.1}/{w:.1}")).collect();
        s.push_str(&format!(
            "- rigid fit: the joint-level figures are taken on each motion fitted onto one rigid skeleton, projected hints met again inside it (generation::Shown: what the page plays and a BVH or GLB holds); over the {} motions that skeleton is {:.1} mm from the joints the features recover on average, {:.1} mm at most (mean/worst mm per group: {})\n",
            f.motions,
            f.mean_mm,
            f.worst_mm,
            g.join(", ")
        ));
    }
    s.push_str(&format!(
        "- date {}, seed {}, mode {}, {} Euler steps, samples: text {} (+ MultiModality {} × {}), trajectory {} per row, in-between {} per row, edits {} per section, style {}; one run (no replications); {:.0} s, RAYON_NUM_THREADS={}\n\n",
        r.date, o.seed, if o.quick { "--quick" } else { "full" }, o.steps, o.text, o.mm_texts, o.mm_gens, o.trajectory, o.inbetween, o.edit, o.style, r.seconds, r.threads
    ));
    for sec in &r.sections {
        s.push_str(&format!("## {}\n\n{}\n\n", sec.name, sec.protocol));
        s.push_str(&format!("| method | n | {} | note |\n", sec.columns.join(" | ")));
        s.push_str(&format!("|---|---|{}---|\n", "---|".repeat(sec.columns.len())));
        for row in &sec.rows {
            let cells: Vec<String> = sec.columns.iter().map(|k| cell(row.metrics.get(k).copied())).collect();
            s.push_str(&format!(
                "| {} | {} | {} | {} |\n",
                row.method,
                row.samples,
                cells.join(" | "),
                row.note.clone().unwrap_or_default()
            ));
        }
        s.push('\n');
    }
    s.push_str("## Sampling time per sample\n\nWall time of the Euler loop (all steps and guidance passes) per sample, batch 1, on this machine's CPU; excludes text encoding, joint recovery and the evaluator.\n\n| task | s / sample |\n|---|---|\n");
    for (k, v) in &r.aits {
        s.push_str(&format!("| {k} | {v:.3} |\n"));
    }
    s.push_str("\n## Floors (issues 6 and 14)\n\n| check | result | figures |\n|---|---|---|\n");
    for f in &r.floor {
        s.push_str(&format!("| {} | {} | {} |\n", f.check, if f.pass { "pass" } else { "FAIL" }, f.detail));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(utc_date(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_date(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_date(1_797_150_896), "2026-12-13T08:34:56Z");
    }

    #[test]
    fn floor_checks_read_the_table() {
        let r = |method: &str, kv: &[(&str, f64)]| {
            row(method, 32, kv.iter().map(|(k, v)| (k.to_string(), *v)).collect(), None)
        };
        let text = Section {
            name: "Text generation".into(),
            task: "text".into(),
            protocol: String::new(),
            columns: vec![],
            rows: vec![
                r("ground truth", &[("R@3", 0.9)]),
                r("nearest-neighbour retrieval", &[("FID", 1.0), ("Diversity", 5.0), ("MultiModality", 0.0)]),
                r("model", &[("FID", 2.0), ("Diversity", 6.0), ("MultiModality", 1.0), ("R@3", 0.85)]),
            ],
        };
        let f = floor_checks(std::slice::from_ref(&text));
        assert!(f[0].pass, "second clause: {}", f[0].detail);
        let mut worse = text;
        worse.rows[2].metrics.insert("R@3".into(), 0.5);
        assert!(!floor_checks(&[worse])[0].pass);
        let traj = Section {
            name: "Trajectory generation (pelvis)".into(),
            task: String::new(),
            protocol: String::new(),
            columns: vec![],
            rows: vec![
                r("ground truth", &[("foot skating", 0.1)]),
                r("model", &[("error", 0.04), ("foot skating", 0.2)]),
            ],
        };
        assert!(!floor_checks(&[traj])[0].pass, "skating 0.2 > 0.1 + 0.05");
        // Issue 14's gait floors: a walk that steps and holds its toes passes, a glide fails.
        let paths = |toe: f64, steps: f64| Section {
            name: "Sketched paths".into(),
            task: String::new(),
            protocol: String::new(),
            columns: vec![],
            rows: vec![
                r("root warp, walking paths", &[("planted toe m/s", toe), ("steps /foot/s", steps)]),
                r("text alone + foot lock", &[("planted toe m/s", 0.1), ("steps /foot/s", 1.2)]),
                r("model alone", &[("pelvis error", 0.5)]),
            ],
        };
        let f = floor_checks(&[paths(0.03, 1.7)]);
        assert_eq!(f.iter().map(|c| c.pass).collect::<Vec<_>>(), [true, true, false], "{f:?}");
        assert!(!floor_checks(&[paths(0.03, 0.2)])[0].pass, "a figure that does not step");
        assert!(!floor_checks(&[paths(0.2, 1.7)])[0].pass, "a figure whose toes slide");
    }
}
