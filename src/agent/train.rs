//! The DQRM training loop: episodes on the MDPRM with epsilon-greedy pick-and-place actions, per-state replay, K updates of the visited states' Q-functions after each episode (every state's with `--update-states all`), greedy evaluations every few episodes, checkpoints.
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use ndarray::{Array3, ArrayView3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

use super::checkpoint::{Checkpoint, Fingerprint};
use super::demonstrations::{check_dataset, demo_transitions};
use super::learner::Learner;
pub use super::learner::{margin, UpdateTiming, MARGIN_RADIUS};
pub use super::log::EvalEpisode;
use super::log::{plot_curves, EvalRow, TrainRow};
use super::mask::ActionMask;
use super::policy::{PathRule, Policy, Shown};
use super::qfunction::{value_bounds, Losses, QFunction, StateQ};
use super::replay::{counterfactuals, goal_candidates, Frame, ReplayBuffer, Transition};
use super::rm_source::{AgentLabeler, AgentRm, RmChoice};
use super::run_dir::RunDir;
pub use super::run_dir::RunMode;
use super::runner::run_episode;
use super::schedule::{EpsilonSchedule, UpdateStates};
use crate::demo::Dataset;
use crate::env::{
    max_steps, EnvConfig, Info, Labeler, Observation, Outcome, Perturbation, PickPlaceEnv,
    RewardMachineEnv, TimeLimit,
};
use crate::infer::LabelingMode;
use crate::nn::backbone::BackboneKind;
use crate::nn::qnet::QNetConfig;
use crate::nn::runtime::SessionOptions;
use crate::rm::{PropositionId, RewardMachine, StateId};
use crate::task::Task;
use crate::{Error, Result};

/// Settings of a training run (`rmi train`'s flags, whose defaults are these).
///
/// The paper's: Adam, lr 1e-4, batch 16, gamma 0.9, epsilon 0.7 -> 0.1, an evaluation every
/// 5 episodes, one pick and one place network per RM state, every parameter trained.
/// Beyond the paper: update rounds that train only the states an episode visited
/// (`update_states`; the paper updates every Q-function after every episode), DQfD's pre-training on the demonstrations (`pretrain_updates`) and its
/// large margin (`demo_margin`), place networks that see what the pick took
/// (`pick_conditioned`), a random start layout per episode (`start_radius`), evaluations
/// over several held-out layouts (`eval_episodes`), and the transition test in the inferred
/// labeling function (`labeling`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DqrmConfig {
    /// Built-in task name or task file.
    pub task: String,
    pub rm: RmChoice,
    /// An `rmi demos` dataset of the task.
    pub demos: PathBuf,
    pub episodes: usize,
    pub seed: u64,
    /// `efficientnet-lite0` (pretrained, default) or `resnet50` (needs `weights`).
    pub backbone: String,
    pub weights: Option<PathBuf>,
    /// Random trunk initialisation instead of pretrained weights (tests).
    pub random_weights: bool,
    pub lr: f32,
    pub batch: usize,
    /// Channels of the Q head's 3x3 convolution.
    pub hidden: usize,
    /// The RM's discount (shaping and TD targets).
    pub gamma: f64,
    pub epsilon_start: f64,
    pub epsilon_end: f64,
    /// The episodes epsilon decays over (`None`: `episodes`). A run extended with `--resume
    /// --episodes N` keeps the horizon it started with; epsilon stays at its end value
    /// after it.
    #[serde(default)]
    pub epsilon_episodes: Option<usize>,
    /// K: update steps of each trained Q-function after each episode.
    pub updates_per_episode: usize,
    /// Which states' Q-functions those K steps train: the states the episode fed
    /// (default), or all of them (every run before this was a setting).
    #[serde(default = "legacy_update_states")]
    pub update_states: UpdateStates,
    /// The target networks take the acting networks' parameters every this many episodes.
    pub target_sync: usize,
    /// Agent transitions kept per RM state (demonstrations are never evicted).
    pub buffer_capacity: usize,
    /// The fraction `f` of each update batch drawn from the state's demonstration
    /// transitions; the rest is drawn from all its transitions, demonstrations included, so
    /// the expected share of demonstrations in a batch is `f + (1 - f) D / (D + A)` for `D`
    /// demonstration and `A` agent transitions in the buffer.
    pub demo_fraction: f64,
    /// The margin `l` of DQfD's large-margin loss on demonstration frames (0: off).
    pub demo_margin: f64,
    /// DQfD's pre-training phase: update steps of every Q-function on its demonstration
    /// transitions alone (with their large-margin samples), before episode 1.
    #[serde(default)]
    pub pretrain_updates: usize,
    /// Counterfactual experiences (CRM): every transition also goes to every other state's buffer.
    pub counterfactual: bool,
    /// The place networks see what the pick took ([`QNetConfig::pick_conditioned`]); off,
    /// they are the paper's (observation and goal prototype only).
    #[serde(default)]
    pub pick_conditioned: bool,
    pub eval_every: usize,
    /// Greedy episodes per evaluation, each on its own held-out layout (the same layouts at
    /// every evaluation of a run, from a seed stream training never draws from).
    #[serde(default = "one")]
    pub eval_episodes: usize,
    pub checkpoint_every: usize,
    /// Radius of the start distribution of training and evaluation episodes (metres): each
    /// draws every block's start uniformly in a disc of this radius around its task start.
    /// `None`: the task's ([`Task::start_radius`], 3 cm unless its file says otherwise).
    #[serde(default, alias = "jitter")]
    pub start_radius: Option<f64>,
    /// How an inferred labeling function decides in the loop (the transition test, or the
    /// paper's eq. 5 alone); the ground truth reads poses either way.
    #[serde(default = "legacy_labeling")]
    pub labeling: LabelingMode,
    /// ONNX Runtime intra-op threads (0: one per core).
    pub threads: usize,
    /// The greedy policy takes another outgoing transition of its RM state when its attempt
    /// at one left the RM where it was ([`PathRule::KeepPaths`]); off, it avoids only picks
    /// that closed on nothing ([`PathRule::AvoidEmptyPicks`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_paths: bool,
    /// After a step on which the RM took no transition, the RM follows the scene back to the
    /// state whose configuration it shows ([`RewardMachineEnv::with_resync`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub resync: bool,
    /// A perturbation of every training and evaluation episode (`hold:random:3`, ...): part
    /// of the environment, never told to the agent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<Perturbation>,
}

