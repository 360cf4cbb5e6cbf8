//! `rmi experiment`'s engine: the paper's grid (every task x agent x seed) laid out in one folder, trained by `rmi train` child processes locally ([`local`]) or as Ray tasks ([`ray`]), continued where it stopped, and its Fig. 4 figure and summary table ([`report`]).
//!
//! The folder:
//!
//! ```text
//! DIR/experiment.json              the grid's training settings (a rerun must match them)
//! DIR/<task>/demos/, demos.done    the task's demonstration set, recorded once
//! DIR/<task>/rm/, rm.done          the RM inferred from it (inferred agents only)
//! DIR/<task>/<agent>/seed-<k>/     one `rmi train` run: eval.csv, train.csv, checkpoint/, ...,
//!                                  train.log (its output), attempts.log, done (when finished)
//! DIR/figure.png, DIR/summary.csv  the report
//! ```
//!
//! A run is *finished* when its `done` file exists (written atomically after `rmi train`
//! exited successfully); a rerun skips it. An unfinished run with a checkpoint resumes from
//! it (`rmi train --resume`, which continues to the same result as an uninterrupted run); an
//! unfinished run without one (killed before its first checkpoint) holds nothing finished and
//! starts over in an emptied folder. The Ray driver (`python/rmi_gym/experiment.py`) applies
//! the same rule on the worker.
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crate::agent::log::write_atomic;
use crate::task::Task;
use crate::{Error, Result};

pub mod local;
pub mod ray;
pub mod report;

/// The format tag of `experiment.json`.
pub const FORMAT: &str = "rmi-experiment";
/// Its version.
pub const VERSION: u32 = 1;

/// The agents a grid compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Agent {
    /// DQRM on the RM inferred from the task's demonstrations.
    Inferred,
    /// DQRM on the task's ground-truth RM.
    GroundTruth,
}

impl Agent {
    /// Every agent, in the figure's colour order.
    pub const ALL: [Agent; 2] = [Agent::Inferred, Agent::GroundTruth];

    /// `inferred` or `ground-truth` (`gt`).
    pub fn parse(s: &str) -> Result<Agent> {
        match s.trim() {
            "inferred" => Ok(Agent::Inferred),
            "ground-truth" | "gt" => Ok(Agent::GroundTruth),
            other => Err(Error::Usage(format!(
                "unknown agent {other:?}: give inferred and/or ground-truth (e.g. --agents inferred,ground-truth)"
            ))),
        }
    }

    /// Its folder name (and `rmi train`'s agent name).
    pub fn name(self) -> &'static str {
        match self {
            Agent::Inferred => "inferred",
            Agent::GroundTruth => "ground-truth",
        }
    }
}

/// What `rmi experiment` was asked to run.
#[derive(Debug, Clone, PartialEq)]
pub struct GridSpec {
    /// The experiment folder.
    pub out: PathBuf,
    /// Tasks: built-in names or task files.
    pub tasks: Vec<String>,
    /// `inferred`, `ground-truth`.
    pub agents: Vec<String>,
    /// Runs (seeds) per task and agent.
    pub runs: usize,
    /// The seeds are `seed0 .. seed0 + runs`.
    pub seed0: u64,
    /// Training episodes of every run.
    pub episodes: usize,
    /// ONNX Runtime threads of every run (its CPU need).
    pub threads_per_run: usize,
    /// Further `rmi train` flags given to every run (`--updates 4`, ...).
    pub train_flags: Vec<String>,
}

/// One training run of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The task's id (its folder name).
    pub task: String,
    /// The task as `rmi train --task` takes it (a built-in name or an absolute file path).
    pub task_arg: String,
    pub agent: Agent,
    pub seed: u64,
    /// `DIR/<task>/<agent>/seed-<k>`.
    pub dir: PathBuf,
}

impl Run {
    /// `task/agent/seed-k`.
    pub fn name(&self) -> String {
        format!("{}/{}/seed-{}", self.task, self.agent.name(), self.seed)
    }

