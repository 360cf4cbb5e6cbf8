//! The grid on a Ray cluster: rmi writes the plan (every unfinished run's `rmi train` words), starts the Python driver (`python/rmi_gym/experiment.py`, built into the binary) with the project's Python, and follows its events; each run is a Ray task declaring `num_cpus` = threads per run.
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, SystemTime};

use super::{Experiment, Outcome, Progress, Run};
use crate::agent::log::write_atomic;
use crate::{Error, Result};

/// The driver's source (also importable as `rmi_gym.experiment`).
pub const DRIVER: &str = include_str!("../../python/rmi_gym/experiment.py");

/// The Ray version `scripts/setup.sh` installs.
pub const RAY_VERSION: &str = "2.55.1";

/// The Python that runs the driver: `python` if given, else `$RMI_PYTHON` (set by the
/// cache's env.sh), else the set-up's venv, else `python3`.
pub fn python(python: Option<&Path>) -> PathBuf {
    if let Some(p) = python {
        return p.to_path_buf();
    }
    if let Some(p) = std::env::var_os("RMI_PYTHON") {
        return PathBuf::from(p);
    }
    let cache = std::env::var_os("RMI_CACHE")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/rmi")));
    if let Some(v) = cache.map(|c| c.join("venv/bin/python")) {
        if v.is_file() {
            return v;
        }
    }
    PathBuf::from("python3")
}

