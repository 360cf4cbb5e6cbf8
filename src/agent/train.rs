//! The DQRM training loop: episodes on the MDPRM with epsilon-greedy pick-and-place actions, per-state replay, K updates of every Q-function after each episode, greedy evaluations every few episodes, checkpoints.
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use ndarray::{Array3, ArrayView3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

use super::checkpoint::{
    checkpoint_dir, Checkpoint, CheckpointMeta, Fingerprint, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
};
use super::demonstrations::{check_dataset, demo_transitions};
use super::log::{
    plot_curves, write_atomic, CsvLog, EvalRow, TrainRow, EVAL_EPISODES_HEADER, EVAL_HEADER,
    TRAIN_HEADER,
};
use super::mask::ActionMask;
use super::policy::{row_col, Policy};
use super::qfunction::{td_target, value_bounds, Losses, StateQ};
use super::replay::{counterfactuals, goal_candidates, Frame, ReplayBuffer, Transition};
use super::rm_source::{AgentLabeler, AgentRm, RmChoice};
use super::runner::run_episode;
use super::schedule::EpsilonSchedule;
use crate::demo::Dataset;
use crate::env::{
    max_steps, EnvConfig, Info, Labeler, Observation, Outcome, PickPlaceEnv, RewardMachineEnv,
    TimeLimit,
};
use crate::infer::LabelingMode;
use crate::nn::backbone::BackboneKind;
use crate::nn::graph::ParamValue;
use crate::nn::qnet::QNetConfig;
use crate::nn::runtime::SessionOptions;
use crate::rm::{PropositionId, RewardMachine, StateId};
use crate::task::Task;
use crate::{Error, Result};

/// Settings of a training run (`rmi train`'s flags, whose defaults are these).
///
/// The paper's: Adam, lr 1e-4, batch 16, gamma 0.9, epsilon 0.7 -> 0.1, an evaluation every
/// 5 episodes, one pick and one place network per RM state, every parameter trained.
/// Beyond the paper: DQfD's pre-training on the demonstrations (`pretrain_updates`) and its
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
    /// K: update steps of every Q-function after each episode.
    pub updates_per_episode: usize,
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

fn check_loss(u: usize, head: &str, l: f32) -> Result<()> {
    if l.is_finite() {
        return Ok(());
    }
    Err(Error::Usage(format!(
        "the TD loss of state u{u}'s {head} network is {l}: training diverged; lower --lr"
    )))
}

/// The distance (Chebyshev, pixels) from a demonstrated action beyond which the large
/// margin is whole: [`margin`] grows linearly up to it (a pixel is about 2.7 mm on the table,
/// a block's top face about 18 pixels wide in a 256-pixel top image).
pub const MARGIN_RADIUS: usize = 4;

/// The stride of the Q head's last convolution ([`QNetConfig::head_stride`]): at 2 the
/// greedy pixel can be any but one in two of a 256-pixel map; at the trunk's 8 a demonstrated
/// place between two cells could not be the greedy one, and Stack-2's greedy place stayed 3
/// pixels (8 mm) from the demonstrated one.
pub const HEAD_STRIDE: usize = 2;

/// The most large-margin samples one demonstration frame gives per batch.
pub const MARGIN_SAMPLES: usize = 8;

/// The least distance (Chebyshev, pixels) between the margin samples of one frame.
pub const MARGIN_SPACING: usize = 2;

/// DQfD's margin `l(a_E, a)` for pixel actions: 0 at the demonstrated pixel, `l * d / R`
/// at Chebyshev distance `d` up to `R` = [`MARGIN_RADIUS`], `l` beyond. Graded rather than
/// DQfD's constant `l` for every other action because neighbouring pixels are nearly the same
/// action: a constant margin one pixel away would ask a smooth map for a step it cannot
/// make, and none within a radius would leave the greedy action anywhere in it (placements
/// up to a centimetre off).
pub fn margin(l: f32, demo: (usize, usize), a: (usize, usize)) -> f32 {
    let d = demo.0.abs_diff(a.0).max(demo.1.abs_diff(a.1));
    l * (d.min(MARGIN_RADIUS) as f32 / MARGIN_RADIUS as f32)
}

/// Per round: (state, head, frame, candidate, pick, demonstrated pixel) -> (`Q(s, a_E)`,
/// violators).
type MarginMaps = std::collections::HashMap<
    (
        usize,
        bool,
        *const Array3<u8>,
        usize,
        (usize, usize),
        (usize, usize),
    ),
    (f32, Vec<Violator>),
>;

/// A margin violator: its candidate (always the demonstration's own for the pick head) and
/// pixel.
type Violator = (usize, (usize, usize));

/// One sample of an update batch.
struct Sample {
    frame: Arc<Array3<u8>>,
    /// The goal candidate (place head).
    goal: usize,
    /// The executed pick (what a pick-conditioned place head sees).
    pick: (usize, usize),
    px: (usize, usize),
    y: f32,
}

/// A DQRM agent and its run folder.
pub struct Dqrm {
    cfg: DqrmConfig,
    out: PathBuf,
    /// How the run folder was opened: [`RunMode::Inspect`] never writes to it.
    mode: RunMode,
    env: AgentEnv,
    rm: RewardMachine,
    /// The range of returns from each state (bootstrapped values are clipped to it).
    bounds: Vec<(f64, f64)>,
    policy: Policy,
    buffers: Vec<ReplayBuffer>,
    schedule: EpsilonSchedule,
    fingerprint: Fingerprint,
    episodes_done: usize,
    /// DQfD pre-training has run in this process (a resumed run never needs it).
    pretrained: bool,
    agent_frames: usize,
    /// The run's logs (none when inspecting).
    logs: Option<RunLogs>,
    evals: Vec<EvalRow>,
    label_seconds: Rc<Cell<f64>>,
    task_name: String,
    timing: UpdateTiming,
}

/// How [`Dqrm::open`] opens a run folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunMode {
    /// A new run: the folder must hold none.
    New,
    /// Continue the run in the folder from its checkpoint (or from episode 0 when it stopped
    /// before its first).
    Resume,
    /// Look at the run at its last complete checkpoint, to evaluate it or read its networks:
    /// nothing in the folder is written, and the run may still be training.
    Inspect,
}

