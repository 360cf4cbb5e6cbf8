//! `rmi eval`: a training run's greedy policy on new held-out layouts, with a progress bar; prints one JSON line. Writes nothing into the run folder; a thin layer over `agent::Dqrm::open_run`.
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};

use rmi::agent::log::{EVAL_EPISODES_HEADER, EVAL_EPISODES_PERTURBED_HEADER};
use rmi::agent::{Dqrm, PathRule};
use rmi::{Error, Result};

/// Evaluate a run's greedy policy (its last complete checkpoint) on N new start layouts.
///
/// The layouts come from a seed stream of their own (`--seed`), never the run's training
/// or evaluation layouts. Success is the task's pose-based success (every block within
/// tolerance of its goal): it judges, and never reaches the agent. The run may still be
/// training; nothing in its folder is written.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  rmi eval --run runs/place2 --episodes 20\n  {\"episodes\":20,\"success_rate\":0.95,\"total_reward_mean\":0.91,\"placement_error_mean_m\":0.0021,\"steps_mean\":2.2}"
)]
pub struct Args {
    /// The run folder `rmi train --out` wrote.
    #[arg(long)]
    run: PathBuf,
    /// Episodes, one per new layout.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Seed of the layouts' stream (another seed, other layouts).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Radius (metres) of the start distribution the layouts are drawn from [default: the
    /// run's].
    #[arg(long, visible_alias = "radius")]
    start_radius: Option<f64>,
    /// Which checkpoint: `latest` (the last complete one, the only one a run keeps).
    #[arg(long, default_value = "latest")]
    checkpoint: String,
    /// Perturb every episode: `hold:BLOCK:K` (the block cannot be grasped for the first K
    /// actions), `hold:random:K`, or `displace:BLOCK` (moved back to its start the first time
    /// it reaches its goal) [default: the run's]. BLOCK: an index or a block name.
    #[arg(long, value_name = "SPEC")]
    perturb: Option<String>,
    /// What the greedy policy does after an attempt that left the RM where it was: `repeat`
    /// (the paper's DQRM), `avoid-empty-picks`, or `keep-paths` [default: the run's].
    #[arg(long)]
    path_rule: Option<String>,
    /// Let the RM follow the scene back after a step on which it took no transition
    /// (`rmi train --resync`) [default: the run's].
    #[arg(long)]
    resync: bool,
    /// Also write one row per episode to this CSV (`eval_episodes.csv`'s columns, the
    /// perturbation last when there is one).
    #[arg(long, value_name = "FILE")]
    episodes_csv: Option<PathBuf>,
}

/// The last line `rmi eval` prints.
#[derive(Debug, serde::Serialize)]
struct EvalSummary {
    episodes: usize,
    success_rate: f64,
    total_reward_mean: f64,
    placement_error_mean_m: f64,
    steps_mean: f64,
    path_rule: &'static str,
    resync: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    perturbation: Option<String>,
}

/// Runs `rmi eval`.
pub fn run(a: Args) -> Result<()> {
    if a.checkpoint != "latest" {
        return Err(Error::Usage(format!(
            "--checkpoint {:?}: a run keeps only its latest checkpoint; pass --checkpoint latest",
            a.checkpoint
        )));
    }
    if a.episodes == 0 {
        return Err(Error::Usage("--episodes must be at least 1".into()));
    }
    let perturbation = a
        .perturb
        .as_deref()
        .map(|p| {
            p.parse()
                .map_err(|e| Error::Usage(format!("--perturb: {e}")))
        })
        .transpose()?;
    let rule = a.path_rule.as_deref().map(PathRule::parse).transpose()?;
    let mut agent = Dqrm::open_run(&a.run)?;
    if let Some(r) = a.start_radius {
        agent.set_start_radius(r)?;
    }
    if perturbation.is_some() {
        agent.set_perturbation(perturbation)?;
    }
    if let Some(rule) = rule {
        agent.set_path_rule(rule)?;
    }
    if a.resync {
        agent.set_resync(true)?;
    }
    let seeds = agent.held_out_seeds(a.seed, a.episodes);
    let bar = ProgressBar::new(a.episodes as u64).with_style(
        ProgressStyle::with_template("[{bar:25}] {pos}/{len} layouts {msg} ({elapsed})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut successes = 0;
    let episodes = agent.evaluate_layouts(&seeds, &mut |e| {
        successes += usize::from(e.success);
        bar.set_message(format!("{successes} succeeded"));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    if let Some(path) = &a.episodes_csv {
        let header = match episodes.iter().any(|e| e.perturbation.is_some()) {
            true => EVAL_EPISODES_PERTURBED_HEADER,
            false => EVAL_EPISODES_HEADER,
        };
        let mut text = format!("{header}\n");
        for e in &episodes {
            text.push_str(&e.csv(agent.episodes_done()));
            text.push('\n');
        }
        rmi::atomic::write_file(path, text.as_bytes())?;
    }
    let n = episodes.len() as f64;
    let mean = |f: fn(&rmi::agent::EvalEpisode) -> f64| episodes.iter().map(f).sum::<f64>() / n;
    let s = EvalSummary {
        episodes: episodes.len(),
        success_rate: mean(|e| f64::from(u8::from(e.success))),
        total_reward_mean: mean(|e| e.total_reward),
        placement_error_mean_m: mean(|e| e.placement_error),
        steps_mean: mean(|e| e.steps as f64),
        path_rule: agent.path_rule().name(),
        resync: agent.resync(),
        perturbation: a.perturb.clone(),
    };
    eprintln!(
        "{}: {} episodes at checkpoint episode {}, start radius {} m, path rule {}{}",
        a.run.display(),
        s.episodes,
        agent.episodes_done(),
        agent.start_radius(),
        agent.path_rule().name(),
        a.perturb
            .as_deref()
            .map(|p| format!(", perturbation {p}"))
            .unwrap_or_default()
    );
    println!("{}", serde_json::to_string(&s).expect("plain data"));
    Ok(())
}
