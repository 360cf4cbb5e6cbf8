//! Regression tests of the whole method on simulator demonstrations: record the paper's demonstration sets with the expert, infer the RM with automatic parameters, and require isomorphism with the ground truth.
use std::path::Path;

mod cli_util;
use cli_util::rmi;

/// Records, infers and compares; returns the number of demonstrations recorded.
fn infer_and_compare(task: &str, seed: u64, start_radius: f64) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let out = dir.path().join("rm");
    let (seed, radius) = (seed.to_string(), start_radius.to_string());
    rmi(&[
        "demos",
        "--task",
        task,
        "--out",
        demos.to_str().unwrap(),
        "--seed",
        &seed,
        "--start-radius",
        &radius,
    ]);
    let report = rmi(&[
        "infer",
        "--demos",
        demos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for f in ["rm.json", "rm.txt", "rm.dot", "params.json", "report.txt"] {
        assert!(out.join(f).is_file(), "{task}: {f} missing");
    }
    let verdict = rmi(&[
        "compare",
        "--rm",
        out.join("rm.json").to_str().unwrap(),
        "--demos",
        demos.to_str().unwrap(),
    ]);
    let last = verdict.lines().last().unwrap();
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    assert_eq!(
        v["isomorphic"], true,
        "{task} (seed {seed}, start radius {start_radius}): {verdict}\n{report}"
    );
    std::fs::read_dir(&demos)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().is_dir())
        .count()
}

#[test]
fn stack2_from_one_demonstration() {
    assert_eq!(infer_and_compare("stack2", 0, 0.0), 1);
}

#[test]
fn place2_from_two_demonstrations() {
    assert_eq!(infer_and_compare("place2", 0, 0.0), 2);
}

#[test]
fn pyramid3_from_two_demonstrations() {
    assert_eq!(infer_and_compare("pyramid3", 0, 0.0), 2);
}

#[test]
fn stack3_from_one_demonstration() {
    assert_eq!(infer_and_compare("stack3", 0, 0.0), 1);
}

#[test]
fn place3_from_six_demonstrations() {
    assert_eq!(infer_and_compare("place3", 0, 0.0), 6);
}

#[test]
fn other_seeds_with_jittered_layouts() {
    for task in ["place2", "pyramid3", "stack3"] {
        infer_and_compare(task, 17, 0.01);
    }
}

#[test]
fn a_task_defined_only_by_a_new_task_file() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("tasks/examples/stack4.toml");
    assert_eq!(infer_and_compare(file.to_str().unwrap(), 3, 0.0), 1);
}
