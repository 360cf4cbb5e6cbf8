//! Off-screen rendering of MuJoCo cameras (EGL or OSMesa) and the pinhole camera model.

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Other(String),
}
