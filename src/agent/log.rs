//! Training logs: `eval.csv` (one row per greedy evaluation, the mean of its held-out episodes), `eval_episodes.csv` (one row per episode), `train.csv` (one row per training episode), and learning curves drawn with plotters (mean ± std over runs, the paper's Fig. 4 layout, one column per task).
use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::{Error, Result};

/// The header of `eval.csv`, exactly.
pub const EVAL_HEADER: &str = "episode,total_reward,placement_error,success,steps";
/// The header of `eval_episodes.csv`: one row per greedy evaluation episode, with the
/// training episodes done before it and its held-out layout.
pub const EVAL_EPISODES_HEADER: &str =
    "episode,layout,layout_seed,total_reward,placement_error,success,steps";
/// The header of `eval_episodes.csv` of a run whose episodes are perturbed: the episode's
/// perturbation, its block drawn, is the last column.
pub const EVAL_EPISODES_PERTURBED_HEADER: &str =
    "episode,layout,layout_seed,total_reward,placement_error,success,steps,perturbation";
/// The header of `train.csv`.
pub const TRAIN_HEADER: &str = "episode,epsilon,steps,total_reward,placement_error,success,outcomes_done,loss_pick,loss_place,updates,env_s,label_s,act_s,update_s,refresh_s,episode_s";

/// One greedy evaluation: the means over its episodes, one per held-out layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalRow {
    /// Training episodes done before it.
    pub episode: usize,
    /// The RM's shaped rewards summed (1 is optimal).
    pub total_reward: f64,
    /// Mean distance of the blocks to their goals at the end (m): evaluation only.
    pub placement_error: f64,
    /// The share of episodes that ended with every block within the task's tolerance of
    /// its goal (poses), in [0, 1]: evaluation only.
    pub success: f64,
    /// Actions per episode.
    pub steps: f64,
}

/// One greedy evaluation episode on a held-out layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalEpisode {
    /// Index of the layout among the run's evaluation layouts.
    pub layout: usize,
    /// The environment seed the layout was drawn from.
    pub layout_seed: u64,
    pub total_reward: f64,
    /// Mean distance of the blocks to their goals at the end (m): evaluation only.
    pub placement_error: f64,
    /// Every block within the task's tolerance at the end (poses): evaluation only.
    pub success: bool,
    pub steps: usize,
    /// The environment's perturbation of the episode, its block drawn (`hold:1:3`): evaluation
    /// only.
    pub perturbation: Option<String>,
    /// What the greedy policy did, step by step (for reading a run, not for training).
    #[serde(skip)]
    pub trace: Vec<serde_json::Value>,
}

impl EvalEpisode {
    /// Its `eval_episodes.csv` row after `episode` training episodes: the perturbation, when
    /// it had one, as the last column.
    pub fn csv(&self, episode: usize) -> String {
        let mut row = format!(
            "{episode},{},{},{:.6},{:.6},{},{}",
            self.layout,
            self.layout_seed,
            self.total_reward,
            self.placement_error,
            u8::from(self.success),
            self.steps
        );
        if let Some(p) = &self.perturbation {
            row.push(',');
            row.push_str(p);
        }
        row
    }
}

impl EvalRow {
    pub fn csv(&self) -> String {
        format!(
            "{},{:.6},{:.6},{},{}",
            self.episode,
            self.total_reward,
            self.placement_error,
            trim_float(self.success),
            trim_float(self.steps)
        )
    }

    fn parse(line: &str, path: &Path) -> Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            Error::Usage(format!(
                "{}: the row {line:?} is not `{EVAL_HEADER}`; the file is damaged (remove it to start the run over)",
                path.display()
            ))
        };
        if f.len() != 5 {
            return Err(bad());
        }
        Ok(EvalRow {
            episode: f[0].parse().map_err(|_| bad())?,
            total_reward: f[1].parse().map_err(|_| bad())?,
            placement_error: f[2].parse().map_err(|_| bad())?,
            success: match f[3] {
                "true" => 1.0,
                "false" => 0.0,
                x => x.parse().map_err(|_| bad())?,
            },
            steps: f[4].parse().map_err(|_| bad())?,
        })
    }
}

/// `x` with up to 4 decimals and no trailing zeros (`1`, `0.7`, `4.25`).
fn trim_float(x: f64) -> String {
    let s = format!("{x:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.into()
    }
}

/// One training episode.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TrainRow {
    pub episode: usize,
    pub epsilon: f64,
    pub steps: usize,
    pub total_reward: f64,
    pub placement_error: f64,
    pub success: bool,
    /// Primitives that ended in `done`.
    pub outcomes_done: usize,
    /// Mean losses of this episode's updates (NaN without updates).
    pub loss_pick: f64,
    pub loss_place: f64,
    pub updates: usize,
    /// Wall seconds: environment steps (primitives and rendering, labeling excluded),
    /// labeling, action selection, updates, refreshing the acting networks, the whole episode.
    pub env_s: f64,
    pub label_s: f64,
    pub act_s: f64,
    pub update_s: f64,
    pub refresh_s: f64,
    pub episode_s: f64,
}

