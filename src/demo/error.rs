//! The demonstrations' error enum: a recording setting out of range, a folder that exists, a
//! corrupt file, and the simulator, renderer and task errors met while recording.
use std::path::PathBuf;

use crate::io_error::IoError;

/// `Result` with this module's [`DatasetError`] as the default error type.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;

/// Errors of datasets: always the exact file and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {problem}")]
    Corrupt { path: PathBuf, problem: String },
    #[error("{path}: no demonstrations found (expected demo_NNN folders; record some with `rmi demos --task TASK --out {path}`)")]
    Empty { path: PathBuf },
    /// A recording setting out of range; the message names the flag and what to give.
    #[error("{0}")]
    InvalidSetting(String),
    /// A folder that would be overwritten.
    #[error("{path} exists already: refusing to overwrite a recorded demonstration (a folder without rmi's recording.json cannot be resumed; pass another --out)")]
    Exists { path: PathBuf },
    /// A dataset folder holding another recording than the command would make.
    #[error("{path} holds another recording: {differences}; rerun with its settings to complete it, or pass another --out")]
    OtherRecording { path: PathBuf, differences: String },
    /// A point the expert needs that the top camera does not see.
    #[error("the {what} of block {block} is outside the top camera's view")]
    OutOfView { what: String, block: usize },
    #[error(transparent)]
    Io(#[from] IoError),
    /// The workcell or the expert's environment failed while recording.
    #[error(transparent)]
    Env(#[from] crate::env::Error),
    #[error(transparent)]
    Robot(#[from] crate::robot::Error),
    #[error(transparent)]
    Sim(#[from] crate::sim::Error),
    #[error(transparent)]
    Render(#[from] crate::render::Error),
    #[error(transparent)]
    Task(#[from] crate::task::Error),
}
