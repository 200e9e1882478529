//! Captions and edit texts composed from labels (DESIGN.md "Tasks → Pair kinds").
//!
//! Owns the merged label vocabularies of the two Bandai-Namco datasets (25 contents, 16 styles:
//! identical names merge, plus masculinity = masculine, old = elderly, tired = exhausted), the
//! phrase of every content and the adjective/adverb of every style, the caption templates (at
//! least three per (content, style)), the lateral swap of contents under mirroring, the
//! hand-written captions of the CMU sample, and the edit texts of the ES/EM/ER/EC pairs.
//!
//! Everything is plain data in this file so that a caption never depends on a file at run time.

/// One content label of the merged vocabulary.
#[derive(Clone, Copy, Debug)]
pub struct Content {
    /// Merged label, e.g. `wave-left-hand`.
    pub name: &'static str,
    /// Third-person verb phrases: "walks forward", "moves forward at a walk".
    pub verbs: &'static [&'static str],
    /// Gerund phrase: "walking forward".
    pub gerund: &'static str,
    /// Imperative phrase for edit texts: "walk forward".
    pub imperative: &'static str,
    /// The content it becomes under left/right mirroring (itself when not lateral).
    pub mirror: &'static str,
    /// What changes under mirroring, for the EM edit texts.
    pub lateral: Lateral,
}

/// How a content is lateral.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lateral {
    /// Symmetric content: mirroring swaps left and right limbs but keeps the meaning.
    None,
    /// Done with one hand: mirroring switches the hand.
    Hand,
    /// Goes or turns to one side: mirroring switches the direction.
    Direction,
}

/// One style label of the merged vocabulary.
#[derive(Clone, Copy, Debug)]
pub struct Style {
    /// Merged label, e.g. `elderly`.
    pub name: &'static str,
    /// The per-dataset labels that merge into it (without the `dataset-N_` prefix).
    pub aliases: &'static [&'static str],
    /// Adjective for a person: "a {adj} person" ("" for normal).
    pub adjective: &'static str,
    /// Adverb or manner phrases placed after the verb phrase: "happily", "in a cheerful way".
    pub manners: &'static [&'static str],
    /// Word for "do it in a {word} way" / "make it more {word}".
    pub way: &'static str,
    /// The label as people write it: "not confident".
    pub spoken: &'static str,
}

const fn c(
    name: &'static str,
    verbs: &'static [&'static str],
    gerund: &'static str,
    imperative: &'static str,
    mirror: &'static str,
    lateral: Lateral,
) -> Content {
    Content { name, verbs, gerund, imperative, mirror, lateral }
}

use Lateral::{Direction, Hand, None as Sym};

