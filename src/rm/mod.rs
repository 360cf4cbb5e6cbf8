//! The reward machine: states, propositions, transitions, rewards, shaping and serialisation.

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Other(String),
}
