//! A table of text token states and sentence vectors: the interface the trainer and the
//! evaluator read strings through.
//!
//! Training and evaluation never run MiniLM: every caption, edit text and instruction is encoded
//! once into an [`EmbeddingCache`] stored under the data directory, and they read from it.

use std::collections::HashMap;

use crate::{EmbeddingCache, HIDDEN};

/// Token states `(L × 384, row-major)` and the normalised sentence vector of known strings.
pub trait TextTable {
    /// Token states and their count `L`.
    fn tokens(&self, text: &str) -> Option<(Vec<f32>, usize)>;
    /// The L2-normalised sentence vector (used as the instruction vector).
    fn sentence(&self, text: &str) -> Option<[f32; HIDDEN]>;
}

impl TextTable for EmbeddingCache {
    fn tokens(&self, text: &str) -> Option<(Vec<f32>, usize)> {
        let (states, _) = self.get(text)?;
        let l = states.len() / HIDDEN;
        Some((states, l))
    }
    fn sentence(&self, text: &str) -> Option<[f32; HIDDEN]> {
        EmbeddingCache::sentence(self, text)
    }
}

/// A table held in memory, filled from any encoder's outputs (e.g. a few strings encoded at
/// generation time, or fixtures in tests).
#[derive(Clone, Debug, Default)]
pub struct MemoryTextTable {
    entries: HashMap<String, (Vec<f32>, usize, [f32; HIDDEN])>,
}

impl MemoryTextTable {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one string: `tokens` is `L × 384` row-major, `sentence` 384 values.
    pub fn insert(&mut self, text: &str, tokens: Vec<f32>, sentence: [f32; HIDDEN]) {
        let l = tokens.len() / HIDDEN;
        self.entries.insert(text.to_string(), (tokens, l, sentence));
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

impl TextTable for MemoryTextTable {
    fn tokens(&self, text: &str) -> Option<(Vec<f32>, usize)> {
        self.entries.get(text).map(|(t, l, _)| (t.clone(), *l))
    }
    fn sentence(&self, text: &str) -> Option<[f32; HIDDEN]> {
        self.entries.get(text).map(|(_, _, s)| *s)
    }
}