/// The logs a training run appends to.
struct RunLogs {
    train: CsvLog,
    eval: CsvLog,
    eval_episodes: CsvLog,
}

/// One greedy evaluation episode on a held-out layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalEpisode {
    /// Index of the layout among the run's evaluation layouts.
    pub layout: usize,
    /// The environment seed the layout was drawn from.
    pub layout_seed: u64,
    pub total_reward: f64,
    /// Mean distance of the blocks to their goals at the end (m): evaluation only.
    pub placement_error: f64,
    /// Every block within the task's tolerance at the end (poses): evaluation only.
    pub success: bool,
    pub steps: usize,
    /// What the greedy policy did, step by step (for reading a run, not for training).
    #[serde(skip)]
    pub trace: Vec<serde_json::Value>,
}

/// Where the update rounds' time went, summed over the run (for `rmi bench train`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateTiming {
    /// Computing TD targets: `V^{u'}(s')` of next frames not yet cached this round.
    pub targets_s: f64,
    /// Values computed for targets (two forward passes each, double DQN).
    pub target_values: usize,
    /// Finding the large-margin samples of demonstration frames.
    pub margin_s: f64,
    /// Q maps computed for margins (one forward pass each, batched over candidates).
    pub margin_maps: usize,
    /// The windowed Adam steps themselves.
    pub steps_s: f64,
    /// Adam steps taken.
    pub steps: usize,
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