    /// Whether it has finished (its `done` file exists).
    pub fn is_done(&self) -> bool {
        self.dir.join(DONE).is_file()
    }

    /// Training episodes it has logged (`train.csv`'s rows).
    pub fn episodes_logged(&self) -> usize {
        std::fs::read_to_string(self.dir.join("train.csv"))
            .map(|t| t.lines().skip(1).filter(|l| !l.trim().is_empty()).count())
            .unwrap_or(0)
    }
}

/// The file that marks a finished run.
pub const DONE: &str = "done";

/// What a finished run's `done` file holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DoneMark {
    /// Wall seconds of the attempt that finished it (a resumed run's last part only).
    pub wall_seconds: f64,
    /// Attempts it took (1 unless it was interrupted and resumed or restarted).
    pub attempts: usize,
    /// Whether the finishing attempt resumed from a checkpoint.
    pub resumed: bool,
}

/// Whether a run folder holds a checkpoint `rmi train --resume` can continue from.
pub fn has_checkpoint(dir: &Path) -> bool {
    ["checkpoint", "checkpoint.old"]
        .iter()
        .any(|c| dir.join(c).join("state.json").is_file())
}

/// Readies a run folder for an attempt: with a checkpoint, the attempt resumes (`true`);
/// without one, whatever the folder holds is from an attempt killed before its first
/// checkpoint (nothing finished) and goes, but for `attempts.log`, which the attempt is
/// appended to.
/// Returns (resume, attempt number).
pub fn begin_attempt(run: &Run) -> Result<(bool, usize)> {
    let resume = has_checkpoint(&run.dir);
    let log = run.dir.join("attempts.log");
    let history = std::fs::read_to_string(&log).unwrap_or_default();
    if !resume && run.dir.exists() {
        std::fs::remove_dir_all(&run.dir)
            .map_err(|e| Error::io(format!("emptying {}", run.dir.display()), e))?;
    }
    std::fs::create_dir_all(&run.dir)
        .map_err(|e| Error::io(format!("creating {}", run.dir.display()), e))?;
    if !resume && !history.is_empty() {
        // The attempts' history stays.
        std::fs::write(&log, &history)
            .map_err(|e| Error::io(format!("writing {}", log.display()), e))?;
    }
    let attempt = history.lines().count() + 1;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .map_err(|e| Error::io(format!("opening {}", log.display()), e))?;
    writeln!(
        f,
        "attempt {attempt}: local pid {} resume={resume}",
        std::process::id()
    )
    .map_err(|e| Error::io(format!("writing {}", log.display()), e))?;
    Ok((resume, attempt))
}

/// Marks a run finished (atomically).
pub fn mark_done(run: &Run, mark: &DoneMark) -> Result<()> {
    Ok(write_atomic(
        &run.dir.join(DONE),
        serde_json::to_string(mark).expect("plain data").as_bytes(),
    )?)
}

/// Reads a finished run's `done` file (`None` when unfinished or unreadable).
pub fn read_done(dir: &Path) -> Option<DoneMark> {
    let t = std::fs::read_to_string(dir.join(DONE)).ok()?;
    serde_json::from_str(&t).ok()
}

/// `rmi train` flags the experiment sets itself, per run.
const OWN_FLAGS: [&str; 8] = [
    "--task",
    "--rm",
    "--demos",
    "--seed",
    "--out",
    "--resume",
    "--threads",
    "--episodes",
];

/// A checked grid in its folder, holding the folder's lock (one `rmi experiment` per folder
/// at a time).
#[derive(Debug)]
pub struct Experiment {
    spec: GridSpec,
    /// The folder, absolute.
    out: PathBuf,
    /// `(id, as rmi train takes it)` per task.
    tasks: Vec<(String, String)>,
    agents: Vec<Agent>,
    /// The `rmi` executable the runs are started from.
    binary: PathBuf,
    /// The settings that every run of the folder shares (`experiment.json`'s `train`).
    settings: serde_json::Value,
    _lock: std::fs::File,
}

