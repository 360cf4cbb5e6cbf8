//! `rmi bench`: figures measured in one run beside a reference, reported as medians and ratios.
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use rand::{Rng, SeedableRng};

use super::median;
use rmi::render::Renderer;
use rmi::sim::Data;
use rmi::{Error, Result};

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi bench sim")]
pub struct Args {
    #[command(subcommand)]
    target: Target,
}

#[derive(Debug, clap::Subcommand)]
enum Target {
    /// Physics steps/s through the Rust API beside mujoco-testspeed (a 2.2.2 program: on rmi's
    /// AVX build when there is one, and on Debian's) and the official bindings, on the same
    /// MJCF; 256x256 RGB+depth frames/s per camera.
    Sim(SimArgs),
    /// Q-network training step / forward time at 256x256, batch 16, and embedder frames/s.
    Nn(super::bench_nn::Args),
    /// Wall time per pick-and-place environment step and recorded demonstration frames/s.
    Env(EnvArgs),
    /// Cost of a DQRM training episode: environment, labeling, action selection, updates.
    Train(super::bench_train::Args),
    /// RM inference's wall time and peak memory for 1, 2, 4, 8 takes per order, beside
    /// the exact brute-force path and scikit-learn's DBSCAN.
    Infer(super::bench_infer::Args),
}

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi bench env --episodes 3")]
struct EnvArgs {
    /// Task.
    #[arg(long, default_value = "place3")]
    task: String,
    /// Episodes of expert actions through the environment, per control profile.
    #[arg(long, default_value_t = 5)]
    episodes: usize,
    /// Radius of the start distribution of the episodes (metres), so they differ.
    #[arg(long, default_value_t = 0.01)]
    start_radius: f64,
}

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi bench sim --task place3 --steps 20000")]
struct SimArgs {
    /// Task whose scene is simulated.
    #[arg(long, default_value = super::task::DEFAULT_TASK)]
    task: String,
    /// Steps per rollout.
    #[arg(long, default_value_t = 20_000)]
    steps: usize,
    /// Rollouts per side (the median is reported); the two sides alternate.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Control noise scale, as mujoco-testspeed's `ctrlnoise`.
    #[arg(long, default_value_t = 0.01)]
    ctrlnoise: f64,
    /// Frames rendered per camera and repeat.
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// The reference program.
    #[arg(long, default_value = "mujoco-testspeed")]
    testspeed: PathBuf,
    /// The Python whose PyPI `mujoco` is the second reference (default: the set-up
    /// script's venv).
    #[arg(long)]
    python: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    match args.target {
        Target::Sim(a) => sim(a),
        Target::Nn(a) => super::bench_nn::run(a),
        Target::Env(a) => env(a),
        Target::Train(a) => super::bench_train::run(a),
        Target::Infer(a) => super::bench_infer::run(a),
    }
}

/// What expert episodes through the environment under one control profile gave.
struct ProfileRun {
    wall: f64,
    simulated: f64,
    steps: usize,
    done: usize,
    episodes: usize,
    successes: usize,
    error_median: f64,
    error_max: f64,
}

/// `episodes` expert episodes (every valid sub-goal order in turn), one primitive per
/// sub-goal, with the controller's `control`; judged by the simulator's poses.
fn expert_episodes(
    task: &rmi::task::Task,
    control: rmi::robot::ControlConfig,
    start_radius: f64,
    episodes: usize,
) -> Result<ProfileRun> {
    use rmi::env::{Env, EnvConfig, Outcome, PickPlaceEnv};
    let cfg = EnvConfig {
        control,
        start_radius: Some(start_radius),
        ..EnvConfig::default()
    };
    let mut env = PickPlaceEnv::new(task.clone(), cfg)?;
    let orders = task.orders();
    let (mut wall, mut sim, mut errors) = (Vec::new(), Vec::new(), Vec::new());
    let (mut done, mut successes) = (0, 0);
    for e in 0..episodes {
        env.reset(Some(e as u64))?;
        let mut last = None;
        for &b in &orders[e % orders.len()] {
            let action = rmi::demo::action_for(env.workcell(), b)?;
            let t0 = env.workcell().data.time();
            let t = Instant::now();
            let s = env.step(&action)?;
            wall.push(t.elapsed().as_secs_f64());
            sim.push(env.workcell().data.time() - t0);
            done += usize::from(s.info.outcome == Some(Outcome::Done));
            let end = s.terminated || s.truncated;
            last = Some(s);
            if end {
                break;
            }
        }
        if let Some(s) = last {
            successes += usize::from(s.info.success);
            errors.push(s.info.placement_error);
        }
    }
    Ok(ProfileRun {
        steps: wall.len(),
        wall: median(wall),
        simulated: median(sim),
        done,
        episodes,
        successes,
        error_max: errors.iter().copied().fold(0.0, f64::max),
        error_median: median(errors),
    })
}

