//! `rmi bench train`: the cost of a DQRM training episode per task and update setting from one run, split into environment steps (the primitive), labeling, action selection, updates and refreshing the acting networks, beside one Q-network forward pass measured in the same run.
use std::time::Instant;

use super::median;
use rmi::agent::log::TrainRow;
use rmi::agent::schedule::UpdateStates;
use rmi::agent::{Dqrm, DqrmConfig, RmChoice};
use rmi::demo::{record_demo, RecordConfig};
use rmi::env::{EnvConfig, Workcell};
use rmi::infer::{infer_dataset_dir, InferConfig};
use rmi::nn::qnet::{QNetConfig, QNetwork, IMAGE};
use rmi::nn::runtime::SessionOptions;
use rmi::task::Task;
use rmi::{Error, Result};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  rmi bench train --task place3 --episodes 2 --pretrain-updates 16\n  rmi bench train --task all --update-states all,visited --episodes 3 --pretrain-updates 16"
)]
pub struct Args {
    /// Tasks, comma-separated, or `all` (each has its demonstrations recorded and its RM
    /// inferred first, in a temporary folder).
    #[arg(long, default_value = "stack2")]
    task: String,
    /// Training episodes timed.
    #[arg(long, default_value_t = 5)]
    episodes: usize,
    /// Update steps of each trained Q-function after each episode.
    #[arg(long, default_value_t = 16)]
    updates: usize,
    /// Which states the update rounds train, comma-separated to time several in one run
    /// (`all`, `visited`; the first is the reference of the ratios).
    #[arg(long, default_value = "visited")]
    update_states: String,
    /// Train on the ground-truth RM instead of the inferred one.
    #[arg(long)]
    ground_truth: bool,
    /// DQfD pre-training steps per head before the timed episodes (`rmi train`'s default
    /// unless given; Place-3's 14 heads make the default take long).
    #[arg(long)]
    pretrain_updates: Option<usize>,
}

/// One task and update setting's timed episodes.
struct Timed {
    task: String,
    setting: UpdateStates,
    rows: Vec<TrainRow>,
    /// Non-goal states, and those on a shortest path from the initial state to a goal.
    states: usize,
    path: usize,
}

