//! The accuracy of an inferred labeling function on start layouts the demonstrations never showed: the expert's actions drive the machine, and the ground truth judges the RM state after each.
//!
//! For each held-out layout (drawn from the task's start distribution of a given radius,
//! on seeds that no training run draws), the expert moves the blocks in one valid order
//! (the orders in turn), one pick-and-place per sub-goal. After every action the inferred
//! machine's state, reached through its labeling function on the front frame alone, is
//! compared with the ground-truth machine's state on the simulator's poses, through the
//! mapping of inferred states onto ground-truth ones ([`super::ground_truth`]). Poses judge;
//! they never reach the labeler.
use std::path::Path;

use serde::Serialize;

use crate::demo::Dataset;
use crate::env::{Env, EnvConfig, Labeler, Outcome, PickPlaceEnv, RewardMachineEnv};
use crate::infer::{Inference, LabelingMode};
use crate::rm::StateId;

/// First layout seed of the held-out layouts (training runs draw theirs through
/// `agent::derive_seed`, a hash, never from this plain range).
pub const HELD_OUT_SEED: u64 = 1_000_000;

/// Settings of a [`labeling_accuracy`] run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AccuracyConfig {
    /// The radius of the start distribution the layouts are drawn from (metres).
    pub radius: f64,
    /// How many layouts.
    pub layouts: usize,
    /// The first layout's seed; layout `j` uses `first_seed + j`.
    pub first_seed: u64,
    /// How the labeler decides in the loop.
    pub mode: LabelingMode,
    /// Before each sub-goal, a decoy action: the next block to a free spot of the table
    /// that is not its goal, where the machine must stay in its state.
    pub decoys: bool,
}

/// What [`labeling_accuracy`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Accuracy {
    pub radius: f64,
    pub mode: &'static str,
    pub layouts: usize,
    /// Expert actions judged (one per sub-goal per layout, up to a failed primitive).
    pub actions: usize,
    /// Actions after which the inferred state stood for the ground-truth state.
    pub correct: usize,
    /// `correct / actions`.
    pub accuracy: f64,
    /// Layouts whose inferred machine reached its goal.
    pub reached_goal: usize,
    /// Layouts where the expert's primitive failed (excluded from `actions` from then on).
    pub expert_failures: usize,
    /// Decoy actions done, and those after which the machine stayed in its state.
    pub decoys: usize,
    pub decoys_correct: usize,
}

/// Distance (m) a decoy spot keeps from every block and every goal.
const DECOY_CLEARANCE: f64 = 0.08;

/// A free spot of the table for a decoy: inside the workspace, [`DECOY_CLEARANCE`] from
/// every block and goal; `None` when 200 draws find none.
fn decoy_spot(
    cell: &crate::env::Workcell,
    rng: &mut impl rand::Rng,
) -> Option<nalgebra::Vector3<f64>> {
    use crate::scene::{TABLE_TOP_Z, WORKSPACE_MAX, WORKSPACE_MIN};
    let taken: Vec<nalgebra::Vector3<f64>> = cell
        .positions()
        .into_iter()
        .chain(cell.task.goals())
        .collect();
    let m = 0.06;
    (0..200).find_map(|_| {
        let p = nalgebra::Vector3::new(
            rng.random_range(WORKSPACE_MIN[0] + m..WORKSPACE_MAX[0] - m),
            rng.random_range(WORKSPACE_MIN[1] + m..WORKSPACE_MAX[1] - m),
            TABLE_TOP_Z,
        );
        taken
            .iter()
            .all(|t| (t.xy() - p.xy()).norm() >= DECOY_CLEARANCE)
            .then_some(p)
    })
}

/// Drives the inferred machine of `rm_dir` with the expert on held-out layouts of the
/// machine's task and judges its state after each action (see the module's text). `demos`
/// is the dataset it was inferred from: its prototype frames' poses map the inferred
/// states onto the ground truth.
pub fn labeling_accuracy(
    rm_dir: &Path,
    demos: &Path,
    cfg: &AccuracyConfig,
) -> super::Result<Accuracy> {
    let inf = Inference::load(rm_dir)?;
    let data = Dataset::open(demos)?;
    let (task, matches) = super::ground_truth::map_to_ground_truth(&inf.rm, &data)?;
    let mapping = super::ground_truth::mapping_of(&matches);
    let gt = task.reward_machine().clone();
    let size = data.demos[0].meta.image_size;
    let env = PickPlaceEnv::new(
        task.clone(),
        EnvConfig {
            size,
            start_radius: Some(cfg.radius),
            end_on_success: false,
            ..EnvConfig::default()
        },
    )?;
    let labeler = inf.labeler()?.with_mode(cfg.mode);
    let mut env = RewardMachineEnv::new(env, inf.rm.clone(), labeler);
    let orders = task.orders();
    let mut out = Accuracy {
        radius: cfg.radius,
        mode: cfg.mode.name(),
        layouts: cfg.layouts,
        actions: 0,
        correct: 0,
        accuracy: f64::NAN,
        reached_goal: 0,
        expert_failures: 0,
        decoys: 0,
        decoys_correct: 0,
    };
    use rand::SeedableRng;
    for j in 0..cfg.layouts {
        env.reset(Some(cfg.first_seed + j as u64))?;
        let mut g = gt.initial();
        let mut goal = false;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(cfg.first_seed + j as u64);
        for &block in &orders[j % orders.len()] {
            if cfg.decoys {
                let cell = env.inner.workcell();
                let spot = decoy_spot(cell, &mut rng);
                let place = spot.and_then(|p| cell.top_camera().pixel_of(p));
                if let Some((pu, pv)) = place {
                    let mut decoy = crate::demo::action_for(cell, block)?;
                    decoy.place = [pu as i64, pv as i64];
                    let before = StateId(env.rm_state().0);
                    let step = env.step(&decoy)?;
                    if step.info.outcome == Some(Outcome::Done) {
                        out.decoys += 1;
                        // The block is off its start and not at its goal: the task's state
                        // is what it was.
                        out.decoys_correct += usize::from(StateId(step.obs.rm_state) == before);
                    }
                    if step.terminated {
                        break; // a decoy took the machine to its goal: the layout is over
                    }
                }
            }
            let action = crate::demo::action_for(env.inner.workcell(), block)?;
            let step = env.step(&action)?;
            if step.info.outcome != Some(Outcome::Done) {
                out.expert_failures += 1;
                break;
            }
            g = gt
                .step(
                    g,
                    &crate::env::GroundTruthLabeler.labels(&step.obs.obs, &step.info)?,
                )?
                .next;
            out.actions += 1;
            let u = StateId(step.obs.rm_state);
            if mapping.get(u.0).copied().flatten() == Some(g) {
                out.correct += 1;
            }
            goal = step.terminated;
            if goal {
                break;
            }
        }
        out.reached_goal += usize::from(goal);
    }
    out.accuracy = out.correct as f64 / out.actions.max(1) as f64;
    Ok(out)
}
