//! The grid's report from whatever runs have finished: `DIR/summary.csv` (final held-out success rate, total reward and placement error, episodes to a held-out success of 0.9, per task and agent) and `DIR/figure.png` (the paper's Fig. 4 layout with a success-rate row, one column per task).
use std::path::{Path, PathBuf};

use super::{read_done, Agent, DONE};
use crate::agent::log::{mean_std, plot_grid, read_eval, EvalRow, Series};
use crate::task::Task;
use crate::{Error, Result};

/// The header of `summary.csv`, exactly.
pub const SUMMARY_HEADER: &str = "task,agent,runs,final_success_mean,final_success_std,final_total_reward_mean,final_total_reward_std,final_placement_error_mean,final_placement_error_std,episodes_to_success_0.9_mean,runs_to_success_0.9";

/// How many evaluations at the end of a run make its "final" figures.
pub const FINAL_EVALS: usize = 3;

/// One row of `summary.csv`: a task and agent over its finished runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    pub task: String,
    pub agent: String,
    pub runs: usize,
    /// Per run, the mean of its last 3 evaluations; then mean and population standard
    /// deviation over runs (as the figure's bands).
    pub final_success: (f64, f64),
    pub final_total_reward: (f64, f64),
    pub final_placement_error: (f64, f64),
    /// Per run, the episode of its first evaluation with a held-out success rate >= 0.9; the
    /// mean over the runs that reached it (`None` when none did), and how many did.
    pub episodes_to_09: Option<f64>,
    pub reached_09: usize,
}

impl SummaryRow {
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{}",
            self.task,
            self.agent,
            self.runs,
            self.final_success.0,
            self.final_success.1,
            self.final_total_reward.0,
            self.final_total_reward.1,
            self.final_placement_error.0,
            self.final_placement_error.1,
            self.episodes_to_09
                .map_or(String::new(), |e| format!("{e}")),
            self.reached_09
        )
    }
}

/// The finished runs of a folder: per task (in `experiment.json`'s order, then any other),
/// per agent (inferred, ground-truth), the evaluations of each run in seed order.
pub type Runs = Vec<(String, Vec<(Agent, Vec<(u64, Vec<EvalRow>)>)>)>;

/// Reads every finished run (`DIR/<task>/<agent>/seed-<k>/done`) and how many are unfinished.
pub fn finished_runs(out: &Path) -> Result<(Runs, usize)> {
    let mut order: Vec<String> = std::fs::read_to_string(out.join("experiment.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            v.get("tasks").and_then(|t| t.as_array()).map(|a| {
                a.iter()
                    .filter_map(|x| x.as_str().map(String::from))
                    .collect()
            })
        })
        .unwrap_or_default();
    let mut others: Vec<String> = subdirs(out)?
        .into_iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .filter(|n| !order.contains(n))
        .collect();
    others.sort();
    order.extend(others);
    let mut all = Vec::new();
    let mut unfinished = 0;
    for task in order {
        let mut agents = Vec::new();
        for agent in Agent::ALL {
            let d = out.join(&task).join(agent.name());
            let mut runs = Vec::new();
            for s in subdirs(&d)? {
                let Some(seed) = s
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.strip_prefix("seed-"))
                    .and_then(|k| k.parse::<u64>().ok())
                else {
                    continue;
                };
                if !s.join(DONE).is_file() {
                    unfinished += 1;
                    continue;
                }
                runs.push((seed, read_eval(&s.join("eval.csv"))?));
            }
            runs.sort_by_key(|(s, _)| *s);
            if !runs.is_empty() {
                agents.push((agent, runs));
            }
        }
        if !agents.is_empty() {
            all.push((task, agents));
        }
    }
    Ok((all, unfinished))
}

fn subdirs(d: &Path) -> Result<Vec<PathBuf>> {
    let Ok(rd) = std::fs::read_dir(d) else {
        return Ok(Vec::new());
    };
    let mut v = Vec::new();
    for e in rd {
        let e = e.map_err(|e| Error::io(format!("listing {}", d.display()), e))?;
        if e.path().is_dir() {
            v.push(e.path());
        }
    }
    v.sort();
    Ok(v)
}

/// The mean of a run's last [`FINAL_EVALS`] evaluations (fewer when it has fewer).
fn final_mean(evals: &[EvalRow], f: fn(&EvalRow) -> f64) -> f64 {
    let last = &evals[evals.len().saturating_sub(FINAL_EVALS)..];
    if last.is_empty() {
        return f64::NAN;
    }
    last.iter().map(f).sum::<f64>() / last.len() as f64
}

/// The summary rows of these runs.
pub fn summarise(runs: &Runs) -> Vec<SummaryRow> {
    let mut rows = Vec::new();
    for (task, agents) in runs {
        for (agent, rs) in agents {
            let success: Vec<f64> = rs
                .iter()
                .map(|(_, e)| final_mean(e, |r| r.success))
                .collect();
            let reward: Vec<f64> = rs
                .iter()
                .map(|(_, e)| final_mean(e, |r| r.total_reward))
                .collect();
            let error: Vec<f64> = rs
                .iter()
                .map(|(_, e)| final_mean(e, |r| r.placement_error))
                .collect();
            let reached: Vec<f64> = rs
                .iter()
                .filter_map(|(_, e)| e.iter().find(|r| r.success >= 0.9))
                .map(|r| r.episode as f64)
                .collect();
            rows.push(SummaryRow {
                task: task.clone(),
                agent: agent.name().into(),
                runs: rs.len(),
                final_success: mean_std(&success),
                final_total_reward: mean_std(&reward),
                final_placement_error: mean_std(&error),
                episodes_to_09: (!reached.is_empty())
                    .then(|| reached.iter().sum::<f64>() / reached.len() as f64),
                reached_09: reached.len(),
            });
        }
    }
    rows
}

