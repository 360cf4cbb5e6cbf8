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
