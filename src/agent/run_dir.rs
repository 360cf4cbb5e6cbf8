//! The run folder: one type owns a training run's files (`config.json`, the logs, the replay frames, the checkpoint), opened as a new run, a resumed one, or read-only to look at.
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::Array3;

use super::checkpoint::{checkpoint_dir, Checkpoint, Fingerprint};
use super::log::{
    open_jsonl, write_atomic, CsvLog, EvalEpisode, EvalRow, TrainRow, EVAL_EPISODES_HEADER,
    EVAL_EPISODES_PERTURBED_HEADER, EVAL_HEADER, TRAIN_HEADER,
};
use super::replay::{Frame, FrameId};
use crate::{Error, Result};

/// How a run folder is opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunMode {
    /// A new run: the folder must hold none.
    New,
    /// Continue the run in the folder from its checkpoint (or from episode 0 when it stopped
    /// before its first, or before it wrote anything).
    Resume,
    /// Look at the run at its last complete checkpoint, to evaluate it or read its networks:
    /// nothing in the folder is written, and the run may still be training.
    Inspect,
}

/// The logs a training run appends to.
struct RunLogs {
    train: CsvLog,
    eval: CsvLog,
    eval_episodes: CsvLog,
}

/// A training run's folder: `config.json`, `train.csv`, `eval.csv`, `eval_episodes.csv`,
/// `eval_actions.jsonl`, `frames/` (the agent's replay frames, by number), `checkpoint/` and
/// `curves.png`. Opened with [`RunMode::Inspect`], it writes nothing.
pub struct RunDir {
    out: PathBuf,
    mode: RunMode,
    /// The run's logs (none when inspecting, or before [`RunDir::start_logs`]).
    logs: Option<RunLogs>,
    /// Agent frames written so far (the next frame's number).
    frames: Cell<usize>,
}

impl RunDir {
    /// Opens `out` as `mode` says and returns the checkpoint to restore, if any. A new run
    /// never overwrites one; `Resume` continues only a run of the same fingerprint, from its
    /// checkpoint (from episode 0 if it stopped before its first); `Inspect` reads the last
    /// complete checkpoint and writes nothing.
    pub fn open(
        out: &Path,
        mode: RunMode,
        fingerprint: &Fingerprint,
    ) -> Result<(RunDir, Option<Checkpoint>)> {
        let checkpoint = match mode {
            RunMode::Inspect => Some(Checkpoint::load_latest(out, fingerprint)?),
            RunMode::Resume if !Checkpoint::exists(out) && out.join("config.json").is_file() => {
                // Stopped before its first checkpoint: nothing to continue from but its
                // settings, which must be this run's; it starts again from episode 0.
                let old: Fingerprint = run_config_entry(
                    &out.join("config.json"),
                    "fingerprint",
                    "; --resume needs a run folder written by `rmi train`",
                )?;
                let diff = old.differences(fingerprint);
                if !diff.is_empty() {
                    return Err(Error::Usage(format!(
                        "{}: this run folder is another run's and cannot be resumed by this one: {}; resume with the run's own settings or train into another --out",
                        out.display(),
                        diff.join("; ")
                    )));
                }
                tracing::warn!(
                    "{} has no checkpoint yet (the run stopped before its first): training from episode 0",
                    out.display()
                );
                None
            }
            RunMode::Resume
                if !Checkpoint::exists(out)
                    && ["config.json", "train.csv", "eval.csv"]
                        .iter()
                        .all(|f| !out.join(f).exists()) =>
            {
                // Stopped before it wrote its settings (or never started): nothing of a run
                // to continue or to protect; it starts from episode 0.
                tracing::warn!(
                    "{} holds no run yet (it stopped before writing its config.json): training from episode 0",
                    out.display()
                );
                None
            }
            RunMode::Resume => Some(Checkpoint::load(out, fingerprint)?),
            RunMode::New => {
                if checkpoint_dir(out).exists() || out.join("eval.csv").exists() {
                    return Err(Error::Usage(format!(
                        "{} holds a training run already: pass --resume to continue it, or another --out",
                        out.display()
                    )));
                }
                None
            }
        };
        if mode != RunMode::Inspect {
            std::fs::create_dir_all(out.join("frames"))
                .map_err(|e| Error::io(format!("creating {}", out.join("frames").display()), e))?;
        }
        let frames = checkpoint.as_ref().map_or(0, |c| c.meta.agent_frames);
        Ok((
            RunDir {
                out: out.to_path_buf(),
                mode,
                logs: None,
                frames: Cell::new(frames),
            },
            checkpoint,
        ))
    }

    /// The settings a run folder's `config.json` records (a `DqrmConfig`).
    pub fn config<C: serde::de::DeserializeOwned>(dir: &Path) -> Result<C> {
        run_config_entry(
            &dir.join("config.json"),
            "config",
            "; pass the folder `rmi train --out` wrote",
        )
    }

    pub fn path(&self) -> &Path {
        &self.out
    }

    pub fn mode(&self) -> RunMode {
        self.mode
    }