/// What [`write_report`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub summary: PathBuf,
    pub figure: PathBuf,
    pub rows: Vec<SummaryRow>,
    /// Runs left out because they have not finished.
    pub unfinished: usize,
    /// Mean wall seconds of a run's finishing attempt, over the finished runs that ran in
    /// one attempt (the cost of one run), and how many those are.
    pub seconds_per_run: Option<(f64, usize)>,
}

/// Writes `DIR/summary.csv` and `DIR/figure.png` from the folder's finished runs.
pub fn write_report(out: &Path) -> Result<Report> {
    let (runs, unfinished) = finished_runs(out)?;
    if runs.is_empty() {
        return Err(Error::Usage(format!(
            "{} holds no finished run (DIR/<task>/<agent>/seed-<k>/done; {unfinished} unfinished): run the grid with rmi experiment first",
            out.display()
        )));
    }
    let rows = summarise(&runs);
    let mut text = format!("{SUMMARY_HEADER}\n");
    for r in &rows {
        text.push_str(&r.csv());
        text.push('\n');
    }
    let summary = out.join("summary.csv");
    crate::agent::log::write_atomic(&summary, text.as_bytes())?;

    let columns: Vec<(String, Vec<Series>)> = runs
        .iter()
        .map(|(task, agents)| {
            let title = Task::load(task).map_or(task.clone(), |t| t.spec.name.clone());
            (
                title,
                agents
                    .iter()
                    .map(|(a, rs)| {
                        (
                            a.name().to_string(),
                            rs.iter().map(|(_, e)| e.clone()).collect(),
                        )
                    })
                    .collect(),
            )
        })
        .collect();
    let colour_order: Vec<String> = Agent::ALL.iter().map(|a| a.name().to_string()).collect();
    let figure = out.join("figure.png");
    plot_grid(
        &figure,
        "DQRM (mean ± std over runs)",
        &colour_order,
        &columns,
    )?;

    let mut walls = Vec::new();
    for (task, agents) in &runs {
        for (a, rs) in agents {
            for (seed, _) in rs {
                let d = out.join(task).join(a.name()).join(format!("seed-{seed}"));
                if let Some(m) = read_done(&d) {
                    if m.attempts == 1 && !m.resumed {
                        walls.push(m.wall_seconds);
                    }
                }
            }
        }
    }
    let seconds_per_run =
        (!walls.is_empty()).then(|| (walls.iter().sum::<f64>() / walls.len() as f64, walls.len()));
    Ok(Report {
        summary,
        figure,
        rows,
        unfinished,
        seconds_per_run,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An evaluation whose success rate is its total reward (a success rate of 1 pays 1).
    fn ev(episode: usize, total_reward: f64, placement_error: f64) -> EvalRow {
        EvalRow {
            episode,
            total_reward,
            placement_error,
            success: total_reward.clamp(0.0, 1.0),
            steps: 2.0,
        }
    }

    #[test]
    fn final_is_the_last_three_evaluations_and_episodes_to_09_the_first_reaching_it() {
        let a = vec![
            ev(5, 0.2, 0.1),
            ev(10, 0.95, 0.02),
            ev(15, 0.5, 0.05),
            ev(20, 1.0, 0.01),
        ];
        let b = vec![ev(5, 0.1, 0.2), ev(10, 0.2, 0.2)];
        let runs: Runs = vec![(
            "stack2".into(),
            vec![(Agent::Inferred, vec![(0, a), (1, b)])],
        )];
        let rows = summarise(&runs);
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!(r.runs, 2);
        let fa = (0.95 + 0.5 + 1.0) / 3.0;
        let fb = (0.1 + 0.2) / 2.0;
        assert!((r.final_total_reward.0 - (fa + fb) / 2.0).abs() < 1e-12);
        assert!((r.final_total_reward.1 - (fa - fb).abs() / 2.0).abs() < 1e-12);
        assert!((r.final_success.0 - (fa + fb) / 2.0).abs() < 1e-12);
        assert_eq!(r.episodes_to_09, Some(10.0), "only the run that reached it");
        assert_eq!(r.reached_09, 1);
        // The first evaluation at a held-out success of 0.9 counts, whatever its reward.
        let mut c = vec![ev(5, 0.2, 0.1), ev(10, 0.3, 0.1)];
        c[0].success = 0.9;
        let rc = summarise(&vec![(
            "stack2".into(),
            vec![(Agent::Inferred, vec![(0, c)])],
        )]);
        assert_eq!(rc[0].episodes_to_09, Some(5.0));
        let none = summarise(&vec![(
            "stack2".into(),
            vec![(Agent::GroundTruth, vec![(0, vec![ev(5, 0.1, 0.2)])])],
        )]);
        assert!(none[0].csv().ends_with(",,0"), "{}", none[0].csv());
        assert_eq!(
            none[0].csv().split(',').count(),
            SUMMARY_HEADER.split(',').count()
        );
    }
}
