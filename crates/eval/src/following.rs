//! What a user sees: does the model do what it is asked?
//!
//! Three sections of the results table, each with a ground-truth or real-clip reference row:
//! - **Text following per content**: every content of the vocabulary asked for in the training
//!   templates' own words ([`data::captions::compose_captions`]) and in held-out paraphrases
//!   ([`CONTENT_PARAPHRASES`], which no training caption uses: a test checks it), classified by
//!   the evaluator's content classifier; per-content accuracy, its mean with a bootstrap 95 %
//!   interval, and its minimum.
//! - **Text following per style**: "a {style} person walks" in the templates' words and in
//!   paraphrases, through the style classifier.
//! - **Sketched paths**: pelvis paths as the page gives them (a point every 4th frame, height at
//!   the mean pelvis height, only x and z meant), for the model alone and with hint projection
//!   and foot locking: the pelvis error on the floor, the planted-toe speed, steps (contact runs
//!   per foot per second) and foot skating; a real-walk reference row.

use std::collections::BTreeMap;

use data::captions::{compose_captions, CONTENTS, STYLES};
use data::task::Task;
use generation::{HintPoint, Request};
use motion::features::FeatureRow;
use motion::{Pose, FPS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use text::table::TextTable;

use crate::bench::{Row, Section};
use crate::{EvalError, Result};

/// Held-out paraphrases, four per content in [`CONTENTS`] order: how a user might ask, in words
/// no training caption uses.
pub const CONTENT_PARAPHRASES: [[&str; 4]; 25] = [
    [
        "someone strolls straight ahead",
        "a man goes for a walk",
        "a woman walks at a steady pace",
        "a figure strolls forward",
    ],
    ["someone jogs straight ahead", "a man goes for a run", "a woman runs at a steady pace", "a figure runs along"],
    [
        "someone sprints as fast as they can",
        "a man bolts forward",
        "a woman races ahead at top speed",
        "a figure sprints off",
    ],
    [
        "someone backs away step by step",
        "a man retreats walking backward",
        "a woman moves backward on foot",
        "a figure steps back several times",
    ],
    [
        "someone strolls off to their left",
        "a man heads left on foot",
        "a woman walks sideways to the left",
        "a figure walks leftward",
    ],
    [
        "someone strolls off to their right",
        "a man heads right on foot",
        "a woman walks sideways to the right",
        "a figure walks rightward",
    ],
    [
        "someone bends at the waist in a bow",
        "a man bows politely",
        "a woman takes a deep bow",
        "a figure leans forward in a respectful bow",
    ],
    [
        "someone waves farewell to a friend",
        "a man waves to say goodbye",
        "a woman waves as she says goodbye",
        "a figure lifts a hand to wave goodbye",
    ],
    [
        "someone points out the way with an arm",
        "a man gestures where to go",
        "a woman directs someone with her hand",
        "a figure shows the direction with an open hand",
    ],
    [
        "someone waves bye bye over and over",
        "a man waves bye bye quickly",
        "a woman keeps waving bye bye",
        "a figure waves bye bye several times",
    ],
    [
        "someone answers when their name is called",
        "a man reacts to a call",
        "a woman turns to reply to someone",
        "a figure acknowledges someone with a gesture",
    ],
    [
        "someone beckons a friend to come closer",
        "a man waves someone over to him",
        "a woman calls a person over with her hand",
        "a figure motions someone to come here",
    ],
    [
        "someone throws a jab with a fist",
        "a man hits forward with his fist",
        "a woman punches the air",
        "a figure delivers a punch",
    ],
    [
        "someone delivers a kick with one leg",
        "a man kicks forward with his foot",
        "a woman swings her leg up in a kick",
        "a figure kicks the air",
    ],
    [
        "someone cuts the air with a blade",
        "a man swings a sword down",
        "a woman attacks with a sword",
        "a figure slashes with a blade",
    ],
    [
        "someone dances for a long time",
        "a man performs a long dance routine",
        "a woman dances on and on",
        "a figure keeps dancing",
    ],
    [
        "someone dances briefly",
        "a man does a quick dance",
        "a woman performs a short dance routine",
        "a figure dances for a moment",
    ],
    [
        "someone walks and then turns to the left",
        "a man walks and veers left",
        "a woman walks forward and turns left",
        "a figure walks and makes a left turn",
    ],
    [
        "someone walks and then turns to the right",
        "a man walks and veers right",
        "a woman walks forward and turns right",
        "a figure walks and makes a right turn",
    ],
    [
        "someone waves both arms in the air",
        "a man waves with two hands",
        "a woman waves hello with both hands",
        "a figure waves both hands over the head",
    ],
    [
        "someone waves hello with their left hand",
        "a man waves his left hand",
        "a woman greets by waving her left hand",
        "a figure waves the left arm",
    ],
    [
        "someone waves hello with their right hand",
        "a man waves his right hand",
        "a woman greets by waving her right hand",
        "a figure waves the right arm",
    ],
    [
        "someone lifts both arms overhead",
        "a man puts both hands up",
        "a woman raises her arms up high",
        "a figure holds both hands up",
    ],
    [
        "someone lifts their left arm overhead",
        "a man puts his left hand up",
        "a woman raises her left arm up high",
        "a figure holds the left hand up",
    ],
    [
        "someone lifts their right arm overhead",
        "a man puts his right hand up",
        "a woman raises her right arm up high",
        "a figure holds the right hand up",
    ],
];

/// Held-out paraphrases of a walk in each style, four per style in [`STYLES`] order.
pub const STYLE_PARAPHRASES: [[&str; 4]; 16] = [
    [
        "someone walks in an everyday manner",
        "a man walks the usual way",
        "a woman strolls along plainly",
        "a figure walks casually",
    ],
    [
        "someone walks along cheerfully",
        "a man walks with a big smile in his step",
        "a woman strolls in a joyful mood",
        "a glad figure walks",
    ],
    [
        "someone walks along unhappily",
        "a man walks with his head down in sorrow",
        "a woman strolls in a gloomy mood",
        "a sorrowful figure walks",
    ],
    [
        "someone stomps along furiously",
        "a man walks in a rage",
        "a woman strolls in an irritated mood",
        "a furious figure walks",
    ],
    [
        "someone walks with the chest puffed out",
        "a man walks full of pride",
        "a woman strolls in a haughty manner",
        "a proud figure struts",
    ],
    [
        "someone walks hesitantly",
        "a man walks shyly with his shoulders hunched",
        "a woman strolls without any confidence",
        "a timid figure walks",
    ],
    [
        "someone walks in a macho way",
        "a man walks with a manly swagger",
        "a woman strolls in a masculine manner",
        "a masculine figure walks",
    ],
    [
        "someone walks in a ladylike way",
        "a man walks in a feminine manner",
        "a woman strolls gracefully",
        "a feminine figure walks",
    ],
    [
        "someone walks like a little kid",
        "a man walks in a childlike way",
        "a woman strolls like a young child",
        "a childish figure walks",
    ],
    [
        "someone walks like a very old person",
        "a man walks like an aged grandfather",
        "a woman strolls slowly with age",
        "an old figure walks",
    ],
    [
        "someone drags themselves along wearily",
        "a man walks completely worn out",
        "a woman strolls as if drained of energy",
        "a tired figure walks",
    ],
    [
        "someone walks along full of energy",
        "a man walks briskly and lively",
        "a woman strolls in a very energetic way",
        "an energetic figure walks",
    ],
    [
        "someone walks as if on a theatre stage",
        "a man walks in a showy musical manner",
        "a woman strolls theatrically",
        "a theatrical figure walks",
    ],
    [
        "someone walks with huge heavy steps",
        "a man walks like an enormous giant",
        "a woman strolls with lumbering strides",
        "a giant figure walks",
    ],
    [
        "someone walks like a street punk",
        "a man walks with a thuggish swagger",
        "a woman strolls like a gangster",
        "a thug-like figure walks",
    ],
    [
        "someone walks in a young fresh way",
        "a man walks youthfully",
        "a woman strolls with a youthful bounce",
        "a youthful figure walks",
    ],
];

/// Every prompt these sections encode (templates and paraphrases), for the text table.
pub fn prompts() -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for (c, paraphrases) in CONTENT_PARAPHRASES.iter().enumerate().take(CONTENTS.len()) {
        out.extend(compose_captions(c, 0));
        out.extend(paraphrases.iter().map(|s| s.to_string()));
    }
    for (s, paraphrases) in STYLE_PARAPHRASES.iter().enumerate().take(STYLES.len()) {
        out.extend(compose_captions(0, s));
        out.extend(paraphrases.iter().map(|p| p.to_string()));
    }
    out.extend(PATH_TEXTS.iter().map(|s| s.to_string()));
    out.sort();
    out.dedup();
    out
}