impl TrainRow {
    pub fn csv(&self) -> String {
        format!(
            "{},{:.6},{},{:.6},{:.6},{},{},{:.6},{:.6},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
            self.episode,
            self.epsilon,
            self.steps,
            self.total_reward,
            self.placement_error,
            self.success as u8,
            self.outcomes_done,
            self.loss_pick,
            self.loss_place,
            self.updates,
            self.env_s,
            self.label_s,
            self.act_s,
            self.update_s,
            self.refresh_s,
            self.episode_s
        )
    }
}

/// A CSV file that rows are appended to (and flushed) one at a time.
#[derive(Debug)]
pub struct CsvLog {
    path: PathBuf,
}

impl CsvLog {
    /// Starts `path` with `header`, or, when resuming, keeps its header and the rows of
    /// episodes `<= keep_through` (rows a crashed run wrote after its last checkpoint go: the
    /// resumed run writes them again), rewriting the file atomically.
    pub fn open(path: &Path, header: &str, keep_through: Option<usize>) -> Result<Self> {
        let mut text = format!("{header}\n");
        if let Some(keep) = keep_through {
            let old = std::fs::read_to_string(path)
                .map_err(|e| Error::io(format!("reading {} to resume", path.display()), e))?;
            let mut lines = old.lines();
            if lines.next() != Some(header) {
                return Err(Error::Usage(format!(
                    "{}: its header is not `{header}`; it was not written by this rmi (remove the run folder or pass another --out)",
                    path.display()
                )));
            }
            for l in lines {
                let ep: Option<usize> = l.split(',').next().and_then(|x| x.parse().ok());
                if ep.is_some_and(|e| e <= keep) {
                    text.push_str(l);
                    text.push('\n');
                }
            }
        }
        write_atomic(path, text.as_bytes())?;
        Ok(CsvLog {
            path: path.to_path_buf(),
        })
    }

    /// Appends one row.
    pub fn append(&mut self, row: &str) -> Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| Error::io(format!("opening {}", self.path.display()), e))?;
        writeln!(f, "{row}")
            .and_then(|_| f.flush())
            .map_err(|e| Error::io(format!("writing {}", self.path.display()), e))
    }
}

/// Starts a JSON-lines log, or when resuming keeps its lines whose `"episode"` is at most
/// `keep_through` (atomically).
pub fn open_jsonl(path: &Path, keep_through: Option<usize>) -> Result<()> {
    let mut text = String::new();
    if let (Some(keep), true) = (keep_through, path.exists()) {
        let old = std::fs::read_to_string(path)
            .map_err(|e| Error::io(format!("reading {} to resume", path.display()), e))?;
        for l in old.lines() {
            let ep = serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v.get("episode").and_then(|e| e.as_u64()));
            if ep.is_some_and(|e| e as usize <= keep) {
                text.push_str(l);
                text.push('\n');
            }
        }
    }
    Ok(write_atomic(path, text.as_bytes())?)
}

pub use crate::atomic::write_file as write_atomic;

/// Reads an `eval.csv`.
pub fn read_eval(path: &Path) -> Result<Vec<EvalRow>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let mut lines = text.lines();
    if lines.next() != Some(EVAL_HEADER) {
        return Err(Error::Usage(format!(
            "{}: not an eval.csv (its first line is not `{EVAL_HEADER}`)",
            path.display()
        )));
    }
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| EvalRow::parse(l, path))
        .collect()
}

/// `(episode, mean, std)` points of a curve.
type Curve = Vec<(f64, f64, f64)>;

/// Mean and standard deviation over runs at each evaluation episode present in every run.
fn curve_of(runs: &[Vec<EvalRow>], value: impl Fn(&EvalRow) -> f64) -> Curve {
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for row in first {
        let vals: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.iter().find(|x| x.episode == row.episode).map(&value))
            .collect();
        if vals.len() != runs.len() {
            continue;
        }
        let (m, sd) = mean_std(&vals);
        out.push((row.episode as f64, m, sd));
    }
    out
}

/// The mean and the population standard deviation of `v` (NaN for no values): the shading
/// of the curves and the grid's summary.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt(),
    )
}

/// Draws the held-out success rate (top), total reward (middle) and placement error
/// (bottom) against episode: for each series (an agent), the mean over its runs with a ± std
/// band.
pub fn plot_curves(path: &Path, title: &str, series: &[Series]) -> Result<()> {
    let names: Vec<String> = series.iter().map(|(n, _)| n.clone()).collect();
    plot_grid(path, title, &names, &[(String::new(), series.to_vec())])
}

/// A labelled set of runs (an agent's), each run its evaluations.
pub type Series = (String, Vec<Vec<EvalRow>>);

