//! `rmi experiment` end to end on a tiny grid (Stack-2, both agents, 2 seeds, 2 episodes; real MuJoCo, ONNX Runtime and Ray): the report is written, a rerun does no finished work again, interrupted runs resume or restart, the grid on a local Ray cluster (127.0.0.1) gives the same summary.csv and survives a killed worker, and bad input is refused before anything runs.
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime};

const HEADER: &str = "task,agent,runs,final_success_mean,final_success_std,final_total_reward_mean,final_total_reward_std,final_placement_error_mean,final_placement_error_std,episodes_to_success_0.9_mean,runs_to_success_0.9";

/// The grids share the machine's cores: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// The tiny grid's flags (a checkpoint after every episode, so that a killed run resumes).
fn grid(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = [
        "experiment",
        "--tasks",
        "stack2",
        "--agents",
        "inferred,ground-truth",
        "--runs",
        "2",
        "--episodes",
        "2",
        "--jobs",
        "2",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.push(out.to_string_lossy().into_owned());
    v.extend(
        [
            "--",
            "--pretrain-updates",
            "2",
            "--updates",
            "1",
            "--batch",
            "2",
            "--eval-every",
            "1",
            "--eval-episodes",
            "1",
            "--checkpoint-every",
            "1",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    v
}

/// Runs `rmi` and returns (success, stdout + stderr).
fn rmi(args: &[String]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args)
        .output()
        .expect("rmi runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

fn ok(args: &[String]) -> String {
    let (success, text) = rmi(args);
    assert!(success, "rmi {args:?} failed:\n{text}");
    text
}

fn run_dirs(out: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for a in ["inferred", "ground-truth"] {
        for s in 0..2 {
            v.push(out.join("stack2").join(a).join(format!("seed-{s}")));
        }
    }
    v
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p)
        .and_then(|m| m.modified())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The tiny grid in local mode, run once per test binary: its folder and summary.csv.
fn local_grid() -> &'static (tempfile::TempDir, String) {
    static G: OnceLock<(tempfile::TempDir, String)> = OnceLock::new();
    G.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("grid");
        let text = ok(&grid(&out));
        assert!(text.contains("4 runs finished now"), "{text}");
        let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
        (tmp, summary)
    })
}

#[test]
fn local_grid_writes_the_report_and_a_rerun_does_no_finished_work_again() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let t = Instant::now();
    let (tmp, summary) = local_grid();
    let out = tmp.path().join("grid");
    eprintln!("local grid: {:.1} s", t.elapsed().as_secs_f64());

    let lines: Vec<&str> = summary.lines().collect();
    assert_eq!(lines[0], HEADER);
    assert_eq!(lines.len(), 3, "{summary}");
    assert!(lines[1].starts_with("stack2,inferred,2,"), "{summary}");
    assert!(lines[2].starts_with("stack2,ground-truth,2,"), "{summary}");
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), 11, "{l}");
        for x in &f[3..9] {
            let v: f64 = x.parse().unwrap_or_else(|_| panic!("{l}"));
            assert!(v.is_finite(), "{l}");
        }
    }
    let png = std::fs::read(out.join("figure.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let dirs = run_dirs(&out);
    for d in &dirs {
        for f in ["done", "eval.csv", "train.log", "checkpoint/state.json"] {
            assert!(d.join(f).is_file(), "{}/{f}", d.display());
        }
    }

    // A rerun trains nothing and records nothing again.
    let before: Vec<SystemTime> = dirs
        .iter()
        .flat_map(|d| [mtime(&d.join("eval.csv")), mtime(&d.join("done"))])
        .chain([mtime(&out.join("stack2/demos.done"))])
        .collect();
    let text = ok(&grid(&out));
    assert!(
        text.contains("4 runs: 4 finished already, 0 to train"),
        "{text}"
    );
    assert!(text.contains("demonstrations recorded already"), "{text}");
    let after: Vec<SystemTime> = dirs
        .iter()
        .flat_map(|d| [mtime(&d.join("eval.csv")), mtime(&d.join("done"))])
        .chain([mtime(&out.join("stack2/demos.done"))])
        .collect();
    assert_eq!(before, after, "finished runs untouched");
    assert_eq!(
        std::fs::read_to_string(out.join("summary.csv")).unwrap(),
        *summary
    );

    // Interrupted runs: one killed between its checkpoints resumes from the first and trains
    // the episode after it, one killed before its first checkpoint starts over; both end as
    // before (runs are deterministic per seed).
    let (resumable, fresh) = (&dirs[0], &dirs[3]);
    std::fs::remove_dir_all(resumable).unwrap();
    std::fs::remove_file(fresh.join("done")).unwrap();
    std::fs::remove_dir_all(fresh.join("checkpoint")).unwrap();
    let state = resumable.join("checkpoint/state.json");
    let episodes_done = || -> Option<u64> {
        let text = std::fs::read_to_string(&state).ok()?;
        serde_json::from_str::<serde_json::Value>(&text).ok()?["episodes_done"].as_u64()
    };
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(grid(&out))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while episodes_done() != Some(1) {
        assert!(
            t.elapsed() < Duration::from_secs(600),
            "no checkpoint after episode 1"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the grid ended before its kill"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Killed between the checkpoints of episodes 1 and 2 (its `rmi train` dies with it).
    child.kill().unwrap();
    child.wait().unwrap();
    let t = Instant::now();
    while Command::new("pgrep")
        .args(["-f", &resumable.to_string_lossy()])
        .output()
        .is_ok_and(|o| o.status.success())
    {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "its rmi train outlived the grid"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        episodes_done(),
        Some(1),
        "killed after its second checkpoint"
    );
    assert!(!resumable.join("done").exists());
    let text = ok(&grid(&out));
    assert!(text.contains("to train"), "{text}");
    assert_eq!(
        episodes_done(),
        Some(2),
        "the resumed run trained its second episode"
    );
    let rows = std::fs::read_to_string(resumable.join("train.csv")).unwrap();
    assert_eq!(
        rows.lines().count(),
        3,
        "episodes 1 and 2, once each: {rows}"
    );
    let attempts = std::fs::read_to_string(resumable.join("attempts.log")).unwrap();
    assert!(
        attempts
            .lines()
            .nth(1)
            .is_some_and(|l| l.contains("resume=true")),
        "{attempts}"
    );
    let attempts = std::fs::read_to_string(fresh.join("attempts.log")).unwrap();
    assert!(
        attempts
            .lines()
            .nth(1)
            .is_some_and(|l| l.contains("resume=false")),
        "{attempts}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("summary.csv")).unwrap(),
        *summary,
        "the resumed and the restarted run end as the uninterrupted ones"
    );

    // --report redraws from the runs there.
    std::fs::remove_file(out.join("summary.csv")).unwrap();
    std::fs::remove_file(out.join("figure.png")).unwrap();
    ok(&[
        "experiment".into(),
        "--report".into(),
        out.to_string_lossy().into_owned(),
    ]);
    assert_eq!(
        std::fs::read_to_string(out.join("summary.csv")).unwrap(),
        *summary
    );
    assert!(out.join("figure.png").is_file());

    // The same folder with other training settings is refused, saying which.
    let mut other = grid(&out);
    let i = other.iter().position(|w| w == "--episodes").unwrap();
    other[i + 1] = "3".into();
    let (success, text) = rmi(&other);
    assert!(!success);
    assert!(
        text.contains("another grid") && text.contains("episodes is 2 there, 3 here"),
        "{text}"
    );

    // A grid written before a setting existed reads as the value its runs trained with,
    // and the error gives the flag that continues it.
    let json = out.join("experiment.json");
    let kept = std::fs::read_to_string(&json).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&kept).unwrap();
    v["train"]
        .as_object_mut()
        .unwrap()
        .remove("update_states")
        .expect("the grid records update_states");
    std::fs::write(&json, v.to_string()).unwrap();
    let (success, text) = rmi(&grid(&out));
    std::fs::write(&json, kept).unwrap();
    assert!(!success);
    assert!(
        text.contains("update_states is \"all\" there, \"visited\" here")
            && text.contains("pass `-- --update-states all` to continue it"),
        "{text}"
    );
}

#[test]
fn bad_input_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("grid");
    // The grid with `flag`'s value replaced.
    let with = |flag: &str, value: &str| -> Vec<String> {
        let mut v = grid(&out);
        let i = v.iter().position(|w| w == flag).unwrap();
        v[i + 1] = value.to_string();
        v
    };
    for (args, expect) in [
        (with("--tasks", "stack2,stack9"), "unknown task \"stack9\""),
        (
            with("--agents", "inferred,oracle"),
            "unknown agent \"oracle\"",
        ),
        (with("--runs", "0"), "--runs 0"),
        (with("--jobs", "64"), "oversubscribe"),
        (with("--episodes", "0"), "--episodes 0"),
    ] {
        let (success, text) = rmi(&args);
        assert!(!success, "{args:?}");
        assert!(text.contains(expect), "{args:?}: {text}");
        assert!(!out.exists(), "nothing written for {args:?}");
    }
    // A flag the experiment sets per run, and one rmi train does not have.
    let mut args = grid(&out);
    args.extend(["--seed".to_string(), "3".to_string()]);
    let (success, text) = rmi(&args);
    assert!(
        !success && text.contains("--seed is set by rmi experiment"),
        "{text}"
    );
    let mut args = grid(&out);
    args.extend(["--bogus".to_string()]);
    let (success, text) = rmi(&args);
    assert!(!success && text.contains("--bogus"), "{text}");
    // A folder of something else.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let (success, text) = rmi(&grid(&out));
    assert!(
        !success && text.contains("not an rmi experiment folder"),
        "{text}"
    );
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
}

/// The pid of the `rmi train` process training into `run`, if one is alive.
fn train_pid(run: &Path) -> Option<u32> {
    let want = run.to_string_lossy().into_owned();
    for e in std::fs::read_dir("/proc").ok()? {
        let e = e.ok()?;
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let words: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|w| String::from_utf8_lossy(w).into_owned())
            .collect();
        if words.get(1).map(String::as_str) == Some("train")
            && words.windows(2).any(|w| w[0] == "--out" && w[1] == want)
        {
            return Some(pid);
        }
    }
    None
}