/// Checks that `python` imports Ray, before anything runs; returns its version.
pub fn check_ray(python: &Path) -> Result<String> {
    let out = Command::new(python)
        .args(["-c", "import ray; print(ray.__version__)"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            Error::Usage(format!(
                "--ray needs Python with Ray: cannot start {} ({e}); run bash scripts/setup.sh (it installs ray=={RAY_VERSION} into the project's venv) or pass --python",
                python.display()
            ))
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(Error::Usage(format!(
            "--ray needs Ray in {}: it cannot import ray ({}); run bash scripts/setup.sh (it installs ray=={RAY_VERSION}) or pass --python",
            python.display(),
            err.lines().last().unwrap_or("").trim()
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Trains every unfinished run on the Ray cluster at `address` (`local`: a new one-node
/// cluster on 127.0.0.1 with this machine's cores). The driver's own output goes to
/// `DIR/ray.log`. Run folders and the `rmi` binary must be at the same paths on every node
/// (a shared filesystem).
pub fn run_ray(
    exp: &Experiment,
    address: &str,
    python: &Path,
    max_retries: usize,
    cpus: usize,
) -> Result<Outcome> {
    let runs = exp.runs();
    let mut outcome = Outcome::default();
    let mut todo = Vec::new();
    for r in &runs {
        if r.is_done() {
            outcome.skipped.push(r.name());
        } else {
            todo.push(r.clone());
        }
    }
    let progress = Progress::new(runs.clone(), exp.spec().episodes);
    progress.say(&format!(
        "{} runs: {} finished already, {} to train on Ray ({address}), {} CPUs each",
        runs.len(),
        outcome.skipped.len(),
        todo.len(),
        exp.spec().threads_per_run
    ));
    if todo.is_empty() {
        progress.finish();
        return Ok(outcome);
    }
    let plan_path = write_plan(exp, &todo, max_retries)?;
    let log_path = exp.out().join("ray.log");
    let started = SystemTime::now();
    let mut driver = spawn_driver(python, &plan_path, address, cpus, &log_path)?;
    let stdout = driver.stdout.take().expect("piped");
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut finished_or_failed: Vec<String> = Vec::new();
    let status = loop {
        match rx.recv_timeout(Duration::from_millis(300)) {
            Ok(line) => {
                if let Some(name) = driver_event(&line, &progress, &mut outcome) {
                    finished_or_failed.push(name);
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                break driver
                    .wait()
                    .map_err(|e| Error::io("waiting for the Ray driver", e))?;
            }
        }
        // Running: unfinished runs whose attempts.log this invocation's tasks touched.
        let running = todo
            .iter()
            .filter(|r| !finished_or_failed.contains(&r.name()))
            .filter(|r| {
                std::fs::metadata(r.dir.join("attempts.log"))
                    .and_then(|m| m.modified())
                    .is_ok_and(|t| t >= started)
            })
            .count();
        let done = runs.iter().filter(|r| r.is_done()).count();
        let pending = todo.len() - finished_or_failed.len() - running;
        progress.update(done, running, pending, outcome.failed.len());
    };
    progress.finish();
    if !status.success() {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        let last: Vec<&str> = text.lines().rev().take(3).collect();
        return Err(Error::Usage(format!(
            "the Ray driver ended with {status}; its log is {}: {}",
            log_path.display(),
            last.into_iter().rev().collect::<Vec<_>>().join(" / ")
        )));
    }
    Ok(outcome)
}

/// Starts the Ray driver (`python -c DRIVER`) on the plan; its stderr is appended to
/// `log_path`, its stdout (one JSON event per line) is piped.
fn spawn_driver(
    python: &Path,
    plan_path: &Path,
    address: &str,
    cpus: usize,
    log_path: &Path,
) -> Result<std::process::Child> {
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_path)
        .map_err(|e| Error::io(format!("opening {}", log_path.display()), e))?;
    Command::new(python)
        .arg("-c")
        .arg(DRIVER)
        .arg("--plan")
        .arg(plan_path)
        .arg("--address")
        .arg(address)
        .arg("--cpus")
        .arg(cpus.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(log)
        .spawn()
        .map_err(|e| {
            Error::io(
                format!("starting the Ray driver with {}", python.display()),
                e,
            )
        })
}

/// Writes the driver's plan (`ray-plan.json`: the binary, the CPUs and retries per run, and
/// each run's folder and `rmi train` words) and returns its path.
fn write_plan(exp: &Experiment, todo: &[Run], max_retries: usize) -> Result<PathBuf> {
    let plan = serde_json::json!({
        "binary": exp.binary(),
        "threads_per_run": exp.spec().threads_per_run,
        "max_retries": max_retries,
        "runs": todo.iter().map(|r| serde_json::json!({
            "name": r.name(),
            "dir": r.dir,
            "words": exp.train_words(r),
        })).collect::<Vec<_>>(),
    });
    let plan_path = exp.out().join("ray-plan.json");
    write_atomic(
        &plan_path,
        serde_json::to_string_pretty(&plan)
            .expect("plain data")
            .as_bytes(),
    )?;
    Ok(plan_path)
}

/// One line of the driver's output: a JSON event (a run done or failed, the cluster's size)
/// recorded in `outcome` and shown, or any other line shown as it is. Returns the run that
/// ended, if any.
fn driver_event(line: &str, progress: &Progress, outcome: &mut Outcome) -> Option<String> {
    let Ok(ev) = serde_json::from_str::<serde_json::Value>(line) else {
        progress.say(line);
        return None;
    };
    let name = ev["run"].as_str().unwrap_or("").to_string();
    match ev["event"].as_str() {
        Some("done") => {
            let wall = ev["wall_seconds"].as_f64().unwrap_or(f64::NAN);
            progress.say(&format!(
                "{name}: finished in {wall:.1} s (attempt {})",
                ev["attempts"]
            ));
            outcome.finished.push((name.clone(), wall));
            Some(name)
        }
        Some("failed") => {
            let why = ev["error"].as_str().unwrap_or("").to_string();
            progress.say(&format!("{name}: failed: {why}"));
            outcome.failed.push((name.clone(), why));
            Some(name)
        }
        Some("cluster") => {
            progress.say(&format!(
                "Ray cluster: {} CPUs on {} node(s)",
                ev["cpus"], ev["nodes"]
            ));
            None
        }
        _ => {
            progress.say(line);
            None
        }
    }
}
