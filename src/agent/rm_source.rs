//! The reward machine an agent learns on: an inferred one (`rmi infer`'s folder; its labeling function reads the front camera) or the task's ground truth (simulator poses), with each state's top-down goal image.
use std::path::{Path, PathBuf};

use ndarray::{Array3, ArrayView3};
use sha2::{Digest, Sha256};

use crate::demo::Demo;
use crate::env::{GroundTruthLabeler, Info, Labeler, Observation, Workcell};
use crate::infer::{Inference, InferredLabeler};
use crate::rm::{PropositionId, RewardMachine, StateId};
use crate::task::Task;
use crate::{Error, Result};

/// Which reward machine: `--rm DIR` or `--rm ground-truth`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RmChoice {
    /// The folder `rmi infer` wrote.
    Inferred(PathBuf),
    /// The task's ground-truth RM, labelled from the simulator's poses (evaluation baseline).
    GroundTruth,
}

impl RmChoice {
    /// An existing folder of that name, else `ground-truth` (or `gt`), else a folder (which
    /// loading then checks).
    pub fn parse(s: &str) -> Self {
        match s {
            "ground-truth" | "gt" if !Path::new(s).is_dir() => RmChoice::GroundTruth,
            dir => RmChoice::Inferred(PathBuf::from(dir)),
        }
    }

    /// `inferred` or `ground-truth`.
    pub fn agent_name(&self) -> &'static str {
        match self {
            RmChoice::Inferred(_) => "inferred",
            RmChoice::GroundTruth => "ground-truth",
        }
    }
}

/// The labeling function in the loop.
// One labeler per agent, never stored in bulk: the size gap costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum AgentLabeler {
    /// Eq. 5 on the front frame (never reads poses).
    Inferred(InferredLabeler),
    /// The task's propositions from the simulator's poses.
    GroundTruth,
}

impl Labeler for AgentLabeler {
    fn labels(&mut self, obs: &Observation, info: &Info) -> crate::env::Result<Vec<PropositionId>> {
        match self {
            AgentLabeler::Inferred(l) => l.labels(obs, info),
            AgentLabeler::GroundTruth => GroundTruthLabeler.labels(obs, info),
        }
    }
    fn labels_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        match self {
            AgentLabeler::Inferred(l) => l.labels_in(rm, u, obs, info),
            AgentLabeler::GroundTruth => GroundTruthLabeler.labels(obs, info),
        }
    }
    fn begin_episode(&mut self, obs: &Observation) -> crate::env::Result<()> {
        match self {
            AgentLabeler::Inferred(l) => l.begin_episode(obs),
            AgentLabeler::GroundTruth => Ok(()),
        }
    }
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Option<StateId>> {
        match self {
            AgentLabeler::Inferred(l) => crate::env::Labeler::scene_state(l, rm, u, obs, info),
            AgentLabeler::GroundTruth => GroundTruthLabeler.scene_state(rm, u, obs, info),
        }
    }
}

impl AgentLabeler {
    /// An inferred labeler deciding by `mode` in the loop; the ground truth is unchanged.
    pub fn with_mode(self, mode: crate::infer::LabelingMode) -> Self {
        match self {
            AgentLabeler::Inferred(l) => AgentLabeler::Inferred(l.with_mode(mode)),
            g => g,
        }
    }

    /// `L(s)` at the given frames of a recorded demonstration: the front frames for an
    /// inferred machine, the recorded poses for the ground truth.
    pub fn label_demo(
        &mut self,
        task: &Task,
        demo: &Demo,
        frames: &[usize],
    ) -> Result<Vec<Vec<PropositionId>>> {
        match self {
            AgentLabeler::Inferred(l) => {
                let fronts: Vec<Array3<u8>> = frames
                    .iter()
                    .map(|&f| demo.frame("front", f))
                    .collect::<crate::demo::Result<_>>()?;
                let views: Vec<ArrayView3<'_, u8>> = fronts.iter().map(|f| f.view()).collect();
                // The take's colours are mapped as inference mapped them: from its first frame.
                l.begin_take(demo.frame("front", 0)?.view())?;
                Ok(l.label_frames(&views)?)
            }
            AgentLabeler::GroundTruth => {
                let starts = demo.positions(0);
                Ok(frames
                    .iter()
                    .map(|&f| task.true_propositions(&demo.positions(f), &starts))
                    .collect())
            }
        }
    }
}

/// A reward machine ready for an agent.
pub struct AgentRm {
    pub choice: RmChoice,
    /// The machine, shaped with the agent's discount (eq. 6-7).
    pub rm: RewardMachine,
    /// The top-down goal image of every state: the inferred top prototypes, or renders of the
    /// ground-truth states' configurations.
    pub goal_images: Vec<Array3<u8>>,
    /// SHA-256 of everything that defines the machine and its labeling (for checkpoints).
    pub fingerprint: String,
    pub labeler: AgentLabeler,
}