impl DqrmConfig {
    /// The episodes epsilon decays over.
    pub fn epsilon_horizon(&self) -> usize {
        self.epsilon_episodes.unwrap_or(self.episodes)
    }

    /// Checks the settings that need no file (the schedule, batch, intervals, gamma, learning
    /// rate, backbone name): what `Dqrm::new` checks first, and `rmi experiment` before
    /// anything of its grid runs.
    pub fn check(&self) -> Result<(EpsilonSchedule, BackboneKind)> {
        let schedule =
            EpsilonSchedule::new(self.epsilon_start, self.epsilon_end, self.epsilon_horizon())?;
        if self.batch == 0 {
            return Err(Error::Usage("--batch must be at least 1".into()));
        }
        if self.eval_every == 0
            || self.eval_episodes == 0
            || self.checkpoint_every == 0
            || self.target_sync == 0
        {
            return Err(Error::Usage(
                "--eval-every, --eval-episodes, --checkpoint-every and --target-sync must be at least 1".into(),
            ));
        }
        if let Some(r) = self.start_radius {
            crate::task::check_start_radius(r)
                .map_err(|e| Error::Usage(format!("--start-radius: {e}")))?;
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0 && self.lr > 0.0 && self.lr.is_finite()) {
            return Err(Error::Usage(format!(
                "gamma {} must be in (0, 1] and the learning rate {} positive",
                self.gamma, self.lr
            )));
        }
        Ok((schedule, BackboneKind::parse(&self.backbone)?))
    }
}

/// Runs from before `eval_episodes` was a setting evaluated one episode.
fn one() -> usize {
    1
}

/// Runs from before `labeling` was a setting labelled with eq. 5 alone.
fn legacy_update_states() -> UpdateStates {
    UpdateStates::All
}

fn legacy_labeling() -> LabelingMode {
    LabelingMode::Eq5
}

impl Default for DqrmConfig {
    fn default() -> Self {
        DqrmConfig {
            task: "stack2".into(),
            rm: RmChoice::GroundTruth,
            demos: PathBuf::new(),
            episodes: 100,
            seed: 0,
            backbone: BackboneKind::EfficientNetLite0.name().into(),
            weights: None,
            random_weights: false,
            lr: 1e-4,
            batch: 16,
            hidden: 64,
            gamma: crate::env::DEFAULT_GAMMA,
            epsilon_start: 0.7,
            epsilon_end: 0.1,
            epsilon_episodes: None,
            updates_per_episode: 16,
            update_states: UpdateStates::Visited,
            target_sync: 2,
            buffer_capacity: 2000,
            demo_fraction: 0.25,
            demo_margin: 0.1,
            pretrain_updates: 160,
            counterfactual: false,
            pick_conditioned: true,
            eval_every: 5,
            eval_episodes: 10,
            checkpoint_every: 10,
            start_radius: None,
            labeling: LabelingMode::Transition,
            threads: 0,
            keep_paths: false,
            resync: false,
            perturbation: None,
        }
    }
}

/// What a run achieved.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub evaluations: usize,
    /// Mean over the last 3 evaluations (fewer when there are fewer).
    pub last3_total_reward: f64,
    pub last3_placement_error: f64,
    /// Mean held-out success rate over the last 3 evaluations.
    pub last3_success: f64,
    pub wall_seconds: f64,
}

/// Times the labeling function inside the environment wrapper.
struct TimedLabeler {
    inner: AgentLabeler,
    seconds: Rc<Cell<f64>>,
}

impl TimedLabeler {
    /// `f`'s result, its wall time added to the labeling seconds.
    fn timed<T>(&mut self, f: impl FnOnce(&mut AgentLabeler) -> T) -> T {
        let t = Instant::now();
        let out = f(&mut self.inner);
        self.seconds
            .set(self.seconds.get() + t.elapsed().as_secs_f64());
        out
    }
}

impl Labeler for TimedLabeler {
    fn labels(&mut self, obs: &Observation, info: &Info) -> crate::env::Result<Vec<PropositionId>> {
        self.timed(|l| l.labels(obs, info))
    }
    fn labels_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        self.timed(|l| l.labels_in(rm, u, obs, info))
    }
    fn begin_episode(&mut self, obs: &Observation) -> crate::env::Result<()> {
        self.timed(|l| l.begin_episode(obs))
    }
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Option<StateId>> {
        self.timed(|l| l.scene_state(rm, u, obs, info))
    }
}

