//! Checkpoints of a training run: the networks and their Adam state (safetensors), the agent's part of the replay buffers (frames by id), the episode count; taken from and restored into an agent; and the fingerprint that refuses a checkpoint of another architecture, task or RM.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use ndarray::Array3;

use super::qfunction::StateQ;
use super::replay::{Frame, FrameId, ReplayBuffer, StoredTransition, Transition};
use crate::nn::graph::ParamValue;
use crate::rm::{PropositionId, StateId};
use crate::{Error, Result};

pub const CHECKPOINT_FORMAT: &str = "rmi-dqrm-checkpoint";
pub const CHECKPOINT_VERSION: u32 = 1;

/// Everything that must match for a checkpoint to continue a run to the result an
/// uninterrupted run gives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fingerprint {
    pub task: String,
    /// SHA-256 of the task's full spec (JSON).
    pub task_spec: String,
    /// `inferred` or `ground-truth`, and the machine's fingerprint (RM, labeling, goal images).
    pub agent: String,
    pub rm: String,
    pub rm_states: usize,
    pub backbone: String,
    /// SHA-256 of the trunk's weights file (`None`: random initialisation).
    pub weights: Option<String>,
    pub image_size: usize,
    pub batch: usize,
    pub hidden: usize,
    /// The Q head's stride (checkpoints before it was a setting had 8).
    #[serde(default = "trunk_stride")]
    pub head_stride: usize,
    pub lr: f32,
    pub gamma: f64,
    pub seed: u64,
    /// The episodes epsilon decays over (the run's `episodes` before a run could be
    /// extended).
    #[serde(alias = "episodes")]
    pub epsilon_episodes: usize,
    pub updates_per_episode: usize,
    /// Which states an update round trains (every state before it was a setting).
    #[serde(default = "all_states")]
    pub update_states: super::schedule::UpdateStates,
    pub target_sync: usize,
    pub buffer_capacity: usize,
    pub demo_fraction: f64,
    pub demo_margin: f64,
    #[serde(default)]
    pub pretrain_updates: usize,
    pub counterfactual: bool,
    /// Pick-conditioned place networks (checkpoints before it was a setting had none).
    #[serde(default)]
    pub pick_conditioned: bool,
    /// The pick descriptor's gain ([`crate::nn::qnet::PICK_GAIN`]; 1 before it had one).
    #[serde(default = "unit_gain")]
    pub pick_gain: f32,
    /// The start radius episodes draw with (metres; runs from before it was one started
    /// from a layout jittered by `jitter`, 0 in every run that had it at its default).
    #[serde(alias = "jitter")]
    pub start_radius: f64,
    /// Greedy episodes per evaluation (1 before it was a setting).
    #[serde(default = "one")]
    pub eval_episodes: usize,
    /// How an inferred labeling function decides in the loop (eq. 5 before it was a setting).
    #[serde(default = "eq5")]
    pub labeling: crate::infer::LabelingMode,
    /// SHA-256 of the demonstration transitions (frames, actions, labels).
    pub demos: String,
    /// The keep-paths rule acts in training (runs without it have no entry).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_paths: bool,
    /// The RM follows the scene back (runs without it have no entry).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub resync: bool,
    /// The environment's perturbation of every episode (runs without one have no entry).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<String>,
}

fn all_states() -> super::schedule::UpdateStates {
    super::schedule::UpdateStates::All
}

fn unit_gain() -> f32 {
    1.0
}

fn one() -> usize {
    1
}

fn eq5() -> crate::infer::LabelingMode {
    crate::infer::LabelingMode::Eq5
}

fn trunk_stride() -> usize {
    8
}

impl Fingerprint {
    /// The fields that differ, as `name: checkpoint value != this run's value`.
    pub fn differences(&self, current: &Fingerprint) -> Vec<String> {
        let a = serde_json::to_value(self).expect("plain data");
        let b = serde_json::to_value(current).expect("plain data");
        let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
            return vec![];
        };
        a.iter()
            .filter(|(k, v)| b.get(*k) != Some(v))
            .map(|(k, v)| {
                format!(
                    "{k}: checkpoint {v} != this run {}",
                    b.get(k).cloned().unwrap_or_default()
                )
            })
            .collect()
    }
}

/// `state.json` of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: String,
    pub version: u32,
    pub fingerprint: Fingerprint,
    /// Training episodes completed.
    pub episodes_done: usize,
    /// Agent frames written to `frames/` so far (ids `0 .. agent_frames`).
    pub agent_frames: usize,
    /// The agent transitions of each RM state's buffer, oldest first.
    pub buffers: Vec<Vec<StoredTransition>>,
    /// Adam step counts of each state's (pick, place) heads; `None` for goal states.
    pub steps: Vec<Option<[u64; 2]>>,
}

/// A checkpoint in memory.
#[derive(Debug)]
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    /// Network and optimiser tensors, named `u{state}.{pick|place}.{tensor}`.
    pub tensors: HashMap<String, ParamValue>,
}

/// The checkpoint folder of a run.
pub fn checkpoint_dir(run: &Path) -> PathBuf {
    run.join("checkpoint")
}

