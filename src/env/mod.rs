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
    /// The labeling function failed on an observation (an inferred labeler's embedder).
    #[error("the labeling function failed: {0}")]
    Labeler(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error(transparent)]
    Sim(#[from] crate::sim::Error),
    #[error(transparent)]
    Render(#[from] crate::render::Error),
    #[error(transparent)]
    Scene(#[from] crate::scene::Error),
    #[error(transparent)]
    Robot(#[from] crate::robot::Error),
    #[error(transparent)]
    Task(#[from] crate::task::Error),
    #[error(transparent)]
    Rm(#[from] crate::rm::Error),
}

/// `Result` with the environments' [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

mod perturb;
mod pick_place;
mod registry;
mod spaces;
mod wrappers;

pub use perturb::{BlockChoice, EpisodePerturbation, Perturbation};
pub use pick_place::{EnvConfig, PickPlace, PickPlaceEnv, Workcell, SETTLE_SECONDS};
pub use registry::{ids, make, make_with, max_steps, task_of, RegisteredEnv, DEFAULT_GAMMA};

pub use spaces::{DType, Space, Value};
pub use wrappers::{GroundTruthLabeler, Labeler, RewardMachineEnv, TimeLimit};

use ndarray::{Array2, Array3};
use serde::Serialize;

use crate::rm::PropositionId;

/// What the pick-and-place environment shows: the top-down RGB and depth images its
/// actions refer to and the front RGB image RM inference uses. It knows nothing of reward
/// machines; [`RewardMachineEnv`] extends it with the RM state ([`WithRmState`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Top-down camera, (H, W, 3), rows top-down.
    pub top_rgb: Array3<u8>,
    /// Top-down metric depth along the optical axis, (H, W), metres.
    pub top_depth: Array2<f32>,
    /// Front camera, (H, W, 3).
    pub front_rgb: Array3<u8>,
}

/// An observation extended by a wrapper with the reward machine's state `u` (the MDPRM's
/// state is the pair). Dereferences to the inner observation, so `obs.top_rgb` reads through.
#[derive(Debug, Clone, PartialEq)]
pub struct WithRmState<O = Observation> {
    /// The inner environment's observation.
    pub obs: O,
    /// The reward machine state `u`.
    pub rm_state: usize,
}

impl<O: ObservationValue> WithRmState<O> {
    /// The observation as a [`Value`] with its `rm_state` entry, moving the arrays. (An
    /// inherent method, so that the inner observation's, reached through `Deref`, never
    /// answers for it and drops the RM state.)
    pub fn into_value(self) -> Value {
        ObservationValue::into_value(self)
    }
    /// A copy as a [`Value`], with its `rm_state` entry.
    pub fn to_value(&self) -> Value {
        ObservationValue::to_value(self)
    }
}

impl<O> std::ops::Deref for WithRmState<O> {
    type Target = O;
    fn deref(&self) -> &O {
        &self.obs
    }
}

impl<O> std::ops::DerefMut for WithRmState<O> {
    fn deref_mut(&mut self) -> &mut O {
        &mut self.obs
    }
}

/// An observation as a [`Value`] of its environment's observation space.
pub trait ObservationValue {
    /// Moves the observation's arrays into a [`Value`] (no copy).
    fn into_value(self) -> Value;
    /// A copy as a [`Value`].
    fn to_value(&self) -> Value;
}

impl ObservationValue for Observation {
    fn into_value(self) -> Value {
        Observation::into_value(self)
    }
    fn to_value(&self) -> Value {
        Observation::to_value(self)
    }
}

impl<O: ObservationValue> ObservationValue for WithRmState<O> {
    fn into_value(self) -> Value {
        with_rm_state(self.obs.into_value(), self.rm_state)
    }
    fn to_value(&self) -> Value {
        with_rm_state(self.obs.to_value(), self.rm_state)
    }
}

/// `v` (a dict) with the entry `rm_state` added.
fn with_rm_state(v: Value, u: usize) -> Value {
    match v {
        Value::Dict(mut d) => {
            d.push(("rm_state".into(), Value::Int(u as i64)));
            Value::Dict(d)
        }
        other => Value::Dict(vec![
            ("obs".into(), other),
            ("rm_state".into(), Value::Int(u as i64)),
        ]),
    }
}

impl Observation {
    /// The observation as a [`Value`], moving its arrays (no copy).
    pub fn into_value(self) -> Value {
        Value::Dict(vec![
            ("top_rgb".into(), Value::U8(self.top_rgb.into_dyn())),
            ("top_depth".into(), Value::F32(self.top_depth.into_dyn())),
            ("front_rgb".into(), Value::U8(self.front_rgb.into_dyn())),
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
        ])
    }
}

/// The observation space for images of `size` x `size` and depth up to `max_depth` metres
/// (the camera's far clipping plane).
pub fn observation_space(size: usize, max_depth: f64) -> Space {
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
    /// This episode's perturbation, its block drawn (`hold:1:3`, `displace:0@2` once the
    /// block was moved back after action 2): for evaluation, never for an agent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<String>,
}

/// Per-episode options of `reset` (gymnasium's `options`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ResetOptions {
    /// The start radius of this episode in metres, instead of the configured one.
    pub start_radius: Option<f64>,
}

/// The result of one `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<O = Observation> {
    pub obs: O,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// An environment in gymnasium's meaning.
pub trait Env {
    /// The action type.
    type Action;
    /// The observation type (a wrapper may extend its inner environment's).
    type Obs;
    /// Starts an episode with `options`. `seed = None` continues the environment's RNG stream.
    fn reset_with(
        &mut self,
        seed: Option<u64>,
        options: &ResetOptions,
    ) -> crate::env::Result<(Self::Obs, Info)>;
    /// Starts an episode with the default options (gymnasium's `reset(seed=...)`).
    fn reset(&mut self, seed: Option<u64>) -> crate::env::Result<(Self::Obs, Info)> {
        self.reset_with(seed, &ResetOptions::default())
    }
    /// Executes one action.
    fn step(&mut self, action: &Self::Action) -> crate::env::Result<Step<Self::Obs>>;
    /// The space observations lie in.
    fn observation_space(&self) -> Space;
    /// The space actions lie in.
    fn action_space(&self) -> Space;
    /// Converts an element of [`Env::action_space`] to an action, rejecting others.
    fn action_from_value(&self, v: &Value) -> crate::env::Result<Self::Action>;
}