/// The official bindings' speed script (`python/bench/mujoco_official.py`), run as
/// `python -c`.
const OFFICIAL: &str = include_str!("../../python/bench/mujoco_official.py");

/// Runs the official Python bindings once on `xml`: (version, steps/s of the Python loop,
/// steps/s of `mujoco.rollout`'s C++ loop).
fn official(
    python: &std::path::Path,
    xml: &std::path::Path,
    steps: usize,
    noise: f64,
) -> Result<(String, f64, f64)> {
    let out = Command::new(python)
        .args(["-c", OFFICIAL])
        .arg(xml)
        .arg(steps.to_string())
        .arg(format!("{noise:.6}"))
        .output()
        .map_err(|e| Error::io(format!("running {}", python.display()), e))?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(Error::Usage(format!(
            "the official MuJoCo bindings did not run under {} ({}): install them with scripts/setup.sh (PyPI mujoco in its venv) or pass --python",
            python.display(),
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("no output")
        )));
    }
    let version = text
        .lines()
        .find_map(|l| l.strip_prefix("mujoco "))
        .unwrap_or("?")
        .to_string();
    let rate = |label: &str| {
        text.lines()
            .find(|l| l.starts_with(label))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|v| v.trim().parse::<f64>().ok())
            .ok_or_else(|| {
                Error::Usage(format!(
                    "could not parse the official bindings' output (no {label:?} line):\n{text}"
                ))
            })
    };
    Ok((
        version,
        rate("Steps per second")?,
        rate("Rollout steps per second")?,
    ))
}