impl AgentRm {
    /// Loads and checks the machine for `task`: an inferred folder must come from the same
    /// task, rebuild its embedder exactly and have a top prototype per state; the goal must be
    /// reachable from the initial state. `cell` renders the ground truth's goal images.
    pub fn load(choice: &RmChoice, task: &Task, gamma: f64, cell: &mut Workcell) -> Result<Self> {
        let mut h = Sha256::new();
        let (rm, goal_images, labeler) = match choice {
            RmChoice::GroundTruth => {
                let rm = task.reward_machine().clone();
                // Goal images: each state's configuration from the task's unjittered layout.
                cell.reset_drawn(0, 0.0)?;
                let starts = cell.starts.clone();
                let images = rm
                    .states()
                    .map(|(u, _)| cell.render_top_configuration(&task.configuration(u, &starts)))
                    .collect::<crate::env::Result<Vec<_>>>()?;
                h.update(b"ground-truth");
                (rm, images, AgentLabeler::GroundTruth)
            }
            RmChoice::Inferred(dir) => {
                let inf = Inference::load(dir)?;
                check_inferred_task(dir, &inf, task)?;
                let images = (0..inf.rm.num_states())
                    .map(|u| {
                        inf.top_prototype(StateId(u)).cloned().ok_or_else(|| {
                            Error::Usage(format!(
                                "{}: state u{u} has no top-down prototype image (prototypes/u{u}_top.png); the place network needs one per state: infer from demonstrations recorded by `rmi demos`, which record the top camera",
                                dir.display()
                            ))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?;
                let size = cell.cfg.size;
                if let Some(bad) = images.iter().find(|i| i.dim() != (size, size, 3)) {
                    return Err(Error::Usage(format!(
                        "{}: the top prototypes are {:?} pixels, the environment renders {size}x{size}; record the demonstrations at the environment's size",
                        dir.display(),
                        bad.dim()
                    )));
                }
                h.update(b"inferred");
                h.update(serde_json::to_string(&inf.embedder).unwrap_or_default());
                h.update(serde_json::to_string(&inf.crop).unwrap_or_default());
                h.update(serde_json::to_string(&inf.labeling).unwrap_or_default());
                let labeler = inf.labeler()?;
                (inf.rm.clone(), images, AgentLabeler::Inferred(labeler))
            }
        };
        let rm = rm.with_shaping(gamma)?;
        check_goal_reachable(&rm, choice)?;
        h.update(rm.to_json());
        for img in &goal_images {
            h.update(img.as_slice().unwrap_or_default());
        }
        let fingerprint = format!("{:x}", h.finalize());
        Ok(AgentRm {
            choice: choice.clone(),
            rm,
            goal_images,
            fingerprint,
            labeler,
        })
    }
}

/// The task an inferred machine's folder was inferred for, as `--task` would name it: its
/// built-in name; a task from a file needs `--task FILE`.
pub fn inferred_task(dir: &Path) -> Result<String> {
    let inf = Inference::load(dir)?;
    let (Some(id), Some(spec)) = (&inf.task, &inf.task_spec) else {
        return Err(Error::Usage(format!(
            "{}: this reward machine does not say which task it was inferred for; pass --task",
            dir.display()
        )));
    };
    match Task::load(id) {
        Ok(t) if &t.spec == spec => Ok(id.clone()),
        _ => Err(Error::Usage(format!(
            "{}: this reward machine was inferred for the task {id:?} of a task file; pass --task with that file",
            dir.display()
        ))),
    }
}

fn check_inferred_task(dir: &Path, inf: &Inference, task: &Task) -> Result<()> {
    match (&inf.task, &inf.task_spec) {
        (Some(_), Some(spec)) if spec == &task.spec => Ok(()),
        (Some(id), _) => Err(Error::Usage(format!(
            "{}: this reward machine was inferred from demonstrations of task {id:?}, not of {:?} ({}); pass --task {id} or infer from demonstrations of this task",
            dir.display(),
            task.id,
            if id == &task.id { "same name, different task file" } else { "another task" }
        ))),
        (None, _) => Err(Error::Usage(format!(
            "{}: this reward machine does not say which task it was inferred for (its demonstrations were not recorded by `rmi demos`), so it cannot be checked against {:?}; infer it from an `rmi demos` dataset",
            dir.display(),
            task.id
        ))),
    }
}

/// An RM whose goal cannot be reached from its initial state cannot be learned on.
pub fn check_goal_reachable(rm: &RewardMachine, choice: &RmChoice) -> Result<()> {
    if rm.goals().is_empty() || rm.goal_distances()[rm.initial().0].is_none() {
        let what = match choice {
            RmChoice::Inferred(d) => d.display().to_string(),
            RmChoice::GroundTruth => "the ground-truth RM".into(),
        };
        return Err(Error::Usage(format!(
            "{what}: no goal state is reachable from the initial state u{} (goals {:?}); an agent cannot learn on it: re-infer from demonstrations that each reach the goal",
            rm.initial().0,
            rm.goals().iter().map(|g| g.0).collect::<Vec<_>>()
        )));
    }
    Ok(())
}