impl Experiment {
    /// Checks the whole grid before anything runs: the tasks and agents exist, the counts are
    /// at least 1, the training flags are `rmi train`'s and not ones the experiment sets per
    /// run, the runs would log an evaluation, and a folder that holds a grid already holds
    /// one with the same training settings. Then takes the folder's lock.
    pub fn new(spec: GridSpec, binary: &Path) -> Result<Self> {
        let tasks = resolve_tasks(&spec)?;
        let agents = resolve_agents(&spec)?;
        check_counts_and_flags(&spec)?;
        let settings = settings(&spec, &tasks[0].1)?;
        let binary = std::fs::canonicalize(binary).map_err(|e| {
            Error::io(
                format!("finding the rmi executable {}", binary.display()),
                e,
            )
        })?;

        check_folder(&spec, &settings)?;
        std::fs::create_dir_all(&spec.out)
            .map_err(|e| Error::io(format!("creating {}", spec.out.display()), e))?;
        let out = std::fs::canonicalize(&spec.out)
            .map_err(|e| Error::io(format!("resolving {}", spec.out.display()), e))?;
        let lock = lock(&out)?;
        Ok(Experiment {
            spec,
            out,
            tasks,
            agents,
            binary,
            settings,
            _lock: lock,
        })
    }

    /// The experiment folder (absolute).
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// The grid as asked.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Every run of the grid, task by task, seed by seed, agent by agent.
    pub fn runs(&self) -> Vec<Run> {
        let mut v = Vec::new();
        for (id, arg) in &self.tasks {
            for k in 0..self.spec.runs as u64 {
                for &agent in &self.agents {
                    let seed = self.spec.seed0 + k;
                    v.push(Run {
                        task: id.clone(),
                        task_arg: arg.clone(),
                        agent,
                        seed,
                        dir: self
                            .out
                            .join(id)
                            .join(agent.name())
                            .join(format!("seed-{seed}")),
                    });
                }
            }
        }
        v
    }

    /// The `rmi` executable runs are started from.
    pub fn binary(&self) -> &Path {
        &self.binary
    }

    /// `rmi train`'s words for a run (without `--resume`).
    pub fn train_words(&self, run: &Run) -> Vec<String> {
        let task_dir = self.out.join(&run.task);
        let rm = match run.agent {
            Agent::Inferred => task_dir.join("rm").to_string_lossy().into_owned(),
            Agent::GroundTruth => "ground-truth".into(),
        };
        let mut w: Vec<String> = vec![
            "--task".into(),
            run.task_arg.clone(),
            "--rm".into(),
            rm,
            "--demos".into(),
            task_dir.join("demos").to_string_lossy().into_owned(),
            "--episodes".into(),
            self.spec.episodes.to_string(),
            "--seed".into(),
            run.seed.to_string(),
            "--out".into(),
            run.dir.to_string_lossy().into_owned(),
            "--threads".into(),
            self.spec.threads_per_run.to_string(),
        ];
        w.extend(self.spec.train_flags.iter().cloned());
        w
    }

