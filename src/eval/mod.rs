//! Evaluation against the ground truth: the only place that reads simulator poses to judge an inferred reward machine.
//!
//! Inference ([`crate::infer`]) sees only the recorded frames. This module maps each
//! inferred state onto a ground-truth state through the object poses recorded at its
//! prototype frame ([`ground_truth`]) and compares the two machines through that mapping
//! ([`compare()`]), or structurally without one ([`structurally_isomorphic`]). `rmi compare`,
//! the main job's verdict and the robustness scripts use it; nothing in inference or in the
//! inferred-RM agent does.

pub mod compare;
pub mod ground_truth;
pub mod labeling;

pub use compare::{compare, structurally_isomorphic, Difference, Verdict};

/// Errors of evaluation.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("state mapping has {got} entries; the inferred reward machine has {expected} states")]
    MappingLength { got: usize, expected: usize },
    #[error("state mapping names ground-truth state {state}, but the ground-truth machine has {count} states")]
    MappingTarget { state: usize, count: usize },
    /// An inferred machine whose prototypes are not in the dataset it is compared against.
    #[error("{0}")]
    Prototype(String),
    /// The dataset's task cannot be rebuilt.
    #[error(transparent)]
    Task(#[from] crate::task::Error),
    #[error(transparent)]
    Rm(#[from] crate::rm::Error),
    /// The inferred machine's folder or its labeler.
    #[error(transparent)]
    Infer(#[from] crate::infer::Error),
    /// The demonstrations, or the expert's action.
    #[error(transparent)]
    Demo(#[from] crate::demo::DatasetError),
    /// The environment the labeler is judged in.
    #[error(transparent)]
    Env(#[from] crate::env::Error),
}

/// `Result` with evaluation's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
