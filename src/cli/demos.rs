//! `rmi demos` (record the demonstration set of a task) and `rmi expert` (the expert's success table).
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};

use super::median;
use rmi::demo::{
    record_demonstration_set, run_order, DemoSetConfig, RecordConfig, RestPose, SetEvent, Variation,
};
use rmi::env::{EnvConfig, Outcome, Workcell};
use rmi::robot::NoObserver;
use rmi::task::Task;
use rmi::{Error, Result};

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi demos --task place2 --out out/place2/demos")]
pub struct DemosArgs {
    /// Task (built-in name or task file).
    #[arg(long)]
    pub(crate) task: String,
    /// Output dataset folder.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Seed of the start layout drawn from the start distribution; every demonstration of the set starts from the
    /// same layout, as a demonstrator resetting the scene between takes.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Demonstrations per valid sub-goal order.
    #[arg(long, default_value_t = 1)]
    pub(crate) per_order: usize,
    /// Radius of the start distribution the set's layout is drawn from (metres; 0: the
    /// task's exact layout, as the paper's demonstrations).
    #[arg(long, default_value_t = 0.0)]
    pub(crate) start_radius: f64,
    #[command(flatten)]
    pub(crate) renamed: super::task::RenamedJitter,
    /// Frames per second of simulated time.
    #[arg(long, default_value_t = 10.0)]
    pub(crate) fps: f64,
    /// Frames of rest at the start and after each sub-goal: `K`, or `A..B` for a length
    /// drawn per rest (inclusive) [default: 30; --human: 15..45].
    #[arg(long, allow_hyphen_values = true)]
    pub(crate) rest_frames: Option<Span<usize>>,
    /// Each take (recorded demonstration) lays the blocks out anew: every block moves from
    /// the set's layout by up to M metres in x and y, drawn from the take's seed (<= 0.03)
    /// [default: 0, every take the same layout; --human: 0.01].
    #[arg(long, allow_hyphen_values = true, value_name = "M")]
    pub(crate) take_jitter: Option<f64>,
    /// Motion-speed factor drawn per primitive from `A..B` (or fixed `F`); 1 is the
    /// expert's nominal speed, 0.25..2 the allowed range [default: 1; --human: 0.7..1.3].
    #[arg(long, allow_hyphen_values = true)]
    pub(crate) speed: Option<Span<f64>>,
    /// Probability per primitive of a hesitation: a pause between two of its motions of
    /// 0.2-0.4 times the shortest rest [default: 0; --human: 0.3].
    #[arg(long, allow_hyphen_values = true, value_name = "P")]
    pub(crate) hesitation: Option<f64>,
    /// Gaussian camera noise added to every recorded pixel, sigma in 0-255 levels
    /// [default: 0; --human: 2].
    #[arg(long, allow_hyphen_values = true, value_name = "SIGMA")]
    pub(crate) pixel_noise: Option<f64>,
    /// Each take's front camera moved by up to M metres on each axis (uniform) [default: 0;
    /// --sessions: 0.005].
    #[arg(long, allow_hyphen_values = true, value_name = "M")]
    pub(crate) camera_jitter: Option<f64>,
    /// Each take's front camera turned by up to DEG degrees about a random axis [default: 0;
    /// --sessions: 0.5].
    #[arg(long, allow_hyphen_values = true, value_name = "DEG")]
    pub(crate) camera_tilt: Option<f64>,
    /// Each take's lights: every diffuse intensity scaled by 1 ± F, their direction turned by
    /// up to F x 45 degrees [default: 0; --sessions: 0.2].
    #[arg(long, allow_hyphen_values = true, value_name = "F")]
    pub(crate) light_jitter: Option<f64>,
    /// Where the arm rests after each placement: `home`, or `above` the block it placed (in
    /// view) [default: home; --sessions: above].
    #[arg(long, value_name = "home|above")]
    pub(crate) rest_pose: Option<String>,
    /// Demonstrations as a person records them: --take-jitter 0.01 --rest-frames 15..45
    /// --speed 0.7..1.3 --hesitation 0.3 --pixel-noise 2 (flags given as well override these).
    #[arg(long)]
    pub(crate) human: bool,
    /// --human with every take in a session of its own: --camera-jitter 0.005
    /// --camera-tilt 0.5 --light-jitter 0.2 --rest-pose above (flags given as well override
    /// these).
    #[arg(long)]
    pub(crate) sessions: bool,
}

/// `A..B` (inclusive) or a single value `A` (= `A..A`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span<T>(pub T, pub T);

impl<T: std::str::FromStr + Copy> std::str::FromStr for Span<T> {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let parse = |x: &str| {
            x.trim().parse::<T>().map_err(|_| {
                format!("{x:?} is not a number: write A..B (e.g. 15..45) or one value")
            })
        };
        match s.split_once("..") {
            Some((a, b)) => Ok(Span(parse(a)?, parse(b.trim_start_matches('='))?)),
            None => {
                let v = parse(s)?;
                Ok(Span(v, v))
            }
        }
    }
}