    /// Opens the logs, continued from the checkpoint's episode `keep` on a resume (rows after
    /// it dropped), and writes `config.json`. Inspecting writes nothing and has no logs.
    pub fn start_logs(
        &mut self,
        keep: Option<usize>,
        cfg: &impl serde::Serialize,
        fingerprint: &Fingerprint,
    ) -> Result<()> {
        if self.mode == RunMode::Inspect {
            return Ok(());
        }
        let out = &self.out;
        let train = CsvLog::open(&out.join("train.csv"), TRAIN_HEADER, keep)?;
        let eval = CsvLog::open(&out.join("eval.csv"), EVAL_HEADER, keep)?;
        let per_episode = out.join("eval_episodes.csv");
        let header = match fingerprint.perturbation {
            Some(_) => EVAL_EPISODES_PERTURBED_HEADER,
            None => EVAL_EPISODES_HEADER,
        };
        let eval_episodes =
            CsvLog::open(&per_episode, header, keep.filter(|_| per_episode.is_file()))?;
        open_jsonl(&out.join("eval_actions.jsonl"), keep)?;
        let config = serde_json::json!({ "config": cfg, "fingerprint": fingerprint });
        write_atomic(
            &out.join("config.json"),
            serde_json::to_string_pretty(&config)
                .expect("plain data")
                .as_bytes(),
        )?;
        self.logs = Some(RunLogs {
            train,
            eval,
            eval_episodes,
        });
        Ok(())
    }

    fn logs_mut(&mut self) -> Result<&mut RunLogs> {
        let out = self.out.display().to_string();
        self.logs.as_mut().ok_or_else(|| {
            Error::Usage(format!("{out}: opened to look at: it has no logs to write"))
        })
    }

    /// Appends a training episode's row to `train.csv`.
    pub fn log_episode(&mut self, row: &TrainRow) -> Result<()> {
        self.logs_mut()?.train.append(&row.csv())
    }

    /// Appends an evaluation after episode `episode`: its row to `eval.csv`, its episodes to
    /// `eval_episodes.csv` and their actions to `eval_actions.jsonl`.
    pub fn log_evaluation(
        &mut self,
        episode: usize,
        row: &EvalRow,
        episodes: &[EvalEpisode],
    ) -> Result<()> {
        let logs = self.logs_mut()?;
        logs.eval.append(&row.csv())?;
        for e in episodes {
            logs.eval_episodes.append(&e.csv(episode))?;
        }
        let p = self.out.join("eval_actions.jsonl");
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&p)
            .map_err(|e| Error::io(format!("opening {}", p.display()), e))?;
        for e in episodes {
            let line =
                serde_json::json!({ "episode": episode, "layout": e.layout, "steps": e.trace });
            std::io::Write::write_all(&mut f, format!("{line}\n").as_bytes())
                .map_err(|e| Error::io(format!("writing {}", p.display()), e))?;
        }
        Ok(())
    }

    /// The evaluations `eval.csv` holds up to episode `done`.
    pub fn evaluations(&self, done: usize) -> Result<Vec<EvalRow>> {
        Ok(super::log::read_eval(&self.out.join("eval.csv"))?
            .into_iter()
            .filter(|r| r.episode <= done)
            .collect())
    }

    /// Agent frames written so far.
    pub fn frames_written(&self) -> usize {
        self.frames.get()
    }

    fn frame_path(&self, id: usize) -> PathBuf {
        self.out.join("frames").join(format!("{id:07}.png"))
    }

    /// Writes the next agent frame to `frames/` and returns it (checkpoints refer to it by
    /// number).
    pub fn write_frame(&self, rgb: &Array3<u8>) -> Result<Frame> {
        let id = self.frames.get();
        let p = self.frame_path(id);
        let img = crate::frame_io::rgb_image(rgb).expect("an (H, W, 3) observation");
        crate::frame_io::write_png(&p, &img)
            .map_err(|e| Error::Usage(format!("cannot write {}: {}", p.display(), e.reason)))?;
        self.frames.set(id + 1);
        Ok(Frame {
            id: FrameId::Agent(id),
            rgb: Arc::new(rgb.clone()),
        })
    }

    /// Agent frame `id`, read back.
    pub fn read_frame(&self, id: usize) -> Result<Array3<u8>> {
        let p = self.frame_path(id);
        crate::frame_io::read_rgb(&p).map_err(|e| {
            Error::Usage(format!(
                "{}: cannot read a replay frame ({}); the run folder is damaged, train into a new --out",
                p.display(),
                e.reason
            ))
        })
    }

    /// Writes the checkpoint (atomically: a reader sees the old or the new one).
    pub fn save_checkpoint(&self, c: &Checkpoint) -> Result<()> {
        c.save(&self.out)
    }

    /// `curves.png`.
    pub fn curves_path(&self) -> PathBuf {
        self.out.join("curves.png")
    }
}

/// The entry `key` of a run's `config.json` (`config` or `fingerprint`); a file that is not
/// one is refused with its path, followed by `hint`.
fn run_config_entry<T: serde::de::DeserializeOwned>(
    path: &Path,
    key: &str,
    hint: &str,
) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| serde_json::from_value(v[key].clone()).ok())
        .ok_or_else(|| {
            Error::Usage(format!(
                "{}: not the config.json of an rmi training run{hint}",
                path.display()
            ))
        })
}
