//! Gym-style environments: the `Env` contract (gymnasium's reset/step meaning), observations, spaces and wrappers.
//!
//! - `reset(seed)` starts an episode and returns `(observation, info)`; the same seed
//!   gives the same episode, bit for bit.
//! - `step(action)` returns a [`Step`]: `terminated` when the task (or the RM) reached
//!   its goal, `truncated` when a time limit cut the episode. Truncation is not termination.
//! - Observations own their memory: nothing aliases the simulator.

/// Errors of the environments: bad actions and arguments, misuse of the episode protocol.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An action outside the action space.
    #[error("action {action} is not in the action space ({space})")]
    InvalidAction { action: String, space: String },
    /// `step` after the episode ended.
    #[error("step() after the episode terminated: call reset() first")]
    NotReset,
    /// An environment id that is not registered.
    #[error("unknown environment id {id:?}: registered ids are {known}")]
    UnknownId { id: String, known: String },
    /// An argument out of its range.
    #[error("{what}: {reason}")]
    InvalidArgument { what: String, reason: String },
}

mod pick_place;
mod registry;
mod spaces;
mod wrappers;

pub use pick_place::{EnvConfig, PickPlace, PickPlaceEnv, Workcell, SETTLE_SECONDS};
pub use registry::{ids, make, make_with, max_steps, task_of, RegisteredEnv, DEFAULT_GAMMA};

pub use spaces::{DType, Space, Value};
pub use wrappers::{GroundTruthLabeler, Labeler, RewardMachineEnv, TimeLimit};

use ndarray::{Array2, Array3};
use serde::Serialize;

use crate::rm::PropositionId;

/// What an agent sees: the top-down RGB and depth images its actions refer to, the front
/// RGB image RM inference uses, and the RM state (0 without an RM wrapper).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Top-down camera, (H, W, 3), rows top-down.
    pub top_rgb: Array3<u8>,
    /// Top-down metric depth along the optical axis, (H, W), metres.
    pub top_depth: Array2<f32>,
    /// Front camera, (H, W, 3).
    pub front_rgb: Array3<u8>,
    /// The reward machine state `u`.
    pub rm_state: usize,
}

impl Observation {
    /// The observation as a [`Value`], moving its arrays (no copy).
    pub fn into_value(self) -> Value {
        Value::Dict(vec![
            ("top_rgb".into(), Value::U8(self.top_rgb.into_dyn())),
            ("top_depth".into(), Value::F32(self.top_depth.into_dyn())),
            ("front_rgb".into(), Value::U8(self.front_rgb.into_dyn())),
            ("rm_state".into(), Value::Int(self.rm_state as i64)),
        ])
    }

    /// The observation as a [`Value`] of [`observation_space`] (a copy).
    pub fn to_value(&self) -> Value {
        Value::Dict(vec![
            ("top_rgb".into(), Value::U8(self.top_rgb.clone().into_dyn())),
            (
                "top_depth".into(),
                Value::F32(self.top_depth.clone().into_dyn()),
            ),
            (
                "front_rgb".into(),
                Value::U8(self.front_rgb.clone().into_dyn()),
            ),
            ("rm_state".into(), Value::Int(self.rm_state as i64)),
        ])
    }
}

/// The observation space for images of `size` x `size`, depth up to `max_depth` metres (the
/// camera's far clipping plane) and an RM with `num_rm_states` states.
pub fn observation_space(size: usize, max_depth: f64, num_rm_states: usize) -> Space {
    let rgb = Space::Box {
        shape: vec![size, size, 3],
        low: 0.0,
        high: 255.0,
        dtype: DType::U8,
    };
    Space::Dict(vec![
        ("top_rgb".into(), rgb.clone()),
        (
            "top_depth".into(),
            Space::Box {
                shape: vec![size, size],
                low: 0.0,
                high: max_depth,
                dtype: DType::F32,
            },
        ),
        ("front_rgb".into(), rgb),
        (
            "rm_state".into(),
            Space::Discrete {
                n: num_rm_states.max(1),
            },
        ),
    ])
}

/// How the last action's primitive ended.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Outcome {
    /// The block was picked and released at the place point.
    Done,
    /// The gripper closed on nothing at the pick point.
    NothingGrasped,
    /// The block slipped out of the hand on the way.
    Dropped,
    /// The arm cannot reach a pose of the primitive.
    Unreachable { detail: String },
    /// A pixel maps to a point outside the robot's workspace.
    OutsideWorkspace { point: [f64; 3] },
    /// A pixel lies outside the image.
    OutsideImage { pixel: [i64; 2] },
}

/// Per-step facts that are not part of the observation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Info {
    /// Pose of every block: x, y, z, qw, qx, qy, qz (world frame).
    pub object_poses: Vec<[f64; 7]>,
    /// Placement error to the task's goal: mean distance of the blocks to their goals (m).
    pub placement_error: f64,
    /// Ground-truth propositions that hold (the task's labeling function).
    pub true_propositions: Vec<PropositionId>,
    /// Whether every block is within the task's tolerance of its goal.
    pub success: bool,
    /// Outcome of the primitive of the last step (`None` after reset).
    pub outcome: Option<Outcome>,
    /// The environment's own (sparse) reward of the last step.
    pub env_reward: f64,
    /// The reward machine's reward of the last step, when an RM wrapper is on.
    pub rm_reward: Option<f64>,
    /// Propositions the RM wrapper's labeling function returned.
    pub labels: Vec<PropositionId>,
}

/// Per-episode options of `reset` (gymnasium's `options`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ResetOptions {
    /// Block start jitter in metres for this episode, instead of the configured one.
    pub jitter: Option<f64>,
}

/// The result of one `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Observation,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// An environment in gymnasium's meaning.
pub trait Env {
    /// The action type.
    type Action;
    /// Starts an episode with `options`. `seed = None` continues the environment's RNG stream.
    fn reset_with(
        &mut self,
        seed: Option<u64>,
        options: &ResetOptions,
    ) -> crate::Result<(Observation, Info)>;
    /// Starts an episode with the default options (gymnasium's `reset(seed=...)`).
    fn reset(&mut self, seed: Option<u64>) -> crate::Result<(Observation, Info)> {
        self.reset_with(seed, &ResetOptions::default())
    }
    /// Executes one action.
    fn step(&mut self, action: &Self::Action) -> crate::Result<Step>;
    /// The space observations lie in.
    fn observation_space(&self) -> Space;
    /// The space actions lie in.
    fn action_space(&self) -> Space;
    /// Converts an element of [`Env::action_space`] to an action, rejecting others.
    fn action_from_value(&self, v: &Value) -> crate::Result<Self::Action>;
}
