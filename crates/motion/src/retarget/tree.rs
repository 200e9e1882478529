//! The source hierarchy with ignored joints contracted out, and walks over it.

use super::names::{classify, NameInfo, Role, Side};
use super::SourceSkeleton;
use crate::error::{MotionError, Result};
use crate::quat::{norm, sub, Vec3};

/// The source skeleton with its names classified and its ignored joints contracted out, and
/// the positions of the frame that decides the geometry.
pub(super) struct Tree<'a> {
    pub(super) n: usize,
    pub(super) info: Vec<NameInfo>,
    /// Parent after contracting ignored joints.
    pub(super) eparent: Vec<Option<usize>>,
    pub(super) echildren: Vec<Vec<usize>>,
    pub(super) depth: Vec<usize>,
    pub(super) pos: &'a [Vec3],
    pub(super) names: &'a [String],
    /// Raw parents (before contraction).
    pub(super) parents: &'a [Option<usize>],
    /// Pseudo-joints that are End Sites (never mapped, except a foot's as its toe).
    pub(super) end_site: Vec<bool>,
}

impl<'a> Tree<'a> {
    pub(super) fn ignored(&self, i: usize) -> bool {
        self.info[i].role == Role::Ignore
    }
    pub(super) fn is_ancestor(&self, a: usize, mut j: usize) -> bool {
        // a is a (contracted) ancestor of j, or j itself
        loop {
            if j == a {
                return true;
            }
            match self.eparent[j] {
                Some(p) => j = p,
                None => return false,
            }
        }
    }
    pub(super) fn path_up(&self, from: usize, to: usize) -> Option<Vec<usize>> {
        // from (inclusive) up to `to` (inclusive), or None if `to` is not an ancestor
        let mut v = vec![from];
        let mut j = from;
        while j != to {
            j = self.eparent[j]?;
            v.push(j);
        }
        Some(v)
    }
    pub(super) fn dist(&self, a: usize, b: usize) -> f32 {
        norm(sub(self.pos[a], self.pos[b]))
    }
    pub(super) fn name(&self, i: usize) -> &str {
        &self.names[i]
    }
    pub(super) fn lca(&self, a: usize, b: usize) -> Option<usize> {
        let mut x = a;
        loop {
            if self.is_ancestor(x, b) {
                return Some(x);
            }
            x = self.eparent[x]?;
        }
    }
    pub(super) fn subtree_size(&self, j: usize) -> usize {
        1 + self.echildren[j].iter().map(|&c| self.subtree_size(c)).sum::<usize>()
    }
}

pub(super) fn build_tree<'a>(skel: &'a SourceSkeleton, pos: &'a [Vec3], end_sites: &[bool]) -> Result<Tree<'a>> {
    let n = skel.names.len();
    if !end_sites.is_empty() && end_sites.len() != n {
        return Err(MotionError::Mapping(format!("{n} joint names but {} End Site flags", end_sites.len())));
    }
    let end_site: Vec<bool> = (0..n).map(|i| end_sites.get(i).copied().unwrap_or(false)).collect();
    if skel.parents.len() != n {
        return Err(MotionError::Mapping(format!("{} joint names but {} parents", n, skel.parents.len())));
    }
    if pos.len() != n {
        return Err(MotionError::Mapping(format!(
            "skeleton has {} joints but the first frame has {} positions",
            n,
            pos.len()
        )));
    }
    for (i, p) in skel.parents.iter().enumerate() {
        if let Some(p) = *p {
            if p >= n || p == i {
                return Err(MotionError::Mapping(format!(
                    "joint {} ({}) has invalid parent index {p}",
                    i, skel.names[i]
                )));
            }
        }
        if pos[i].iter().any(|v| !v.is_finite()) {
            return Err(MotionError::Mapping(format!(
                "joint {} ({}) has a non-finite position in the first frame",
                i, skel.names[i]
            )));
        }
    }
    // Depths; reject cycles.
    let mut depth = vec![usize::MAX; n];
    for i in 0..n {
        let mut chain = vec![];
        let mut j = i;
        while depth[j] == usize::MAX {
            chain.push(j);
            if chain.len() > n {
                return Err(MotionError::Mapping(format!("the hierarchy has a cycle through joint {}", skel.names[i])));
            }
            match skel.parents[j] {
                Some(p) => j = p,
                None => break,
            }
        }
        let mut d = if depth[j] == usize::MAX { 0 } else { depth[j] + 1 };
        if depth[j] == usize::MAX {
            // j is a root still in chain (last element)
            d = 0;
        }
        for &c in chain.iter().rev() {
            if depth[c] == usize::MAX {
                depth[c] = d;
                d += 1;
            }
        }
    }
    let info: Vec<NameInfo> = skel
        .names
        .iter()
        .zip(&end_site)
        .map(|(s, &e)| if e { NameInfo { side: None, role: Role::Ignore } } else { classify(s) })
        .collect();
    let eparent: Vec<Option<usize>> = (0..n)
        .map(|i| {
            let mut p = skel.parents[i];
            while let Some(q) = p {
                if info[q].role != Role::Ignore {
                    break;
                }
                p = skel.parents[q];
            }
            p
        })
        .collect();
    let mut echildren = vec![Vec::new(); n];
    for i in 0..n {
        if info[i].role == Role::Ignore {
            continue;
        }
        if let Some(p) = eparent[i] {
            echildren[p].push(i);
        }
    }
    Ok(Tree { n, info, eparent, echildren, depth, pos, names: &skel.names, parents: &skel.parents, end_site })
}

/// Non-ignored joints with one of `roles` and side `side`, shallowest first.
pub(super) fn candidates(t: &Tree, roles: &[Role], side: Option<Side>) -> Vec<usize> {
    let mut v: Vec<usize> = (0..t.n).filter(|&i| roles.contains(&t.info[i].role) && t.info[i].side == side).collect();
    v.sort_by_key(|&i| (roles.iter().position(|r| *r == t.info[i].role), t.depth[i], i));
    v
}

/// Unbranched chain starting at `j` (following single children), including `j`.
pub(super) fn chain_from(t: &Tree, j: usize) -> (Vec<usize>, bool) {
    let mut v = vec![j];
    let mut k = j;
    loop {
        match t.echildren[k].len() {
            0 => return (v, false),
            1 => {
                k = t.echildren[k][0];
                v.push(k);
            }
            _ => return (v, true),
        }
    }
}
