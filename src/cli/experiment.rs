//! `rmi experiment`: the paper's grid (every task x agent x seed) trained on this machine or on Ray, then its figure and summary; a thin layer over `experiment`.
use std::path::PathBuf;

use rmi::experiment::local::{available_cores, plan_jobs, run_local};
use rmi::experiment::ray::{check_ray, python, run_ray};
use rmi::experiment::report::{write_report, Report};
use rmi::experiment::{Experiment, GridSpec};
use rmi::{Error, Result};

/// Train every (task, agent, seed) run of the paper's comparison, then write
/// DIR/figure.png and DIR/summary.csv. Rerunning continues: finished runs are kept,
/// interrupted ones resume from their checkpoint. Further `rmi train` flags go after `--`
/// (e.g. `-- --updates 4 --crm`).
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  rmi experiment --tasks stack2,place2 --runs 3 --episodes 20 --out grid"
)]
pub struct Args {
    /// Tasks, comma-separated (built-in names or task files).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Agents, comma-separated: inferred, ground-truth.
    #[arg(long, value_delimiter = ',', default_value = "inferred,ground-truth")]
    pub agents: Vec<String>,
    /// Runs (seeds) per task and agent.
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// Training episodes per run.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// The experiment folder: DIR/<task>/{demos,rm}, DIR/<task>/<agent>/seed-<k>/, the report.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The first seed; runs use seed0, seed0 + 1, ...
    #[arg(long, default_value_t = 0)]
    pub seed0: u64,
    /// Runs at once on this machine (default: as many as the cores hold at
    /// --threads-per-run each; never more).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// ONNX Runtime threads of each run, its CPU need (runs are deterministic per seed for a
    /// fixed value).
    #[arg(long, default_value_t = 1)]
    pub threads_per_run: usize,
    /// Submit the runs to the Ray cluster at this address (`local`: start a one-node cluster
    /// on 127.0.0.1); see docs/experiments.md.
    #[arg(long, value_name = "ADDRESS")]
    pub ray: Option<String>,
    /// The Python with Ray that runs the Ray driver (default: $RMI_PYTHON, the set-up's venv).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Retries of a run whose worker or `rmi train` process is killed (each resumes from the
    /// run's last checkpoint).
    #[arg(long, default_value_t = 3)]
    pub max_retries: usize,
    /// Only redraw DIR/figure.png and DIR/summary.csv from the runs that have finished
    /// (`--report DIR`, or `--report --out DIR`).
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    pub report: Option<Option<PathBuf>>,
    /// Further `rmi train` flags for every run, after `--`.
    #[arg(last = true, value_name = "TRAIN_FLAGS")]
    pub train_flags: Vec<String>,
}

pub fn run(a: Args) -> Result<()> {
    if let Some(dir) = &a.report {
        let dir = dir.clone().or_else(|| a.out.clone()).ok_or_else(|| {
            Error::Usage("--report needs the experiment folder: --report DIR".into())
        })?;
        let r = write_report(&dir)?;
        print_report(&r);
        return Ok(());
    }
    let out = a
        .out
        .clone()
        .ok_or_else(|| Error::Usage("--out DIR: give the experiment folder".into()))?;
    let spec = GridSpec {
        out,
        tasks: a.tasks.clone(),
        agents: a.agents.clone(),
        runs: a.runs,
        seed0: a.seed0,
        episodes: a.episodes,
        threads_per_run: a.threads_per_run,
        train_flags: a.train_flags.clone(),
    };
    let binary = std::env::current_exe()
        .map_err(|e| Error::io("finding the rmi executable (current_exe)", e))?;
    // Everything is checked before anything runs.
    let cores = available_cores();
    let jobs = match &a.ray {
        None => plan_jobs(a.jobs, a.threads_per_run, cores)?,
        Some(_) => 0,
    };
    let py = python(a.python.as_deref());
    if a.ray.is_some() {
        let v = check_ray(&py)?;
        println!("Ray {v} ({})", py.display());
    }
    let exp = Experiment::new(spec, &binary)?;
    exp.prepare(&mut |line| println!("{line}"))?;
    let outcome = match &a.ray {
        None => run_local(&exp, jobs, a.max_retries)?,
        Some(addr) => run_ray(&exp, addr, &py, a.max_retries, cores)?,
    };
    println!(
        "{} runs finished now, {} finished before (skipped), {} failed",
        outcome.finished.len(),
        outcome.skipped.len(),
        outcome.failed.len()
    );
    let report = write_report(exp.out());
    match report {
        Ok(r) => print_report(&r),
        Err(e) if outcome.failed.is_empty() => return Err(e),
        Err(_) => {}
    }
    if !outcome.failed.is_empty() {
        let list: Vec<String> = outcome
            .failed
            .iter()
            .map(|(n, why)| format!("{n}: {why}"))
            .collect();
        return Err(Error::Usage(format!(
            "{} runs failed (rerun the command to retry them; finished runs are kept):\n  {}",
            outcome.failed.len(),
            list.join("\n  ")
        )));
    }
    Ok(())
}

fn print_report(r: &Report) {
    println!("{}", rmi::experiment::report::SUMMARY_HEADER);
    for row in &r.rows {
        println!("{}", row.csv());
    }
    if r.unfinished > 0 {
        println!("{} unfinished runs left out", r.unfinished);
    }
    if let Some((s, n)) = r.seconds_per_run {
        println!("wall time per run: {s:.1} s (mean of {n} runs trained in one attempt)");
    }
    println!("wrote {} and {}", r.summary.display(), r.figure.display());
}
