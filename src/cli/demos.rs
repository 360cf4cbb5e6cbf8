//! `rmi demos` (record the demonstration set of a task) and `rmi expert` (the expert's success table).
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};

use super::median;
use crate::demo::{record_demo, run_order, RecordConfig};
use crate::env::{EnvConfig, Outcome, Workcell};
use crate::robot::NoObserver;
use crate::task::Task;
use crate::{Error, Result};

#[derive(Debug, clap::Args)]
pub struct DemosArgs {
    /// Task (built-in name or task file).
    #[arg(long)]
    pub(crate) task: String,
    /// Output dataset folder.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Seed of the start layout's jitter; every demonstration of the set starts from the
    /// same layout, as a demonstrator resetting the scene between takes.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Demonstrations per valid sub-goal order.
    #[arg(long, default_value_t = 1)]
    pub(crate) per_order: usize,
    /// Block start jitter in metres.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) jitter: f64,
    /// Frames per second of simulated time.
    #[arg(long, default_value_t = 10.0)]
    pub(crate) fps: f64,
    /// Frames of rest at the start and after each sub-goal.
    #[arg(long, default_value_t = 30)]
    pub(crate) rest_frames: usize,
}

pub fn demos(a: DemosArgs) -> Result<()> {
    let task = Task::load(&a.task)?;
    let orders = task.orders();
    let cfg = RecordConfig {
        frame_rate: a.fps,
        rest_frames: a.rest_frames,
    };
    let mut cell = Workcell::new(
        task.clone(),
        EnvConfig {
            jitter: a.jitter,
            ..EnvConfig::default()
        },
    )?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Error::io(format!("creating {}", a.out.display()), e))?;
    let total = orders.len() * a.per_order;
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} demos, {elapsed} ({eta} left)")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message(format!("recording {}", task.spec.name));
    let mut k = 0;
    for order in &orders {
        for _ in 0..a.per_order {
            let dir = a.out.join(format!("demo_{k:03}"));
            let meta = record_demo(&mut cell, order, a.seed, &cfg, &dir)?;
            if !meta.success {
                bar.println(format!(
                    "warning: {} did not complete the task: {:?}",
                    dir.display(),
                    meta.results.last().map(|r| &r.outcome)
                ));
            }
            k += 1;
            bar.inc(1);
        }
    }
    bar.finish();
    println!(
        "wrote {k} demonstrations of {} to {}",
        task.spec.name,
        a.out.display()
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct ExpertArgs {
    /// Tasks (built-in names or task files); all built-in tasks when omitted.
    #[arg(long, num_args = 1..)]
    pub(crate) task: Vec<String>,
    /// Episodes per task.
    #[arg(long, default_value_t = 100)]
    pub(crate) episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Block start jitter in metres (seeded per episode).
    #[arg(long, default_value_t = 0.01)]
    pub(crate) jitter: f64,
}

pub fn expert(a: ExpertArgs) -> Result<()> {
    if a.episodes == 0 {
        return Err(Error::Usage("--episodes must be at least 1".into()));
    }
    let tasks: Vec<String> = if a.task.is_empty() {
        Task::builtin_ids().iter().map(|s| s.to_string()).collect()
    } else {
        a.task.clone()
    };
    println!(
        "{:<10} {:>8} {:>8} {:>10} {:>16} {:>14}",
        "task", "episodes", "success", "rate", "median place err", "s/primitive"
    );
    for name in tasks {
        let task = Task::load(&name)?;
        let orders = task.orders();
        let mut cell = Workcell::new(
            task.clone(),
            EnvConfig {
                jitter: a.jitter,
                ..EnvConfig::default()
            },
        )?;
        let (mut ok, mut errs, mut walls) = (0, Vec::new(), Vec::new());
        for e in 0..a.episodes {
            cell.reset(a.seed + e as u64)?;
            let order = &orders[e % orders.len()];
            let results = run_order(&mut cell, order, 0.0, &mut NoObserver)?;
            for r in &results {
                if r.outcome == Outcome::Done {
                    errs.push(r.placement_error);
                }
                walls.push(r.wall_seconds);
            }
            if cell.task.success(&cell.positions()) {
                ok += 1;
            }
        }
        println!(
            "{:<10} {:>8} {:>8} {:>9.1}% {:>13.2} mm {:>14.3}",
            task.id,
            a.episodes,
            ok,
            100.0 * ok as f64 / a.episodes as f64,
            1e3 * median(errs),
            median(walls)
        );
    }
    Ok(())
}
