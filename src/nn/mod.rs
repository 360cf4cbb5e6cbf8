//! Neural networks on ONNX Runtime: ONNX writer, graph builder, training graphs, backbones.
//!
//! The pieces, bottom up:
//! - [`runtime`]: finds and loads the ONNX Runtime C library, creates sessions;
//! - [`onnx`]: the ONNX protobuf messages (written here from the ONNX spec) and their encoding;
//! - [`graph`]: a small graph builder over the ops the networks need, exporting ONNX models;
//! - [`autodiff`]: reverse-mode differentiation over a builder graph plus Adam, emitted as
//!   ordinary ONNX ops, so that one training step is one plain ONNX model ([`train`] runs it);
//! - [`nchwc`]: the same step lowered to ONNX Runtime's blocked-channel CPU kernels (what a
//!   [`train::Trainer`] runs where they exist), with [`fused`], rmi's own kernels for what
//!   ONNX has no op for (ReLU masks with bias sums, strided depthwise input gradients);
//! - [`torch`]: PyTorch checkpoints (legacy and zip formats) read without torch;
//! - [`backbone`]: EfficientNet-Lite0 (ImageNet weights) and ResNet-50 (torchvision layout);
//! - [`embedder`]: the image embedder phi(s) used by reward machine inference;
//! - [`qnet`]: the fully-convolutional Q-network of the paper and its training graph;
//! - [`window`]: receptive fields through a graph and the training windows they allow (the
//!   Q-network's one-pixel TD loss trained exactly on crops around each action);
//! - [`reference`](mod@reference): a float64 interpreter of builder graphs, the oracle of gradient checks.
//!
//! A training step is one ONNX model run by the ordinary inference library:
//!
//! ```
//! use rmi::nn::autodiff::Adam;
//! use rmi::nn::graph::{DType, Graph, Padding, ParamValue};
//! use rmi::nn::runtime::{tensor_f32, tensor_i64, SessionOptions};
//! use rmi::nn::train::Trainer;
//!
//! # fn main() -> rmi::Result<()> {
//! let mut g = Graph::new();
//! let x = g.input("x", DType::F32, &[Some(2), Some(1), Some(8), Some(8)])?;
//! let w = g.param("w", ParamValue { shape: vec![1, 1, 3, 3], data: vec![0.1; 9] })?;
//! let q = g.conv(x, w, None, 1, Padding::Symmetric, 1)?;
//! let q = g.reshape(q, &[8, 8])?;
//! let a = g.input("a", DType::I64, &[Some(2), Some(2)])?;
//! let t = g.input("t", DType::F32, &[Some(2)])?;
//! let qa = g.gather_nd(q, a)?;
//! let loss = g.huber_loss(qa, t, 1.0)?;
//! let mut trainer = Trainer::new(&g, loss, &[w], Adam::default(), 1e-2, &SessionOptions::default())?;
//! let (xv, av, tv) = (
//!     tensor_f32(&[2, 1, 8, 8], vec![1.0; 128])?,
//!     tensor_i64(&[2, 2], vec![0, 0, 7, 7])?,
//!     tensor_f32(&[2], vec![1.0, -1.0])?,
//! );
//! let l = trainer.step(&[("x", &xv), ("a", &av), ("t", &tv)])?;
//! println!("loss {l}");
//! # Ok(())
//! # }
//! ```

pub mod autodiff;
pub mod backbone;
pub mod embedder;
pub mod fused;
pub mod graph;
pub mod imagenet;
pub mod nchwc;
pub mod onnx;
pub mod qnet;
pub mod reference;
pub mod runtime;
pub mod torch;
pub mod train;
pub mod window;

pub use embedder::CnnEmbedder;
pub use graph::{DType, Graph, Tensor};
pub use runtime::Model;

use std::path::PathBuf;