impl Checkpoint {
    /// The checkpoint of a run after `episodes_done` episodes and `agent_frames` frames: each
    /// non-goal state's networks with their Adam state and target parameters, and the agent
    /// part of every state's buffer (frames by number).
    pub fn capture(
        fingerprint: &Fingerprint,
        episodes_done: usize,
        agent_frames: usize,
        qs: &[Option<StateQ>],
        buffers: &[ReplayBuffer],
    ) -> Result<Checkpoint> {
        let mut tensors = HashMap::new();
        let mut steps = Vec::new();
        for (u, q) in qs.iter().enumerate() {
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
            fingerprint: fingerprint.clone(),
            episodes_done,
            agent_frames,
            buffers: buffers
                .iter()
                .map(|b| b.agent().filter_map(|t| t.stored()).collect())
                .collect(),
            steps,
        };
        Ok(Checkpoint { meta, tensors })
    }

    /// Checks that the checkpoint fits a machine of `states` states (`run` names the folder
    /// in the error).
    pub fn check_states(&self, run: &Path, states: usize) -> Result<()> {
        let m = &self.meta;
        if m.buffers.len() != states || m.steps.len() != states {
            return Err(Error::Usage(format!(
                "{}: the checkpoint has {} state buffers, this RM has {states} states",
                checkpoint_dir(run).display(),
                m.buffers.len(),
            )));
        }
        Ok(())
    }

    /// The agent transitions of each state's buffer, oldest first, with their frames from
    /// `read_frame` (each read once, shared by the transitions that refer to it); `run`
    /// names the folder in the errors.
    pub fn transitions(
        &self,
        run: &Path,
        read_frame: impl Fn(usize) -> Result<Array3<u8>>,
    ) -> Result<Vec<Vec<Transition>>> {
        let m = &self.meta;
        let mut frames: HashMap<usize, Arc<Array3<u8>>> = HashMap::new();
        let mut frame = |id: usize| -> Result<Frame> {
            if id >= m.agent_frames {
                return Err(Error::Usage(format!(
                    "{}: a buffer refers to frame {id}, beyond the {} frames it recorded; the checkpoint is damaged",
                    checkpoint_dir(run).display(),
                    m.agent_frames
                )));
            }
            let rgb = match frames.get(&id) {
                Some(f) => f.clone(),
                None => {
                    let f = Arc::new(read_frame(id)?);
                    frames.insert(id, f.clone());
                    f
                }
            };
            Ok(Frame {
                id: FrameId::Agent(id),
                rgb,
            })
        };
        m.buffers
            .iter()
            .map(|stored| {
                stored
                    .iter()
                    .map(|st| {
                        Ok(Transition {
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
                        })
                    })
                    .collect()
            })
            .collect()
    }

    /// Every non-goal state's networks take the checkpoint's parameters, Adam state and
    /// target parameters (the tensors are moved out).
    pub fn restore_networks(&mut self, qs: &mut [Option<StateQ>]) -> Result<()> {
        let steps = self.meta.steps.clone();
        for (u, q) in qs.iter_mut().enumerate() {
            if let (Some(q), Some(st)) = (q.as_mut(), steps[u]) {
                let prefix = format!("u{u}.target.");
                let target: HashMap<String, ParamValue> = self
                    .tensors
                    .iter()
                    .filter_map(|(k, v)| {
                        k.strip_prefix(&prefix).map(|n| (n.to_string(), v.clone()))
                    })
                    .collect();
                q.import_state(&mut self.tensors, &format!("u{u}."), st)?;
                q.set_target_params(&target)?;
            }
        }
        Ok(())
    }