impl DemosArgs {
    /// The recording's variation: the flags given, else `--human`'s values, else none.
    pub fn variation(&self) -> Result<(usize, Variation)> {
        let base = if self.sessions {
            Variation::sessions()
        } else if self.human {
            Variation::human()
        } else {
            Variation::none()
        };
        let rest_pose = match &self.rest_pose {
            None => base.rest_pose,
            Some(w) => RestPose::parse(w)
                .ok_or_else(|| Error::Usage(format!("--rest-pose {w:?}: use home or above")))?,
        };
        let rest = match self.rest_frames {
            Some(Span(a, b)) => Some((a, b)),
            None => base.rest_frames,
        };
        let v = Variation {
            take_jitter: self.take_jitter.unwrap_or(base.take_jitter),
            rest_frames: rest.filter(|(a, b)| a != b),
            speed: self.speed.map_or(base.speed, |Span(a, b)| (a, b)),
            hesitation: self.hesitation.unwrap_or(base.hesitation),
            pixel_noise: self.pixel_noise.unwrap_or(base.pixel_noise),
            camera_jitter: self.camera_jitter.unwrap_or(base.camera_jitter),
            camera_tilt: self.camera_tilt.unwrap_or(base.camera_tilt),
            light_jitter: self.light_jitter.unwrap_or(base.light_jitter),
            rest_pose,
        };
        let fixed = rest.map_or(30, |(a, _)| a);
        if let Some((a, b)) = rest {
            // A fixed length goes through the same check as a range.
            Variation {
                rest_frames: Some((a, b)),
                ..Variation::none()
            }
            .validate()?;
        }
        v.validate()?;
        Ok((fixed, v))
    }
}

pub fn demos(a: DemosArgs) -> Result<()> {
    a.renamed.refuse()?;
    let task = Task::load(&a.task)?;
    let (rest_frames, variation) = a.variation()?;
    let cfg = DemoSetConfig {
        seed: a.seed,
        start_radius: a.start_radius,
        per_order: a.per_order,
        record: RecordConfig {
            frame_rate: a.fps,
            rest_frames,
        },
        variation,
    };
    record_with_progress(&task, &cfg, &a.out)
}

/// [`record_demonstration_set`] with a progress bar and a warning per failed take.
pub fn record_with_progress(task: &Task, cfg: &DemoSetConfig, out: &std::path::Path) -> Result<()> {
    let bar = ProgressBar::new(0);
    let k = record_demonstration_set(task, cfg, out, &mut |event| match event {
        SetEvent::Opened { done, total } => {
            if done > 0 {
                println!(
                    "resuming the recording in {}: {done} of {total} demonstrations recorded already",
                    out.display()
                );
            }
            bar.set_length(total as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{msg} [{bar:30}] {pos}/{len} demos, {elapsed} ({eta} left)",
                )
                .expect("static template")
                .progress_chars("=> "),
            );
            bar.set_message(format!("recording {}", task.spec.name));
            bar.inc(done as u64);
        }
        SetEvent::Recorded { dir, meta, .. } => {
            if !meta.success {
                bar.println(format!(
                    "warning: {} did not complete the task: {:?}",
                    dir.display(),
                    meta.results.last().map(|r| &r.outcome)
                ));
            }
            bar.inc(1);
        }
    })?;
    bar.finish();
    println!(
        "wrote {k} demonstrations of {} to {}",
        task.spec.name,
        out.display()
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi expert --task place3 --episodes 10")]
pub struct ExpertArgs {
    /// Tasks (built-in names or task files); all built-in tasks when omitted.
    #[arg(long, num_args = 1..)]
    pub(crate) task: Vec<String>,
    /// Episodes per task.
    #[arg(long, default_value_t = 100)]
    pub(crate) episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Radius of the start distribution each episode is drawn from (metres) [default: the
    /// task's, 3 cm unless its file says otherwise].
    #[arg(long)]
    pub(crate) start_radius: Option<f64>,
    #[command(flatten)]
    pub(crate) renamed: super::task::RenamedJitter,
}

pub fn expert(a: ExpertArgs) -> Result<()> {
    a.renamed.refuse()?;
    if a.episodes == 0 {
        return Err(Error::Usage("--episodes must be at least 1".into()));
    }
    let tasks: Vec<String> = if a.task.is_empty() {
        Task::builtin_ids().iter().map(|s| s.to_string()).collect()
    } else {
        a.task.clone()
    };
    println!(
        "{:<10} {:>8} {:>8} {:>10} {:>16} {:>14}",
        "task", "episodes", "success", "rate", "median place err", "s/primitive"
    );
    for name in tasks {
        let task = Task::load(&name)?;
        let orders = task.orders();
        let mut cell = Workcell::new(
            task.clone(),
            EnvConfig {
                start_radius: a.start_radius,
                ..EnvConfig::default()
            },
        )?;
        let (mut ok, mut errs, mut walls) = (0, Vec::new(), Vec::new());
        for e in 0..a.episodes {
            cell.reset(a.seed + e as u64)?;
            let order = &orders[e % orders.len()];
            let results = run_order(&mut cell, order, 0.0, &mut NoObserver)?;
            for r in &results {
                if r.outcome == Outcome::Done {
                    errs.push(r.placement_error);
                }
                walls.push(r.wall_seconds);
            }
            if cell.task.success(&cell.positions()) {
                ok += 1;
            }
        }
        println!(
            "{:<10} {:>8} {:>8} {:>9.1}% {:>13.2} mm {:>14.3}",
            task.id,
            a.episodes,
            ok,
            100.0 * ok as f64 / a.episodes as f64,
            1e3 * median(errs),
            median(walls)
        );
    }
    Ok(())
}
