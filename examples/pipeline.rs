//! The pipeline from Rust, without the CLI: record Stack-2's demonstration set, infer its
//! reward machine from the front frames, write the folder `rmi infer` writes, then judge
//! the RM against the ground truth (evaluation only: poses never feed the inference).
//!
//! Run: `source ~/.cache/rmi/env.sh && cargo run --release --example pipeline -- OUT_DIR`
use std::path::PathBuf;

use rmi::demo::{record_demonstration_set, Dataset, DemoSetConfig, SetEvent};
use rmi::infer::{infer_dataset_dir, write_inference_dir, InferConfig, InferenceParams};
use rmi::task::Task;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "pipeline-out".into()),
    );
    let task = Task::load("stack2")?;

    // 1. The demonstration set: every valid sub-goal order once (resumes if interrupted).
    let demos = out.join("demos");
    record_demonstration_set(&task, &DemoSetConfig::default(), &demos, &mut |e| {
        if let SetEvent::Recorded { dir, .. } = e {
            println!("recorded {}", dir.display());
        }
    })?;

    // 2. RM inference with automatic parameters (the paper's section 4 and Algorithm 1).
    let cfg = InferConfig {
        params: InferenceParams {
            gamma: Some(rmi::env::DEFAULT_GAMMA),
            ..InferenceParams::default()
        },
        ..InferConfig::default()
    };
    let (result, inference) = infer_dataset_dir(&demos, &cfg)?;
    write_inference_dir(&out.join("rm"), &result, &inference, &cfg.params)?;
    print!("{}", result.report());

    // 3. Evaluation: map each inferred state to a ground-truth one through the poses.
    let (task, matches) =
        rmi::eval::ground_truth::map_to_ground_truth(&result.rm, &Dataset::open(&demos)?)?;
    let mapping = rmi::eval::ground_truth::mapping_of(&matches);
    let verdict = rmi::eval::compare(&result.rm, task.reward_machine(), &mapping, true)?;
    println!("{}", verdict.to_json_line());
    Ok(())
}