/// Texts of the sketched-path rows.
pub const PATH_TEXTS: [&str; 2] = ["a person walks", "a person runs"];

/// Mean of per-label accuracies and its bootstrap 95 % interval: labels are kept, the samples
/// within each label are resampled with replacement (`draws` times).
pub fn mean_accuracy_interval(hits: &[Vec<bool>], draws: usize, rng: &mut ChaCha8Rng) -> (f64, f64, f64) {
    let labels: Vec<&Vec<bool>> = hits.iter().filter(|h| !h.is_empty()).collect();
    if labels.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let acc = |h: &[bool]| h.iter().filter(|&&b| b).count() as f64 / h.len() as f64;
    let mean = labels.iter().map(|h| acc(h)).sum::<f64>() / labels.len() as f64;
    let means: Vec<f64> = (0..draws)
        .map(|_| {
            labels
                .iter()
                .map(|h| (0..h.len()).filter(|_| h[rng.random_range(0..h.len())]).count() as f64 / h.len() as f64)
                .sum::<f64>()
                / labels.len() as f64
        })
        .collect();
    let (lo, hi) = percentile_interval(means);
    (mean, lo, hi)
}

/// Percentiles 2.5 and 97.5 of bootstrap means (NaN for none).
fn percentile_interval(mut means: Vec<f64>) -> (f64, f64) {
    if means.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    means.sort_by(f64::total_cmp);
    let q = |p: f64| means[((p * (means.len() - 1) as f64).round() as usize).min(means.len() - 1)];
    (q(0.025), q(0.975))
}

/// What a following section needs from the benchmark run.
pub(crate) struct Following<'a> {
    pub texts: &'a dyn TextTable,
    /// Generations per label and prompt set.
    pub per_label: usize,
    /// Seeds per sketched path and text.
    pub path_seeds: usize,
    pub frames: usize,
    pub steps: usize,
    pub seed: u64,
    /// λ_C of the text generations (`None`: the task's default, `data::Task::default_cfg`).
    pub text_guidance: Option<f64>,
    /// λ_C of the sketched paths' generations (`None`: the task's default, `data::Task::default_cfg`).
    pub hint_guidance: Option<f64>,
}

impl Following<'_> {
    fn tokens(&self, s: &str) -> Result<(Vec<f32>, usize)> {
        self.texts.tokens(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
    }

    /// The guidance of the text generations, in words for a protocol line.
    fn guidance_words(&self) -> String {
        match self.text_guidance {
            Some(g) => format!("text guidance λ_C {g}"),
            None => "default guidance".into(),
        }
    }
}

fn pct(x: f64) -> f64 {
    100.0 * x
}

fn acc(h: &[bool]) -> Option<f64> {
    (!h.is_empty()).then(|| h.iter().filter(|&&b| b).count() as f64 / h.len() as f64)
}

