//! Running the `rmi` binary from integration tests: the shared helper of the command-line tests.
use std::process::Command;

/// Runs `rmi` with `args` and returns its stdout; panics with stdout and stderr when it fails.
pub fn rmi(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args)
        .output()
        .expect("rmi runs");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success(),
        "rmi {args:?} failed:\n{stdout}\n{stderr}"
    );
    stdout.into_owned()
}

/// Runs `rmi` with `args`, which must fail; returns its stderr (the error message).
#[allow(dead_code)] // not every test binary checks a failure
pub fn rmi_err(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args)
        .output()
        .expect("rmi runs");
    assert!(
        !out.status.success(),
        "rmi {args:?} succeeded but should fail:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Records `task`'s demonstration set with `rmi demos` into `dir/demos` and infers its RM with
/// `rmi infer --gamma 0.9` into `dir/rm`; returns both folders.
#[allow(dead_code)] // not every test binary records
pub fn record_and_infer(
    task: &str,
    dir: &std::path::Path,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let demos = dir.join("demos");
    let rm = dir.join("rm");
    rmi(&["demos", "--task", task, "--out", demos.to_str().unwrap()]);
    rmi(&[
        "infer",
        "--demos",
        demos.to_str().unwrap(),
        "--out",
        rm.to_str().unwrap(),
        "--gamma",
        "0.9",
    ]);
    (demos, rm)
}

/// `rmi compare --rm OUT/rm.json --demos DEMOS`: whether it says isomorphic, and its output.
#[allow(dead_code)] // not every test binary compares
pub fn isomorphic(out: &str, demos: &str) -> (bool, String) {
    let verdict = rmi(&[
        "compare",
        "--rm",
        &format!("{out}/rm.json"),
        "--demos",
        demos,
    ]);
    let v: serde_json::Value = serde_json::from_str(verdict.lines().last().unwrap()).unwrap();
    (v["isomorphic"] == true, verdict)
}
