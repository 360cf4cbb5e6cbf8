//! The `rmi` command line: one file per subcommand, wired together here.
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod bench_infer;
mod bench_nn;
mod bench_train;
mod classify;
pub mod compare;
mod demos;
mod eval;
mod experiment;
pub mod infer;
mod plot;
mod render;
mod run;
mod task;
pub mod train;

/// rmi: reward machines inferred from robot demonstrations.
///
/// Simulates a Franka Emika Panda doing block manipulation in MuJoCo, records camera
/// demonstrations with an algorithmic expert, infers a reward machine from the front-camera
/// video, and trains a DQRM agent on it. A task is a built-in name (stack2, place2, pyramid3,
/// stack3, place3) or the path of a task file.
#[derive(Debug, Parser)]
#[command(
    name = "rmi",
    version,
    verbatim_doc_comment,
    after_help = "Example: the main job, then its steps one at a time:
  rmi run --task pyramid3
  rmi demos --task place2 --out out/place2/demos
  rmi infer --demos out/place2/demos --out out/place2/rm
  rmi compare --rm out/place2/rm --demos out/place2/demos
  rmi train --rm out/place2/rm --demos out/place2/demos --out runs/place2 --episodes 100

`rmi COMMAND --help` gives a command's flags and an example; docs/cli.md every output file."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job: scene, demonstration set, inferred RM, verdict and a short training run.
    Run(run::Args),
    /// Render a task's start scene from one camera to a PNG file.
    Render(render::Args),
    /// Record the demonstration set of a task (every valid sub-goal order).
    Demos(demos::DemosArgs),
    /// Run the expert without recording and print its success table.
    Expert(demos::ExpertArgs),
    /// Infer a reward machine from recorded demonstrations or another tool's recording.
    Infer(infer::Args),
    /// Compare an inferred reward machine with the ground truth of its demonstrations.
    Compare(compare::Args),
    /// Print each image's top-5 ImageNet classes (checks a backbone and its weights).
    Classify(classify::Args),
    /// Train the DQRM agent on an inferred reward machine (or the ground truth).
    #[command(after_help = "Example:\n  \
        rmi train --rm out/place2/rm --demos out/place2/demos --out runs/place2 --episodes 100")]
    Train(train::Args),
    /// Evaluate a training run's greedy policy on new held-out layouts (one JSON line).
    Eval(eval::Args),
    /// Learning curves of several runs (mean ± std per agent), the paper's Fig. 4 layout.
    Plot(plot::Args),
    /// The paper's experiment: every task x agent x seed trained (locally or on Ray), its
    /// Fig. 4 figure and summary table.
    Experiment(experiment::Args),
    /// Benchmarks that print figures and ratios against a reference from the same run.
    Bench(bench::Args),
}

/// Entry point of the `rmi` binary: runs the subcommand, prints errors with their causes.
pub fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("RMI_LOG")
                .unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    rmi::experiment::die_with_parent_if_asked();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(a) => render::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Run(a) => run::run(a),
        Command::Demos(a) => demos::demos(a),
        Command::Expert(a) => demos::expert(a),
        Command::Classify(a) => classify::run(a),
        Command::Infer(a) => infer::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Experiment(a) => experiment::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            let mut src = std::error::Error::source(&e);
            while let Some(s) = src {
                eprintln!("  caused by: {s}");
                src = s.source();
            }
            ExitCode::FAILURE
        }
    }
}

/// The median of a sample (the mean of the two middle values for an even count; NaN when
/// empty), as every benchmark and table of the command line reports.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
