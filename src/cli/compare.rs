//! `rmi compare`: is an inferred reward machine isomorphic to the ground truth? Prints the JSON verdict last.

use std::path::PathBuf;

use rmi::eval::compare;
use rmi::rm::{RewardMachine, StateId};
use rmi::Error;

/// Compare an inferred reward machine with a ground-truth one.
///
/// With `--demos DIR` (the dataset it was inferred from), the ground truth is the task's
/// RM and each inferred state is mapped to the ground-truth state whose configuration is
/// closest to the object poses at its prototype frame. Otherwise give `--ground-truth`
/// (RM JSON) and `--mapping`: a JSON array with one entry per inferred state, the index
/// of the ground-truth state it stands for, or null.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  rmi compare --rm out/place2/rm --demos out/place2/demos --layouts 20 --start-radius 0.03"
)]
pub struct Args {
    /// The inferred reward machine: rm.json, or the folder `rmi infer` wrote it to.
    #[arg(long)]
    pub rm: PathBuf,
    /// The demonstrations the machine was inferred from.
    #[arg(long, conflicts_with_all = ["ground_truth", "mapping"], required_unless_present_all = ["ground_truth", "mapping"])]
    pub demos: Option<PathBuf>,
    /// The ground-truth reward machine (JSON).
    #[arg(long, requires = "mapping")]
    pub ground_truth: Option<PathBuf>,
    /// JSON array mapping each inferred state to a ground-truth state index (or null).
    #[arg(long, requires = "ground_truth")]
    pub mapping: Option<PathBuf>,
    /// Leave self-loops out of the comparison.
    #[arg(long)]
    pub ignore_self_loops: bool,
    /// Also judge the labeling function on N start layouts the demonstrations never showed:
    /// the expert moves the blocks, and after each action the inferred machine's state (from
    /// the front frame alone) is checked against the ground truth on the poses. Prints its
    /// JSON line last, e.g. `{"radius":0.03,"mode":"transition","accuracy":1.0,...}`.
    /// Needs `--rm` to be the folder `rmi infer` wrote.
    #[arg(long, requires = "demos")]
    pub layouts: Option<usize>,
    /// The radius (metres) of the start distribution those layouts are drawn from
    /// [default: the task's, 3 cm unless its file says otherwise].
    #[arg(long, requires = "layouts")]
    pub start_radius: Option<f64>,
    /// How the labeler decides in the loop: `transition` (the transition test, as agents
    /// use it) or `eq5` (the paper's eq. 5 alone).
    #[arg(long, default_value = "transition", requires = "layouts")]
    pub labeling: String,
    /// Before each sub-goal, move its block to a free spot that is not its goal (a decoy),
    /// after which the machine must stay in its state; counts `decoys_correct` of `decoys`.
    #[arg(long, requires = "layouts")]
    pub decoys: bool,
}

fn read(path: &std::path::Path) -> rmi::Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(format!("reading {}", path.display()), e))
}

/// Runs `rmi compare`: one line per difference, then the verdict JSON as the last line.
pub fn run(args: Args) -> rmi::Result<()> {
    let rm_file = if args.rm.is_dir() {
        args.rm.join("rm.json")
    } else {
        args.rm.clone()
    };
    let inferred = RewardMachine::from_json(&read(&rm_file)?)?;
    let (gt, mapping) = match (&args.demos, &args.ground_truth, &args.mapping) {
        (Some(dir), _, _) => {
            print_against_demos(&inferred, dir, !args.ignore_self_loops)?;
            if let Some(n) = args.layouts {
                print_labeling_accuracy(&args, dir, n)?;
            }
            return Ok(());
        }
        (None, Some(gt), Some(map)) => {
            let gt = RewardMachine::from_json(&read(gt)?)?;
            let mapping: Vec<Option<usize>> = serde_json::from_str(&read(map)?).map_err(|e| {
                Error::Usage(format!(
                    "{}: expected a JSON array of state indices or null ({e})",
                    map.display()
                ))
            })?;
            let mapping: Vec<Option<StateId>> =
                mapping.into_iter().map(|m| m.map(StateId)).collect();
            (gt, mapping)
        }
        _ => {
            return Err(Error::Usage(
                "give --demos DIR, or both --ground-truth and --mapping".into(),
            ))
        }
    };
    print_verdict(&inferred, &gt, &mapping, !args.ignore_self_loops)
}

/// `rmi compare --rm RM --demos DIR`: maps each state of `inferred` to a ground-truth state
/// through the simulator's poses at its prototype frame in the demonstrations at `demos`,
/// prints the mapping, then the verdict (its JSON on the last line).
pub fn print_against_demos(
    inferred: &RewardMachine,
    demos: &std::path::Path,
    self_loops: bool,
) -> rmi::Result<()> {
    let data = rmi::demo::Dataset::open(demos)?;
    let (task, matches) = rmi::eval::ground_truth::map_to_ground_truth(inferred, &data)?;
    for m in &matches {
        match m.ground_truth {
            Some(g) => println!(
                "u{} -> ground truth {} ({:?}), placement error {:.4} m",
                m.inferred,
                g,
                task.reward_machine().state(StateId(g))?.name,
                m.placement_error
            ),
            None => println!(
                "u{} -> no ground-truth state (closest placement error {:.4} m)",
                m.inferred, m.placement_error
            ),
        }
    }
    let mapping = rmi::eval::ground_truth::mapping_of(&matches);
    print_verdict(inferred, task.reward_machine(), &mapping, self_loops)
}

/// `--layouts N`: the labeling function's accuracy on held-out layouts, as a JSON line.
fn print_labeling_accuracy(args: &Args, demos: &std::path::Path, n: usize) -> rmi::Result<()> {
    let mode = rmi::infer::LabelingMode::parse(&args.labeling).ok_or_else(|| {
        Error::Usage(format!(
            "--labeling {:?}: use transition or eq5",
            args.labeling
        ))
    })?;
    if !args.rm.is_dir() {
        return Err(Error::Usage(format!(
            "--layouts needs --rm to be the folder `rmi infer` wrote (its labeling function), not {}",
            args.rm.display()
        )));
    }
    if n == 0 {
        return Err(Error::Usage("--layouts must be at least 1".into()));
    }
    let radius = match args.start_radius {
        Some(r) => r,
        None => {
            let data = rmi::demo::Dataset::open(demos)?;
            let m = &data.demos[0].meta;
            rmi::task::Task::new(&m.task, m.task_spec.clone())?.start_radius()
        }
    };
    let cfg = rmi::eval::labeling::AccuracyConfig {
        radius,
        layouts: n,
        first_seed: rmi::eval::labeling::HELD_OUT_SEED,
        mode,
        decoys: args.decoys,
    };
    let acc = rmi::eval::labeling::labeling_accuracy(&args.rm, demos, &cfg)?;
    println!("{}", serde_json::to_string(&acc).expect("plain data"));
    Ok(())
}

fn print_verdict(
    inferred: &RewardMachine,
    gt: &RewardMachine,
    mapping: &[Option<StateId>],
    self_loops: bool,
) -> rmi::Result<()> {
    let verdict = compare(inferred, gt, mapping, self_loops)?;
    for d in &verdict.differences {
        println!("{d}");
    }
    println!("{}", verdict.to_json_line());
    Ok(())
}