type AgentEnv = TimeLimit<RewardMachineEnv<PickPlaceEnv, TimedLabeler>>;

/// A seed derived from the run's seed, a stream and an index (SplitMix64's finaliser): the
/// RNG of training episode `e`, its environment seed and the evaluation seeds are separate
/// streams, so a resumed run draws exactly what an uninterrupted one does.
pub fn derive_seed(seed: u64, stream: u64, index: u64) -> u64 {
    let mut z = seed
        .wrapping_add(stream.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const RNG_STREAM: u64 = 0;
const TRAIN_ENV_STREAM: u64 = 1;
const EVAL_ENV_STREAM: u64 = 2;
const PRETRAIN_STREAM: u64 = 3;
const HELD_OUT_STREAM: u64 = 4;

/// Update steps between refreshes of the acting networks during DQfD pre-training.
pub const PRETRAIN_ROUND: usize = 2;

/// The stride of the Q head's last convolution ([`QNetConfig::head_stride`]): at 2 the
/// greedy pixel can be any but one in two of a 256-pixel map; at the trunk's 8 a demonstrated
/// place between two cells could not be the greedy one, and Stack-2's greedy place stayed 3
/// pixels (8 mm) from the demonstrated one.
pub const HEAD_STRIDE: usize = 2;

/// A DQRM agent and its run folder.
pub struct Dqrm {
    cfg: DqrmConfig,
    /// The run folder (opened [`RunMode::Inspect`], it is never written to).
    run: RunDir,
    env: AgentEnv,
    rm: RewardMachine,
    /// Builds the update rounds' losses.
    learner: Learner,
    policy: Policy,
    buffers: Vec<ReplayBuffer>,
    schedule: EpsilonSchedule,
    fingerprint: Fingerprint,
    episodes_done: usize,
    /// DQfD pre-training has run in this process (a resumed run never needs it).
    pretrained: bool,
    evals: Vec<EvalRow>,
    label_seconds: Rc<Cell<f64>>,
    task_name: String,
    /// What the greedy policy does after an attempt that left the RM where it was.
    path_rule: PathRule,
    /// The RM follows the scene back.
    resync_on: bool,
}

/// The trunk's pretrained weights: `--weights`, else the backbone's bundled file; none
/// only with `--random-weights`, asked for on purpose.
fn trunk_weights(cfg: &DqrmConfig, backbone: BackboneKind) -> Result<Option<PathBuf>> {
    match (&cfg.weights, cfg.random_weights) {
        (Some(w), false) => Ok(Some(w.clone())),
        (None, false) => Ok(Some(backbone.default_weights().ok_or_else(|| {
            Error::Usage(format!(
                "--backbone {} has no bundled pretrained weights: pass --weights FILE (an ImageNet checkpoint of it), or --random-weights to train from a random initialisation on purpose",
                backbone.name()
            ))
        })?)),
        (Some(_), true) => Err(Error::Usage(
            "--weights and --random-weights exclude each other".into(),
        )),
        (None, true) => Ok(None),
    }
}

/// The SHA-256 of the demonstration transitions as the agent labelled them: their states,
/// actions, labels, rewards and frames.
fn demonstrations_fingerprint(demos: &[(StateId, Transition)]) -> String {
    let mut dh = Sha256::new();
    for (u, t) in demos {
        dh.update(format!(
            "{} {:?} {} {:?} {}",
            u.0, t.action, t.next_state.0, t.labels, t.reward
        ));
        dh.update(t.s.rgb.as_slice().unwrap_or_default());
        dh.update(t.next.rgb.as_slice().unwrap_or_default());
    }
    format!("{:x}", dh.finalize())
}

/// The Q-networks' settings for RM state `u` (its own initialisation seed).
fn state_qnet_config(
    cfg: &DqrmConfig,
    backbone: BackboneKind,
    size: usize,
    u: usize,
) -> QNetConfig {
    QNetConfig {
        backbone,
        height: size,
        width: size,
        batch: cfg.batch,
        place: false,
        hidden: cfg.hidden,
        huber_delta: 1.0,
        seed: derive_seed(cfg.seed, 10, u as u64),
        pretrained: !cfg.random_weights,
        zero_output: true,
        head_stride: HEAD_STRIDE,
        pick_conditioned: cfg.pick_conditioned,
    }
}

fn sha256_file(p: &Path) -> Result<String> {
    let bytes = std::fs::read(p).map_err(|e| Error::io(format!("reading {}", p.display()), e))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

impl Dqrm {
    /// Sets up a run in `out`: checks every input before any training (task, RM folder,
    /// demonstrations, weights), loads the demonstrations into the buffers, builds the
    /// networks, and with `resume` continues from `out`'s checkpoint.
    pub fn new(cfg: DqrmConfig, out: &Path, resume: bool) -> Result<Self> {
        let mode = if resume {
            RunMode::Resume
        } else {
            RunMode::New
        };
        Dqrm::open(cfg, out, mode)
    }

    /// As [`Dqrm::new`], opening the folder as `mode` says.
    pub fn open(mut cfg: DqrmConfig, out: &Path, mode: RunMode) -> Result<Self> {
        if mode == RunMode::Resume && cfg.epsilon_episodes.is_none() {
            // Continuing a run: its epsilon decays over the episodes it started with, whatever
            // `episodes` now asks for.
            if let Ok(old) = RunDir::config::<DqrmConfig>(out) {
                cfg.epsilon_episodes = Some(old.epsilon_horizon());
            }
        }
        let task = Task::load(&cfg.task)?;
        let (schedule, backbone) = cfg.check()?;
        let weights = trunk_weights(&cfg, backbone)?;
        let weights_sha = weights.as_deref().map(sha256_file).transpose()?;

        // The environment: episodes end only on the RM's goal or the time limit.
        let data = Dataset::open(&cfg.demos)?;
        let size = data.demos[0].meta.image_size;
        let env_cfg = EnvConfig {
            size,
            start_radius: cfg.start_radius,
            end_on_success: false,
            perturbation: cfg.perturbation.clone(),
            ..EnvConfig::default()
        };
        let start_radius = cfg.start_radius.unwrap_or_else(|| task.start_radius());
        check_dataset(&data, &task, size)?;
        let mut inner = PickPlaceEnv::new(task.clone(), env_cfg)?;
        let AgentRm {
            rm,
            goal_images,
            fingerprint: rm_fingerprint,
            labeler,
            ..
        } = AgentRm::load(&cfg.rm, &task, cfg.gamma, inner.workcell_mut())?;
        let mut labeler = labeler.with_mode(cfg.labeling);
        let mask = ActionMask::table_region(&inner.workcell().top_camera())?;

        // Demonstration transitions, labelled by the agent's own labeling function, into
        // the buffers of their RM states.
        let demos = demo_transitions(&data, &task, &rm, &mut labeler)?;
        let demos_sha = demonstrations_fingerprint(&demos);
        let n = rm.num_states();
        let candidates: Vec<Vec<StateId>> = (0..n)
            .map(|u| goal_candidates(&rm, StateId(u)))
            .collect::<Result<_>>()?;
        let buffers = demo_buffers(&cfg, &rm, demos)?;

        let fingerprint = run_fingerprint(
            &cfg,
            &task,
            backbone,
            RunIdentity {
                rm: rm_fingerprint,
                rm_states: n,
                weights: weights_sha,
                image_size: size,
                demos: demos_sha,
                start_radius,
            },
        );
        let (mut run, checkpoint) = RunDir::open(out, mode, &fingerprint)?;

        // The networks: a pick and a place Q-network per non-goal state.
        let qs = state_networks(&cfg, backbone, size, &rm, &candidates, weights.as_deref())?;

        let label_seconds = Rc::new(Cell::new(0.0));
        let env = TimeLimit::new(
            RewardMachineEnv::new(
                inner,
                rm.clone(),
                TimedLabeler {
                    inner: labeler,
                    seconds: label_seconds.clone(),
                },
            )
            .with_resync(cfg.resync),
            max_steps(task.num_blocks()),
        )?;

        let keep = checkpoint.as_ref().map(|c| c.meta.episodes_done);
        run.start_logs(keep, &cfg, &fingerprint)?;
        let learner = Learner {
            gamma: cfg.gamma,
            batch: cfg.batch,
            demo_margin: cfg.demo_margin as f32,
            bounds: value_bounds(&rm, cfg.gamma)?,
            timing: UpdateTiming::default(),
        };
        let (keep_paths, resync) = (cfg.keep_paths, cfg.resync);
        let mut agent = Dqrm {
            cfg,
            run,
            env,
            rm,
            learner,
            policy: Policy {
                qs,
                goal_images: goal_images.into_iter().map(Arc::new).collect(),
                candidates,
                mask,
            },
            buffers,
            schedule,
            fingerprint,
            episodes_done: 0,
            pretrained: false,
            evals: Vec::new(),
            label_seconds,
            task_name: task.spec.name.clone(),
            resync_on: resync,
            path_rule: match keep_paths {
                true => PathRule::KeepPaths,
                false => PathRule::AvoidEmptyPicks,
            },
        };
        if let Some(c) = checkpoint {
            agent.restore(c)?;
        }
        Ok(agent)
    }

    /// The reward machine (shaped).
    pub fn reward_machine(&self) -> &RewardMachine {
        &self.rm
    }

    /// Where the update rounds' time has gone so far in this process.
    pub fn update_timing(&self) -> UpdateTiming {
        self.learner.timing
    }

    /// Episodes trained so far.
    pub fn episodes_done(&self) -> usize {
        self.episodes_done
    }

    /// Transitions held by each state's buffer (demonstrations included).
    pub fn buffer_sizes(&self) -> Vec<usize> {
        self.buffers.iter().map(|b| b.len()).collect()
    }

    /// Demonstration transitions held by each state's buffer.
    pub fn demo_sizes(&self) -> Vec<usize> {
        self.buffers.iter().map(|b| b.demo_len()).collect()
    }

    /// The evaluations so far.
    pub fn evaluations(&self) -> &[EvalRow] {
        &self.evals
    }

    /// The action mask.
    pub fn mask(&self) -> &ActionMask {
        &self.policy.mask
    }

    /// The buffer of RM state `u`.
    pub fn buffer(&self, u: StateId) -> &ReplayBuffer {
        &self.buffers[u.0]
    }

    /// The pick Q map (row-major H x W) of state `u` on a top frame, from the acting network
    /// (to look at what a run learned; `None` for goal states).
    pub fn pick_q(&mut self, u: StateId, frame: ArrayView3<'_, u8>) -> Result<Option<Vec<f32>>> {
        match self.policy.qs.get_mut(u.0).and_then(|q| q.as_mut()) {
            Some(q) => q.pick_q(frame).map(Some),
            None => Ok(None),
        }
    }

    /// Opens the run `rmi train` wrote in `dir` at its last complete checkpoint, with the
    /// settings of its `config.json`, to look at what it learned: nothing in the folder is
    /// written (see [`RunMode::Inspect`]), and the run may still be training.
    pub fn open_run(dir: &Path) -> Result<Self> {
        let cfg = Dqrm::run_config(dir)?;
        Dqrm::open(cfg, dir, RunMode::Inspect)
    }

    /// The settings a run folder's `config.json` records.
    pub fn run_config(dir: &Path) -> Result<DqrmConfig> {
        RunDir::config(dir)
    }

    /// The settings of this run.
    pub fn config(&self) -> &DqrmConfig {
        &self.cfg
    }

    /// The start radius episodes draw with (metres).
    pub fn start_radius(&self) -> f64 {
        self.env.inner.inner.workcell().start_radius()
    }

    /// Draws the episodes from here on with start radius `radius` (to evaluate a policy on
    /// another start distribution than it trained on); refused while training a run, whose
    /// checkpoints record its radius.
    pub fn set_start_radius(&mut self, radius: f64) -> Result<()> {
        self.inspecting("the start radius", "--start-radius")?;
        let cell = self.env.inner.inner.workcell_mut();
        cell.task.check_start_region(radius, "--start-radius")?;
        cell.cfg.start_radius = Some(radius);
        Ok(())
    }

    /// Refuses to change `what` of a run opened to train: its checkpoints record it (`flag`
    /// of `rmi train` sets it).
    fn inspecting(&self, what: &str, flag: &str) -> Result<()> {
        match self.run.mode() {
            RunMode::Inspect => Ok(()),
            _ => Err(Error::Usage(format!(
                "{what} of a training run is one of its settings: pass {flag} to rmi train"
            ))),
        }
    }

    /// What the greedy policy does after an attempt that left the RM where it was.
    pub fn path_rule(&self) -> PathRule {
        self.path_rule
    }

    /// Acts under `rule` from here on (to evaluate a run's networks under another rule than
    /// it trained with); refused while training a run, whose checkpoints record its rule.
    pub fn set_path_rule(&mut self, rule: PathRule) -> Result<()> {
        if rule != self.path_rule {
            self.inspecting("the path rule", "--keep-paths")?;
        }
        self.path_rule = rule;
        Ok(())
    }

    /// Whether the RM follows the scene back ([`RewardMachineEnv::with_resync`]).
    pub fn resync(&self) -> bool {
        self.resync_on
    }

    /// Lets the RM follow the scene back from here on, or not (to evaluate a run under
    /// another setting than it trained with); refused while training a run.
    pub fn set_resync(&mut self, on: bool) -> Result<()> {
        if on != self.resync_on {
            self.inspecting("resync", "--resync")?;
        }
        self.env.inner.set_resync(on);
        self.resync_on = on;
        Ok(())
    }

    /// Perturbs the episodes from here on with `p` (to evaluate a policy under a
    /// perturbation it did not train with); refused while training a run.
    pub fn set_perturbation(&mut self, p: Option<Perturbation>) -> Result<()> {
        self.inspecting("the perturbation", "--perturb")?;
        let cell = self.env.inner.inner.workcell_mut();
        if let Some(p) = &p {
            p.check(&cell.task)
                .map_err(|e| Error::Usage(format!("--perturb: {e}")))?;
        }
        cell.cfg.perturbation = p;
        Ok(())
    }

    /// The place Q maps (row-major H x W, one per goal candidate of `u`) of a top frame after a
    /// pick at `pick`, from the acting network (to look at what a run learned; `None` for goal
    /// states).
    pub fn place_q(
        &mut self,
        u: StateId,
        frame: ArrayView3<'_, u8>,
        pick: (usize, usize),
    ) -> Result<Option<Vec<Vec<f32>>>> {
        let goals = self.policy.goals_of(u);
        let g: Vec<&Array3<u8>> = goals.iter().map(|g| g.as_ref()).collect();
        match self.policy.qs.get_mut(u.0).and_then(|q| q.as_mut()) {
            Some(q) => q.place_q(frame, &g, pick).map(Some),
            None => Ok(None),
        }
    }

    /// Trains the remaining episodes (all of them, or up to `stop_after` episodes done),
    /// calling `on_episode` after each with its row and the evaluation it ran, if any.
    pub fn train(
        &mut self,
        stop_after: Option<usize>,
        on_episode: &mut dyn FnMut(&TrainRow, Option<&EvalRow>),
    ) -> Result<Summary> {
        if self.run.mode() == RunMode::Inspect {
            return Err(Error::Usage(format!(
                "{}: opened to look at, not to train; continue it with `rmi train --resume`",
                self.run.path().display()
            )));
        }
        let t0 = Instant::now();
        let end = stop_after
            .unwrap_or(self.cfg.episodes)
            .min(self.cfg.episodes);
        if end > 0 {
            self.pretrain()?;
        }
        while self.episodes_done < end {
            let e = self.episodes_done;
            let row = self.episode(e)?;
            self.run.log_episode(&row)?;
            self.episodes_done += 1;
            let eval = if self.episodes_done.is_multiple_of(self.cfg.eval_every) {
                let episodes = self.evaluate_layouts(&self.evaluation_seeds(), &mut |_| {})?;
                let ev = self.log_evaluation(&episodes)?;
                self.evals.push(ev.clone());
                Some(ev)
            } else {
                None
            };
            if self.episodes_done.is_multiple_of(self.cfg.checkpoint_every)
                || self.episodes_done == self.cfg.episodes
            {
                self.checkpoint()?;
                self.plot()?;
            }
            on_episode(&row, eval.as_ref());
        }
        Ok(self.summary(t0.elapsed().as_secs_f64()))
    }

    /// The environment seeds of the run's evaluation layouts: `eval_episodes` of them on
    /// their own stream, the same at every evaluation.
    pub fn evaluation_seeds(&self) -> Vec<u64> {
        (0..self.cfg.eval_episodes as u64)
            .map(|j| derive_seed(self.cfg.seed, EVAL_ENV_STREAM, j))
            .collect()
    }

    /// `n` environment seeds of layouts for `rmi eval --seed s`: a stream of their own,
    /// neither training's nor the run's evaluations'.
    pub fn held_out_seeds(&self, s: u64, n: usize) -> Vec<u64> {
        let stream = derive_seed(self.cfg.seed, HELD_OUT_STREAM, s);
        (0..n as u64).map(|j| derive_seed(stream, 0, j)).collect()
    }

    /// Appends one evaluation (its episodes) to the logs and returns its row: means over the
    /// episodes, `success` the share that succeeded.
    fn log_evaluation(&mut self, episodes: &[EvalEpisode]) -> Result<EvalRow> {
        let n = episodes.len().max(1) as f64;
        let mean = |f: fn(&EvalEpisode) -> f64| episodes.iter().map(f).sum::<f64>() / n;
        let row = EvalRow {
            episode: self.episodes_done,
            total_reward: mean(|e| e.total_reward),
            placement_error: mean(|e| e.placement_error),
            success: mean(|e| f64::from(u8::from(e.success))),
            steps: mean(|e| e.steps as f64),
        };
        self.run
            .log_evaluation(self.episodes_done, &row, episodes)?;
        Ok(row)
    }

    fn summary(&self, wall_seconds: f64) -> Summary {
        let last: Vec<&EvalRow> = self.evals.iter().rev().take(3).collect();
        let mean = |f: fn(&EvalRow) -> f64| {
            if last.is_empty() {
                f64::NAN
            } else {
                last.iter().map(|r| f(r)).sum::<f64>() / last.len() as f64
            }
        };
        Summary {
            episodes: self.episodes_done,
            evaluations: self.evals.len(),
            last3_total_reward: mean(|r| r.total_reward),
            last3_placement_error: mean(|r| r.placement_error),
            last3_success: mean(|r| r.success),
            wall_seconds,
        }
    }

    /// Draws `curves.png` from this run's evaluations.
    pub fn plot(&self) -> Result<()> {
        if self.evals.is_empty() {
            return Ok(());
        }
        let title = format!(
            "{} — {} RM, seed {}",
            self.task_name,
            self.cfg.rm.agent_name(),
            self.cfg.seed
        );
        plot_curves(
            &self.run.curves_path(),
            &title,
            &[(
                self.cfg.rm.agent_name().to_string(),
                vec![self.evals.clone()],
            )],
        )
    }

    /// One training episode, then the updates.
    fn episode(&mut self, e: usize) -> Result<TrainRow> {
        let t_ep = Instant::now();
        let seed = self.cfg.seed;
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, RNG_STREAM, e as u64));
        let eps = self.schedule.at(e);
        let mut row = TrainRow {
            episode: e + 1,
            epsilon: eps,
            ..TrainRow::default()
        };
        let lab0 = self.label_seconds.get();
        let env_seed = derive_seed(seed, TRAIN_ENV_STREAM, e as u64);
        // The frames of the transitions: each observation's top image, written once.
        let rule = self.path_rule;
        let (policy, env, buffers, rm, counterfactual, run) = (
            &mut self.policy,
            &mut self.env,
            &mut self.buffers,
            &self.rm,
            self.cfg.counterfactual,
            &self.run,
        );
        let new_frame = |rgb: &Array3<u8>| run.write_frame(rgb);
        // The frame the next transition starts from.
        let s: std::cell::RefCell<Option<Frame>> = std::cell::RefCell::new(None);
        let mut outcomes_done = 0;
        let mut fed = vec![false; buffers.len()];
        let end = run_episode(
            env,
            env_seed,
            &mut |u, obs, memory| policy.act(u, obs.top_rgb.view(), eps, rule, memory, &mut rng),
            &mut |obs| {
                *s.borrow_mut() = Some(new_frame(&obs.top_rgb)?);
                Ok(())
            },
            &mut |seen| {
                let step = seen.step;
                let next = new_frame(&step.obs.obs.top_rgb)?;
                if step.info.outcome == Some(Outcome::Done) {
                    outcomes_done += 1;
                }
                let t = Transition {
                    s: s.borrow_mut()
                        .replace(next.clone())
                        .expect("a frame from the reset"),
                    action: seen.action,
                    goal: seen.goal,
                    reward: step.reward,
                    next,
                    next_state: StateId(step.obs.rm_state),
                    terminated: step.terminated,
                    labels: step.info.labels.clone(),
                    place_executed: step.info.outcome != Some(Outcome::NothingGrasped),
                    demo: false,
                };
                store(buffers, &mut fed, rm, counterfactual, seen.u, t)
            },
        )?;
        let trained: Vec<bool> = fed
            .iter()
            .map(|&f| self.cfg.update_states.trains(f))
            .collect();
        row.steps = end.steps;
        row.total_reward = end.total_reward;
        row.placement_error = end.placement_error;
        row.success = end.success;
        row.outcomes_done = outcomes_done;
        row.env_s = end.env_s;
        row.act_s = end.act_s;
        row.label_s = self.label_seconds.get() - lab0;
        row.env_s -= row.label_s;

        let t = Instant::now();
        let l = self.update_round(
            &mut rng,
            self.cfg.updates_per_episode,
            self.cfg.demo_fraction,
            &trained,
        )?;
        row.update_s = t.elapsed().as_secs_f64();
        row.updates = l.pick_steps + l.place_steps;
        let mean = |sum: f64, n: usize| if n > 0 { sum / n as f64 } else { f64::NAN };
        row.loss_pick = mean(l.pick, l.pick_steps);
        row.loss_place = mean(l.place, l.place_steps);
        let t = Instant::now();
        self.end_round((e + 1).is_multiple_of(self.cfg.target_sync))?;
        row.refresh_s = t.elapsed().as_secs_f64();
        row.episode_s = t_ep.elapsed().as_secs_f64();
        Ok(row)
    }

    /// The acting networks take the trained parameters after a round of updates; the target
    /// networks too when `sync`.
    fn end_round(&mut self, sync: bool) -> Result<()> {
        for q in self.policy.qs.iter_mut().flatten() {
            q.refresh()?;
            if sync {
                q.sync_target()?;
            }
        }
        Ok(())
    }

    /// DQfD's pre-training phase (Hester et al. 2018, section 3): before the first episode,
    /// `pretrain_updates` update steps of every Q-function on batches of its demonstration
    /// transitions alone, half of each batch TD samples and half large-margin samples, in
    /// rounds of [`PRETRAIN_ROUND`] steps after which the acting networks take the trained
    /// parameters (so the margin samples follow the pixels the network now prefers), the
    /// target networks every `target_sync` rounds; on its own seed stream. It only runs from
    /// episode 0 and once, so a resumed run (whose checkpoint holds the pre-trained
    /// parameters) never repeats it; [`Dqrm::train`] calls it.
    pub fn pretrain(&mut self) -> Result<()> {
        if self.pretrained || self.episodes_done > 0 {
            return Ok(());
        }
        self.pretrained = true;
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(self.cfg.seed, PRETRAIN_STREAM, 0));
        let rounds = self.cfg.pretrain_updates.div_ceil(PRETRAIN_ROUND);
        for round in 0..rounds {
            let steps = PRETRAIN_ROUND.min(self.cfg.pretrain_updates - round * PRETRAIN_ROUND);
            let every = vec![true; self.buffers.len()];
            let l = self.update_round(&mut rng, steps, 1.0, &every)?;
            self.end_round((round + 1).is_multiple_of(self.cfg.target_sync))?;
            tracing::debug!(
                round = round + 1,
                loss_pick = l.pick / l.pick_steps.max(1) as f64,
                loss_place = l.place / l.place_steps.max(1) as f64,
                "DQfD pre-training"
            );
        }
        Ok(())
    }

    /// One update round of the learner over the buffers (see [`Learner::round`]).
    fn update_round(
        &mut self,
        rng: &mut ChaCha8Rng,
        steps: usize,
        frac: f64,
        states: &[bool],
    ) -> Result<Losses> {
        let Policy {
            qs,
            goal_images,
            candidates,
            mask,
        } = &mut self.policy;
        let shown = Shown {
            goal_images,
            candidates,
            mask,
        };
        self.learner
            .round(qs, &self.buffers, &shown, rng, steps, frac, states)
    }

    /// Greedy episodes (epsilon = 0), one from each environment seed in `seeds`, calling
    /// `progress` after each; nothing is written.
    pub fn evaluate_layouts(
        &mut self,
        seeds: &[u64],
        progress: &mut dyn FnMut(&EvalEpisode),
    ) -> Result<Vec<EvalEpisode>> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let rule = self.path_rule;
        let mut out = Vec::with_capacity(seeds.len());
        for (layout, &layout_seed) in seeds.iter().enumerate() {
            let policy = &mut self.policy;
            let mut trace = Vec::new();
            let end = run_episode(
                &mut self.env,
                layout_seed,
                &mut |u, obs, memory| {
                    policy.act(u, obs.top_rgb.view(), 0.0, rule, memory, &mut rng)
                },
                &mut |_| Ok(()),
                &mut |seen| {
                    trace.push(serde_json::json!({
                        "u": seen.u.0, "action": seen.action, "goal": seen.goal,
                        "outcome": seen.step.info.outcome,
                        "u_next": seen.step.obs.rm_state, "reward": seen.step.reward,
                    }));
                    Ok(())
                },
            )?;
            let e = EvalEpisode {
                layout,
                layout_seed,
                total_reward: end.total_reward,
                placement_error: end.placement_error,
                success: end.success,
                steps: end.steps,
                perturbation: end.perturbation,
                trace,
            };
            progress(&e);
            out.push(e);
        }
        Ok(out)
    }

    /// Writes the checkpoint of the episodes done so far.
    pub fn checkpoint(&self) -> Result<()> {
        let c = Checkpoint::capture(
            &self.fingerprint,
            self.episodes_done,
            self.run.frames_written(),
            &self.policy.qs,
            &self.buffers,
        )?;
        self.run.save_checkpoint(&c)
    }

    /// Continues from checkpoint `c`: its buffers (not when inspecting: the networks are
    /// all a look needs), networks, episode count and evaluations.
    fn restore(&mut self, mut c: Checkpoint) -> Result<()> {
        c.check_states(self.run.path(), self.buffers.len())?;
        if self.run.mode() != RunMode::Inspect {
            let run = &self.run;
            for (u, ts) in c
                .transitions(run.path(), |id| run.read_frame(id))?
                .into_iter()
                .enumerate()
            {
                for t in ts {
                    self.buffers[u].push(t);
                }
            }
        }
        c.restore_networks(&mut self.policy.qs)?;
        self.episodes_done = c.meta.episodes_done;
        self.evals = self.run.evaluations(self.episodes_done)?;
        Ok(())
    }
}