/// The 25 merged contents: dataset-1's 17 in its cfg order, then dataset-2's 8 new ones
/// (walk and run are shared).
pub const CONTENTS: [Content; 25] = [
    c(
        "walk",
        &["walks forward", "walks ahead", "takes a walk forward"],
        "walking forward",
        "walk forward",
        "walk",
        Sym,
    ),
    c("run", &["runs forward", "runs ahead", "jogs forward"], "running forward", "run forward", "run", Sym),
    c(
        "dash",
        &["dashes forward", "sprints ahead", "runs forward at full speed"],
        "dashing forward",
        "dash forward",
        "dash",
        Sym,
    ),
    c(
        "walk-back",
        &["walks backwards", "steps backwards", "walks back"],
        "walking backwards",
        "walk backwards",
        "walk-back",
        Sym,
    ),
    c(
        "walk-left",
        &["walks to the left", "walks toward the left", "moves to the left at a walk"],
        "walking to the left",
        "walk to the left",
        "walk-right",
        Direction,
    ),
    c(
        "walk-right",
        &["walks to the right", "walks toward the right", "moves to the right at a walk"],
        "walking to the right",
        "walk to the right",
        "walk-left",
        Direction,
    ),
    c("bow", &["bows", "bows down", "makes a bow"], "bowing", "bow", "bow", Sym),
    c(
        "bye",
        &["waves goodbye", "says goodbye with a wave", "waves farewell"],
        "waving goodbye",
        "wave goodbye",
        "bye",
        Sym,
    ),
    c(
        "guide",
        &["guides someone the way", "shows someone the way with a gesture", "gestures to guide someone"],
        "guiding someone",
        "guide someone the way",
        "guide",
        Sym,
    ),
    c(
        "byebye",
        &["waves bye-bye", "says bye-bye while waving", "waves bye-bye repeatedly"],
        "waving bye-bye",
        "wave bye-bye",
        "byebye",
        Sym,
    ),
    c(
        "respond",
        &["responds to someone", "answers someone with a gesture", "reacts to being called"],
        "responding to someone",
        "respond to someone",
        "respond",
        Sym,
    ),
    c(
        "call",
        &["calls someone over", "calls out to someone", "beckons someone to come"],
        "calling someone over",
        "call someone over",
        "call",
        Sym,
    ),
    c("punch", &["throws a punch", "punches", "strikes with a punch"], "punching", "throw a punch", "punch", Sym),
    c("kick", &["kicks", "does a kick", "kicks with a leg"], "kicking", "kick", "kick", Sym),
    c(
        "slash",
        &["slashes with a sword", "swings a sword", "makes a slashing attack"],
        "slashing with a sword",
        "slash with a sword",
        "slash",
        Sym,
    ),
    c("dance-long", &["dances", "performs a long dance", "dances for a while"], "dancing", "dance", "dance-long", Sym),
    c(
        "dance-short",
        &["dances", "performs a short dance", "does a short dance"],
        "dancing",
        "dance",
        "dance-short",
        Sym,
    ),
    c(
        "walk-turn-left",
        &["walks and turns left", "walks forward and turns to the left", "turns left while walking"],
        "walking and turning left",
        "walk and turn left",
        "walk-turn-right",
        Direction,
    ),
    c(
        "walk-turn-right",
        &["walks and turns right", "walks forward and turns to the right", "turns right while walking"],
        "walking and turning right",
        "walk and turn right",
        "walk-turn-left",
        Direction,
    ),
    c(
        "wave-both-hands",
        &["waves with both hands", "waves both hands", "waves both arms in greeting"],
        "waving with both hands",
        "wave with both hands",
        "wave-both-hands",
        Sym,
    ),
    c(
        "wave-left-hand",
        &["waves with the left hand", "waves the left hand", "waves hello with the left hand"],
        "waving with the left hand",
        "wave with the left hand",
        "wave-right-hand",
        Hand,
    ),
    c(
        "wave-right-hand",
        &["waves with the right hand", "waves the right hand", "waves hello with the right hand"],
        "waving with the right hand",
        "wave with the right hand",
        "wave-left-hand",
        Hand,
    ),
    c(
        "raise-up-both-hands",
        &["raises both hands", "raises both hands up", "lifts both arms up"],
        "raising both hands",
        "raise both hands",
        "raise-up-both-hands",
        Sym,
    ),
    c(
        "raise-up-left-hand",
        &["raises the left hand", "raises the left hand up", "lifts the left arm up"],
        "raising the left hand",
        "raise the left hand",
        "raise-up-right-hand",
        Hand,
    ),
    c(
        "raise-up-right-hand",
        &["raises the right hand", "raises the right hand up", "lifts the right arm up"],
        "raising the right hand",
        "raise the right hand",
        "raise-up-left-hand",
        Hand,
    ),
];

const fn s(
    name: &'static str,
    aliases: &'static [&'static str],
    adjective: &'static str,
    manners: &'static [&'static str],
    way: &'static str,
    spoken: &'static str,
) -> Style {
    Style { name, aliases, adjective, manners, way, spoken }
}