    /// Writes `experiment.json`, then records each task's demonstrations and infers its RM
    /// (for inferred agents), once: a task whose `demos.done` / `rm.done` stamp exists is
    /// kept. Each step runs as a child `rmi demos` / `rmi infer`, its output in
    /// `DIR/<task>/demos.log` / `infer.log`.
    pub fn prepare(&self, say: &mut dyn FnMut(&str)) -> Result<()> {
        let json = self.out.join("experiment.json");
        let (mut tasks, mut agents) = (Vec::new(), Vec::new());
        if let Ok(text) = std::fs::read_to_string(&json) {
            if let Ok(old) = serde_json::from_str::<serde_json::Value>(&text) {
                let strings = |k: &str| -> Vec<String> {
                    old.get(k)
                        .and_then(|v| v.as_array())
                        .map(|a| {
                            a.iter()
                                .filter_map(|x| x.as_str().map(String::from))
                                .collect()
                        })
                        .unwrap_or_default()
                };
                tasks = strings("tasks");
                agents = strings("agents");
            }
        }
        for (id, _) in &self.tasks {
            if !tasks.contains(id) {
                tasks.push(id.clone());
            }
        }
        for a in &self.agents {
            if !agents.iter().any(|x| x == a.name()) {
                agents.push(a.name().into());
            }
        }
        let doc = serde_json::json!({
            "format": FORMAT,
            "version": VERSION,
            "train": self.settings,
            "train_flags": self.spec.train_flags,
            "episodes": self.spec.episodes,
            "threads_per_run": self.spec.threads_per_run,
            "tasks": tasks,
            "agents": agents,
        });
        write_atomic(
            &json,
            serde_json::to_string_pretty(&doc)
                .expect("plain data")
                .as_bytes(),
        )?;
        let need_rm = self.agents.contains(&Agent::Inferred);
        for (id, arg) in &self.tasks {
            let d = self.out.join(id);
            std::fs::create_dir_all(&d)
                .map_err(|e| Error::io(format!("creating {}", d.display()), e))?;
            let demos = d.join("demos");
            if d.join("demos.done").is_file() {
                say(&format!(
                    "{id}: demonstrations recorded already ({})",
                    demos.display()
                ));
            } else {
                say(&format!("{id}: recording the demonstrations"));
                remove_if_exists(&demos)?;
                self.child_step(
                    &["demos", "--task", arg, "--out", &demos.to_string_lossy()],
                    &d.join("demos.log"),
                    &format!("recording {id}'s demonstrations"),
                )?;
                write_atomic(&d.join("demos.done"), b"")?;
            }
            if !need_rm {
                continue;
            }
            let rm = d.join("rm");
            if d.join("rm.done").is_file() {
                say(&format!("{id}: RM inferred already ({})", rm.display()));
            } else {
                say(&format!("{id}: inferring the RM"));
                remove_if_exists(&rm)?;
                self.child_step(
                    &[
                        "infer",
                        "--demos",
                        &demos.to_string_lossy(),
                        "--out",
                        &rm.to_string_lossy(),
                        "--gamma",
                        &crate::env::DEFAULT_GAMMA.to_string(),
                    ],
                    &d.join("infer.log"),
                    &format!("inferring {id}'s RM"),
                )?;
                write_atomic(&d.join("rm.done"), b"")?;
            }
        }
        Ok(())
    }

    /// Runs `rmi WORDS` to the end, its output in `log`.
    fn child_step(&self, words: &[&str], log: &Path, what: &str) -> Result<()> {
        let f = std::fs::File::create(log)
            .map_err(|e| Error::io(format!("creating {}", log.display()), e))?;
        let f2 = f
            .try_clone()
            .map_err(|e| Error::io(format!("opening {}", log.display()), e))?;
        let status = Command::new(&self.binary)
            .args(words)
            .stdin(Stdio::null())
            .stdout(f)
            .stderr(f2)
            .env(DIE_WITH_PARENT, std::process::id().to_string())
            .status()
            .map_err(|e| Error::io(format!("starting {}", self.binary.display()), e))?;
        if !status.success() {
            let tail = std::fs::read_to_string(log).unwrap_or_default();
            let tail: Vec<&str> = tail.lines().rev().take(5).collect();
            return Err(Error::Usage(format!(
                "{what} failed ({status}); its output is in {}: {}",
                log.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join(" / ")
            )));
        }
        Ok(())
    }
}