/// Stores an agent transition taken in state `u` (and, with counterfactual experiences, its
/// copy in every other state's buffer). Marks in `fed` every state whose buffer took it.
fn store(
    buffers: &mut [ReplayBuffer],
    fed: &mut [bool],
    rm: &RewardMachine,
    counterfactual: bool,
    u: StateId,
    t: Transition,
) -> Result<()> {
    if counterfactual {
        for (v, c) in counterfactuals(rm, u, &t)? {
            buffers[v.0].push(c);
            fed[v.0] = true;
        }
    }
    buffers[u.0].push(t);
    fed[u.0] = true;
    Ok(())
}

/// One replay buffer per RM state, holding the demonstrations' transitions (and, with
/// counterfactual experiences, each transition's copy in every other state's buffer).
fn demo_buffers(
    cfg: &DqrmConfig,
    rm: &RewardMachine,
    demos: Vec<(StateId, Transition)>,
) -> Result<Vec<ReplayBuffer>> {
    let mut buffers = vec![ReplayBuffer::new(cfg.buffer_capacity); rm.num_states()];
    for (u, t) in demos {
        if cfg.counterfactual {
            for (v, c) in counterfactuals(rm, u, &t)? {
                buffers[v.0].push(c);
            }
        }
        buffers[u.0].push(t);
    }
    Ok(buffers)
}