#[test]
fn the_grid_on_a_local_ray_cluster_gives_the_same_summary_and_survives_a_killed_worker() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_keep, local_summary) = local_grid();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("grid");
    let mut args = grid(&out);
    let i = args.iter().position(|w| w == "--jobs").unwrap();
    args.drain(i..i + 2);
    args.splice(1..1, ["--ray".to_string(), "local".to_string()]);

    let t = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Kill the first rmi train caught between its first checkpoint and its end.
    let dirs: Vec<PathBuf> = run_dirs(&out)
        .into_iter()
        .map(|d| {
            std::fs::canonicalize(tmp.path())
                .unwrap()
                .join(d.strip_prefix(tmp.path()).unwrap())
        })
        .collect();
    let mut killed: Option<PathBuf> = None;
    while killed.is_none() && child.try_wait().unwrap().is_none() {
        for d in &dirs {
            if d.join("done").exists() || !d.join("checkpoint/state.json").is_file() {
                continue;
            }
            if let Some(pid) = train_pid(d) {
                let st = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status()
                    .unwrap();
                assert!(st.success());
                killed = Some(d.clone());
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let result = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&result.stdout),
        String::from_utf8_lossy(&result.stderr)
    );
    eprintln!("Ray grid: {:.1} s", t.elapsed().as_secs_f64());
    assert!(result.status.success(), "{text}");
    let killed = killed.unwrap_or_else(|| panic!("no rmi train was caught mid-run:\n{text}"));
    let attempts = std::fs::read_to_string(killed.join("attempts.log")).unwrap();
    let lines: Vec<&str> = attempts.lines().collect();
    assert_eq!(lines.len(), 2, "killed once, retried once: {attempts}");
    assert!(
        lines[0].contains("ray") && lines[1].contains("resume=true"),
        "the retry resumed from the checkpoint: {attempts}"
    );
    assert!(text.contains("4 runs finished now"), "{text}");
    assert!(out.join("figure.png").is_file());
    assert_eq!(
        std::fs::read_to_string(out.join("summary.csv")).unwrap(),
        *local_summary,
        "Ray and local mode: the same runs"
    );

    // Rerunning does no finished work again (and starts no cluster).
    let done = mtime(&killed.join("done"));
    let text = ok(&args);
    assert!(
        text.contains("4 runs: 4 finished already, 0 to train on Ray"),
        "{text}"
    );
    assert_eq!(mtime(&killed.join("done")), done);
}