/// Summary and per-label sections of one classifier-scored following protocol.
struct LabelRun {
    name: &'static str,
    labels: Vec<String>,
    /// Takes per label in the data (the content rows' "takes" column).
    takes: Option<Vec<usize>>,
    real: Vec<Vec<bool>>,
    templates: Vec<Vec<bool>>,
    paraphrases: Vec<Vec<bool>>,
}

impl LabelRun {
    fn sections(&self, rng: &mut ChaCha8Rng, protocol: String) -> Vec<Section> {
        let common =
            |idx: &dyn Fn(usize) -> bool| -> Vec<usize> { (0..self.labels.len()).filter(|&i| idx(i)).collect() };
        let all = common(&|_| true);
        let frequent = self.takes.as_ref().map(|t| common(&|i| t[i] >= 15));
        let rare = self.takes.as_ref().map(|t| common(&|i| t[i] <= 2));
        let summary = |hits: &[Vec<bool>], rng: &mut ChaCha8Rng| -> BTreeMap<String, f64> {
            let mut m = BTreeMap::new();
            let pick = |ix: &[usize]| -> Vec<Vec<bool>> { ix.iter().map(|&i| hits[i].clone()).collect() };
            let put = |m: &mut BTreeMap<String, f64>, k: &str, v: f64| {
                if v.is_finite() {
                    m.insert(k.to_string(), v);
                }
            };
            let (mean, lo, hi) = mean_accuracy_interval(&pick(&all), 1000, rng);
            put(&mut m, "mean %", pct(mean));
            put(&mut m, "95% lo", pct(lo));
            put(&mut m, "95% hi", pct(hi));
            put(&mut m, "min %", pct(all.iter().filter_map(|&i| acc(&hits[i])).fold(f64::INFINITY, f64::min)));
            if let Some(f) = &frequent {
                let (mean, lo, hi) = mean_accuracy_interval(&pick(f), 1000, rng);
                put(&mut m, "≥15 takes mean %", pct(mean));
                put(&mut m, "≥15 lo", pct(lo));
                put(&mut m, "≥15 hi", pct(hi));
                put(
                    &mut m,
                    "≥15 takes min %",
                    pct(f.iter().filter_map(|&i| acc(&hits[i])).fold(f64::INFINITY, f64::min)),
                );
            }
            if let Some(r) = &rare {
                put(&mut m, "1-2 takes mean %", pct(mean_accuracy_interval(&pick(r), 1, rng).0));
            }
            m
        };
        let n = |h: &[Vec<bool>]| h.iter().map(Vec::len).sum::<usize>();
        let mut columns: Vec<String> = ["mean %", "95% lo", "95% hi", "min %"].map(String::from).to_vec();
        if self.takes.is_some() {
            columns.extend(
                ["≥15 takes mean %", "≥15 lo", "≥15 hi", "≥15 takes min %", "1-2 takes mean %"].map(String::from),
            );
        }
        let rows = vec![
            Row {
                method: "ground truth (test clips)".into(),
                samples: n(&self.real),
                metrics: summary(&self.real, rng),
                note: Some("labels without test clips are left out of this row".into()),
            },
            Row {
                method: "model, training templates".into(),
                samples: n(&self.templates),
                metrics: summary(&self.templates, rng),
                note: None,
            },
            Row {
                method: "model, held-out paraphrases".into(),
                samples: n(&self.paraphrases),
                metrics: summary(&self.paraphrases, rng),
                note: None,
            },
        ];
        let mut per = Vec::new();
        for (i, label) in self.labels.iter().enumerate() {
            let mut m = BTreeMap::new();
            if let Some(t) = &self.takes {
                m.insert("takes".to_string(), t[i] as f64);
            }
            for (k, h) in [
                ("real %", &self.real[i]),
                ("templates %", &self.templates[i]),
                ("paraphrases %", &self.paraphrases[i]),
            ] {
                if let Some(a) = acc(h) {
                    m.insert(k.to_string(), pct(a));
                }
            }
            per.push(Row {
                method: label.clone(),
                samples: self.templates[i].len() + self.paraphrases[i].len(),
                metrics: m,
                note: None,
            });
        }
        let mut per_cols: Vec<String> = Vec::new();
        if self.takes.is_some() {
            per_cols.push("takes".into());
        }
        per_cols.extend(["real %", "templates %", "paraphrases %"].map(String::from));
        vec![
            Section {
                name: format!("Text following: {}", self.name),
                task: "text".into(),
                protocol: protocol.clone(),
                columns,
                rows,
            },
            Section {
                name: format!("Text following per {}", self.name),
                task: "text".into(),
                protocol,
                columns: per_cols,
                rows: per,
            },
        ]
    }
}

/// A classifier of motions: one label index per motion.
type Classifier<'a> = dyn Fn(&[&[FeatureRow]]) -> Result<Vec<usize>> + 'a;
/// Per label, whether each of its generations (or clips) was recognised.
type Hits = Vec<Vec<bool>>;