/// The 16 merged styles: dataset-1's 15 in its cfg order (merged names), then `youthful`.
pub const STYLES: [Style; 16] = [
    s("normal", &["normal"], "", &["normally", "in a neutral way", "in an ordinary way"], "neutral", "normal"),
    s("happy", &["happy"], "happy", &["happily", "in a cheerful way", "joyfully"], "happy", "happy"),
    s("sad", &["sad"], "sad", &["sadly", "in a gloomy way", "sorrowfully"], "sad", "sad"),
    s("angry", &["angry"], "angry", &["angrily", "in a furious way", "with anger"], "angry", "angry"),
    s("proud", &["proud"], "proud", &["proudly", "with a proud posture", "in a self-satisfied way"], "proud", "proud"),
    s(
        "not-confident",
        &["not-confident"],
        "insecure",
        &["timidly", "without confidence", "in an unsure way"],
        "unconfident",
        "not confident",
    ),
    s(
        "masculine",
        &["masculinity", "masculine"],
        "masculine",
        &["in a masculine way", "in a manly manner", "with a masculine posture"],
        "masculine",
        "masculine",
    ),
    s(
        "feminine",
        &["feminine"],
        "feminine",
        &["in a feminine way", "gracefully in a feminine manner", "with a feminine posture"],
        "feminine",
        "feminine",
    ),
    s(
        "childish",
        &["childish"],
        "childish",
        &["like a child", "in a childish way", "playfully like a kid"],
        "childish",
        "childish",
    ),
    s(
        "elderly",
        &["old", "elderly"],
        "elderly",
        &["like an old person", "in an elderly way", "slowly like an aged person"],
        "elderly",
        "elderly",
    ),
    s(
        "exhausted",
        &["tired", "exhausted"],
        "exhausted",
        &["wearily", "in a tired way", "as if exhausted"],
        "tired",
        "exhausted",
    ),
    s(
        "active",
        &["active"],
        "energetic",
        &["energetically", "in an active way", "with lots of energy"],
        "energetic",
        "active",
    ),
    s(
        "musical",
        &["musical"],
        "theatrical",
        &["like in a musical", "in a musical way", "theatrically"],
        "musical",
        "musical",
    ),
    s(
        "giant",
        &["giant"],
        "giant",
        &["like a giant", "with heavy giant-like movements", "in a lumbering way"],
        "giant-like",
        "giant",
    ),
    s(
        "chimpira",
        &["chimpira"],
        "thuggish",
        &["like a street thug", "in a swaggering way", "like a punk"],
        "thuggish",
        "thug-like",
    ),
    s(
        "youthful",
        &["youthful"],
        "youthful",
        &["youthfully", "in a youthful way", "with youthful energy"],
        "youthful",
        "youthful",
    ),
];

/// Merged content index of a per-dataset content label (with or without the `dataset-N_` prefix).
pub fn content_index(label: &str) -> Option<usize> {
    let l = strip_dataset_prefix(label);
    CONTENTS.iter().position(|c| c.name == l)
}

/// Merged style index of a per-dataset style label (with or without the `dataset-N_` prefix).
pub fn style_index(label: &str) -> Option<usize> {
    let l = strip_dataset_prefix(label);
    STYLES.iter().position(|s| s.aliases.contains(&l) || s.name == l)
}

/// `dataset-2_walk` → `walk`.
pub fn strip_dataset_prefix(label: &str) -> &str {
    let l = label.trim();
    if let Some(rest) = l.strip_prefix("dataset-") {
        if let Some(pos) = rest.find('_') {
            if rest[..pos].chars().all(|c| c.is_ascii_digit()) {
                return &rest[pos + 1..];
            }
        }
    }
    l
}

/// The content a clip shows after left/right mirroring.
pub fn mirrored_content(content: usize) -> usize {
    let m = CONTENTS[content].mirror;
    content_index(m).expect("every mirror target is in the vocabulary")
}

fn article(word: &str) -> &'static str {
    match word.chars().next() {
        Some(ch) if "aeiouAEIOU".contains(ch) => "an",
        _ => "a",
    }
}

fn person(style: &Style) -> String {
    if style.adjective.is_empty() {
        "a person".to_string()
    } else {
        format!("{} {} person", article(style.adjective), style.adjective)
    }
}

/// Captions of a clip with this content and style (merged indices): at least four distinct
/// paraphrases, from five templates. The first is always "a person {verb} {manner}".
pub fn compose_captions(content: usize, style: usize) -> Vec<String> {
    let c = &CONTENTS[content];
    let s = &STYLES[style];
    let v = |i: usize| c.verbs[i % c.verbs.len()];
    let m = |i: usize| s.manners[i % s.manners.len()];
    let mut out = vec![
        format!("a person {} {}", v(0), m(0)),
        format!("someone {} {}", v(1), m(1)),
        format!("{} {}", person(s), v(2)),
        format!("the person is {} {}", c.gerund, m(2)),
    ];
    if s.name == "normal" {
        out.push(format!("a person {}", v(0)));
    } else {
        out.push(format!("{} {} {}", person(s), v(0), m(1)).replace("  ", " "));
    }
    dedup(out)
}

