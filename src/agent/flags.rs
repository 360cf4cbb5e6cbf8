//! The `rmi train` flags as a library type: parsed from command-line words and turned into a [`DqrmConfig`], for the CLI and for `rmi experiment`'s check of the flags it passes on.
use std::path::PathBuf;

use super::schedule::UpdateStates;
use super::{DqrmConfig, RmChoice};
use crate::infer::LabelingMode;
use crate::Result;

/// `rmi train`'s flags (`rmi train --help` prints these docs).
#[derive(Debug, clap::Args)]
pub struct TrainFlags {
    /// Task (built-in name or task file) [default: the task the `--rm` folder was inferred
    /// for; needed with `--rm ground-truth`]. Given with an inferred machine of another
    /// task, it is refused.
    #[arg(long)]
    pub task: Option<String>,
    /// The reward machine: a folder written by `rmi infer`, or `ground-truth` (also `gt`).
    /// An existing folder of either name is the folder; write `./gt` to make that plain.
    #[arg(long)]
    pub rm: String,
    /// Demonstrations of the task (an `rmi demos` folder) for the replay buffers.
    #[arg(long)]
    pub demos: PathBuf,
    /// Training episodes. With `--resume`, a larger number extends a finished run: the
    /// epsilon schedule keeps decaying over the episodes the run started with and stays at
    /// its end value after them.
    #[arg(long, default_value_t = defaults().episodes)]
    pub episodes: usize,
    /// Seed of the run: its start layouts, exploration, networks and evaluation layouts.
    #[arg(long, default_value_t = defaults().seed)]
    pub seed: u64,
    /// Run folder (eval.csv, train.csv, config.json, checkpoint/, frames/, curves.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Q-network trunk: efficientnet-lite0 (pretrained, bundled) or resnet50 (needs --weights).
    #[arg(long, default_value_t = defaults().backbone)]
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
    /// K: update steps of each trained Q-function after each episode.
    #[arg(long, default_value_t = defaults().updates_per_episode)]
    pub updates: usize,
    /// Which RM states those K steps train: `visited` (the states whose buffers took
    /// transitions in the episode; every state under --crm) or `all` (the paper's: every
    /// state after every episode).
    #[arg(long, default_value_t = defaults().update_states.name().to_string())]
    pub update_states: String,
    /// The target networks take the acting networks' parameters every this many episodes.
    #[arg(long, default_value_t = defaults().target_sync)]
    pub target_sync: usize,
    /// Batch size of the updates.
    #[arg(long, default_value_t = defaults().batch)]
    pub batch: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = defaults().lr)]
    pub lr: f32,
    /// Agent transitions kept per RM state (demonstrations are never evicted).
    #[arg(long, default_value_t = defaults().buffer_capacity)]
    pub buffer: usize,
    /// Fraction of each update batch drawn from the demonstrations alone; the rest is drawn
    /// from all of the state's transitions, demonstrations included.
    #[arg(long, default_value_t = defaults().demo_fraction)]
    pub demo_fraction: f64,
    /// DQfD's large margin on demonstration frames (0: plain TD loss).
    #[arg(long, default_value_t = defaults().demo_margin)]
    pub demo_margin: f64,
    /// DQfD pre-training: update steps of every Q-function on the demonstrations alone before episode 1.
    #[arg(long, default_value_t = defaults().pretrain_updates)]
    pub pretrain_updates: usize,
    /// Counterfactual experiences (CRM): every transition also trains every other RM state.
    #[arg(long)]
    pub crm: bool,
    /// The paper's place networks: observation and goal prototype only, without what the
    /// pick took (pick-conditioned is the default).
    #[arg(long)]
    pub no_pick_conditioning: bool,
    /// A greedy evaluation every this many training episodes.
    #[arg(long, default_value_t = defaults().eval_every)]
    pub eval_every: usize,
    /// Greedy episodes of each evaluation, one per held-out layout (the same layouts at
    /// every evaluation, never drawn in training); eval.csv holds their means.
    #[arg(long, default_value_t = defaults().eval_episodes)]
    pub eval_episodes: usize,
    /// A checkpoint every this many episodes (and at the end).
    #[arg(long, default_value_t = defaults().checkpoint_every)]
    pub checkpoint_every: usize,
    /// Radius of the start distribution (metres): every episode draws each block's start
    /// uniformly in a disc of this radius around the task's start [default: the task's,
    /// 3 cm unless its file gives `start_radius`]. 0 trains on the task's exact layout.
    #[arg(long)]
    pub start_radius: Option<f64>,
    /// How an inferred labeling function decides after each step: `transition` (whether the
    /// frame moved from the RM state's prototype towards one of its successors') or `eq5`
    /// (the paper's eq. 5 alone).
    #[arg(long, default_value_t = defaults().labeling.name().to_string())]
    pub labeling: String,
    /// ONNX Runtime threads (0: one per core).
    #[arg(long, default_value_t = defaults().threads)]
    pub threads: usize,
    /// When the greedy attempt at one outgoing transition of the RM state leaves the RM where
    /// it was, take the best action toward another transition of that state (ranked by the
    /// place network's values); without it, the greedy policy only avoids picks that closed
    /// on nothing.
    #[arg(long)]
    pub keep_paths: bool,
    /// After a step on which the RM took no transition, move it to the state whose
    /// configuration the labeling function finds in the scene (a block moved back shows an
    /// earlier state), with that move's shaped reward; without it the RM moves only along
    /// its transitions, as the paper's.
    #[arg(long)]
    pub resync: bool,
    /// Perturb every training and evaluation episode: `hold:BLOCK:K` (the block cannot be
    /// grasped for the first K actions), `hold:random:K`, or `displace:BLOCK` (moved back to
    /// its start the first time it reaches its goal). BLOCK: an index or a block name.
    #[arg(long, value_name = "SPEC")]
    pub perturb: Option<String>,
    /// The old name of --start-radius (refused, with a pointer to it).
    #[arg(
        long = "jitter",
        hide = true,
        value_name = "M",
        allow_hyphen_values = true
    )]
    pub jitter: Option<String>,
}