/// The grid's tasks, each once: (task id, the argument `rmi train` gets: a built-in name or
/// the task file's absolute path).
fn resolve_tasks(spec: &GridSpec) -> Result<Vec<(String, String)>> {
    if spec.tasks.is_empty() {
        return Err(Error::Usage(format!(
            "no task: give --tasks, e.g. --tasks stack2,place2 (built-in: {})",
            Task::builtin_ids().join(", ")
        )));
    }
    let mut tasks: Vec<(String, String)> = Vec::new();
    for name in &spec.tasks {
        let t = Task::load(name)?;
        let arg = if Path::new(name).is_file() {
            std::fs::canonicalize(name)
                .map_err(|e| Error::io(format!("resolving the task file {name}"), e))?
                .to_string_lossy()
                .into_owned()
        } else {
            name.clone()
        };
        if !tasks.iter().any(|(id, _)| *id == t.id) {
            tasks.push((t.id.clone(), arg));
        }
    }
    Ok(tasks)
}

/// The grid's agents, each once.
fn resolve_agents(spec: &GridSpec) -> Result<Vec<Agent>> {
    if spec.agents.is_empty() {
        return Err(Error::Usage(
            "no agent: give --agents inferred,ground-truth (or one of them)".into(),
        ));
    }
    let mut agents = Vec::new();
    for a in &spec.agents {
        let a = Agent::parse(a)?;
        if !agents.contains(&a) {
            agents.push(a);
        }
    }
    Ok(agents)
}

/// Positive runs, episodes and threads per run, and no training flag that the grid sets itself.
fn check_counts_and_flags(spec: &GridSpec) -> Result<()> {
    if spec.runs == 0 {
        return Err(Error::Usage(
            "--runs 0: give at least 1 run (seed) per task and agent".into(),
        ));
    }
    if spec.episodes == 0 {
        return Err(Error::Usage(
            "--episodes 0: give at least 1 training episode per run".into(),
        ));
    }
    if spec.threads_per_run == 0 {
        return Err(Error::Usage(
                "--threads-per-run 0: give the ONNX Runtime threads of each run (at least 1), the CPU budget every run is scheduled with".into(),
            ));
    }
    for w in &spec.train_flags {
        let flag = w.split('=').next().unwrap_or(w);
        if OWN_FLAGS.contains(&flag) {
            return Err(Error::Usage(format!(
                    "the training flag {flag} is set by rmi experiment for each run: use --tasks, --agents, --runs/--seed0, --episodes, --threads-per-run and --out instead"
                )));
        }
    }
    Ok(())
}

/// The output folder is new, empty, or holds a grid with the same settings.
fn check_folder(spec: &GridSpec, settings: &serde_json::Value) -> Result<()> {
    let json = spec.out.join("experiment.json");
    if json.is_file() {
        let text = std::fs::read_to_string(&json)
            .map_err(|e| Error::io(format!("reading {}", json.display()), e))?;
        let old: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
            Error::Usage(format!(
                "{}: not an rmi experiment file ({e}); pass another --out",
                json.display()
            ))
        })?;
        if old.get("format").and_then(|f| f.as_str()) != Some(FORMAT)
            || old.get("version").and_then(|v| v.as_u64()) != Some(VERSION as u64)
        {
            return Err(Error::Usage(format!(
                    "{}: not written by this rmi's experiment (format {FORMAT} version {VERSION}); pass another --out",
                    json.display()
                )));
        }
        let raw = old.get("train").unwrap_or(&serde_json::Value::Null);
        let current = as_current(raw);
        let diff = differences(&current, settings);
        if !diff.is_empty() {
            // Settings added since that grid was written: the flags that continue it.
            let added: Vec<String> = current
                .as_object()
                .into_iter()
                .flatten()
                .filter(|(k, v)| {
                    raw.get(k.as_str()).is_none() && settings.get(k.as_str()) != Some(v)
                })
                .map(|(k, v)| {
                    let v = v.as_str().map_or(v.to_string(), str::to_string);
                    format!("--{} {v}", k.replace('_', "-"))
                })
                .collect();
            let hint = match added.is_empty() {
                true => String::new(),
                false => format!(
                    "; settings added since it was written keep the values its runs trained with: pass `-- {}` to continue it",
                    added.join(" ")
                ),
            };
            return Err(Error::Usage(format!(
                    "{} holds another grid's runs, trained with other settings: {}; rerun with that grid's settings (its experiment.json records its --episodes, --threads-per-run and training flags {}) or pass another --out{hint}",
                    spec.out.display(),
                    diff.join("; "),
                    old.get("train_flags").map(|f| f.to_string()).unwrap_or_default()
                )));
        }
    } else if std::fs::read_dir(&spec.out).is_ok_and(|mut d| d.next().is_some()) {
        return Err(Error::Usage(format!(
                "{} is not empty and holds no experiment.json: it is not an rmi experiment folder; pass another --out",
                spec.out.display()
            )));
    }
    Ok(())
}