pub fn run(a: Args) -> Result<()> {
    if a.episodes == 0 {
        return Err(Error::Usage("--episodes must be positive".into()));
    }
    let tasks: Vec<String> = if a.task == "all" {
        Task::builtin_ids().iter().map(|t| t.to_string()).collect()
    } else {
        a.task.split(',').map(|t| t.trim().to_string()).collect()
    };
    let settings = a
        .update_states
        .split(',')
        .map(|w| {
            UpdateStates::parse(w.trim())
                .ok_or_else(|| Error::Usage(format!("--update-states {w:?}: use visited or all")))
        })
        .collect::<Result<Vec<_>>>()?;
    let fwd = pick_forward_seconds()?;
    let mut timed = Vec::new();
    for name in &tasks {
        let task = Task::load(name)?;
        let dir = std::env::temp_dir().join(format!("rmi-bench-train-{}", std::process::id()));
        let (demos, rm_dir) = record_and_infer(&task, &dir)?;
        for &setting in &settings {
            let cfg = DqrmConfig {
                task: name.clone(),
                rm: if a.ground_truth {
                    RmChoice::GroundTruth
                } else {
                    RmChoice::Inferred(rm_dir.clone())
                },
                demos: demos.clone(),
                episodes: a.episodes,
                updates_per_episode: a.updates,
                update_states: setting,
                eval_every: a.episodes + 1,
                checkpoint_every: a.episodes + 1,
                pretrain_updates: a
                    .pretrain_updates
                    .unwrap_or(DqrmConfig::default().pretrain_updates),
                ..DqrmConfig::default()
            };
            let run_dir = dir.join(format!("run-{}", setting.name()));
            let t = Instant::now();
            let mut agent = Dqrm::new(cfg.clone(), &run_dir, false)?;
            let setup = t.elapsed().as_secs_f64();
            let mut rows: Vec<TrainRow> = Vec::new();
            agent.train(Some(a.episodes), &mut |r, _| rows.push(r.clone()))?;
            let rm = agent.reward_machine();
            let d = rm.goal_distances();
            let states = (0..rm.num_states())
                .filter(|&u| !rm.is_goal(rmi::rm::StateId(u)))
                .count();
            let path = d[rm.initial().0].unwrap_or(0);
            let timing = agent.update_timing();
            drop(agent);
            println!(
                "{} ({} update states): {} RM states ({states} trained by `all`, {path} on a shortest path to the goal), {} episodes of {} steps (median), K = {}, batch {}; set-up {setup:.1} s",
                task.spec.name,
                setting.name(),
                d.len(),
                rows.len(),
                median(rows.iter().map(|r| r.steps as f64).collect()).max(1.0),
                a.updates,
                cfg.batch
            );
            report(&rows, &timing, fwd);
            timed.push(Timed {
                task: task.spec.name.clone(),
                setting,
                rows,
                states,
                path,
            });
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    summary(&timed, a.updates);
    Ok(())
}

/// The per-task table: each setting's measured episodes per hour and its ratio to the first
/// setting's, and the same for an episode that solves the task (every state of a shortest
/// path visited), from this run's per-step costs.
fn summary(timed: &[Timed], k: usize) {
    println!();
    println!("task | update states | head steps per episode | episodes/hour (measured) | ratio | episodes/hour, a solving episode (derived) | ratio");
    let mut reference: Option<(&str, f64, f64)> = None;
    for t in timed {
        let col = |f: fn(&TrainRow) -> f64| median(t.rows.iter().map(f).collect());
        let episode = col(|r| r.episode_s);
        let updates = col(|r| r.updates as f64);
        let head = col(|r| r.update_s) / updates.max(1.0);
        let other = col(|r| r.env_s + r.label_s + r.act_s + r.refresh_s);
        // A solving episode visits `path` states, each trained by both heads K times under
        // `visited`; `all` trains every non-goal state.
        let trained = match t.setting {
            UpdateStates::All => t.states,
            UpdateStates::Visited => t.path,
        };
        let solving = other + (2 * k * trained) as f64 * head;
        let (measured, derived) = (3600.0 / episode, 3600.0 / solving);
        let (r1, r2) = match reference {
            Some((task, m, d)) if task == t.task => (measured / m, derived / d),
            _ => {
                reference = Some((&t.task, measured, derived));
                (1.0, 1.0)
            }
        };
        println!(
            "{} | {} | {updates:.0} | {measured:.0} | {r1:.2} | {derived:.0} | {r2:.2}",
            t.task,
            t.setting.name()
        );
    }
}

/// Records the task's demonstration set (one take per order) under `dir/demos` and infers
/// its RM into `dir/rm` with automatic parameters; returns the two folders.
fn record_and_infer(
    task: &Task,
    dir: &std::path::Path,
) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
    let demos = dir.join("demos");
    std::fs::create_dir_all(&demos)
        .map_err(|e| Error::io(format!("creating {}", demos.display()), e))?;
    // The demonstrations as `rmi demos` records them: from the task's exact layout.
    let exact = EnvConfig {
        start_radius: Some(0.0),
        ..EnvConfig::default()
    };
    let mut cell = Workcell::new(task.clone(), exact)?;
    for (k, order) in task.orders().iter().enumerate() {
        record_demo(
            &mut cell,
            order,
            0,
            &RecordConfig::default(),
            &demos.join(format!("demo_{k:03}")),
        )?;
    }
    drop(cell);
    let rm_dir = dir.join("rm");
    let infer_cfg = InferConfig {
        params: rmi::infer::InferenceParams {
            gamma: Some(rmi::env::DEFAULT_GAMMA),
            ..Default::default()
        },
        ..InferConfig::default()
    };
    let (_, inference) = infer_dataset_dir(&demos, &infer_cfg)?;
    inference.save(&rm_dir)?;
    Ok((demos, rm_dir))
}

/// The median of 10 pick forward passes (batch 1, 256x256): the unit of action selection.
fn pick_forward_seconds() -> Result<f64> {
    let size = 256;
    let net = QNetwork::new(
        QNetConfig {
            batch: 1,
            height: size,
            width: size,
            head_stride: rmi::agent::train::HEAD_STRIDE,
            ..QNetConfig::default()
        },
        None,
    )?;
    let mut model = net.forward_model(&SessionOptions::default())?;
    let frame = ndarray::Array3::<u8>::zeros((size, size, 3));
    let x = net.frames_tensor(IMAGE, &[frame.view()])?;
    let mut fwd = Vec::new();
    for _ in 0..10 {
        let t = Instant::now();
        model.run(vec![(IMAGE.to_string(), &x)])?;
        fwd.push(t.elapsed().as_secs_f64());
    }
    Ok(median(fwd))
}

/// Prints the cost of an episode from the training log's rows (medians), per step against
/// `fwd` (one pick forward pass), per update step and per update-round part.
fn report(rows: &[TrainRow], timing: &rmi::agent::train::UpdateTiming, fwd: f64) {
    let col = |f: fn(&TrainRow) -> f64| median(rows.iter().map(f).collect());
    let steps = col(|r| r.steps as f64).max(1.0);
    let updates = col(|r| r.updates as f64).max(1.0);
    println!("per episode (median s): environment {:.3}, labeling {:.4}, action selection {:.3}, updates {:.3}, refresh {:.3}, total {:.3}",
        col(|r| r.env_s), col(|r| r.label_s), col(|r| r.act_s), col(|r| r.update_s), col(|r| r.refresh_s), col(|r| r.episode_s));
    println!("per step: environment {:.4} s, labeling {:.5} s, action selection {:.4} s = {:.2} forward passes ({:.4} s each, same run; goal <= 2)",
        col(|r| r.env_s) / steps, col(|r| r.label_s) / steps, col(|r| r.act_s) / steps, col(|r| r.act_s) / steps / fwd, fwd);
    println!(
        "per update step (pick or place head, targets included): {:.4} s",
        col(|r| r.update_s) / updates
    );
    let per = |s: f64, n: usize| if n == 0 { 0.0 } else { s / n as f64 };
    println!(
        "update rounds (pre-training included): Adam steps {:.1} s ({} steps, {:.4} s each), TD targets {:.1} s ({} values, {:.4} s each), margins {:.1} s ({} Q maps, {:.4} s each)",
        timing.steps_s,
        timing.steps,
        per(timing.steps_s, timing.steps),
        timing.targets_s,
        timing.target_values,
        per(timing.targets_s, timing.target_values),
        timing.margin_s,
        timing.margin_maps,
        per(timing.margin_s, timing.margin_maps)
    );
    println!(
        "training episodes per hour at this cost: {:.0}",
        3600.0 / col(|r| r.episode_s)
    );
}
