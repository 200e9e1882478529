//! Where the batcher gets text token states and sentence vectors from: the text table of
//! [`text::table`] (training never runs MiniLM; every string is read from the data directory's
//! [`text::EmbeddingCache`]).

pub use text::table::{MemoryTextTable, TextTable};