/// The paper's Fig. 4 layout, with a success-rate row on top: one column per `(title,
/// series)` entry of `columns` (a task), the held-out success rate, the total reward and the
/// placement error per evaluation, each series (an agent) as its mean over runs with a ± std
/// band. Success spans [0, 1], total reward at least [-1, 1], placement error millimetres from 0. A series' colour is its name's place in `colour_order`,
/// so an agent has the same colour in every column.
pub fn plot_grid(
    path: &Path,
    title: &str,
    colour_order: &[String],
    columns: &[(String, Vec<Series>)],
) -> Result<()> {
    let err = |e: String| Error::Usage(format!("drawing {}: {e}", path.display()));
    let ncol = columns.len().max(1);
    let width = if ncol == 1 { 640 } else { 480 * ncol as u32 };
    let root = BitMapBackend::new(path, (width, 960)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(e.to_string()))?;
    let cells = root.split_evenly((3, ncol));
    type Pick = fn(&EvalRow) -> f64;
    let metrics: [(&str, Pick, Axis); 3] = [
        (
            "held-out success rate",
            |r| r.success,
            Axis::Fixed(0.0, 1.0),
        ),
        ("total reward", |r| r.total_reward, Axis::AtLeast(-1.0, 1.0)),
        (
            "placement error (mm)",
            |r| 1000.0 * r.placement_error,
            Axis::FromZero,
        ),
    ];
    for (c, (col_title, series)) in columns.iter().enumerate() {
        let max_ep = series
            .iter()
            .flat_map(|(_, runs)| runs.iter().flatten().map(|r| r.episode))
            .max()
            .unwrap_or(1)
            .max(1) as f64;
        for (m, (label, value, axis)) in metrics.into_iter().enumerate() {
            let curves: Vec<Curve> = series
                .iter()
                .map(|(_, runs)| curve_of(runs, value))
                .collect();
            let caption = (m == 0 && !col_title.is_empty()).then_some(col_title.as_str());
            let panel = Panel {
                caption,
                y_label: label,
                max_episode: max_ep,
                axis,
            };
            panel
                .draw(&cells[m * ncol + c], &curves, series, colour_order)
                .map_err(err)?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// How a panel's y axis spans its values.
#[derive(Clone, Copy)]
enum Axis {
    /// Exactly this range (a rate).
    Fixed(f64, f64),
    /// At least this range, wider when a curve leaves it.
    AtLeast(f64, f64),
    /// From 0 to a little above the largest value.
    FromZero,
}

/// One chart of [`plot_grid`]: a metric's mean ± std curve per series over the episodes.
struct Panel<'a> {
    caption: Option<&'a str>,
    y_label: &'a str,
    max_episode: f64,
    axis: Axis,
}

impl Panel<'_> {
    fn draw(
        &self,
        area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
        curves: &[Curve],
        series: &[Series],
        colour_order: &[String],
    ) -> std::result::Result<(), String> {
        let colours = [
            RGBColor(31, 119, 180),
            RGBColor(255, 127, 14),
            RGBColor(44, 160, 44),
            RGBColor(214, 39, 40),
        ];
        let (lo, hi) = y_range(curves);
        let (lo, hi) = match self.axis {
            Axis::Fixed(a, b) => (a, b),
            Axis::AtLeast(a, b) => (lo.min(a), hi.max(b)),
            Axis::FromZero => (0.0, if hi > 0.0 { hi } else { 1.0 }),
        };
        let pad = 0.05 * (hi - lo);
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(72);
        if let Some(c) = self.caption {
            builder.caption(c, ("sans-serif", 18));
        }
        let e = |e: &dyn std::fmt::Display| e.to_string();
        let mut chart = builder
            .build_cartesian_2d(0f64..self.max_episode, (lo - pad)..(hi + pad))
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("episode")
            .y_desc(self.y_label)
            .y_labels(6)
            .y_label_formatter(&|v| tick_label(*v, hi - lo))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(|x| e(&x))?;
        for (i, c) in curves.iter().enumerate() {
            let name = series[i].0.clone();
            let k = colour_order.iter().position(|n| *n == name).unwrap_or(i);
            let col = colours[k % colours.len()];
            let band: Vec<(f64, f64)> = c
                .iter()
                .map(|&(x, m, s)| (x, m + s))
                .chain(c.iter().rev().map(|&(x, m, s)| (x, m - s)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, col.mix(0.2).filled())))
                .map_err(|x| e(&x))?;
            chart
                .draw_series(LineSeries::new(
                    c.iter().map(|&(x, m, _)| (x, m)),
                    col.stroke_width(2),
                ))
                .map_err(|x| e(&x))?
                .label(match series[i].1.len() {
                    1 => format!("{name} (1 run)"),
                    n => format!("{name} ({n} runs)"),
                })
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        Ok(())
    }
}

/// A tick label with as many decimals as the axis's span needs to tell ticks apart.
fn tick_label(v: f64, span: f64) -> String {
    let step = span / 6.0;
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    };
    format!("{v:.decimals$}")
}

/// The y range covering every curve's mean ± std band (0..1 when there is none; at least
/// 1e-6 wide).
fn y_range(curves: &[Curve]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for &(_, m, s) in c {
            lo = lo.min(m - s);
            hi = hi.max(m + s);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-6 {
        hi = lo + 1.0;
    }
    (lo, hi)
}