/// The entry `key` of a run's `config.json` (`config` or `fingerprint`); a file that is not
/// one is refused with its path, followed by `hint`.
fn run_config_entry<T: serde::de::DeserializeOwned>(
    path: &Path,
    key: &str,
    hint: &str,
) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| serde_json::from_value(v[key].clone()).ok())
        .ok_or_else(|| {
            Error::Usage(format!(
                "{}: not the config.json of an rmi training run{hint}",
                path.display()
            ))
        })
}

/// The run folder: a new run never overwrites one, and `--resume` continues only a run of
/// the same fingerprint, from its checkpoint (from episode 0 if it stopped before its
/// first). Returns the checkpoint to restore.
fn open_run_folder(
    out: &Path,
    resume: bool,
    fingerprint: &Fingerprint,
) -> Result<Option<Checkpoint>> {
    let checkpoint = if resume && !Checkpoint::exists(out) && out.join("config.json").is_file() {
        // Stopped before its first checkpoint: nothing to continue from but its settings,
        // which must be this run's; it starts again from episode 0.
        let old: Fingerprint = run_config_entry(
            &out.join("config.json"),
            "fingerprint",
            "; --resume needs a run folder written by `rmi train`",
        )?;
        let diff = old.differences(fingerprint);
        if !diff.is_empty() {
            return Err(Error::Usage(format!(
                "{}: this run folder is another run's and cannot be resumed by this one: {}; resume with the run's own settings or train into another --out",
                out.display(),
                diff.join("; ")
            )));
        }
        tracing::warn!(
            "{} has no checkpoint yet (the run stopped before its first): training from episode 0",
            out.display()
        );
        None
    } else if resume {
        Some(Checkpoint::load(out, fingerprint)?)
    } else {
        if checkpoint_dir(out).exists() || out.join("eval.csv").exists() {
            return Err(Error::Usage(format!(
                "{} holds a training run already: pass --resume to continue it, or another --out",
                out.display()
            )));
        }
        None
    };
    std::fs::create_dir_all(out.join("frames"))
        .map_err(|e| Error::io(format!("creating {}", out.join("frames").display()), e))?;
    Ok(checkpoint)
}

