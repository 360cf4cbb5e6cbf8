//! `rmi demos` killed with SIGKILL at any moment keeps every demonstration it completed, and the same command run again resumes the recording: it ends with exactly the dataset of an uninterrupted run.
mod cli_util;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rmi::demo::{Dataset, Demo};

fn args(out: &Path) -> Vec<String> {
    [
        "demos",
        "--task",
        "stack2",
        "--per-order",
        "2",
        "--fps",
        "4",
        "--human",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

/// Every file of a dataset folder below `dir`, relative path and bytes, sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                let mut bytes = std::fs::read(&p).unwrap();
                if rel.ends_with("meta.json") {
                    bytes = without_wall_times(&bytes);
                }
                out.push((rel, bytes));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// A `meta.json` without the wall-clock seconds of its primitives (the only thing that differs
/// between two recordings of the same take).
fn without_wall_times(bytes: &[u8]) -> Vec<u8> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| !k.starts_with("wall"));
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    strip(&mut v);
    serde_json::to_vec(&v).unwrap()
}

/// A demonstration folder's name and its files.
type Take = (String, Vec<(String, Vec<u8>)>);

/// The complete demonstrations in `dir` (`demo_NNN` folders) with their files.
fn complete(dir: &Path) -> Vec<Take> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .map(|r| r.map(|e| e.unwrap().path()).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            n.starts_with("demo_") && !n.ends_with(".part")
        })
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                files(&p),
            )
        })
        .collect();
    out.sort();
    out
}

#[test]
fn a_killed_recording_keeps_its_complete_demonstrations_and_the_rerun_completes_it() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("reference");
    let t = Instant::now();
    let a = args(&reference);
    cli_util::rmi(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let whole = t.elapsed();
    let reference_demos = complete(&reference);
    assert_eq!(reference_demos.len(), 2);

    // Kills at spread points of a run's length; each rerun resumes the previous ones.
    let out = dir.path().join("demos");
    let mut kept: Vec<Take> = Vec::new();
    let (mut killed_mid_recording, mut partial) = (0, false);
    // The first kill lands in the first take, the second (a fresh run) after it.
    for (k, at) in [0.2, 0.75].into_iter().enumerate() {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
            .args(args(&out))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole.mul_f64(at));
        let finished = child.try_wait().unwrap().is_some();
        // SIGKILL: nothing of rmi runs after it.
        let _ = child.kill();
        child.wait().unwrap();
        if !finished {
            killed_mid_recording += 1;
        }
        // Every demonstration completed before is still there, byte for byte, and each
        // complete one is the reference's.
        let now = complete(&out);
        for old in &kept {
            assert!(now.contains(old), "kill {k}: {} changed or went", old.0);
        }
        for d in &now {
            assert!(
                reference_demos.contains(d),
                "kill {k}: {} differs from the uninterrupted recording's",
                d.0
            );
            Demo::open(&out.join(&d.0)).unwrap_or_else(|e| panic!("kill {k}: {e}"));
        }
        partial |= !now.is_empty() && now.len() < 2;
        kept = now;
    }
    assert!(killed_mid_recording > 0, "no run was killed mid-recording");
    assert!(
        partial,
        "no kill left a partly recorded dataset (some demonstrations complete, not all)"
    );

    // The rerun completes the recording: the dataset of an uninterrupted run.
    let stdout = cli_util::rmi(&args(&out).iter().map(String::as_str).collect::<Vec<_>>());
    if !kept.is_empty() {
        assert!(stdout.contains("resuming"), "{stdout}");
    }
    assert_eq!(complete(&out), reference_demos);
    assert_eq!(Dataset::open(&out).unwrap().demos.len(), 2);
    // A complete recording run again records nothing.
    let t = Instant::now();
    cli_util::rmi(&args(&out).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(t.elapsed() < whole.max(Duration::from_secs(1)));
    assert_eq!(complete(&out), reference_demos);
}

#[test]
fn a_folder_with_another_recording_is_refused_with_what_differs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    cli_util::rmi(&[
        "demos",
        "--task",
        "stack2",
        "--fps",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let before = complete(&out);
    let run = |extra: &[&str]| {
        let mut a = vec!["demos", "--task", "stack2", "--fps", "4"];
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--out", out.to_str().unwrap()]);
        Command::new(env!("CARGO_BIN_EXE_rmi"))
            .args(&a)
            .output()
            .unwrap()
    };
    let o = run(&["--seed", "1"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("another recording") && err.contains("--seed 0 (this command: 1)"),
        "{err}"
    );
    // A folder of demonstrations without rmi's manifest is not resumed either.
    std::fs::remove_file(out.join("recording.json")).unwrap();
    let o = run(&[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("exists already"), "{err}");
    assert_eq!(complete(&out), before, "a refused run changed the dataset");
}
