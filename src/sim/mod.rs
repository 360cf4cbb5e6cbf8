//! The safe MuJoCo 2.2 layer: models, data, typed ids, stepping, contacts, Jacobians.

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Other(String),
}