fn sha256_file(p: &Path) -> Result<String> {
    let bytes = std::fs::read(p).map_err(|e| Error::io(format!("reading {}", p.display()), e))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

fn frame_path(out: &Path, id: usize) -> PathBuf {
    out.join("frames").join(format!("{id:07}.png"))
}

fn read_frame(p: &Path) -> Result<Array3<u8>> {
    crate::frame_io::read_rgb(p).map_err(|e| {
        Error::Usage(format!(
            "{}: cannot read a replay frame ({}); the run folder is damaged, train into a new --out",
            p.display(),
            e.reason
        ))
    })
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
            if let Ok(old) = Dqrm::run_config(out) {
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
        let checkpoint = match mode {
            RunMode::Inspect => Some(Checkpoint::load_latest(out, &fingerprint)?),
            _ => open_run_folder(out, mode == RunMode::Resume, &fingerprint)?,
        };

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
            ),
            max_steps(task.num_blocks()),
        )?;

        let keep = checkpoint.as_ref().map(|c| c.meta.episodes_done);
        let logs = match mode {
            RunMode::Inspect => None,
            _ => Some(open_logs(out, keep, &cfg, &fingerprint)?),
        };
        let bounds = value_bounds(&rm, cfg.gamma)?;
        let mut agent = Dqrm {
            cfg,
            out: out.to_path_buf(),
            mode,
            env,
            rm,
            bounds,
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
            agent_frames: 0,
            logs,
            evals: Vec::new(),
            label_seconds,
            timing: UpdateTiming::default(),
            task_name: task.spec.name.clone(),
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
        self.timing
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
        run_config_entry(
            &dir.join("config.json"),
            "config",
            "; pass the folder `rmi train --out` wrote",
        )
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
        if self.mode != RunMode::Inspect {
            return Err(Error::Usage(
                "the start radius of a training run is one of its settings: pass --start-radius to rmi train".into(),
            ));
        }
        let cell = self.env.inner.inner.workcell_mut();
        cell.task.check_start_region(radius, "--start-radius")?;
        cell.cfg.start_radius = Some(radius);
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
        if self.mode == RunMode::Inspect {
            return Err(Error::Usage(format!(
                "{}: opened to look at, not to train; continue it with `rmi train --resume`",
                self.out.display()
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
            self.logs_mut()?.train.append(&row.csv())?;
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

    fn logs_mut(&mut self) -> Result<&mut RunLogs> {
        let out = self.out.display().to_string();
        self.logs.as_mut().ok_or_else(|| {
            Error::Usage(format!("{out}: opened to look at: it has no logs to write"))
        })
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
        let episode = self.episodes_done;
        let logs = self.logs_mut()?;
        logs.eval.append(&row.csv())?;
        for e in episodes {
            logs.eval_episodes.append(&format!(
                "{episode},{},{},{:.6},{:.6},{},{}",
                e.layout,
                e.layout_seed,
                e.total_reward,
                e.placement_error,
                u8::from(e.success),
                e.steps
            ))?;
        }
        let p = self.out.join("eval_actions.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| Error::io(format!("opening {}", p.display()), e))?;
        for e in episodes {
            let line =
                serde_json::json!({ "episode": episode, "layout": e.layout, "steps": e.trace });
            std::io::Write::write_all(&mut f, format!("{line}\n").as_bytes())
                .map_err(|e| Error::io(format!("writing {}", p.display()), e))?;
        }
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
            &self.out.join("curves.png"),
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
        let out = self.out.clone();
        let frames = Cell::new(self.agent_frames);
        let new_frame = |rgb: &Array3<u8>| -> Result<Frame> {
            let f = write_frame(&out, frames.get(), rgb)?;
            frames.set(frames.get() + 1);
            Ok(f)
        };
        let (policy, env, buffers, rm, counterfactual) = (
            &mut self.policy,
            &mut self.env,
            &mut self.buffers,
            &self.rm,
            self.cfg.counterfactual,
        );
        // The frame the next transition starts from.
        let s: std::cell::RefCell<Option<Frame>> = std::cell::RefCell::new(None);
        let mut outcomes_done = 0;
        let end = run_episode(
            env,
            env_seed,
            &mut |u, obs, avoid| policy.act(u, obs.top_rgb.view(), eps, avoid, &mut rng),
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
                store(buffers, rm, counterfactual, seen.u, t)
            },
        )?;
        row.steps = end.steps;
        row.total_reward = end.total_reward;
        row.placement_error = end.placement_error;
        row.success = end.success;
        row.outcomes_done = outcomes_done;
        row.env_s = end.env_s;
        row.act_s = end.act_s;
        self.agent_frames = frames.get();
        row.label_s = self.label_seconds.get() - lab0;
        row.env_s -= row.label_s;

        let t = Instant::now();
        let l = self.update_all(
            &mut rng,
            self.cfg.updates_per_episode,
            self.cfg.demo_fraction,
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
            let l = self.update_all(&mut rng, steps, 1.0)?;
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

    /// TD targets of a batch (eq. 2 with cross-state bootstrapping): `V^{u'}(s')` from the
    /// networks of each transition's own next RM state (double DQN), clipped to the returns
    /// the RM can pay from `u'` ([`value_bounds`]), cached per round.
    fn targets(
        &mut self,
        batch: &[Transition],
        cache: &mut std::collections::HashMap<(usize, *const Array3<u8>), f32>,
    ) -> Result<Vec<f32>> {
        let mut targets = Vec::with_capacity(batch.len());
        for t in batch {
            let v = if t.terminated {
                0.0
            } else {
                let key = (t.next_state.0, Arc::as_ptr(&t.next.rgb));
                match cache.get(&key) {
                    Some(&v) => v,
                    None => {
                        let q = self.policy.qs[t.next_state.0].as_mut().ok_or_else(|| {
                            Error::Usage(format!(
                                "a transition into u{} is not terminal but u{} has no Q-function",
                                t.next_state.0, t.next_state.0
                            ))
                        })?;
                        let v = q.value(t.next.rgb.view(), &self.policy.mask)?;
                        self.timing.target_values += 1;
                        cache.insert(key, v);
                        v
                    }
                }
            };
            let (lo, hi) = self.bounds[t.next_state.0];
            let v = (v as f64).clamp(lo, hi);
            targets.push(td_target(t.reward, self.cfg.gamma, t.terminated, v) as f32);
        }
        Ok(targets)
    }

    /// The large-margin samples of DQfD (Hester et al. 2018) for a batch: on each
    /// demonstration frame of the batch, the acting network's masked pixels `a != a_E` that
    /// violate the margin, `Q(s, a) + l(a_E, a) > Q(s, a_E)` ([`margin`], `l` =
    /// `--demo-margin`), best first and each more than [`MARGIN_SPACING`] from the ones
    /// before: the k-th occurrence of a demonstration in the batch gives a sample that
    /// regresses its k-th violator to `Q(s, a_E) - l(a_E, a)`, the subgradient of
    /// `max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E)` there, through the same one-pixel loss. Each
    /// replaces one of the batch's agent samples (in a demonstrations-only batch of
    /// pre-training, one of its second half). The TD loss alone only lowers pixels the agent
    /// has tried; this lowers, on the frames a demonstrator showed, whatever pixels the
    /// network wrongly prefers.
    ///
    /// The place head's actions are (goal candidate, pixel) pairs, so its violators come from
    /// every candidate's map after the demonstrated pick: the greedy place maximises over
    /// candidates too, and the margin of DQfD is over the whole action set. A pixel of
    /// another candidate's map is the same physical place as on the demonstration's, so its
    /// margin is graded by the pixel distance alone. Without this a candidate never shown
    /// after a pick (Place-2: the first block's goal after the second block's pick) is never
    /// lowered there, and the greedy place sends the block to the other block's goal.
    fn apply_margin(
        &mut self,
        u: usize,
        place: bool,
        batch: &[Transition],
        samples: &mut [Sample],
        maps: &mut MarginMaps,
    ) -> Result<()> {
        let l = self.cfg.demo_margin as f32;
        if l <= 0.0 {
            return Ok(());
        }
        // The samples a margin sample may replace (taken from the back) and the
        // demonstration samples that give them.
        let agent: Vec<usize> = (0..batch.len()).filter(|&k| !batch[k].demo).collect();
        let mut slots: Vec<usize> = if agent.is_empty() {
            (batch.len() / 2..batch.len()).collect()
        } else {
            agent
        };
        let sources: Vec<usize> = (0..batch.len())
            .filter(|&k| batch[k].demo && !slots.contains(&k))
            .collect();
        let goals = self.policy.goals_of(StateId(u));
        let mut seen: std::collections::HashMap<_, usize> = std::collections::HashMap::new();
        for i in sources {
            let t = &batch[i];
            if slots.is_empty() {
                break;
            }
            // The acting networks do not change within a round: one list of violators per
            // demonstration frame, head, candidate and demonstrated pixel.
            let (er, ec) = samples[i].px;
            let pick = row_col(t.action.pick);
            let key = (u, place, Arc::as_ptr(&t.s.rgb), t.goal, pick, (er, ec));
            if let std::collections::hash_map::Entry::Vacant(slot) = maps.entry(key) {
                let q = self.policy.qs[u].as_mut().expect("a non-goal state");
                let own = t.goal.min(goals.len() - 1);
                let all: Vec<Vec<f32>> = if place {
                    let g: Vec<&Array3<u8>> = goals.iter().map(|g| g.as_ref()).collect();
                    q.place_q(t.s.rgb.view(), &g, pick)?
                } else {
                    vec![q.pick_q(t.s.rgb.view())?]
                };
                self.timing.margin_maps += 1;
                let w = self.policy.mask.shape().1;
                let mine = if place { own } else { 0 };
                let demo_q = all[mine][er * w + ec];
                let e = (er, ec);
                // Per map, its violators; then the worst over all maps, by how far each
                // exceeds its floor.
                let mut vs: Vec<(f32, Violator)> = Vec::new();
                for (k, map) in all.iter().enumerate() {
                    let floor = |r: usize, c: usize| {
                        ((k, (r, c)) != (mine, e)).then(|| demo_q - margin(l, e, (r, c)))
                    };
                    for px in self
                        .policy
                        .mask
                        .violators(map, floor, MARGIN_SPACING, MARGIN_SAMPLES)
                    {
                        let excess = map[px.0 * w + px.1] - floor(px.0, px.1).unwrap_or(demo_q);
                        vs.push((excess, (if place { k } else { own }, px)));
                    }
                }
                vs.sort_by(|a, b| b.0.total_cmp(&a.0));
                vs.truncate(MARGIN_SAMPLES);
                let vs: Vec<Violator> = vs.into_iter().map(|(_, v)| v).collect();
                tracing::trace!(u, place, demo = ?(er, ec), demo_q, violators = vs.len(), "margin samples");
                slot.insert((demo_q, vs));
            }
            let (demo_q, violators) = &maps[&key];
            let k = seen.entry((Arc::as_ptr(&t.s.rgb), t.goal)).or_insert(0);
            if let Some(&(goal, px)) = violators.get(*k) {
                *k += 1;
                let j = slots.pop().expect("checked above");
                samples[j] = Sample {
                    frame: t.s.rgb.clone(),
                    goal,
                    pick,
                    px,
                    y: demo_q - margin(l, (er, ec), px),
                };
            }
        }
        Ok(())
    }

    /// K update steps of every non-goal state's Q-functions from its own buffer: the pick
    /// head on a batch of all its transitions, the place head on a batch of those whose
    /// place was executed, each with its large-margin samples. TD targets come from the
    /// acting networks, which hold the parameters as they were before this round.
    fn update_all(&mut self, rng: &mut ChaCha8Rng, steps: usize, frac: f64) -> Result<Losses> {
        let mut total = Losses::default();
        let mut cache = std::collections::HashMap::new();
        let mut maps = MarginMaps::new();
        let n = self.cfg.batch;
        for u in 0..self.policy.qs.len() {
            if self.policy.qs[u].is_none() || self.buffers[u].is_empty() {
                continue;
            }
            for _ in 0..steps {
                let picks: Vec<Transition> = self.buffers[u]
                    .sample(n, frac, rng)
                    .into_iter()
                    .cloned()
                    .collect();
                let places: Vec<Transition> = self.buffers[u]
                    .sample_where(n, frac, rng, |t| t.place_executed)
                    .into_iter()
                    .cloned()
                    .collect();
                for (place, batch) in [(false, &picks), (true, &places)] {
                    if batch.is_empty() {
                        continue;
                    }
                    let clock = Instant::now();
                    let y = self.targets(batch, &mut cache)?;
                    self.timing.targets_s += clock.elapsed().as_secs_f64();
                    let mut samples: Vec<Sample> = batch
                        .iter()
                        .zip(y)
                        .map(|(t, y)| Sample {
                            frame: t.s.rgb.clone(),
                            goal: t.goal.min(self.policy.candidates[u].len() - 1),
                            pick: row_col(t.action.pick),
                            px: row_col(if place { t.action.place } else { t.action.pick }),
                            y,
                        })
                        .collect();
                    let clock = Instant::now();
                    self.apply_margin(u, place, batch, &mut samples, &mut maps)?;
                    self.timing.margin_s += clock.elapsed().as_secs_f64();
                    let clock = Instant::now();
                    let frames: Vec<ArrayView3<'_, u8>> =
                        samples.iter().map(|s| s.frame.view()).collect();
                    let px: Vec<(usize, usize)> = samples.iter().map(|s| s.px).collect();
                    let y: Vec<f32> = samples.iter().map(|s| s.y).collect();
                    let goals: Vec<ArrayView3<'_, u8>> = samples
                        .iter()
                        .map(|s| {
                            self.policy.goal_images[self.policy.candidates[u][s.goal].0].view()
                        })
                        .collect();
                    let q = self.policy.qs[u].as_mut().expect("checked above");
                    if place {
                        let picks: Vec<(usize, usize)> = samples.iter().map(|s| s.pick).collect();
                        let l = q.update_place(&frames, &goals, &picks, &px, &y)?;
                        check_loss(u, "place", l)?;
                        total.place += l as f64;
                        total.place_steps += 1;
                    } else {
                        let l = q.update_pick(&frames, &px, &y)?;
                        check_loss(u, "pick", l)?;
                        total.pick += l as f64;
                        total.pick_steps += 1;
                    }
                    self.timing.steps_s += clock.elapsed().as_secs_f64();
                    self.timing.steps += 1;
                }
            }
        }
        Ok(total)
    }

    /// Greedy episodes (epsilon = 0), one from each environment seed in `seeds`, calling
    /// `progress` after each; nothing is written.
    pub fn evaluate_layouts(
        &mut self,
        seeds: &[u64],
        progress: &mut dyn FnMut(&EvalEpisode),
    ) -> Result<Vec<EvalEpisode>> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut out = Vec::with_capacity(seeds.len());
        for (layout, &layout_seed) in seeds.iter().enumerate() {
            let policy = &mut self.policy;
            let mut trace = Vec::new();
            let end = run_episode(
                &mut self.env,
                layout_seed,
                &mut |u, obs, avoid| policy.act(u, obs.top_rgb.view(), 0.0, avoid, &mut rng),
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
                trace,
            };
            progress(&e);
            out.push(e);
        }
        Ok(out)
    }

    /// Writes the checkpoint of the episodes done so far.
    pub fn checkpoint(&self) -> Result<()> {
        let mut tensors = std::collections::HashMap::new();
        let mut steps = Vec::new();
        for (u, q) in self.policy.qs.iter().enumerate() {
            match q {
                Some(q) => {
                    let (ts, st) = q.export_state()?;
                    for (k, v) in ts {
                        tensors.insert(format!("u{u}.{k}"), v);
                    }
                    for (k, v) in q.target_params() {
                        tensors.insert(format!("u{u}.target.{k}"), v);
                    }
                    steps.push(Some(st));
                }
                None => steps.push(None),
            }
        }
        let meta = CheckpointMeta {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            fingerprint: self.fingerprint.clone(),
            episodes_done: self.episodes_done,
            agent_frames: self.agent_frames,
            buffers: self
                .buffers
                .iter()
                .map(|b| b.agent().filter_map(|t| t.stored()).collect())
                .collect(),
            steps,
        };
        Checkpoint { meta, tensors }.save(&self.out)
    }

    fn restore(&mut self, mut c: Checkpoint) -> Result<()> {
        let m = &c.meta;
        if m.buffers.len() != self.buffers.len() || m.steps.len() != self.policy.qs.len() {
            return Err(Error::Usage(format!(
                "{}: the checkpoint has {} state buffers, this RM has {} states",
                checkpoint_dir(&self.out).display(),
                m.buffers.len(),
                self.buffers.len()
            )));
        }
        let mut frames: std::collections::HashMap<usize, Arc<Array3<u8>>> =
            std::collections::HashMap::new();
        let mut frame = |id: usize| -> Result<Frame> {
            if id >= m.agent_frames {
                return Err(Error::Usage(format!(
                    "{}: a buffer refers to frame {id}, beyond the {} frames it recorded; the checkpoint is damaged",
                    checkpoint_dir(&self.out).display(),
                    m.agent_frames
                )));
            }
            let rgb = match frames.get(&id) {
                Some(f) => f.clone(),
                None => {
                    let f = Arc::new(read_frame(&frame_path(&self.out, id))?);
                    frames.insert(id, f.clone());
                    f
                }
            };
            Ok(Frame { id: Some(id), rgb })
        };
        // Inspecting needs the networks only: the buffers (and their frames) stay on disk.
        let buffers: &[Vec<super::replay::StoredTransition>] = match self.mode {
            RunMode::Inspect => &[],
            _ => &m.buffers,
        };
        for (u, stored) in buffers.iter().enumerate() {
            for st in stored {
                let t = Transition {
                    s: frame(st.s)?,
                    action: st.action,
                    goal: st.goal,
                    reward: st.reward,
                    next: frame(st.next)?,
                    next_state: StateId(st.next_state),
                    terminated: st.terminated,
                    labels: st.labels.iter().map(|&p| PropositionId(p)).collect(),
                    place_executed: st.place_executed,
                    demo: false,
                };
                self.buffers[u].push(t);
            }
        }
        self.episodes_done = m.episodes_done;
        self.agent_frames = m.agent_frames;
        let steps = m.steps.clone();
        for (u, q) in self.policy.qs.iter_mut().enumerate() {
            if let (Some(q), Some(st)) = (q.as_mut(), steps[u]) {
                let prefix = format!("u{u}.target.");
                let target: std::collections::HashMap<String, ParamValue> = c
                    .tensors
                    .iter()
                    .filter_map(|(k, v)| {
                        k.strip_prefix(&prefix).map(|n| (n.to_string(), v.clone()))
                    })
                    .collect();
                q.import_state(&mut c.tensors, &format!("u{u}."), st)?;
                q.set_target_params(&target)?;
            }
        }
        let done = self.episodes_done;
        self.evals = super::log::read_eval(&self.out.join("eval.csv"))?
            .into_iter()
            .filter(|r| r.episode <= done)
            .collect();
        Ok(())
    }
}

/// Stores an agent transition taken in state `u` (and, with counterfactual experiences, its
/// copy in every other state's buffer).
fn store(
    buffers: &mut [ReplayBuffer],
    rm: &RewardMachine,
    counterfactual: bool,
    u: StateId,
    t: Transition,
) -> Result<()> {
    if counterfactual {
        for (v, c) in counterfactuals(rm, u, &t)? {
            buffers[v.0].push(c);
        }
    }
    buffers[u.0].push(t);
    Ok(())
}

/// Writes agent frame `id` to the run's `frames/` and returns it (checkpoints refer to it).
fn write_frame(out: &Path, id: usize, rgb: &Array3<u8>) -> Result<Frame> {
    let p = frame_path(out, id);
    let img = crate::frame_io::rgb_image(rgb).expect("an (H, W, 3) observation");
    crate::frame_io::write_png(&p, &img)
        .map_err(|e| Error::Usage(format!("cannot write {}: {}", p.display(), e.reason)))?;
    Ok(Frame {
        id: Some(id),
        rgb: Arc::new(rgb.clone()),
    })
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

/// The run's logs, continued from the checkpoint's episode `keep` on a resume (rows after
/// it dropped), and its `config.json`.
fn open_logs(
    out: &Path,
    keep: Option<usize>,
    cfg: &DqrmConfig,
    fingerprint: &Fingerprint,
) -> Result<RunLogs> {
    let train = CsvLog::open(&out.join("train.csv"), TRAIN_HEADER, keep)?;
    let eval = CsvLog::open(&out.join("eval.csv"), EVAL_HEADER, keep)?;
    let per_episode = out.join("eval_episodes.csv");
    let eval_episodes = CsvLog::open(
        &per_episode,
        EVAL_EPISODES_HEADER,
        keep.filter(|_| per_episode.is_file()),
    )?;
    super::log::open_jsonl(&out.join("eval_actions.jsonl"), keep)?;
    let config = serde_json::json!({ "config": cfg, "fingerprint": fingerprint });
    write_atomic(
        &out.join("config.json"),
        serde_json::to_string_pretty(&config)
            .expect("plain data")
            .as_bytes(),
    )?;
    Ok(RunLogs {
        train,
        eval,
        eval_episodes,
    })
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