/// Generates `per_label` motions per label and prompt set and scores them with `classify`.
fn label_hits(
    f: &Following,
    gen: &mut dyn FnMut(Task, &Request) -> Result<Vec<FeatureRow>>,
    prompts: &dyn Fn(usize, bool) -> Vec<String>,
    labels: usize,
    salt: u64,
    classify: &Classifier<'_>,
) -> Result<(Hits, Hits)> {
    let mut sets = Vec::with_capacity(2);
    for paraphrase in [false, true] {
        let mut hits = Vec::new();
        for label in 0..labels {
            let ps = prompts(label, paraphrase);
            let mut motions = Vec::new();
            for k in 0..f.per_label {
                let prompt = &ps[k % ps.len()];
                let seed = f
                    .seed
                    .wrapping_mul(7919)
                    .wrapping_add(salt * 1_000_000 + (label * 1000 + k) as u64 + if paraphrase { 500 } else { 0 });
                let req = Request {
                    text_tokens: Some(f.tokens(prompt)?),
                    frames: f.frames,
                    steps: f.steps,
                    seed,
                    guidance: f.text_guidance.map(|g| vec![g]),
                    ..Default::default()
                };
                motions.push(gen(Task::Text, &req)?);
            }
            let rows: Vec<&[FeatureRow]> = motions.iter().map(|m| m.as_slice()).collect();
            hits.push(classify(&rows)?.into_iter().map(|p| p == label).collect());
        }
        sets.push(hits);
    }
    let paraphrases = sets.pop().expect("two sets");
    Ok((sets.pop().expect("two sets"), paraphrases))
}

/// The ground-truth row's hits: every single test clip with a label, through the same classifier.
fn real_hits(
    set: &crate::EvalSet,
    labels: usize,
    label_of: impl Fn(&crate::EvalClip) -> Option<usize>,
    classify: &Classifier<'_>,
) -> Result<Hits> {
    let test: Vec<(&crate::EvalClip, usize)> = set
        .test
        .iter()
        .filter(|c| c.single)
        .filter_map(|c| Some((c, label_of(c)?)))
        .filter(|(_, l)| *l < labels)
        .collect();
    let rows: Vec<&[FeatureRow]> = test.iter().map(|(c, _)| c.features.as_slice()).collect();
    let mut real = vec![Vec::new(); labels];
    for ((_, want), p) in test.iter().zip(classify(&rows)?) {
        real[*want].push(p == *want);
    }
    Ok(real)
}