fn remove_if_exists(p: &Path) -> Result<()> {
    if p.exists() {
        std::fs::remove_dir_all(p)
            .map_err(|e| Error::io(format!("removing {}", p.display()), e))?;
    }
    Ok(())
}

/// The training settings every run of a folder shares: `rmi train`'s configuration for the
/// grid's flags with the per-run fields (task, RM, demonstrations, seed) left out.
fn settings(spec: &GridSpec, task_arg: &str) -> Result<serde_json::Value> {
    let mut words: Vec<String> = [
        "--task",
        task_arg,
        "--rm",
        "ground-truth",
        "--demos",
        "demos",
        "--out",
        "run",
        "--episodes",
        &spec.episodes.to_string(),
        "--threads",
        &spec.threads_per_run.to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    words.extend(spec.train_flags.iter().cloned());
    let cfg = crate::agent::flags::config_from_words(&words)
        .and_then(|c| c.check().map(|_| c))
        .map_err(|e| {
            Error::Usage(format!(
                "the training flags {:?} (after --): {e}",
                spec.train_flags
            ))
        })?;
    if cfg.eval_every > cfg.episodes {
        return Err(Error::Usage(format!(
            "--episodes {} with an evaluation every {} episodes: no run would log an evaluation; give more episodes or pass --eval-every {} (or less) after --",
            cfg.episodes, cfg.eval_every, cfg.episodes
        )));
    }
    Ok(shared_settings(&cfg))
}

/// The settings each run sets for itself: not part of the grid's shared settings.
const PER_RUN: [&str; 4] = ["task", "rm", "demos", "seed"];

/// A run's configuration without its per-run settings ([`PER_RUN`]).
fn shared_settings(cfg: &crate::agent::DqrmConfig) -> serde_json::Value {
    let mut v = serde_json::to_value(cfg).expect("plain data");
    if let Some(m) = v.as_object_mut() {
        for k in PER_RUN {
            m.remove(k);
        }
    }
    v
}

/// A grid's stored training settings as this rmi reads them: a setting added since they were
/// written takes the value those runs trained with (the one its `serde` default gives), so a
/// difference names it (`update_states is "all" there`) instead of `(unset)`. Settings this
/// rmi cannot read stay as written.
fn as_current(old: &serde_json::Value) -> serde_json::Value {
    let Some(map) = old.as_object() else {
        return old.clone();
    };
    let mut full = map.clone();
    let d = serde_json::to_value(crate::agent::DqrmConfig::default()).expect("plain data");
    for k in PER_RUN {
        if let Some(v) = d.get(k) {
            full.insert(k.to_string(), v.clone());
        }
    }
    match serde_json::from_value::<crate::agent::DqrmConfig>(serde_json::Value::Object(full)) {
        Ok(cfg) => shared_settings(&cfg),
        Err(_) => old.clone(),
    }
}

/// `key: there X, here Y` for each setting that differs.
fn differences(old: &serde_json::Value, new: &serde_json::Value) -> Vec<String> {
    let empty = serde_json::Map::new();
    let o = old.as_object().unwrap_or(&empty);
    let n = new.as_object().unwrap_or(&empty);
    let keys: BTreeMap<&String, ()> = o.keys().chain(n.keys()).map(|k| (k, ())).collect();
    keys.into_keys()
        .filter(|k| o.get(*k) != n.get(*k))
        .map(|k| {
            let show =
                |v: Option<&serde_json::Value>| v.map_or("(unset)".into(), |v| v.to_string());
            format!("{k} is {} there, {} here", show(o.get(k)), show(n.get(k)))
        })
        .collect()
}

/// Takes `DIR/experiment.lock` (an advisory `flock`, released when the process ends, however
/// it ends).
fn lock(out: &Path) -> Result<std::fs::File> {
    let p = out.join("experiment.lock");
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&p)
        .map_err(|e| Error::io(format!("opening {}", p.display()), e))?;
    // std's advisory lock: flock(LOCK_EX | LOCK_NB) on Unix.
    match f.try_lock() {
        Ok(()) => Ok(f),
        Err(std::fs::TryLockError::WouldBlock) => Err(Error::Usage(format!(
            "another rmi experiment is running in {} (it holds {}): wait for it or stop it first",
            out.display(),
            p.display()
        ))),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(Error::io(format!("locking {}", p.display()), e))
        }
    }
}

