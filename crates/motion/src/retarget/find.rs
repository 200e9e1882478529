//! Steps 2, 3, 5 and 7: the pelvis, legs, arms and head, from names and the hierarchy, else
//! from the hierarchy and first-frame geometry alone; a foot's toe joint.

use super::names::{Role, Side};
use super::tree::{candidates, chain_from, Tree};
use super::Decided;

/// A limb as found: source joints and how they were decided.
#[derive(Clone, Debug)]
pub(super) struct Leg {
    pub(super) hip: usize,
    pub(super) knee: usize,
    pub(super) ankle: usize,
    pub(super) toe: Option<usize>,
    pub(super) how: Decided,
}

#[derive(Clone, Debug)]
pub(super) struct Arm {
    /// `None`: the upper arm hangs directly on the spine.
    pub(super) collar: Option<usize>,
    pub(super) shoulder: usize,
    pub(super) elbow: usize,
    pub(super) wrist: usize,
    pub(super) how: Decided,
}

pub(super) struct Found {
    pub(super) pelvis: usize,
    pub(super) legs: [Leg; 2],
    pub(super) arms: [Arm; 2],
    pub(super) head: usize,
    /// Whether the two legs/arms are already known to be [left, right] (from names).
    pub(super) sided: bool,
    pub(super) how_trunk: Decided,
    /// Which rule chose the pelvis, in words.
    pub(super) pelvis_rule: String,
}

