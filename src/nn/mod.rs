//! Neural networks on ONNX Runtime: ONNX writer, graph builder, training graphs, backbones.

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{0}")]
    Other(String),
}
