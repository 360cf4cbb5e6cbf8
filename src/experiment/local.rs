//! The grid on this machine: each run is a child `rmi train` process of the current executable (isolated: its own MuJoCo, GL context and ONNX Runtime thread pool, killable on its own), as many at once as the thread budget allows.
use std::collections::VecDeque;
use std::os::unix::process::ExitStatusExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::{begin_attempt, mark_done, DoneMark, Experiment, Outcome, Progress, Run};
use crate::{Error, Result};

/// The cores this process may use.
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// How many runs go at once: `jobs` (default: as many as the cores hold at
/// `threads_per_run` each), refused when `jobs x threads_per_run` would oversubscribe the
/// machine.
pub fn plan_jobs(jobs: Option<usize>, threads_per_run: usize, cores: usize) -> Result<usize> {
    let fit = (cores / threads_per_run.max(1)).max(1);
    match jobs {
        None => Ok(fit),
        Some(0) => Err(Error::Usage(
            "--jobs 0: give at least 1 parallel run (or leave --jobs out: as many as the cores hold)"
                .into(),
        )),
        Some(j) if j * threads_per_run > cores.max(threads_per_run) => Err(Error::Usage(format!(
            "--jobs {j} x --threads-per-run {threads_per_run} = {} threads on {cores} cores would oversubscribe the machine: give --jobs {fit} or less",
            j * threads_per_run
        ))),
        Some(j) => Ok(j),
    }
}

struct Running {
    run: Run,
    child: Child,
    started: Instant,
    resumed: bool,
    attempt: usize,
    /// Retries of this run in this invocation.
    retries: usize,
}

/// Trains every unfinished run of the grid, `jobs` at a time. A run whose `rmi train` is
/// killed by a signal is started again (resuming from its checkpoint) up to `max_retries`
/// times; one that fails otherwise is reported, and the others go on.
pub fn run_local(exp: &Experiment, jobs: usize, max_retries: usize) -> Result<Outcome> {
    let runs = exp.runs();
    let mut outcome = Outcome::default();
    let mut pending: VecDeque<(Run, usize)> = VecDeque::new();
    for r in &runs {
        if r.is_done() {
            outcome.skipped.push(r.name());
        } else {
            pending.push_back((r.clone(), 0));
        }
    }
    let progress = Progress::new(runs.clone(), exp.spec().episodes);
    progress.say(&format!(
        "{} runs: {} finished already, {} to train, {jobs} at a time ({} ONNX Runtime thread(s) each)",
        runs.len(),
        outcome.skipped.len(),
        pending.len(),
        exp.spec().threads_per_run
    ));
    let mut running: Vec<Running> = Vec::new();
    loop {
        while running.len() < jobs {
            let Some((run, retries)) = pending.pop_front() else {
                break;
            };
            running.push(start(exp, run, retries, &progress)?);
        }
        if running.is_empty() {
            break;
        }
        let mut i = 0;
        while i < running.len() {
            let status = running[i]
                .child
                .try_wait()
                .map_err(|e| Error::io(format!("waiting for {}", running[i].run.name()), e))?;
            let Some(status) = status else {
                i += 1;
                continue;
            };
            let r = running.swap_remove(i);
            if let Some(retry) = settle(r, status, max_retries, &progress, &mut outcome)? {
                pending.push_front(retry);
            }
        }
        progress.update(
            runs.iter().filter(|r| r.is_done()).count(),
            running.len(),
            pending.len(),
            outcome.failed.len(),
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    progress.finish();
    Ok(outcome)
}

/// Starts (or resumes, from its checkpoint) one run's `rmi train` process.
fn start(exp: &Experiment, run: Run, retries: usize, progress: &Progress) -> Result<Running> {
    let (resume, attempt) = begin_attempt(&run)?;
    let child = spawn(exp, &run, resume)?;
    progress.say(&format!(
        "{}: {} (attempt {attempt})",
        run.name(),
        if resume {
            "resuming from its checkpoint"
        } else {
            "started"
        }
    ));
    Ok(Running {
        run,
        child,
        started: Instant::now(),
        resumed: resume,
        attempt,
        retries,
    })
}

/// Records the end of a run's process in `outcome`: finished (marked done), killed by a
/// signal (returned to be retried from its last checkpoint, up to `max_retries` times in a
/// row) or failed (with the last error line of its log).
fn settle(
    r: Running,
    status: std::process::ExitStatus,
    max_retries: usize,
    progress: &Progress,
    outcome: &mut Outcome,
) -> Result<Option<(Run, usize)>> {
    let name = r.run.name();
    let log = r.run.dir.join("train.log");
    if status.success() {
        let wall = r.started.elapsed().as_secs_f64();
        mark_done(
            &r.run,
            &DoneMark {
                wall_seconds: wall,
                attempts: r.attempt,
                resumed: r.resumed,
            },
        )?;
        progress.say(&format!("{name}: finished in {wall:.1} s"));
        outcome.finished.push((name, wall));
    } else if let Some(sig) = status.signal() {
        let retries = r.retries;
        if retries < max_retries {
            progress.say(&format!(
                "{name}: rmi train was killed (signal {sig}); retrying from its last checkpoint"
            ));
            return Ok(Some((r.run, retries + 1)));
        }
        outcome.failed.push((
            name,
            format!(
                "killed by signal {sig}, {} times in a row (see {})",
                retries + 1,
                log.display()
            ),
        ));
    } else {
        let tail = std::fs::read_to_string(&log).unwrap_or_default();
        let last = tail
            .lines()
            .rev()
            .find(|l| l.starts_with("error"))
            .unwrap_or("")
            .to_string();
        progress.say(&format!("{name}: failed ({status}) {last}"));
        outcome
            .failed
            .push((name, format!("{status}: {last} (see {})", log.display())));
    }
    Ok(None)
}

/// Starts `rmi train` for a run, its output appended to the run's `train.log`.
fn spawn(exp: &Experiment, run: &Run, resume: bool) -> Result<Child> {
    let log_path = run.dir.join("train.log");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| Error::io(format!("opening {}", log_path.display()), e))?;
    let log2 = log
        .try_clone()
        .map_err(|e| Error::io(format!("opening {}", log_path.display()), e))?;
    let mut words = exp.train_words(run);
    if resume {
        words.push("--resume".into());
    }
    Command::new(exp.binary())
        .arg("train")
        .args(&words)
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(log2)
        .env(super::DIE_WITH_PARENT, std::process::id().to_string())
        .spawn()
        .map_err(|e| {
            Error::io(
                format!(
                    "starting {} train for {}",
                    exp.binary().display(),
                    run.name()
                ),
                e,
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_never_oversubscribe() {
        assert_eq!(plan_jobs(None, 1, 2).unwrap(), 2);
        assert_eq!(plan_jobs(None, 2, 2).unwrap(), 1);
        assert_eq!(plan_jobs(None, 4, 2).unwrap(), 1, "one run at least");
        assert_eq!(plan_jobs(Some(1), 1, 2).unwrap(), 1);
        let e = plan_jobs(Some(2), 2, 2).unwrap_err().to_string();
        assert!(e.contains("oversubscribe") && e.contains("--jobs 1"), "{e}");
        assert!(plan_jobs(Some(0), 1, 2).is_err());
    }
}
