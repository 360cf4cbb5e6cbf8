//! `rmi run` run again on its own output resumes: the recording is kept (nothing re-recorded), the RM is inferred again to the same machine, and a folder recorded with other settings is refused.
mod cli_util;

#[test]
fn the_main_job_run_twice_resumes_and_refuses_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let args = ["run", "--task", "stack2", "--episodes", "0", "--out", out];
    let first = cli_util::rmi(&args);
    assert!(first.contains("\"isomorphic\":true"), "{first}");
    let meta = dir.path().join("stack2/demos/demo_000/meta.json");
    let before = std::fs::read(&meta).unwrap();
    let modified = std::fs::metadata(&meta).unwrap().modified().unwrap();

    let second = cli_util::rmi(&args);
    assert!(second.contains("resuming the recording"), "{second}");
    assert!(second.contains("\"isomorphic\":true"), "{second}");
    assert_eq!(std::fs::read(&meta).unwrap(), before);
    assert_eq!(
        std::fs::metadata(&meta).unwrap().modified().unwrap(),
        modified
    );

    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args([
            "run",
            "--task",
            "stack2",
            "--episodes",
            "0",
            "--seed",
            "1",
            "--out",
            out,
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("another recording") && err.contains("--seed 0 (this command: 1)"),
        "{err}"
    );
}
