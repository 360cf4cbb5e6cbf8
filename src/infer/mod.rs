//! Reward machine inference from recorded frames: embeddings, DBSCAN, prototypes, labeling, Algorithm 1.
//!
//! The pipeline of the paper's section "Reward Machine Inference", step by step:
//! crop each frame ([`PixelBox`]), embed it (`phi(s)`, an [`Embedder`]; the
//! deterministic [`ThumbnailEmbedder`] needs no network), optionally reduce it with
//! [`Pca`], cluster all embeddings with [`dbscan()`], take the cluster means and
//! prototypes (eq. 3-4, [`prototypes`]), label every frame (eq. 5,
//! [`LabelingFunction`]), build the abstract demonstrations and run Algorithm 1
//! ([`infer_delta_u`]), and assemble the [`RewardMachine`](crate::rm::RewardMachine).
//! [`infer_reward_machine`] runs it all with parameters chosen from the
//! demonstrations alone ([`choose_parameters`]); [`crate::eval`] judges the result
//! against a ground-truth machine. [`infer_dataset_dir`] runs it on a recording (an rmi
//! dataset or another tool's, [`crate::recording`]) and returns the [`Inference`] that `rmi infer` saves and an agent loads, whose
//! [`InferredLabeler`] labels new frames exactly as inference did.

pub mod algorithm;
pub mod align;
mod clustering;
pub mod crop;
pub mod dbscan;
pub mod inference;
pub mod labeling;
pub mod neighbours;
mod output;
pub mod params;
pub mod pca;
pub mod pipeline;
pub mod prototype;
pub mod thumbnail;
pub mod tone;
pub mod transient;

pub use crate::embed::Embedder;
pub use algorithm::{build_reward_machine, infer_delta_u, AbstractDemo};
pub use clustering::{Clustering, DbscanParams};
pub use crop::PixelBox;
pub use dbscan::{dbscan, dbscan_with_threads, k_distances, radius_neighbours, NeighbourSearch};
pub use inference::{
    infer_dataset_dir, EmbedderSpec, InferConfig, Inference, InferredLabeler, PrototypeImages,
};
pub use labeling::{LabelingFunction, LabelingMode, TRANSITION_SHARE};
pub use output::write_inference_dir;
pub use params::{choose_parameters, ChosenParameters, InferenceParams};
pub use pca::Pca;
pub use pipeline::{
    embed_demo, infer_from_features, infer_reward_machine, Diagnostic, InferenceResult,
};
pub use prototype::{prototypes, Prototype};
pub use thumbnail::ThumbnailEmbedder;
pub use transient::TransientMask;

/// A frame with two or more propositions true: the paper requires at most one.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Overlap {
    pub demo: usize,
    pub frame: usize,
    /// `(proposition index, ||phi(s) - phi(s_i*)||)` of every true proposition.
    pub propositions: Vec<(usize, f64)>,
}

fn overlaps_text(overlaps: &[Overlap]) -> String {
    let mut s: Vec<String> = overlaps
        .iter()
        .take(5)
        .map(|o| {
            let ps: Vec<String> = o
                .propositions
                .iter()
                .map(|(p, d)| format!("p{p} (distance {d:.4})"))
                .collect();
            format!("demo {} frame {}: {}", o.demo, o.frame, ps.join(", "))
        })
        .collect();
    if overlaps.len() > 5 {
        s.push(format!("and {} more frames", overlaps.len() - 5));
    }
    s.join("; ")
}