/// The library's defaults, the one source of the flags' defaults.
fn defaults() -> DqrmConfig {
    DqrmConfig::default()
}

impl TrainFlags {
    /// The library configuration these flags give; a renamed flag or an unknown
    /// `--labeling` is refused.
    pub fn config(&self) -> Result<DqrmConfig> {
        if let Some(v) = &self.jitter {
            return Err(crate::Error::Usage(format!(
                "--jitter was renamed --start-radius: pass --start-radius {v} (metres; every block's start is drawn uniformly in a disc of that radius around the task's start)"
            )));
        }
        let labeling = LabelingMode::parse(&self.labeling).ok_or_else(|| {
            crate::Error::Usage(format!(
                "--labeling {:?}: use transition or eq5",
                self.labeling
            ))
        })?;
        let update_states = UpdateStates::parse(&self.update_states).ok_or_else(|| {
            crate::Error::Usage(format!(
                "--update-states {:?}: use visited or all",
                self.update_states
            ))
        })?;
        let rm = RmChoice::parse(&self.rm);
        let task = match (&self.task, &rm) {
            (Some(t), _) => t.clone(),
            (None, RmChoice::Inferred(dir)) => super::rm_source::inferred_task(dir)?,
            (None, RmChoice::GroundTruth) => {
                return Err(crate::Error::Usage(
                    "--rm ground-truth needs --task (built-in name or task file)".into(),
                ))
            }
        };
        Ok(DqrmConfig {
            task,
            rm,
            demos: self.demos.clone(),
            episodes: self.episodes,
            seed: self.seed,
            backbone: self.backbone.clone(),
            weights: self.weights.clone(),
            random_weights: self.random_weights,
            lr: self.lr,
            batch: self.batch,
            updates_per_episode: self.updates,
            update_states,
            target_sync: self.target_sync,
            buffer_capacity: self.buffer,
            demo_fraction: self.demo_fraction,
            demo_margin: self.demo_margin,
            pretrain_updates: self.pretrain_updates,
            counterfactual: self.crm,
            pick_conditioned: !self.no_pick_conditioning,
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            checkpoint_every: self.checkpoint_every,
            start_radius: self.start_radius,
            labeling,
            threads: self.threads,
            keep_paths: self.keep_paths,
            resync: self.resync,
            perturbation: self
                .perturb
                .as_deref()
                .map(|p| {
                    p.parse()
                        .map_err(|e| crate::Error::Usage(format!("--perturb: {e}")))
                })
                .transpose()?,
            ..DqrmConfig::default()
        })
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
    w.args.config()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(w: &[&str]) -> Vec<String> {
        w.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn defaults_are_the_librarys_and_renamed_or_missing_flags_are_refused() {
        let base = ["--rm", "ground-truth", "--demos", "d", "--out", "o"];
        let mut w = words(&base);
        w.extend(words(&["--task", "stack2"]));
        let cfg = config_from_words(&w).unwrap();
        let d = DqrmConfig::default();
        assert_eq!(
            (
                cfg.episodes,
                cfg.eval_episodes,
                cfg.start_radius,
                cfg.labeling
            ),
            (d.episodes, d.eval_episodes, None, d.labeling)
        );
        assert_eq!(
            (
                cfg.batch,
                cfg.updates_per_episode,
                cfg.update_states,
                cfg.lr
            ),
            (d.batch, d.updates_per_episode, d.update_states, d.lr)
        );
        // The ground truth needs a task: nothing to read it from.
        let e = config_from_words(&words(&base)).unwrap_err().to_string();
        assert!(e.contains("needs --task"), "{e}");
        // --jitter points to --start-radius.
        let mut j = w.clone();
        j.extend(words(&["--jitter", "0.02"]));
        let e = config_from_words(&j).unwrap_err().to_string();
        assert!(e.contains("--start-radius 0.02"), "{e}");
        let mut l = w.clone();
        l.extend(words(&["--labeling", "nearest"]));
        let e = config_from_words(&l).unwrap_err().to_string();
        assert!(e.contains("transition or eq5"), "{e}");
        let mut u = w.clone();
        u.extend(words(&["--update-states", "some"]));
        let e = config_from_words(&u).unwrap_err().to_string();
        assert!(e.contains("visited or all"), "{e}");
        u.pop();
        u.push("all".into());
        assert_eq!(
            config_from_words(&u).unwrap().update_states,
            UpdateStates::All
        );
    }
}
