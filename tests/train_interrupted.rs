//! `rmi train` killed with SIGKILL at any moment leaves a checkpoint that loads (or none, before the first), and `rmi train --resume` continues the run to the logs of an uninterrupted one (from episode 0 when it stopped before its first checkpoint, or before writing anything): a kill costs at most the episodes since the last checkpoint.
mod cli_util;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use rmi::agent::Dqrm;

/// Stack-2 demonstrations and the RM inferred from them.
fn data(dir: &Path) -> (String, String) {
    let (demos, rm) = cli_util::record_and_infer("stack2", dir);
    (demos.display().to_string(), rm.display().to_string())
}

/// A few-episode run with a checkpoint after every episode (one thread: reproducible bit for
/// bit).
fn args(demos: &str, rm: &str, out: &Path, resume: bool) -> Vec<String> {
    let mut a: Vec<String> = [
        "train",
        "--task",
        "stack2",
        "--rm",
        rm,
        "--demos",
        demos,
        "--episodes",
        "4",
        "--seed",
        "5",
        "--batch",
        "2",
        "--updates",
        "1",
        "--pretrain-updates",
        "3",
        "--eval-every",
        "2",
        "--eval-episodes",
        "2",
        "--checkpoint-every",
        "1",
        "--threads",
        "1",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.push(out.display().to_string());
    if resume {
        a.push("--resume".into());
    }
    a
}

/// A log without its wall-time columns (train.csv: the first 10).
fn rows(path: &Path, columns: usize) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| l.split(',').take(columns).collect::<Vec<_>>().join(","))
        .collect()
}

#[test]
fn a_killed_training_run_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rm) = data(dir.path());
    let reference = dir.path().join("reference");
    let t = Instant::now();
    cli_util::rmi(
        &args(&demos, &rm, &reference, false)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let whole = t.elapsed();

    let out = dir.path().join("run");
    let mut killed_mid_run = 0;
    let mut last_done = 0;
    for k in 0..3u32 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
            .args(args(&demos, &rm, &out, k > 0))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole.mul_f64(0.3 + 0.2 * k as f64));
        let finished = child.try_wait().unwrap().is_some();
        // SIGKILL: nothing of rmi runs after it.
        let _ = child.kill();
        child.wait().unwrap();
        if !finished {
            killed_mid_run += 1;
        }
        // The checkpoint, if any, loads, and it never goes back.
        if out.join("config.json").is_file() && rmi::agent::checkpoint::Checkpoint::exists(&out) {
            let agent = Dqrm::open_run(&out).unwrap_or_else(|e| panic!("kill {k}: {e}"));
            assert!(
                agent.episodes_done() >= last_done,
                "kill {k}: checkpoint went back"
            );
            last_done = agent.episodes_done();
        }
    }
    assert!(killed_mid_run > 0, "no run was killed mid-training");

    // The rerun with --resume ends with the uninterrupted run's logs.
    cli_util::rmi(
        &args(&demos, &rm, &out, true)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert_eq!(
        rows(&out.join("train.csv"), 10),
        rows(&reference.join("train.csv"), 10)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("eval.csv")).unwrap(),
        std::fs::read_to_string(reference.join("eval.csv")).unwrap()
    );
}

#[test]
fn resuming_a_run_that_stopped_before_its_first_checkpoint_starts_it_again_but_only_with_its_settings(
) {
    let dir = tempfile::tempdir().unwrap();
    let (demos, rm) = data(dir.path());
    let out = dir.path().join("run");
    // A run killed as soon as it has written its config.json, before any checkpoint.
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args(&demos, &rm, &out, false))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while !out.join("config.json").is_file() {
        assert!(t.elapsed().as_secs() < 300, "no config.json written");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let _ = child.kill();
    child.wait().unwrap();
    assert!(!rmi::agent::checkpoint::Checkpoint::exists(&out));
    // Other settings are refused, naming the difference.
    let mut other = args(&demos, &rm, &out, true);
    let seed = other.iter().position(|a| a == "--seed").unwrap();
    other[seed + 1] = "6".into();
    let o = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(&other)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("another run's") && err.contains("seed"),
        "{err}"
    );
    // A folder with a run's log but no config.json is not taken for an empty one.
    let stray = dir.path().join("stray");
    std::fs::create_dir_all(&stray).unwrap();
    std::fs::write(stray.join("train.csv"), "episode\n1\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args(&demos, &rm, &stray, true))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("checkpoint") && err.contains("--resume"),
        "{err}"
    );
    // The same settings train it from the start.
    cli_util::rmi(
        &args(&demos, &rm, &out, true)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert_eq!(rows(&out.join("train.csv"), 1).len(), 5);
    assert!(rmi::agent::checkpoint::Checkpoint::exists(&out));
}