/// The environment variable that asks an `rmi` process to end with its parent: its value is
/// the parent's pid. The experiment sets it on every child, so that runs do not outlive the
/// process that schedules them (a killed scheduler, a dead Ray worker).
pub const DIE_WITH_PARENT: &str = "RMI_DIE_WITH_PARENT";

/// Honours [`DIE_WITH_PARENT`] (Linux): the process gets SIGKILL when its parent ends, and
/// ends at once when the parent is gone already.
pub fn die_with_parent_if_asked() {
    let Some(pid) = std::env::var(DIE_WITH_PARENT)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return;
    };
    // prctl(PR_SET_PDEATHSIG) through nix's safe wrapper; if it cannot be set the process
    // still runs (it only loses the guarantee), so the error is not fatal.
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL) {
        tracing::warn!("cannot ask to end with the parent (prctl PR_SET_PDEATHSIG): {e}");
    }
    if std::os::unix::process::parent_id() as i32 != pid {
        std::process::exit(1);
    }
}

/// How a grid's runs ended in one invocation.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Outcome {
    /// Finished before this invocation (skipped).
    pub skipped: Vec<String>,
    /// Finished now: name and wall seconds of the finishing attempt.
    pub finished: Vec<(String, f64)>,
    /// Failed now: name and why (see the run's train.log).
    pub failed: Vec<(String, String)>,
}

/// The progress display of both schedulers: one bar over the grid's training episodes with
/// the runs done, running and pending, and the time left.
pub(crate) struct Progress {
    bar: indicatif::ProgressBar,
    runs: Vec<Run>,
    episodes: usize,
}

impl Progress {
    pub(crate) fn new(runs: Vec<Run>, episodes: usize) -> Self {
        let total = (runs.len() * episodes) as u64;
        let bar = indicatif::ProgressBar::new(total).with_style(
            indicatif::ProgressStyle::with_template(
                "[{bar:25}] {pos}/{len} episodes | {msg} ({elapsed}, {eta} left)",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        let p = Progress {
            bar,
            runs,
            episodes,
        };
        p.bar.set_position(p.episodes_done());
        p.bar.reset_eta();
        p
    }

    fn episodes_done(&self) -> u64 {
        self.runs
            .iter()
            .map(|r| {
                if r.is_done() {
                    self.episodes
                } else {
                    r.episodes_logged().min(self.episodes)
                }
            })
            .sum::<usize>() as u64
    }

    /// Redraws with these counts.
    pub(crate) fn update(&self, done: usize, running: usize, pending: usize, failed: usize) {
        self.bar.set_position(self.episodes_done());
        let f = if failed > 0 {
            format!(", {failed} failed")
        } else {
            String::new()
        };
        self.bar.set_message(format!(
            "runs: {done} done, {running} running, {pending} pending{f}"
        ));
    }

    /// Prints a line above the bar (also when the bar is hidden, e.g. into a log).
    pub(crate) fn say(&self, line: &str) {
        self.bar.suspend(|| println!("{line}"));
    }

    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
