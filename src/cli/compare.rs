//! `rmi compare`: is an inferred reward machine isomorphic to the ground truth? Prints the JSON verdict last.

use std::path::PathBuf;

use crate::infer::compare;
use crate::rm::{RewardMachine, StateId};
use crate::Error;

/// Compare an inferred reward machine with a ground-truth one.
///
/// The mapping file is a JSON array with one entry per inferred state: the index of the
/// ground-truth state it stands for, or null. (The demonstrations-based mapping, from
/// the object poses at each prototype frame, plugs in here once the dataset reader exists.)
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The inferred reward machine (rm.json from `rmi infer`).
    #[arg(long)]
    pub rm: PathBuf,
    /// The ground-truth reward machine (JSON).
    #[arg(long)]
    pub ground_truth: PathBuf,
    /// JSON array mapping each inferred state to a ground-truth state index (or null).
    #[arg(long)]
    pub mapping: PathBuf,
    /// Leave self-loops out of the comparison.
    #[arg(long)]
    pub ignore_self_loops: bool,
}

fn read(path: &PathBuf) -> crate::Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(format!("reading {}", path.display()), e))
}

/// Runs `rmi compare`: one line per difference, then the verdict JSON as the last line.
pub fn run(args: Args) -> crate::Result<()> {
    let inferred = RewardMachine::from_json(&read(&args.rm)?)?;
    let gt = RewardMachine::from_json(&read(&args.ground_truth)?)?;
    let mapping: Vec<Option<usize>> = serde_json::from_str(&read(&args.mapping)?).map_err(|e| {
        Error::Usage(format!(
            "{}: expected a JSON array of state indices or null ({e})",
            args.mapping.display()
        ))
    })?;
    let mapping: Vec<Option<StateId>> = mapping.into_iter().map(|m| m.map(StateId)).collect();
    let verdict = compare(&inferred, &gt, &mapping, !args.ignore_self_loops)?;
    for d in &verdict.differences {
        println!("{d}");
    }
    println!("{}", verdict.to_json_line());
    Ok(())
}