pub(super) fn by_names(t: &Tree, warnings: &mut Vec<String>) -> std::result::Result<Found, String> {
    let mut missing = Vec::new();
    let mut heads = {
        let mut h = candidates(t, &[Role::Head], None);
        h.extend(candidates(t, &[Role::Head], Some(Side::Left)));
        h.extend(candidates(t, &[Role::Head], Some(Side::Right)));
        h
    };
    if heads.is_empty() {
        // Rigify names the whole trunk "spine", "spine.001" … "spine.006": the top of a chain of
        // at least five spine-named joints is the head.
        let spines: Vec<usize> =
            (0..t.n).filter(|&i| t.info[i].role == Role::Spine && t.info[i].side.is_none()).collect();
        let chain_len = |top: usize| {
            let mut n = 1;
            let mut j = t.eparent[top];
            while let Some(q) = j {
                if t.info[q].role != Role::Spine {
                    break;
                }
                n += 1;
                j = t.eparent[q];
            }
            n
        };
        let tops: Vec<usize> = spines
            .iter()
            .copied()
            .filter(|&i| !t.echildren[i].iter().any(|&c| t.info[c].role == Role::Spine))
            .collect();
        if let Some(&top) = tops.iter().filter(|&&i| chain_len(i) >= 5).max_by_key(|&&i| (chain_len(i), t.depth[i])) {
            warnings.push(format!(
                "no joint is named as the head: the top of the spine-named chain ({}) is taken as the head",
                t.name(top)
            ));
            heads.push(top);
        }
    }
    let sides = [(Side::Left, "left"), (Side::Right, "right")];
    let ankles: Vec<Vec<usize>> =
        sides.iter().map(|&(s, _)| candidates(t, &[Role::Ankle, Role::Foot], Some(s))).collect();
    let wrists: Vec<Vec<usize>> =
        sides.iter().map(|&(s, _)| candidates(t, &[Role::Wrist, Role::Hand], Some(s))).collect();
    for (k, &(_, side)) in sides.iter().enumerate() {
        if ankles[k].is_empty() {
            missing.push(format!("{side} ankle/foot"));
        }
    }
    for (k, &(_, side)) in sides.iter().enumerate() {
        if wrists[k].is_empty() {
            missing.push(format!("{side} wrist/hand"));
        }
    }
    if heads.is_empty() {
        missing.push("head".into());
    }
    if !missing.is_empty() {
        return Err(format!("no joint named as {}", missing.join(", ")));
    }
    // Legs: the shallowest named ankle whose parent and grandparent make a leg.
    let mut legs = Vec::new();
    for (k, &(_, side)) in sides.iter().enumerate() {
        let mut first_err = None;
        let mut got = None;
        for &a in &ankles[k] {
            match leg_from_ankle(t, a, side) {
                Ok(l) => {
                    got = Some(l);
                    break;
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        legs.push(got.ok_or_else(|| first_err.unwrap_or_default())?);
    }
    let (leg_l, leg_r) = (legs[0].clone(), legs[1].clone());
    // Pelvis: the deepest joint named as pelvis above both hips and the head; else the common
    // ancestor of the hips and the head. Reallusion CC and Daz rigs hang the legs on a "pelvis"
    // beside the spine ("CC_Base_Hip" → "CC_Base_Pelvis" → thighs, "CC_Base_Hip" → "CC_Base_Waist"
    // → spine): our pelvis is where the two meet.
    let lca = t.lca(leg_l.hip, leg_r.hip).ok_or("the two legs are in separate hierarchies")?;
    let above_head = |i: usize| heads.iter().any(|&h| h != i && t.is_ancestor(i, h));
    let named_legs: Vec<usize> =
        (0..t.n).filter(|&i| t.info[i].role == Role::Pelvis && t.is_ancestor(i, lca)).collect();
    let named: Vec<usize> = named_legs.iter().copied().filter(|&i| above_head(i)).collect();
    let legs_pelvis = named_legs.iter().copied().max_by_key(|&i| t.depth[i]);
    let (pelvis, pelvis_rule) = match named.iter().max_by_key(|&&i| t.depth[i]) {
        Some(&p) if legs_pelvis == Some(p) => (p, "named as the pelvis, above both legs and the spine".to_string()),
        Some(&p) => {
            let lp = legs_pelvis.unwrap();
            (p, format!("named as the pelvis; {} carries only the legs, beside the spine", t.name(lp)))
        }
        None => {
            let meet = heads.iter().find_map(|&h| t.lca(lca, h).filter(|&m| m != h));
            match meet {
                Some(m) if m == lca => (m, "common ancestor of the two hips".to_string()),
                Some(m) => (m, format!("where the legs ({}) and the spine meet", t.name(lca))),
                None => (lca, "common ancestor of the two hips".to_string()),
            }
        }
    };
    let head = *heads
        .iter()
        .find(|&&h| h != pelvis && t.is_ancestor(pelvis, h))
        .ok_or_else(|| format!("no joint named as the head is below the pelvis ({})", t.name(pelvis)))?;
    let spine_path = t.path_up(head, pelvis).ok_or("no path from the head to the pelvis")?;
    let mut arms = Vec::new();
    for (k, &(_, side)) in sides.iter().enumerate() {
        let mut first_err = None;
        let mut got = None;
        for &w in &wrists[k] {
            match arm_from_wrist(t, w, &spine_path, side) {
                Ok(a) => {
                    got = Some(a);
                    break;
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        arms.push(got.ok_or_else(|| first_err.unwrap_or_default())?);
    }
    let (arm_l, arm_r) = (arms[0].clone(), arms[1].clone());
    if leg_l.hip == leg_r.hip || arm_l.wrist == arm_r.wrist {
        return Err("left and right limbs share joints".into());
    }
    Ok(Found {
        pelvis,
        legs: [leg_l, leg_r],
        arms: [arm_l, arm_r],
        head,
        sided: true,
        how_trunk: Decided::Name,
        pelvis_rule,
    })
}

fn leg_from_ankle(t: &Tree, ankle: usize, side: &str) -> std::result::Result<Leg, String> {
    let knee = t.eparent[ankle].ok_or(format!("the {side} ankle ({}) has no parent", t.name(ankle)))?;
    let hip = t.eparent[knee].ok_or(format!("the {side} knee ({}) has no parent", t.name(knee)))?;
    for (j, what) in [(knee, "knee"), (hip, "hip")] {
        if matches!(t.info[j].role, Role::Pelvis | Role::Root | Role::Spine | Role::Ankle | Role::Foot) {
            return Err(format!("the {side} {what} would be {}, which is not a leg joint", t.name(j)));
        }
    }
    let toe = pick_toe(t, ankle);
    Ok(Leg { hip, knee, ankle, toe, how: Decided::Hierarchy })
}

fn pick_toe(t: &Tree, ankle: usize) -> Option<usize> {
    let kids = &t.echildren[ankle];
    if let Some(&c) = kids.iter().find(|&&c| matches!(t.info[c].role, Role::Toe | Role::Foot)) {
        return Some(c);
    }
    if kids.len() == 1 {
        return Some(kids[0]);
    }
    // Farthest child, if any.
    kids.iter().copied().max_by(|&a, &b| t.dist(a, ankle).total_cmp(&t.dist(b, ankle)))
}

fn arm_from_wrist(t: &Tree, wrist: usize, spine: &[usize], side: &str) -> std::result::Result<Arm, String> {
    let elbow = t.eparent[wrist].ok_or(format!("the {side} wrist ({}) has no parent", t.name(wrist)))?;
    let shoulder = t.eparent[elbow].ok_or(format!("the {side} elbow ({}) has no parent", t.name(elbow)))?;
    for (j, what) in [(elbow, "elbow"), (shoulder, "upper arm")] {
        if spine.contains(&j)
            || matches!(t.info[j].role, Role::Pelvis | Role::Root | Role::Spine | Role::Neck | Role::Head)
        {
            return Err(format!("the {side} {what} would be {}, which is not an arm joint", t.name(j)));
        }
    }
    let c = t.eparent[shoulder].ok_or(format!("the {side} upper arm ({}) has no parent", t.name(shoulder)))?;
    let collar = if spine.contains(&c) { None } else { Some(c) };
    Ok(Arm { collar, shoulder, elbow, wrist, how: Decided::Hierarchy })
}

pub(super) fn by_structure(t: &Tree) -> std::result::Result<Found, String> {
    // Hub: the shallowest joint with ≥ 3 branches, two of them unbranched chains of ≥ 3 joints.
    let mut order: Vec<usize> = (0..t.n).filter(|&i| !t.ignored(i)).collect();
    order.sort_by_key(|&i| (t.depth[i], i));
    for &hub in &order {
        let kids = &t.echildren[hub];
        if kids.len() < 3 {
            continue;
        }
        let mut legs = Vec::new();
        let mut trunks = Vec::new();
        for &c in kids {
            let (ch, branched) = chain_from(t, c);
            if !branched && ch.len() >= 3 {
                legs.push(ch);
            } else if branched {
                trunks.push(c);
            }
        }
        if legs.len() < 2 || trunks.is_empty() {
            continue;
        }
        // The spine: the largest branching subtree.
        let spine_root = *trunks.iter().max_by_key(|&&c| t.subtree_size(c)).unwrap();
        // Chest: first joint with ≥ 3 branches going up from spine_root.
        let mut chest = spine_root;
        loop {
            let k = &t.echildren[chest];
            if k.len() >= 3 {
                break;
            }
            if k.len() != 1 {
                return Err(format!(
                    "the spine above {} forks into {} branches, not neck and two arms",
                    t.name(hub),
                    k.len()
                ));
            }
            chest = k[0];
        }
        // Branch reach: longest path length to a leaf.
        fn reach(t: &Tree, j: usize) -> f32 {
            t.echildren[j].iter().map(|&c| t.dist(j, c) + reach(t, c)).fold(0.0, f32::max)
        }
        let mut br: Vec<(usize, f32)> =
            t.echildren[chest].iter().map(|&c| (c, t.dist(chest, c) + reach(t, c))).collect();
        br.sort_by(|a, b| b.1.total_cmp(&a.1));
        let arm_of = |c: usize| -> std::result::Result<Arm, String> {
            let (ch, _) = chain_from(t, c);
            match ch.len() {
                0..=2 => Err(format!("the branch {} of {} is too short for an arm", t.name(c), t.name(chest))),
                3 => Ok(Arm { collar: None, shoulder: ch[0], elbow: ch[1], wrist: ch[2], how: Decided::Geometry }),
                _ => {
                    Ok(Arm { collar: Some(ch[0]), shoulder: ch[1], elbow: ch[2], wrist: ch[3], how: Decided::Geometry })
                }
            }
        };
        if br.len() < 3 {
            return Err("no neck and two arms at the top of the spine".into());
        }
        let a0 = arm_of(br[0].0)?;
        let a1 = arm_of(br[1].0)?;
        let (hc, _) = chain_from(t, br[2].0);
        let head = if hc.len() >= 2 { hc[1] } else { hc[0] };
        let leg_of = |ch: &Vec<usize>| {
            let n = ch.len();
            if n == 3 {
                Leg { hip: ch[0], knee: ch[1], ankle: ch[2], toe: None, how: Decided::Geometry }
            } else {
                Leg { hip: ch[n - 4], knee: ch[n - 3], ankle: ch[n - 2], toe: Some(ch[n - 1]), how: Decided::Geometry }
            }
        };
        // If more than two chains hang from the hub, keep the two reaching farthest from the chest.
        legs.sort_by(|a, b| t.dist(*b.last().unwrap(), chest).total_cmp(&t.dist(*a.last().unwrap(), chest)));
        let l0 = leg_of(&legs[0]);
        let l1 = leg_of(&legs[1]);
        let _ = spine_root;
        let pelvis_rule = "the joint where two unbranched leg chains and the branching spine meet".to_string();
        return Ok(Found {
            pelvis: hub,
            legs: [l0, l1],
            arms: [a0, a1],
            head,
            sided: false,
            how_trunk: Decided::Geometry,
            pelvis_rule,
        });
    }
    Err("no joint where two leg chains (3 or more joints, unbranched) and a branching spine meet".into())
}