fn dedup(v: Vec<String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(v.len());
    for x in v {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

/// Hand-written captions for the CMU sample trials (keyed by trial id), in the style of
/// HumanML3D's annotations. `None` for a trial not in the sample.
pub fn cmu_captions(trial: &str) -> Option<Vec<String>> {
    let v: &[&str] = match trial {
        "01_01" => &[
            "a person jumps forward several times and turns around",
            "someone does forward jumps on a playground and then turns back",
            "a person hops forward repeatedly and turns around",
        ],
        "01_08" => &[
            "a person climbs up, sits down, swings the legs and lowers down to the ground",
            "someone climbs onto playground equipment, sits and then climbs back down",
            "a person climbs, sits with dangling legs and rocks back",
        ],
        "02_01" | "16_15" | "35_09" | "38_01" | "39_01" => {
            &["a person walks forward", "someone walks straight ahead", "a person takes a few steps forward"]
        }
        "05_02" => &[
            "a person dances expressively with the arms and does a pirouette",
            "someone performs a modern dance with a spin",
            "a dancer moves the arms expressively and turns on one foot",
        ],
        "05_03" => &[
            "a person dances a sideways arabesque, a turning step and folds the arms",
            "someone performs ballet steps and folds the arms",
            "a dancer does an arabesque to the side and turns",
        ],
        "05_16" => &[
            "a person performs ballet jumps and turns",
            "someone dances a coupe dessous and a turning leap",
            "a dancer leaps while turning in the air",
        ],
        "07_05" => &[
            "a person walks forward slowly",
            "someone walks slowly straight ahead",
            "a person takes slow steps forward",
        ],
        "09_06" => &["a person runs forward", "someone runs straight ahead", "a person jogs forward quickly"],
        "13_30" => &[
            "a person does jumping jacks, twists to the sides, squats and jogs",
            "someone exercises with jumping jacks, side twists and squats",
            "a person warms up with jumping jacks and squats, then jogs",
        ],
        "60_10" => &[
            "a person dances salsa",
            "someone dances salsa steps in place",
            "a person moves the hips and feet in a salsa dance",
        ],
        "131_04" => &[
            "a person starts, hops and stops in a michael jackson style",
            "someone hops in a stylised dance and then stops",
            "a person does a stylised hop and comes to a stop",
        ],
        _ => return None,
    };
    Some(v.iter().map(|s| s.to_string()).collect())
}

/// Captions from a CMU description when no hand-written caption exists: "a person" + the
/// description as written ("walk" → "a person: walk"). Used only for trials outside the sample.
pub fn cmu_fallback_captions(description: &str) -> Vec<String> {
    let d = description.trim().to_lowercase();
    vec![
        format!("a person performs the motion: {d}"),
        format!("someone does this: {d}"),
        format!("motion of a person: {d}"),
    ]
}

/// ES edit texts: same content, style `from` → style `to`.
pub fn style_edit_texts(from: usize, to: usize) -> Vec<String> {
    let (a, b) = (&STYLES[from], &STYLES[to]);
    let mut v = vec![
        format!("do it in {} {} way", article(b.way), b.way),
        format!("make it more {}", b.way),
        format!("change the style from {} to {}", a.spoken, b.spoken),
    ];
    v.push(format!("do the same motion {}", b.manners[0]));
    dedup(v)
}

/// EM edit texts for a clip of this content → its mirror.
pub fn mirror_edit_texts(content: Option<usize>) -> Vec<String> {
    let lateral = content.map(|c| CONTENTS[c].lateral).unwrap_or(Lateral::None);
    let v: &[&str] = match lateral {
        Lateral::Hand => &["use the other hand", "do it with the other hand", "switch hands"],
        Lateral::Direction => &["turn the other way", "go the other way", "do it toward the other side"],
        Lateral::None => &["mirror the motion", "swap left and right", "do the mirrored motion"],
    };
    v.iter().map(|s| s.to_string()).collect()
}

/// The retiming speeds of ER pairs (target = source played `r` times as fast).
pub const RETIME_SPEEDS: [f32; 4] = [0.5, 0.75, 1.33, 2.0];

/// ER edit texts for speed `r` (r > 1: faster).
pub fn retime_edit_texts(r: f32) -> Vec<String> {
    let v: &[&str] = if r >= 1.9 {
        &["twice as fast", "do it faster", "speed it up a lot"]
    } else if r > 1.0 {
        &["do it a bit faster", "speed up slightly", "a little quicker"]
    } else if r > 0.6 {
        &["slow down a little", "do it a bit slower", "a little more slowly"]
    } else {
        &["slow down", "do it at half the speed", "twice as slow"]
    };
    v.iter().map(|s| s.to_string()).collect()
}

/// The EC content swaps (same style and dataset): (from, to, edit texts).
pub const CONTENT_EDITS: &[(&str, &str, &[&str])] = &[
    ("walk", "run", &["run instead of walking", "start running", "go faster, run"]),
    ("run", "walk", &["walk instead of running", "slow down to a walk", "stop running and walk"]),
    ("walk", "walk-turn-left", &["turn left while walking", "walk and turn to the left", "make a left turn"]),
    ("walk", "walk-turn-right", &["turn right while walking", "walk and turn to the right", "make a right turn"]),
    (
        "walk-turn-left",
        "walk",
        &["walk straight instead of turning", "do not turn, keep walking forward", "walk straight ahead"],
    ),
    (
        "walk-turn-right",
        "walk",
        &["walk straight instead of turning", "do not turn, keep walking forward", "walk straight ahead"],
    ),
    (
        "wave-left-hand",
        "wave-both-hands",
        &["use both hands", "wave with both hands instead", "wave with the right hand too"],
    ),
    (
        "wave-right-hand",
        "wave-both-hands",
        &["use both hands", "wave with both hands instead", "wave with the left hand too"],
    ),
    (
        "wave-both-hands",
        "wave-left-hand",
        &["use only the left hand", "wave with the left hand only", "do not use the right hand"],
    ),
    (
        "wave-both-hands",
        "wave-right-hand",
        &["use only the right hand", "wave with the right hand only", "do not use the left hand"],
    ),
    (
        "raise-up-left-hand",
        "raise-up-both-hands",
        &["use both hands", "raise both hands instead", "raise the right hand too"],
    ),
    (
        "raise-up-right-hand",
        "raise-up-both-hands",
        &["use both hands", "raise both hands instead", "raise the left hand too"],
    ),
    (
        "raise-up-both-hands",
        "raise-up-left-hand",
        &["use only the left hand", "raise only the left hand", "keep the right hand down"],
    ),
    (
        "raise-up-both-hands",
        "raise-up-right-hand",
        &["use only the right hand", "raise only the right hand", "keep the left hand down"],
    ),
];

/// EC edit texts for `from → to` (merged content names); `None` when the swap is not an EC edit.
pub fn content_edit_texts(from: &str, to: &str) -> Option<Vec<String>> {
    CONTENT_EDITS
        .iter()
        .find(|(a, b, _)| *a == from && *b == to)
        .map(|(_, _, t)| t.iter().map(|s| s.to_string()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DS1_CONTENT: &str = "dataset-1_walk dataset-1_run dataset-1_dash dataset-1_walk-back dataset-1_walk-left dataset-1_walk-right dataset-1_bow dataset-1_bye dataset-1_guide dataset-1_byebye dataset-1_respond dataset-1_call dataset-1_punch dataset-1_kick dataset-1_slash dataset-1_dance-long dataset-1_dance-short";
    const DS1_STYLE: &str = "dataset-1_normal dataset-1_happy dataset-1_sad dataset-1_angry dataset-1_proud dataset-1_not-confident dataset-1_masculinity dataset-1_feminine dataset-1_childish dataset-1_old dataset-1_tired dataset-1_active dataset-1_musical dataset-1_giant dataset-1_chimpira";
    const DS2_CONTENT: &str = "dataset-2_walk dataset-2_walk-turn-left dataset-2_walk-turn-right dataset-2_run dataset-2_wave-both-hands dataset-2_wave-left-hand dataset-2_wave-right-hand dataset-2_raise-up-both-hands dataset-2_raise-up-left-hand dataset-2_raise-up-right-hand";
    const DS2_STYLE: &str = "dataset-2_active dataset-2_elderly dataset-2_exhausted dataset-2_feminine dataset-2_masculine dataset-2_normal dataset-2_youthful";

    #[test]
    fn vocabularies_merge_to_25_and_16() {
        let mut contents: Vec<usize> =
            DS1_CONTENT.split(' ').chain(DS2_CONTENT.split(' ')).map(|l| content_index(l).unwrap()).collect();
        contents.sort();
        contents.dedup();
        assert_eq!(contents.len(), 25);
        let mut styles: Vec<usize> =
            DS1_STYLE.split(' ').chain(DS2_STYLE.split(' ')).map(|l| style_index(l).unwrap()).collect();
        styles.sort();
        styles.dedup();
        assert_eq!(styles.len(), 16);
        assert_eq!(style_index("dataset-1_masculinity"), style_index("dataset-2_masculine"));
        assert_eq!(style_index("dataset-1_old"), style_index("dataset-2_elderly"));
        assert_eq!(style_index("dataset-1_tired"), style_index("dataset-2_exhausted"));
        assert_ne!(style_index("dataset-1_childish"), style_index("dataset-2_youthful"));
        assert_eq!(content_index("nonsense"), None);
    }

    #[test]
    fn mirror_swaps_lateral_contents_and_is_an_involution() {
        for (i, content) in CONTENTS.iter().enumerate() {
            assert_eq!(mirrored_content(mirrored_content(i)), i);
            let lateral = content.lateral != Lateral::None;
            assert_eq!(mirrored_content(i) != i, lateral, "{}", content.name);
        }
        assert_eq!(CONTENTS[mirrored_content(content_index("wave-left-hand").unwrap())].name, "wave-right-hand");
        assert_eq!(CONTENTS[mirrored_content(content_index("walk-turn-right").unwrap())].name, "walk-turn-left");
    }

    #[test]
    fn captions_have_several_distinct_paraphrases() {
        for ci in 0..CONTENTS.len() {
            for si in 0..STYLES.len() {
                let caps = compose_captions(ci, si);
                assert!(caps.len() >= 4, "{:?}", caps);
                for cap in &caps {
                    assert!(!cap.contains("  ") && !cap.ends_with(' '), "{cap:?}");
                }
            }
        }
        let happy_walk = compose_captions(content_index("walk").unwrap(), style_index("happy").unwrap());
        assert!(happy_walk.contains(&"a person walks forward happily".to_string()), "{happy_walk:?}");
        assert!(happy_walk.contains(&"someone walks ahead in a cheerful way".to_string()), "{happy_walk:?}");
        let old = compose_captions(content_index("wave-right-hand").unwrap(), style_index("old").unwrap());
        assert!(old.iter().any(|c| c.starts_with("an elderly person waves")), "{old:?}");
    }

    #[test]
    fn edit_texts() {
        let t = style_edit_texts(style_index("normal").unwrap(), style_index("elderly").unwrap());
        assert!(t.contains(&"do it in an elderly way".to_string()), "{t:?}");
        assert!(t.contains(&"change the style from normal to elderly".to_string()));
        assert_eq!(mirror_edit_texts(content_index("wave-left-hand"))[0], "use the other hand");
        assert_eq!(mirror_edit_texts(content_index("walk-turn-left"))[0], "turn the other way");
        assert_eq!(mirror_edit_texts(content_index("bow"))[0], "mirror the motion");
        assert_eq!(retime_edit_texts(2.0)[0], "twice as fast");
        assert_eq!(retime_edit_texts(0.5)[0], "slow down");
        assert_eq!(content_edit_texts("walk", "run").unwrap()[0], "run instead of walking");
        assert!(content_edit_texts("bow", "run").is_none());
        for (a, b, _) in CONTENT_EDITS {
            assert!(content_index(a).is_some() && content_index(b).is_some());
        }
        assert!(cmu_captions("60_10").unwrap()[0].contains("salsa"));
    }
}