/// `Result` with this module's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No ONNX Runtime library was found in any of the searched places.
    #[error(
        "ONNX Runtime library not found (looked for {searched}); run scripts/setup.sh, \
         or set ORT_DYLIB_PATH to a libonnxruntime.so of version 1.24 or newer"
    )]
    RuntimeMissing { searched: String },
    /// The library exists but could not be loaded (wrong file, too old, ...).
    #[error(
        "ONNX Runtime library {path} cannot be used: {reason}; run scripts/setup.sh, \
         or set ORT_DYLIB_PATH to a libonnxruntime.so of version 1.24 or newer"
    )]
    RuntimeLoad { path: PathBuf, reason: String },
    /// An ONNX Runtime call failed.
    #[error("ONNX Runtime failed while {context}: {message}")]
    Ort { context: String, message: String },
    /// A graph was built with inconsistent shapes or arguments.
    #[error("graph op {op}: {detail}")]
    Graph { op: String, detail: String },
    /// Reverse-mode differentiation met an op or configuration it cannot differentiate.
    #[error("cannot differentiate op {op} (node {node}): {detail}")]
    NoGradient {
        op: String,
        node: String,
        detail: String,
    },
    /// A checkpoint file could not be read.
    #[error("checkpoint {path}: {detail}")]
    Checkpoint { path: PathBuf, detail: String },
    /// A checkpoint's tensors do not match the architecture.
    #[error(
        "checkpoint does not match {arch}: {} missing, {} unexpected, {} with wrong shape\n{listing}",
        tensors.missing.len(), tensors.unexpected.len(), tensors.wrong_shape.len()
    )]
    CheckpointMismatch {
        arch: String,
        /// Boxed: the three lists would make every `Result` of the crate carry them.
        tensors: Box<TensorMismatch>,
        listing: String,
    },
    /// An input tensor or image has the wrong size.
    #[error("input {name}: expected {expected}, got {got}")]
    InputShape {
        name: String,
        expected: String,
        got: String,
    },
    /// A backbone name that is not known.
    #[error("unknown backbone {name:?}; known backbones: {known}")]
    UnknownBackbone { name: String, known: String },
    /// Pretrained weights were expected but not found.
    #[error(
        "weights for {backbone} not found at {path}; run scripts/setup.sh or pass --weights FILE"
    )]
    WeightsMissing { backbone: String, path: PathBuf },
    /// A backbone without bundled pretrained weights was asked for without a weights file.
    #[error(
        "{backbone} has no bundled pretrained weights: pass --weights FILE (an ImageNet checkpoint of it, e.g. torchvision's {backbone} file from download.pytorch.org/models), or --random-weights to use a random initialisation on purpose"
    )]
    NoPretrainedWeights { backbone: String },
    /// An image file could not be read.
    #[error("image {path}: {detail}")]
    Image { path: PathBuf, detail: String },
    /// A training or inference session was used with the wrong named value.
    #[error("{what} {name:?} is not known to this model; known: {known}")]
    UnknownName {
        what: String,
        name: String,
        known: String,
    },
    /// A model or checkpoint file could not be read or written.
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
}

/// The tensors of a checkpoint that do not match an architecture (name, shape).
#[derive(Debug, Clone, PartialEq)]
pub struct TensorMismatch {
    pub missing: Vec<(String, Vec<usize>)>,
    pub unexpected: Vec<(String, Vec<usize>)>,
    /// (name, the architecture's shape, the checkpoint's shape).
    pub wrong_shape: Vec<(String, Vec<usize>, Vec<usize>)>,
}

/// Converts an `ort` error into this module's error, naming what was being done.
pub(crate) fn ort_err<E: std::fmt::Display>(context: impl Into<String>) -> impl FnOnce(E) -> Error {
    let context = context.into();
    move |e| Error::Ort {
        context,
        message: e.to_string(),
    }
}

/// Shorthand for a [`Error::Graph`] error.
pub(crate) fn graph_err(op: &str, detail: impl Into<String>) -> Error {
    Error::Graph {
        op: op.to_string(),
        detail: detail.into(),
    }
}