/// Runs mujoco-testspeed once and parses its "Steps per second" line. `lib_dir` is put
/// first on its library path, so it runs that folder's libmujoco (None: the system's,
/// Debian's).
fn testspeed(
    prog: &std::path::Path,
    xml: &std::path::Path,
    steps: usize,
    noise: f64,
    lib_dir: Option<&std::path::Path>,
) -> Result<f64> {
    let mut cmd = Command::new(prog);
    match lib_dir {
        Some(dir) => cmd.env("LD_LIBRARY_PATH", dir),
        None => cmd.env_remove("LD_LIBRARY_PATH"),
    };
    let out = cmd
        .arg(xml)
        .arg(steps.to_string())
        .arg("1")
        .arg(format!("{noise:.6}"))
        .output()
        .map_err(|e| {
            Error::io(
                format!(
                    "running {} (install libmujoco-samples: scripts/setup.sh)",
                    prog.display()
                ),
                e,
            )
        })?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find(|l| l.contains("Steps per second"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .ok_or_else(|| {
            Error::Usage(format!(
                "could not parse the output of {}:\n{text}",
                prog.display()
            ))
        })
}

fn sim(a: SimArgs) -> Result<()> {
    if a.steps == 0 || a.repeats == 0 {
        return Err(Error::Usage(
            "--steps and --repeats must be positive".into(),
        ));
    }
    let spec = super::task::scene(&a.task)?;
    let xml = rmi::scene::workcell_xml(&spec)?;
    let dir = std::env::temp_dir().join(format!("rmi-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| Error::io(format!("creating {}", dir.display()), e))?;
    let path = dir.join("scene.xml");
    std::fs::write(&path, &xml).map_err(|e| Error::io(format!("writing {}", path.display()), e))?;
    let model = std::sync::Arc::new(rmi::sim::Model::from_xml_file(&path)?);
    let linked = Linked::of_this_process();
    println!("library: {}", linked.describe());
    println!(
        "physics: task {}, {} steps x {} rollouts, dt = {} s, nq = {}, nu = {}",
        a.task,
        a.steps,
        a.repeats,
        model.timestep(),
        model.nq(),
        model.nu()
    );
    physics(&a, &model, &path, &linked)?;
    rendering(&a, &model)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// The MuJoCo library this process runs, and the 2.2.2 libraries testspeed can run beside it.
struct Linked {
    path: Option<PathBuf>,
    version: String,
    /// The linked library is rmi's AVX build of 2.2.2.
    avx: bool,
    /// The folder of rmi's AVX build of 2.2.2, when there is one (linked, or, with the 4.1
    /// backend, named by MUJOCO_LIB_DIR): testspeed runs on it.
    avx_dir: Option<PathBuf>,
}

impl Linked {
    fn of_this_process() -> Self {
        let path = rmi::sim::library_path();
        let version = rmi::sim::version();
        let avx = path.as_deref().is_some_and(rmi::sim::is_avx_build);
        let avx_dir = if avx {
            path.as_deref().and_then(|p| p.parent()).map(PathBuf::from)
        } else {
            std::env::var_os("MUJOCO_LIB_DIR")
                .map(PathBuf::from)
                .filter(|d| rmi::sim::is_avx_build(&d.join("libmujoco.so.2.2.2")))
        };
        Linked {
            path,
            version,
            avx,
            avx_dir,
        }
    }

    /// Whether testspeed (a 2.2.2 program) runs this same library.
    fn testspeed_is_same(&self) -> bool {
        self.version.starts_with("2.")
    }

    fn describe(&self) -> String {
        let what = if !self.testspeed_is_same() {
            format!(
                "MuJoCo {}, the PyPI wheel's library: cargo feature mujoco4",
                self.version
            )
        } else if self.avx {
            "rmi's AVX -O3 build of 2.2.2, scripts/build_mujoco.sh".into()
        } else {
            "Debian's build of 2.2.2; scripts/build_mujoco.sh makes the AVX one".into()
        };
        let path = self
            .path
            .as_deref()
            .map_or("unknown".into(), |p| p.display().to_string());
        format!("{path} ({what})")
    }
}

/// Steps/s of the Rust loop beside its references, one rollout of each per repeat, and
/// their ratios. The protocol is testspeed's: start from the model's reference state
/// (qpos0), set a small pseudo-random control every step, call mj_step.
fn physics(
    a: &SimArgs,
    model: &std::sync::Arc<rmi::sim::Model>,
    path: &std::path::Path,
    linked: &Linked,
) -> Result<()> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let nu = model.nu();
    let noise: Vec<f64> = (0..a.steps * nu)
        .map(|_| a.ctrlnoise * rng.random_range(-1.0..1.0))
        .collect();
    let python = rmi::experiment::ray::python(a.python.as_deref());
    let (mut ours, mut avx, mut debian) = (Vec::new(), Vec::new(), Vec::new());
    let (mut off, mut off_rollout) = (Vec::new(), Vec::new());
    let mut version = String::new();
    for _ in 0..a.repeats {
        let mut d = Data::new(model)?;
        let t = Instant::now();
        for s in 0..a.steps {
            d.ctrl_mut().copy_from_slice(&noise[s * nu..(s + 1) * nu]);
            d.step()?;
        }
        ours.push(a.steps as f64 / t.elapsed().as_secs_f64());
        if let Some(dir) = &linked.avx_dir {
            avx.push(testspeed(
                &a.testspeed,
                path,
                a.steps,
                a.ctrlnoise,
                Some(dir),
            )?);
        }
        debian.push(testspeed(&a.testspeed, path, a.steps, a.ctrlnoise, None)?);
        let (v, rate, rollout) = official(&python, path, a.steps, a.ctrlnoise)?;
        version = v;
        off.push(rate);
        off_rollout.push(rollout);
    }
    let rates = Rates {
        ours,
        avx,
        debian,
        official: off,
        official_rollout: off_rollout,
        official_version: version,
    };
    rates.print(linked);
    Ok(())
}

/// Steps/s of each side of [`physics`], one per rollout.
struct Rates {
    ours: Vec<f64>,
    /// testspeed on rmi's AVX build of 2.2.2 (empty when there is none).
    avx: Vec<f64>,
    debian: Vec<f64>,
    official: Vec<f64>,
    official_rollout: Vec<f64>,
    official_version: String,
}

impl Rates {
    /// One row per side (median and all rollouts), then the ratios that hold for the
    /// linked library.
    fn print(&self, linked: &Linked) {
        let row = |name: &str, v: &[f64], what: &str| {
            let all: Vec<f64> = v.iter().map(|x| x.round()).collect();
            println!(
                "  {name:<17} median {:>9.0} steps/s  (all: {all:?}{what})",
                median(v.to_vec())
            );
        };
        let (o, deb) = (median(self.ours.clone()), median(self.debian.clone()));
        row(&format!("rust api {}", linked.version), &self.ours, "");
        let same = |yes: bool| if yes { "; the same library" } else { "" };
        if !self.avx.is_empty() {
            row("testspeed avx", &self.avx, same(linked.avx));
        }
        row(
            "testspeed debian",
            &self.debian,
            same(linked.testspeed_is_same() && !linked.avx),
        );
        row(
            &format!("official {}", self.official_version),
            &self.official,
            "; PyPI mujoco, Python loop",
        );
        row(
            "official rollout",
            &self.official_rollout,
            "; mujoco.rollout, its C++ loop on one thread",
        );
        let avx_m = (!self.avx.is_empty()).then(|| median(self.avx.clone()));
        if linked.testspeed_is_same() {
            let same_lib = if linked.avx {
                avx_m.unwrap_or(deb)
            } else {
                deb
            };
            println!(
                "  ratio rust/testspeed = {:.3} (goal >= 0.95)",
                o / same_lib
            );
        }
        if let Some(x) = avx_m {
            println!(
                "  ratio avx/debian = {:.3} (testspeed on each 2.2.2 library)",
                x / deb
            );
            if !linked.testspeed_is_same() {
                println!(
                    "  ratio rust {}/testspeed avx = {:.3} (MuJoCo {} against rmi's AVX build of 2.2.2)",
                    linked.version,
                    o / x,
                    linked.version
                );
            }
        }
        println!(
            "  ratio rust/official = {:.3} (goal >= 1.0)",
            o / median(self.official.clone())
        );
        println!(
            "  ratio rust/official-rollout = {:.3}",
            o / median(self.official_rollout.clone())
        );
    }
}

/// 256x256 RGB + depth frames/s per camera, from the home keyframe.
fn rendering(a: &SimArgs, model: &std::sync::Arc<rmi::sim::Model>) -> Result<()> {
    let mut d = Data::new(model)?;
    d.reset_keyframe(model.keyframe("home")?)?;
    let mut renderer = Renderer::new(model, 256, 256)?;
    println!(
        "rendering: 256x256 RGB + metric depth, {:?}, {} frames x {} repeats",
        renderer.backend(),
        a.frames,
        a.repeats
    );
    for cam in ["front", "top"] {
        let id = model.camera(cam)?;
        let mut frame = renderer.render(&mut d, id)?; // warm-up
        let mut fps = Vec::new();
        for _ in 0..a.repeats {
            let t = Instant::now();
            for _ in 0..a.frames {
                renderer.render_into(&mut d, id, &mut frame)?;
            }
            fps.push(a.frames as f64 / t.elapsed().as_secs_f64());
        }
        println!(
            "  {cam:<5} median {:>7.1} frames/s  (all: {:?})",
            median(fps.clone()),
            fps.iter()
                .map(|x| (x * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    Ok(())
}

fn env(a: EnvArgs) -> Result<()> {
    use rmi::robot::ControlConfig;
    let task = rmi::task::Task::load(&a.task)?;
    println!(
        "environment: task {}, {} expert episodes per control profile, start radius {} m",
        task.id,
        a.episodes.max(1),
        a.start_radius
    );
    let mut walls = Vec::new();
    for (name, control) in [
        ("demonstrator (default)", ControlConfig::default()),
        ("agent", ControlConfig::agent()),
    ] {
        let p = expert_episodes(&task, control, a.start_radius, a.episodes.max(1))?;
        println!(
            "  {name:<24} wall per step median {:.3} s, {:.1} s simulated ({:.0}x real time, incl. rendering the observation); \
             primitives done {}/{}, episodes successful {}/{}, final placement error median {:.1} mm, max {:.1} mm",
            p.wall, p.simulated, p.simulated / p.wall, p.done, p.steps, p.successes, p.episodes,
            1e3 * p.error_median, 1e3 * p.error_max
        );
        walls.push(p.wall);
    }
    println!(
        "  agent / demonstrator wall time per step: {:.2} (goal: a primitive in at most 0.1 s)",
        walls[1] / walls[0]
    );

    let dir = std::env::temp_dir().join(format!("rmi-bench-env-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let orders = task.orders();
    let exact = rmi::env::EnvConfig {
        start_radius: Some(0.0),
        ..rmi::env::EnvConfig::default()
    };
    let mut cell = rmi::env::Workcell::new(task.clone(), exact)?;
    let cfg = rmi::demo::RecordConfig::default();
    let mut fps = Vec::new();
    for (k, order) in orders.iter().enumerate().take(3) {
        let t = Instant::now();
        let meta =
            rmi::demo::record_demo(&mut cell, order, 0, &cfg, &dir.join(format!("demo_{k:03}")))?;
        fps.push(meta.num_frames as f64 / t.elapsed().as_secs_f64());
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "  recording            median {:.1} frames/s (front + top PNG, poses; simulation included; {} demos)",
        median(fps.clone()),
        fps.len()
    );
    Ok(())
}
