//! Reward machine inference from recorded frames: embeddings, DBSCAN, prototypes, labeling, Algorithm 1.

pub mod embed;
pub use embed::Embedder;

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Other(String),
}