    /// Writes `run/checkpoint/` (state.json, networks.safetensors) atomically: a new
    /// checkpoint replaces the old one only once it is complete.
    pub fn save(&self, run: &Path) -> Result<()> {
        let dir = checkpoint_dir(run);
        let tmp = run.join("checkpoint.tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .map_err(|e| Error::io(format!("removing {}", tmp.display()), e))?;
        }
        std::fs::create_dir_all(&tmp)
            .map_err(|e| Error::io(format!("creating {}", tmp.display()), e))?;
        let mut names: Vec<&String> = self.tensors.keys().collect();
        names.sort();
        let bytes: Vec<Vec<u8>> = names
            .iter()
            .map(|n| {
                self.tensors[*n]
                    .data
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect()
            })
            .collect();
        let views = names
            .iter()
            .zip(&bytes)
            .map(|(n, b)| {
                TensorView::new(Dtype::F32, self.tensors[*n].shape.clone(), b)
                    .map(|v| (n.to_string(), v))
                    .map_err(|e| Error::Usage(format!("checkpoint tensor {n}: {e}")))
            })
            .collect::<Result<Vec<_>>>()?;
        let nets = tmp.join("networks.safetensors");
        safetensors::serialize_to_file(views, None, &nets)
            .map_err(|e| Error::Usage(format!("writing {}: {e}", nets.display())))?;
        let state = serde_json::to_string(&self.meta).expect("plain data");
        std::fs::write(tmp.join("state.json"), state)
            .map_err(|e| Error::io(format!("writing {}", tmp.join("state.json").display()), e))?;
        // On disk before the renames: a crash after them never finds a checkpoint whose
        // files are still in the page cache only.
        crate::atomic::sync_tree(&tmp)?;
        let old = run.join("checkpoint.old");
        if dir.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old)
                    .map_err(|e| Error::io(format!("removing {}", old.display()), e))?;
            }
            std::fs::rename(&dir, &old)
                .map_err(|e| Error::io(format!("renaming {}", dir.display()), e))?;
        }
        std::fs::rename(&tmp, &dir).map_err(|e| {
            Error::io(
                format!("renaming {} to {}", tmp.display(), dir.display()),
                e,
            )
        })?;
        crate::atomic::sync_dir(run)?;
        if old.exists() {
            std::fs::remove_dir_all(&old)
                .map_err(|e| Error::io(format!("removing {}", old.display()), e))?;
        }
        Ok(())
    }

    /// Whether `run` holds a checkpoint ([`Checkpoint::load`] finds one to read).
    pub fn exists(run: &Path) -> bool {
        checkpoint_dir(run).join("state.json").is_file()
            || run.join("checkpoint.old/state.json").is_file()
    }

    /// Reads `run/checkpoint/` (or the previous one, when a save was interrupted between its
    /// two renames) and checks it belongs to a run with `expected`'s fingerprint.
    pub fn load(run: &Path, expected: &Fingerprint) -> Result<Checkpoint> {
        let mut dir = checkpoint_dir(run);
        if !dir.join("state.json").is_file() && run.join("checkpoint.old/state.json").is_file() {
            dir = run.join("checkpoint.old");
        }
        let sp = dir.join("state.json");
        let text = std::fs::read_to_string(&sp).map_err(|e| {
            Error::Usage(format!(
                "{}: cannot read the checkpoint ({e}); --resume needs a run folder written by `rmi train`",
                sp.display()
            ))
        })?;
        let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| {
            Error::Usage(format!(
                "{}: not an rmi training checkpoint ({e})",
                sp.display()
            ))
        })?;
        if meta.format != CHECKPOINT_FORMAT || meta.version != CHECKPOINT_VERSION {
            return Err(Error::Usage(format!(
                "{}: format {:?} version {}, this rmi reads {CHECKPOINT_FORMAT} version {CHECKPOINT_VERSION}",
                sp.display(),
                meta.format,
                meta.version
            )));
        }
        let diff = meta.fingerprint.differences(expected);
        if !diff.is_empty() {
            return Err(Error::Usage(format!(
                "{}: this checkpoint is from another run and cannot be resumed by this one: {}; resume with the run's own settings (see config.json) or train into another --out",
                sp.display(),
                diff.join("; ")
            )));
        }
        let np = dir.join("networks.safetensors");
        let bytes =
            std::fs::read(&np).map_err(|e| Error::io(format!("reading {}", np.display()), e))?;
        let st = SafeTensors::deserialize(&bytes)
            .map_err(|e| Error::Usage(format!("{}: damaged checkpoint ({e})", np.display())))?;
        let mut tensors = HashMap::new();
        for (name, v) in st.tensors() {
            if v.dtype() != Dtype::F32 {
                return Err(Error::Usage(format!(
                    "{}: tensor {name} is {:?}, expected F32",
                    np.display(),
                    v.dtype()
                )));
            }
            let data: Vec<f32> = v
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(
                name,
                ParamValue {
                    shape: v.shape().to_vec(),
                    data,
                },
            );
        }
        Ok(Checkpoint { meta, tensors })
    }

    /// As [`Checkpoint::load`], for a run that may still be training: a save that replaces
    /// the checkpoint while it is read (its `state.json` changed between the start and the
    /// end of the read, or a file vanished) is waited out and the read starts again, so the
    /// checkpoint returned is one complete save. Only reads.
    pub fn load_latest(run: &Path, expected: &Fingerprint) -> Result<Checkpoint> {
        if !Checkpoint::exists(run) {
            return Err(Error::Usage(format!(
                "{}: no checkpoint yet; a run writes its first after --checkpoint-every episodes",
                run.display()
            )));
        }
        let state = || {
            std::fs::read(checkpoint_dir(run).join("state.json"))
                .or_else(|_| std::fs::read(run.join("checkpoint.old/state.json")))
                .ok()
        };
        let mut failures = 0;
        for _ in 0..40 {
            let before = state();
            match Checkpoint::load(run, expected) {
                Ok(c) if before.is_some() && state() == before => return Ok(c),
                Ok(_) => {}
                // A file gone in a swap reads again; a checkpoint that is not this run's, or
                // damaged, fails the same way every time.
                Err(e) => {
                    failures += 1;
                    if failures >= 4 {
                        return Err(e);
                    }
                }
            }
            std::thread::sleep(std::time::Duration::from_millis(250));
        }
        Err(Error::Usage(format!(
            "{}: the checkpoint kept changing while it was read (for 10 s); try again",
            run.display()
        )))
    }
}