/// Text following per content: the content classifier on generations from each content's
/// templates and paraphrases, and on the test clips.
pub(crate) fn content_sections(
    f: &Following,
    set: &crate::EvalSet,
    ev: &crate::Evaluator,
    gen: &mut dyn FnMut(Task, &Request) -> Result<Vec<FeatureRow>>,
) -> Result<Vec<Section>> {
    let n = CONTENTS.len();
    let prompts = |c: usize, para: bool| -> Vec<String> {
        if para {
            CONTENT_PARAPHRASES[c].iter().map(|s| s.to_string()).collect()
        } else {
            compose_captions(c, 0)
        }
    };
    let classify = |rows: &[&[FeatureRow]]| ev.classify_content(rows);
    let (templates, paraphrases) = label_hits(f, gen, &prompts, n, 11, &classify)?;
    let real = real_hits(set, n, |c| c.content, &classify)?;
    let run = LabelRun {
        name: "content",
        labels: CONTENTS.iter().map(|c| c.name.to_string()).collect(),
        takes: Some(set.takes_by_content.clone()),
        real,
        templates,
        paraphrases,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(f.seed ^ 0xC0_4E47);
    Ok(run.sections(
        &mut rng,
        format!(
            "{} generations per content and prompt set ({} frames, {} Euler steps, {}), classified by the evaluator's content classifier; templates: the normal-style training captions of the content; paraphrases: 4 held-out phrasings per content (eval::following); mean over contents with a bootstrap 95 % interval over samples; takes: distinct takes of the content in the data",
            f.per_label, f.frames, f.steps, f.guidance_words()
        ),
    ))
}

/// Text following per style: "a {style} person walks" (templates and paraphrases) through the
/// style classifier; ground truth: the test clips of each style.
pub(crate) fn style_sections(
    f: &Following,
    set: &crate::EvalSet,
    ev: &crate::Evaluator,
    gen: &mut dyn FnMut(Task, &Request) -> Result<Vec<FeatureRow>>,
) -> Result<Vec<Section>> {
    let n = STYLES.len();
    let prompts = |s: usize, para: bool| -> Vec<String> {
        if para {
            STYLE_PARAPHRASES[s].iter().map(|p| p.to_string()).collect()
        } else {
            compose_captions(0, s)
        }
    };
    let classify = |rows: &[&[FeatureRow]]| ev.classify_style(rows);
    let (templates, paraphrases) = label_hits(f, gen, &prompts, n, 12, &classify)?;
    let real = real_hits(set, n, |c| c.style, &classify)?;
    let run = LabelRun {
        name: "style",
        labels: STYLES.iter().map(|s| s.name.to_string()).collect(),
        takes: None,
        real,
        templates,
        paraphrases,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(f.seed ^ 0x57_7E);
    Ok(run.sections(
        &mut rng,
        format!(
            "{} generations per style and prompt set of a walk in that style ({} frames, {} Euler steps, {}), classified by the evaluator's style classifier; ground truth: every single test clip of the style, any content",
            f.per_label, f.frames, f.steps, f.guidance_words()
        ),
    ))
}

/// A content is followed well where at least this share of its generations (templates and
/// paraphrases together) is recognised, and poorly where at most [`POORLY`].
pub const WELL: f64 = 70.0;
pub const POORLY: f64 = 20.0;

/// What a report's per-content text following says the model follows, in a user's words (the
/// contents' gerunds, "walking forward"), for the page to show next to its text box. `None`
/// when the report has no per-content section.
pub fn text_following(sections: &[Section], command: &str) -> Option<generation::bundle::TextFollowing> {
    let s = sections.iter().find(|s| s.name == "Text following per content")?;
    let (mut well, mut poorly) = (Vec::new(), Vec::new());
    let mut n = 0;
    for r in &s.rows {
        let Some(c) = CONTENTS.iter().find(|c| c.name == r.method) else { continue };
        let rates: Vec<f64> =
            ["templates %", "paraphrases %"].iter().filter_map(|k| r.metrics.get(*k).copied()).collect();
        if rates.is_empty() {
            continue;
        }
        n = n.max(r.samples);
        let rate = rates.iter().sum::<f64>() / rates.len() as f64;
        let list = if rate >= WELL {
            &mut well
        } else if rate <= POORLY {
            &mut poorly
        } else {
            continue;
        };
        // Two labels can share words (the long and the short dance are both "dancing").
        if !list.iter().any(|g| g == c.gerund) {
            list.push(c.gerund.to_string());
        }
    }
    Some(generation::bundle::TextFollowing {
        well,
        poorly,
        measured: format!(
            "{command}: {n} generations per content (training captions and held-out phrasings), recognised by the evaluator's content classifier in at least {WELL} % (well) or at most {POORLY} % (poorly) of them"
        ),
    })
}

// ---------------------------------------------------------------------------------------------
// Sketched paths

/// A toe is planted below this height (m), as in the foot-skating metric and foot locking.
pub const PLANTED: f32 = 0.05;
/// The toe joints (left, right).
const TOES: [usize; 2] = [10, 11];

/// Gait figures of one motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gait {
    /// Mean horizontal toe speed over the frames where that toe is below [`PLANTED`] (m/s);
    /// NaN when no toe is ever planted.
    pub planted_toe_speed: f64,
    /// Contact runs (maximal runs of planted frames, at least 2 frames long) per foot per second.
    pub steps_per_foot_s: f64,
}

/// Gait figures of `joints` at `fps`.
pub fn gait(joints: &[Pose], fps: f32) -> Gait {
    let n = joints.len();
    let (mut speed_sum, mut speed_n, mut runs) = (0.0f64, 0usize, 0usize);
    for &toe in &TOES {
        let mut run = 0usize;
        for t in 0..n {
            let planted = joints[t][toe][1] < PLANTED;
            if planted && t + 1 < n && joints[t + 1][toe][1] < PLANTED {
                let (a, b) = (joints[t][toe], joints[t + 1][toe]);
                speed_sum += (fps as f64) * (((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)) as f64).sqrt();
                speed_n += 1;
            }
            if planted {
                run += 1;
            } else {
                runs += (run >= 2) as usize;
                run = 0;
            }
        }
        runs += (run >= 2) as usize;
    }
    let seconds = (n.max(1) as f64) / fps as f64;
    Gait {
        planted_toe_speed: if speed_n == 0 { f64::NAN } else { speed_sum / speed_n as f64 },
        steps_per_foot_s: runs as f64 / 2.0 / seconds,
    }
}

/// One synthetic pelvis path: floor positions (x, z) per frame, metres, in the model's canonical
/// frame (the figure starts at the origin facing +z).
pub struct SketchPath {
    pub name: String,
    /// The text the path is asked with ("a person walks" / "a person runs").
    pub text: &'static str,
    pub points: Vec<[f32; 2]>,
}

/// The protocol's paths over `frames` frames at 20 fps: straight lines at 0.8, 1.4 and 2.5 m/s,
/// arcs of radius 1.5 and 3 m and an S-curve at 1.2 m/s, and a line that stops halfway.
pub fn sketch_paths(frames: usize) -> Vec<SketchPath> {
    let dt = 1.0 / FPS;
    let along = |speed: f32, shape: &dyn Fn(f32) -> [f32; 2]| -> Vec<[f32; 2]> {
        (0..frames).map(|t| shape(speed * t as f32 * dt)).collect()
    };
    let line = |s: f32| [0.0, s];
    let arc = |r: f32| move |s: f32| [r - r * (s / r).cos(), r * (s / r).sin()];
    let s_curve = |s: f32| [0.6 * (s * std::f32::consts::PI / 3.6).sin(), s];
    let half = frames / 2;
    let stop: Vec<[f32; 2]> = (0..frames).map(|t| [0.0, 1.2 * t.min(half) as f32 * dt]).collect();
    vec![
        SketchPath { name: "line 0.8 m/s".into(), text: PATH_TEXTS[0], points: along(0.8, &line) },
        SketchPath { name: "line 1.4 m/s".into(), text: PATH_TEXTS[0], points: along(1.4, &line) },
        SketchPath { name: "line 2.5 m/s".into(), text: PATH_TEXTS[1], points: along(2.5, &line) },
        SketchPath { name: "arc r 1.5 m".into(), text: PATH_TEXTS[0], points: along(1.2, &arc(1.5)) },
        SketchPath { name: "arc r 3 m".into(), text: PATH_TEXTS[0], points: along(1.2, &arc(3.0)) },
        SketchPath { name: "S-curve".into(), text: PATH_TEXTS[0], points: along(1.2, &s_curve) },
        SketchPath { name: "stops halfway".into(), text: PATH_TEXTS[0], points: stop },
    ]
}

/// Mean horizontal distance of the pelvis to the path's points on the hinted frames.
fn pelvis_floor_error(joints: &[Pose], path: &[[f32; 2]], every: usize) -> f64 {
    let mut s = 0.0;
    let mut n = 0;
    for t in (0..path.len().min(joints.len())).step_by(every) {
        let p = joints[t][0];
        s += (((p[0] - path[t][0]).powi(2) + (p[2] - path[t][1]).powi(2)) as f64).sqrt();
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Figures of a set of motions against their paths.
fn path_figures(motions: &[(Vec<Pose>, usize)], paths: &[SketchPath], every: usize) -> BTreeMap<String, f64> {
    let mut m = BTreeMap::new();
    let mean = |v: Vec<f64>| {
        let v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let put = |m: &mut BTreeMap<String, f64>, k: &str, v: f64| {
        if v.is_finite() {
            m.insert(k.to_string(), v);
        }
    };
    let gaits: Vec<Gait> = motions.iter().map(|(j, _)| gait(j, FPS)).collect();
    let pelvis: Vec<f64> = motions
        .iter()
        .map(|(j, p)| pelvis_floor_error(j, &paths[*p].points, every))
        .filter(|x| x.is_finite())
        .collect();
    put(&mut m, "pelvis error", mean(pelvis.clone()));
    let (lo, hi) = bootstrap_mean_interval(&pelvis, 1000);
    put(&mut m, "pelvis 95% lo", lo);
    put(&mut m, "pelvis 95% hi", hi);
    let toe: Vec<f64> = gaits.iter().map(|g| g.planted_toe_speed).filter(|x| x.is_finite()).collect();
    put(&mut m, "planted toe m/s", mean(toe.clone()));
    let (lo, hi) = bootstrap_mean_interval(&toe, 1000);
    put(&mut m, "toe 95% lo", lo);
    put(&mut m, "toe 95% hi", hi);
    put(&mut m, "steps /foot/s", mean(gaits.iter().map(|g| g.steps_per_foot_s).collect()));
    put(
        &mut m,
        "foot skating",
        mean(motions.iter().map(|(j, _)| crate::metrics::foot_skating_ratio(j, FPS)).collect()),
    );
    m
}

/// Path figures of motions made without a path: the pelvis error and its interval are no
/// figures of theirs.
fn without_pelvis(mut m: BTreeMap<String, f64>) -> BTreeMap<String, f64> {
    for k in ["pelvis error", "pelvis 95% lo", "pelvis 95% hi"] {
        m.remove(k);
    }
    m
}

/// The 95 % bootstrap interval (percentiles 2.5 and 97.5 of `draws` resampled means, a fixed
/// seed) of the mean of `v`; NaN for no values.
fn bootstrap_mean_interval(v: &[f64], draws: usize) -> (f64, f64) {
    bootstrap_ratio_interval(v, &vec![1.0; v.len()], draws)
}

/// The 95 % bootstrap interval of the pooled ratio `Σ num / Σ den` over samples (sample `i`
/// contributes `num[i]` over `den[i]`, e.g. its summed error over its hinted points), samples
/// resampled with replacement `draws` times with a fixed seed; NaN for no samples.
pub(crate) fn bootstrap_ratio_interval(num: &[f64], den: &[f64], draws: usize) -> (f64, f64) {
    let n = num.len().min(den.len());
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x70E5);
    percentile_interval(
        (0..draws.max(1))
            .map(|_| {
                let (a, b) =
                    (0..n).map(|_| rng.random_range(0..n)).fold((0.0, 0.0), |(a, b), i| (a + num[i], b + den[i]));
                a / b
            })
            .collect(),
    )
}

/// The columns of the sketched-path section.
pub const PATH_COLUMNS: [&str; 8] = [
    "pelvis error",
    "pelvis 95% lo",
    "pelvis 95% hi",
    "planted toe m/s",
    "toe 95% lo",
    "toe 95% hi",
    "steps /foot/s",
    "foot skating",
];

/// Sketched paths: every path with its text and without text, `path_seeds` seeds each, for the
/// model alone and with hint projection + foot lock; per-path rows for the defaults; a real-walk
/// reference row (test walks of normal style, their own first `frames` frames).
pub(crate) fn path_section(
    f: &Following,
    set: &crate::EvalSet,
    pelvis_height: f32,
    gen: &mut dyn FnMut(Task, &Request) -> Result<Vec<FeatureRow>>,
    lock: &dyn Fn(&mut Vec<FeatureRow>, &Request) -> Result<()>,
) -> Result<Section> {
    const EVERY: usize = 4;
    let paths = sketch_paths(f.frames);
    let mut alone: Vec<(Vec<Pose>, usize)> = Vec::new();
    let mut defaults: Vec<(Vec<Pose>, usize)> = Vec::new();
    let mut per_path: Vec<Vec<(Vec<Pose>, usize)>> = vec![Vec::new(); paths.len()];
    let mut walking_defaults: Vec<(Vec<Pose>, usize)> = Vec::new();
    for (p, path) in paths.iter().enumerate() {
        let points: Vec<HintPoint> = (0..f.frames)
            .step_by(EVERY)
            .map(|t| HintPoint::at(t, 0, [path.points[t][0], pelvis_height, path.points[t][1]]))
            .collect();
        for with_text in [true, false] {
            for s in 0..f.path_seeds {
                let seed = f.seed.wrapping_mul(104_729).wrapping_add((p * 100 + s * 2 + with_text as usize) as u64);
                let (task, text_tokens) = if with_text {
                    (Task::TextTrajectory, Some(f.tokens(path.text)?))
                } else {
                    (Task::Trajectory, None)
                };
                let mut req = Request {
                    text_tokens,
                    hint_points: Some(points.clone()),
                    frames: f.frames,
                    steps: f.steps,
                    seed,
                    guidance: f.hint_guidance.map(|g| vec![g]),
                    ..Default::default()
                };
                let rows = gen(task, &req)?;
                alone.push((crate::bench::joints_of(&rows), p));
                req.hint_projection = true;
                let mut rows = gen(task, &req)?;
                lock(&mut rows, &req)?;
                let j = crate::bench::joints_locked(&rows, &req.joint_targets(), &[]);
                if !path.name.starts_with("line 2.5") {
                    walking_defaults.push((j.clone(), p));
                }
                per_path[p].push((j.clone(), p));
                defaults.push((j, p));
            }
        }
    }
    // The baseline that needs no learning: a walk from the path's text, its root warped onto the
    // path (motion::pathwarp), feet locked.
    let mut warped: Vec<(Vec<Pose>, usize)> = Vec::new();
    let mut warped_walking: Vec<(Vec<Pose>, usize)> = Vec::new();
    // The same walks and runs as the text made them (no path): the text's own gait.
    let mut text_raw: Vec<(Vec<Pose>, usize)> = Vec::new();
    let mut text_locked: Vec<(Vec<Pose>, usize)> = Vec::new();
    let mut glide = 0usize;
    let mut repeated = 0usize;
    for (p, path) in paths.iter().enumerate() {
        for s in 0..f.path_seeds {
            let seed = f.seed.wrapping_mul(104_729).wrapping_add((p * 100 + s * 2 + 1) as u64);
            let req = Request {
                text_tokens: Some(f.tokens(path.text)?),
                frames: f.frames,
                steps: f.steps,
                seed,
                ..Default::default()
            };
            let rows = gen(Task::Text, &req)?;
            text_raw.push((crate::bench::joints_of(&rows), p));
            let mut own = rows.clone();
            lock(&mut own, &req)?;
            text_locked.push((crate::bench::joints_locked(&own, &[], &[]), p));
            let w = motion::pathwarp::warp_onto_path(&rows, &path.points)
                .map_err(|e| EvalError::Data(format!("path warp of {}: {e}", path.name)))?;
            glide += w.glide_frames;
            repeated += w.cycle.map_or(0, |c| c.repeated_frames);
            let mut rows = w.rows;
            lock(&mut rows, &req)?;
            let j = crate::bench::joints_locked(&rows, &[], &[]);
            if !path.name.starts_with("line 2.5") {
                warped_walking.push((j.clone(), p));
            }
            warped.push((j, p));
        }
    }
    let mut rows = Vec::new();
    // Real walks: test clips of content walk, normal style, cut to the protocol's length.
    let walk = data::captions::content_index("walk");
    let real: Vec<(Vec<Pose>, usize)> = set
        .test
        .iter()
        .filter(|c| c.single && c.content == walk && c.style == Some(0) && c.joints.len() >= f.frames / 2)
        .map(|c| (c.joints[..c.joints.len().min(f.frames)].to_vec(), 0))
        .collect();
    let real_m = without_pelvis(path_figures(&real, &paths, EVERY));
    rows.push(Row {
        method: "real walks (test clips, normal style)".into(),
        samples: real.len(),
        metrics: real_m,
        note: Some("no path: the gait reference".into()),
    });
    rows.push(Row {
        method: "model alone".into(),
        samples: alone.len(),
        metrics: path_figures(&alone, &paths, EVERY),
        note: Some("the hint only conditions the model".into()),
    });
    rows.push(Row {
        method: "model + hint projection + foot lock".into(),
        samples: defaults.len(),
        metrics: path_figures(&defaults, &paths, EVERY),
        note: Some("`--path-mode model` (the paper's model with the defaults' projection and foot lock)".into()),
    });
    rows.push(Row {
        method: "model + projection, walking paths (0.8-1.4 m/s, arcs, S, stop)".into(),
        samples: walking_defaults.len(),
        metrics: path_figures(&walking_defaults, &paths, EVERY),
        note: None,
    });
    rows.push(Row {
        method: "text + root warp + foot lock".into(),
        samples: warped.len(),
        metrics: path_figures(&warped, &paths, EVERY),
        note: Some(format!("the baseline without learning: a walk (or run) from the path's text, its root carried along the path by arc length (motion::pathwarp), its last gait cycle repeated where the path is longer than the walk ({repeated} frames); {glide} frames where the path outran a walk without a repeatable cycle; what the CLI and the studio do for a pelvis path with a text (`--path-mode auto`, the default)")),
    });
    rows.push(Row {
        method: "root warp, walking paths".into(),
        samples: warped_walking.len(),
        metrics: path_figures(&warped_walking, &paths, EVERY),
        note: None,
    });
    let own = |motions: &[(Vec<Pose>, usize)]| without_pelvis(path_figures(motions, &paths, EVERY));
    rows.push(Row {
        method: "text alone (the warp's walks and runs)".into(),
        samples: text_raw.len(),
        metrics: own(&text_raw),
        note: Some("the paths' texts without a path, as the model made them".into()),
    });
    rows.push(Row {
        method: "text alone + foot lock".into(),
        samples: text_locked.len(),
        metrics: own(&text_locked),
        note: Some("the same motions with the defaults' foot lock: what `generate --task text` gives".into()),
    });
    for (p, path) in paths.iter().enumerate() {
        rows.push(Row {
            method: format!("model + projection: {}", path.name),
            samples: per_path[p].len(),
            metrics: path_figures(&per_path[p], &paths, EVERY),
            note: Some(format!("text \"{}\" and none", path.text)),
        });
    }
    Ok(Section {
        name: "Sketched paths".into(),
        task: "trajectory".into(),
        protocol: format!(
            "synthetic pelvis paths as the page gives them (a point every {EVERY}th frame, height the mean pelvis height, {} frames), each with its text (trajectory with text) and without (trajectory), {} seeds each; pelvis error: horizontal, on the hinted frames; planted toe: mean horizontal toe speed while the toe is below 5 cm; steps: contact runs per foot per second{}",
            f.frames,
            f.path_seeds,
            f.hint_guidance.map_or(String::new(), |g| format!("; hint guidance λ_C {g}"))
        ),
        columns: PATH_COLUMNS.map(String::from).to_vec(),
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paraphrases_are_not_training_captions() {
        let mut training: Vec<String> = Vec::new();
        for c in 0..CONTENTS.len() {
            for s in 0..STYLES.len() {
                training.extend(compose_captions(c, s));
            }
        }
        for p in CONTENT_PARAPHRASES.iter().flatten().chain(STYLE_PARAPHRASES.iter().flatten()) {
            assert!(!training.iter().any(|t| t == p), "paraphrase {p:?} is a training caption");
        }
        assert_eq!(prompts().len(), prompts().iter().collect::<std::collections::HashSet<_>>().len());
    }

    #[test]
    fn bootstrap_interval_brackets_the_mean_and_shrinks_with_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let few: Vec<Vec<bool>> = (0..5).map(|i| (0..4).map(|k| (i + k) % 2 == 0).collect()).collect();
        let many: Vec<Vec<bool>> = (0..5).map(|i| (0..400).map(|k| (i + k) % 2 == 0).collect()).collect();
        let (m1, lo1, hi1) = mean_accuracy_interval(&few, 2000, &mut rng);
        let (m2, lo2, hi2) = mean_accuracy_interval(&many, 2000, &mut rng);
        assert!((m1 - 0.5).abs() < 1e-9 && (m2 - 0.5).abs() < 1e-9);
        assert!(lo1 <= m1 && m1 <= hi1 && lo2 <= m2 && m2 <= hi2);
        assert!(hi2 - lo2 < (hi1 - lo1) / 3.0, "{lo1}..{hi1} vs {lo2}..{hi2}");
        let all_hit = vec![vec![true; 8]; 3];
        assert_eq!(mean_accuracy_interval(&all_hit, 100, &mut rng), (1.0, 1.0, 1.0));
    }

    #[test]
    fn ratio_interval_pools_points_and_brackets_the_pooled_error() {
        // Sample errors summed over their points: 0.1 m on 100 points, 1.0 m on 1 point, ten each.
        let sums: Vec<f64> = (0..20).map(|i| if i % 2 == 0 { 10.0 } else { 1.0 }).collect();
        let points: Vec<f64> = (0..20).map(|i| if i % 2 == 0 { 100.0 } else { 1.0 }).collect();
        let pooled = 110.0 / 1010.0;
        let (lo, hi) = bootstrap_ratio_interval(&sums, &points, 2000);
        assert!(lo <= pooled && pooled <= hi, "{lo}..{hi} around {pooled}");
        // The mean of per-sample errors (0.55) lies far outside: points weigh, not samples.
        assert!(hi < 0.55, "{hi}");
        assert!(bootstrap_ratio_interval(&[], &[], 100).0.is_nan());
        assert_eq!(bootstrap_ratio_interval(&[2.0, 4.0], &[4.0, 8.0], 100), (0.5, 0.5));
    }

    /// A synthetic walk: each toe alternates 10 planted frames and 10 swing frames.
    fn stepping(slide: f32) -> Vec<Pose> {
        (0..120)
            .map(|t| {
                let mut p: Pose = [[0.0, 1.0, 0.0]; motion::NUM_JOINTS];
                for (k, &toe) in TOES.iter().enumerate() {
                    let phase = (t + 10 * k) % 20;
                    let planted = phase < 10;
                    p[toe] = [0.0, if planted { 0.02 } else { 0.15 }, slide * t as f32 / FPS];
                }
                p
            })
            .collect()
    }

    #[test]
    fn gait_counts_steps_and_planted_speed() {
        let g = gait(&stepping(0.0), FPS);
        assert!(g.planted_toe_speed.abs() < 1e-9);
        // 6 s, each foot planted 6 times.
        assert!((g.steps_per_foot_s - 1.0).abs() < 0.1, "{g:?}");
        let s = gait(&stepping(1.2), FPS);
        assert!((s.planted_toe_speed - 1.2).abs() < 1e-3, "{s:?}");
        // Toes never planted: no speed, no steps.
        let air: Vec<Pose> = (0..40).map(|_| [[0.0, 0.5, 0.0]; motion::NUM_JOINTS]).collect();
        let a = gait(&air, FPS);
        assert!(a.planted_toe_speed.is_nan() && a.steps_per_foot_s == 0.0);
    }

    #[test]
    fn text_following_sorts_contents_by_their_rate() {
        let row = |label: &str, t: f64, p: f64| Row {
            method: label.into(),
            samples: 8,
            metrics: [("templates %".to_string(), t), ("paraphrases %".to_string(), p)].into_iter().collect(),
            note: None,
        };
        let s = Section {
            name: "Text following per content".into(),
            task: "text".into(),
            protocol: String::new(),
            columns: vec![],
            rows: vec![
                row("walk", 100.0, 75.0),
                row("kick", 0.0, 25.0),
                row("bow", 75.0, 25.0),
                row("nonsense", 0.0, 0.0),
            ],
        };
        let t = text_following(std::slice::from_ref(&s), "motionlab eval").unwrap();
        assert_eq!(t.well, ["walking forward"]);
        assert_eq!(t.poorly, ["kicking"]);
        assert!(t.measured.contains("8 generations per content"), "{}", t.measured);
        assert!(text_following(&[], "x").is_none());
    }

    #[test]
    fn the_gait_interval_brackets_its_mean() {
        let v: Vec<f64> = (0..40).map(|i| 0.02 * (i % 7) as f64).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let (lo, hi) = bootstrap_mean_interval(&v, 1000);
        assert!(lo < mean && mean < hi && hi - lo < 0.05, "{lo} {mean} {hi}");
        assert_eq!(bootstrap_mean_interval(&[0.3; 5], 100), (0.3, 0.3));
        assert!(bootstrap_mean_interval(&[], 100).0.is_nan());
    }

    #[test]
    fn sketch_paths_have_the_asked_speed() {
        for p in sketch_paths(120) {
            assert_eq!(p.points.len(), 120);
            let len: f32 =
                p.points.windows(2).map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt()).sum();
            let want = match p.name.as_str() {
                "line 0.8 m/s" => 0.8 * 119.0 / FPS,
                "line 1.4 m/s" => 1.4 * 119.0 / FPS,
                "line 2.5 m/s" => 2.5 * 119.0 / FPS,
                "stops halfway" => 1.2 * 60.0 / FPS,
                "S-curve" => continue,
                _ => 1.2 * 119.0 / FPS,
            };
            assert!((len - want).abs() < 0.02 * want, "{}: {len} vs {want}", p.name);
        }
    }
}
