//! The `rmi train` flags as a library type: parsed from command-line words and turned into a [`DqrmConfig`], for the CLI and for `rmi experiment`'s check of the flags it passes on.
use std::path::PathBuf;

use super::{DqrmConfig, RmChoice};
use crate::Result;

/// `rmi train`'s flags (`rmi train --help` prints these docs).
#[derive(Debug, clap::Args)]
pub struct TrainFlags {
    /// Task (built-in name or task file).
    #[arg(long)]
    pub task: String,
    /// The reward machine: a folder written by `rmi infer`, or `ground-truth`.
    #[arg(long)]
    pub rm: String,
    /// Demonstrations of the task (an `rmi demos` folder) for the replay buffers.
    #[arg(long)]
    pub demos: PathBuf,
    /// Training episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run folder (eval.csv, train.csv, config.json, checkpoint/, frames/, curves.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Q-network trunk: efficientnet-lite0 (pretrained, bundled) or resnet50 (needs --weights).
    #[arg(long, default_value = "efficientnet-lite0")]
    pub backbone: String,
    /// Pretrained trunk weights (a torch checkpoint of the backbone).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Start from a random trunk instead of pretrained weights.
    #[arg(long)]
    pub random_weights: bool,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// K: update steps of every Q-function after each episode.
    #[arg(long, default_value_t = 16)]
    pub updates: usize,
    /// The target networks take the acting networks' parameters every this many episodes.
    #[arg(long, default_value_t = 2)]
    pub target_sync: usize,
    /// Batch size of the updates.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f32,
    /// Agent transitions kept per RM state (demonstrations are never evicted).
    #[arg(long, default_value_t = 2000)]
    pub buffer: usize,
    /// Fraction of each update batch drawn from the demonstrations.
    #[arg(long, default_value_t = 0.25)]
    pub demo_fraction: f64,
    /// DQfD's large margin on demonstration frames (0: plain TD loss).
    #[arg(long, default_value_t = 0.1)]
    pub demo_margin: f64,
    /// DQfD pre-training: update steps of every Q-function on the demonstrations alone before episode 1.
    #[arg(long, default_value_t = 160)]
    pub pretrain_updates: usize,
    /// Counterfactual experiences (CRM): every transition also trains every other RM state.
    #[arg(long)]
    pub crm: bool,
    /// The paper's place networks: observation and goal prototype only, without what the
    /// pick took (pick-conditioned is the default).
    #[arg(long)]
    pub no_pick_conditioning: bool,
    /// A greedy evaluation episode every this many training episodes.
    #[arg(long, default_value_t = 5)]
    pub eval_every: usize,
    /// A checkpoint every this many episodes (and at the end).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: usize,
    /// Block start jitter of the episodes (metres).
    #[arg(long, default_value_t = 0.0)]
    pub jitter: f64,
    /// ONNX Runtime threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

impl TrainFlags {
    /// The library configuration these flags give.
    pub fn config(&self) -> DqrmConfig {
        DqrmConfig {
            task: self.task.clone(),
            rm: RmChoice::parse(&self.rm),
            demos: self.demos.clone(),
            episodes: self.episodes,
            seed: self.seed,
            backbone: self.backbone.clone(),
            weights: self.weights.clone(),
            random_weights: self.random_weights,
            lr: self.lr,
            batch: self.batch,
            updates_per_episode: self.updates,
            target_sync: self.target_sync,
            buffer_capacity: self.buffer,
            demo_fraction: self.demo_fraction,
            demo_margin: self.demo_margin,
            pretrain_updates: self.pretrain_updates,
            counterfactual: self.crm,
            pick_conditioned: !self.no_pick_conditioning,
            eval_every: self.eval_every,
            checkpoint_every: self.checkpoint_every,
            jitter: self.jitter,
            threads: self.threads,
            ..DqrmConfig::default()
        }
    }
}

/// The configuration `rmi train` runs with for these command-line words (everything after
/// `rmi train`), or clap's own message for words it does not take: how `rmi experiment`
/// checks the training flags it passes through before anything of its grid runs.
pub fn config_from_words(words: &[String]) -> Result<DqrmConfig> {
    use clap::Parser;
    #[derive(Debug, Parser)]
    #[command(name = "rmi train", no_binary_name = true)]
    struct Words {
        #[command(flatten)]
        args: TrainFlags,
    }
    let w = Words::try_parse_from(words).map_err(|e| {
        let text = e.render().to_string();
        let first = text.lines().next().unwrap_or("").trim();
        crate::Error::Usage(format!(
            "{} (see rmi train --help)",
            first.strip_prefix("error: ").unwrap_or(first)
        ))
    })?;
    Ok(w.args.config())
}