/// What a run's fingerprint takes from its inputs beyond the configuration.
struct RunIdentity {
    rm: String,
    rm_states: usize,
    weights: Option<String>,
    image_size: usize,
    demos: String,
    /// The start radius episodes draw with (metres).
    start_radius: f64,
}

/// Everything a checkpoint must match to continue this run.
fn run_fingerprint(
    cfg: &DqrmConfig,
    task: &Task,
    backbone: BackboneKind,
    id: RunIdentity,
) -> Fingerprint {
    Fingerprint {
        task: task.id.clone(),
        task_spec: format!(
            "{:x}",
            Sha256::digest(serde_json::to_string(&task.spec).expect("plain data"))
        ),
        agent: cfg.rm.agent_name().into(),
        rm: id.rm,
        rm_states: id.rm_states,
        backbone: backbone.name().into(),
        weights: id.weights,
        image_size: id.image_size,
        batch: cfg.batch,
        hidden: cfg.hidden,
        head_stride: HEAD_STRIDE,
        lr: cfg.lr,
        gamma: cfg.gamma,
        seed: cfg.seed,
        epsilon_episodes: cfg.epsilon_horizon(),
        updates_per_episode: cfg.updates_per_episode,
        update_states: cfg.update_states,
        target_sync: cfg.target_sync,
        buffer_capacity: cfg.buffer_capacity,
        demo_fraction: cfg.demo_fraction,
        demo_margin: cfg.demo_margin,
        pretrain_updates: cfg.pretrain_updates,
        counterfactual: cfg.counterfactual,
        pick_conditioned: cfg.pick_conditioned,
        pick_gain: crate::nn::qnet::PICK_GAIN,
        start_radius: id.start_radius,
        eval_episodes: cfg.eval_episodes,
        labeling: cfg.labeling,
        demos: id.demos,
        keep_paths: cfg.keep_paths,
        resync: cfg.resync,
        perturbation: cfg.perturbation.as_ref().map(|p| p.to_string()),
    }
}

/// A pick and a place Q-network for each non-goal state (`None` for goal states).
fn state_networks(
    cfg: &DqrmConfig,
    backbone: BackboneKind,
    size: usize,
    rm: &RewardMachine,
    candidates: &[Vec<StateId>],
    weights: Option<&Path>,
) -> Result<Vec<Option<StateQ>>> {
    let opts = SessionOptions {
        threads: cfg.threads,
        ..SessionOptions::default()
    };
    let mut qs = Vec::with_capacity(candidates.len());
    for (u, cands) in candidates.iter().enumerate() {
        qs.push(match rm.is_goal(StateId(u)) {
            true => None,
            false => Some(StateQ::new(
                &state_qnet_config(cfg, backbone, size, u),
                weights,
                cands.len(),
                cfg.lr,
                &opts,
            )?),
        });
    }
    Ok(qs)
}