/// `Result` with this module's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An output (a prototype image, the `--out` folder) that cannot be written as asked.
    #[error("{0}")]
    Output(String),
    #[error(transparent)]
    Io(#[from] crate::io_error::IoError),
    /// The embedder failed on the frames.
    #[error(transparent)]
    Embed(#[from] crate::embed::Error),
    /// A CNN embedder could not be built or run.
    #[error(transparent)]
    Nn(#[from] crate::nn::Error),
    /// The demonstrations could not be read.
    #[error(transparent)]
    Recording(#[from] crate::recording::Error),
    /// The inferred machine could not be built or written.
    #[error(transparent)]
    Rm(#[from] crate::rm::Error),
    #[error(
        "the dataset has no demonstrations; record some first (rmi demos --task TASK --out DIR)"
    )]
    EmptyDataset,
    #[error("demonstration {demo} has {frames} frames; inference needs at least {needed} per demonstration")]
    TooFewFrames {
        demo: usize,
        frames: usize,
        needed: usize,
    },
    #[error("demonstration {demo} frame {frame} has shape {got:?}; expected (height, width, 3) = {expected:?} like the first frame")]
    FrameShape {
        demo: usize,
        frame: usize,
        got: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("frame {frame} of the batch has shape {shape:?}; the thumbnail embedder needs RGB frames of at least {grid}x{grid} pixels (lower --grid or check the crop)")]
    FrameTooSmall {
        frame: usize,
        shape: Vec<usize>,
        grid: usize,
    },
    #[error("crop box x={x} y={y} {width}x{height} does not fit in a {frame_width}x{frame_height} frame; pass a box inside the frame")]
    CropOutside {
        x: usize,
        y: usize,
        width: usize,
        height: usize,
        frame_width: usize,
        frame_height: usize,
    },
    #[error("the embedder returned shape {got:?} for {frames} frames; expected ({frames}, {dim})")]
    EmbeddingShape {
        frames: usize,
        dim: usize,
        got: Vec<usize>,
    },
    #[error("features of demonstration {demo} have {got} columns; the first demonstration has {expected}")]
    FeatureDim {
        demo: usize,
        got: usize,
        expected: usize,
    },
    #[error("demonstration {demo} frame {frame} has a non-finite feature value")]
    NonFinite { demo: usize, frame: usize },
    #[error("parameter {name} = {value}: {reason}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        reason: String,
    },
    #[error("the KD-tree search supports at most {max} dimensions, the features have {dim}; reduce them with PCA (e.g. --pca 8) or use brute force")]
    KdTreeDimension { dim: usize, max: usize },
    #[error("PCA failed: {reason}")]
    Pca { reason: String },
    #[error("no frame-to-frame change above zero in any demonstration: the videos show no motion, so no sub-goal can be told apart; check the recording")]
    NoMotion,
    #[error("no frame-to-frame step was small enough to count as a dwell (the robot never rests); record demonstrations that rest at each sub-goal or pass --min-points and --eps")]
    NoDwell,
    #[error("DBSCAN with eps = {eps:.6} and min points = {min_points} found {found} cluster(s) among {points} frames; at least 2 are needed (the initial state and a sub-goal): raise --eps or lower --min-points, or record longer dwells")]
    TooFewClusters {
        eps: f64,
        min_points: usize,
        found: usize,
        points: usize,
    },
    #[error("with kappa = {kappa:.6}, {count} frames have two or more propositions true ({}); lower --kappa (automatic choice: leave it out)", overlaps_text(.overlaps))]
    PropositionsNotExclusive {
        kappa: f64,
        count: usize,
        overlaps: Vec<Overlap>,
    },
    #[error("no frame of demonstration {demo} is within kappa = {kappa:.6} of a prototype, so it has no abstract state; raise --kappa")]
    DemoNeverLabelled { demo: usize, kappa: f64 },
    /// A file of an inference folder (`rmi infer --out`) is missing, corrupt or disagrees with the others.
    #[error("{}: {problem}; {fix}", path.display())]
    Artifact {
        path: std::path::PathBuf,
        problem: String,
        fix: String,
    },
    #[error("the weights file {} has SHA-256 {found}, but inference recorded {recorded}: restore the file inference used, or re-run rmi infer to infer again with this one", path.display())]
    WeightsChecksum {
        path: std::path::PathBuf,
        recorded: String,
        found: String,
    },
    #[error("the weights file {} that inference used cannot be read ({reason}): restore it, or re-run rmi infer", path.display())]
    WeightsUnreadable {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error("frame {frame} has shape {got:?}; the inferred labeling function was computed on frames of shape {expected:?}: label frames of that size, or re-run rmi infer on demonstrations of this size")]
    LabelFrameShape {
        frame: usize,
        got: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("the transient mask of a {grid}x{grid} grid cannot fill a frame of shape {frame:?} from a reference of shape {reference:?}: label frames of the size inference ran on (its reference frame's), at least {grid} pixels a side")]
    MaskReference {
        frame: Vec<usize>,
        reference: Vec<usize>,
        grid: usize,
    },
    #[error("the embedder gives {embedder}-dimensional phi(s), the labeling function takes {labeling}: build the labeler from one Inference")]
    LabelerDim { embedder: usize, labeling: usize },
}
