//! Demonstration datasets on disk: the recorder (an observer of the control loop), the writer (atomic per demo) and the validating reader.
//!
//! Layout of a dataset folder:
//! ```text
//! DIR/recording.json            the recording's settings (RecordingManifest)
//! DIR/demo_000/meta.json        task, seed, order, frame rate, cameras, outcomes (DemoMeta)
//! DIR/demo_000/front/000000.png front camera frames, RGB
//! DIR/demo_000/top/000000.png   top-down camera frames, RGB
//! DIR/demo_000/poses.npy        (T, blocks, 7) f64: x y z qw qx qy qz of every block
//! DIR/demo_000/robot.npy        (T, 9) f64: joint1..7 and the two finger joints
//! DIR/demo_000/time.npy         (T,) f64: simulation time of each frame
//! ```
//! Each demonstration is written under `demo_NNN.part` and renamed when complete, so an
//! interrupted recording leaves no half demonstration (a stale `.part` is ignored by the
//! reader and replaced by the next recording).
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2, Array3};
use ndarray_npy::write_npy;
use serde::{Deserialize, Serialize};

use super::error::{DatasetError, Result};
pub use super::expert::RestPose;
use super::expert::{run_order_resting, SubgoalResult};
use super::session::{SessionDraw, MAX_CAMERA_JITTER, MAX_CAMERA_TILT, MAX_LIGHT_JITTER};
use crate::env::{Outcome, Workcell};
use crate::io_error::IoError;
use crate::render::CameraModel;
use crate::robot::Observer;
use crate::sim::Data;
use crate::task::TaskSpec;

/// Format tag and version of `meta.json`. Version 2 adds the take's variation (per-rest
/// lengths, speed factors, hesitations, layout offsets, pixel noise); version 1 files (one
/// fixed rest length, no variation) still load, with those fields at their neutral values.
pub const DEMO_FORMAT: &str = "rmi-demo";
pub const DEMO_VERSION: u32 = 2;
/// The oldest `meta.json` version this rmi reads.
pub const DEMO_VERSION_MIN: u32 = 1;

/// Human-like variation of a recording (`rmi demos --take-jitter --rest-frames A..B
/// --speed A..B --hesitation P --pixel-noise SIGMA`, or `--human`). Every draw comes from
/// the take's seed ([`take_seed`]), so a recording is reproducible. [`Variation::none`]
/// (the default) records as rmi always did: one layout, fixed rests, one speed, no
/// pauses, noise-free frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variation {
    /// Each take's blocks are moved from the set's layout by up to this much in x and in y
    /// (uniform, metres; at most [`MAX_TAKE_JITTER`]).
    pub take_jitter: f64,
    /// Each rest lasts a uniform draw from this range of frames (inclusive); `None`:
    /// [`RecordConfig::rest_frames`] for every rest.
    pub rest_frames: Option<(usize, usize)>,
    /// Each primitive's motion-speed factor is a uniform draw from this range
    /// ([`crate::robot::SPEED_FACTOR_RANGE`] bounds it).
    pub speed: (f64, f64),
    /// Probability per primitive of a hesitation: a pause between two of its motions, of
    /// [`HESITATION_FRACTION`] of the shortest rest.
    pub hesitation: f64,
    /// Standard deviation of the Gaussian noise added to every recorded pixel (0-255
    /// levels, independently per channel; clamped to 0..255).
    pub pixel_noise: f64,
    /// Each take's front camera is moved by a uniform draw of up to this much on each axis
    /// (metres; at most [`MAX_CAMERA_JITTER`]).
    #[serde(default)]
    pub camera_jitter: f64,
    /// Each take's front camera is turned by up to this many degrees about a random axis
    /// (at most [`MAX_CAMERA_TILT`]).
    #[serde(default)]
    pub camera_tilt: f64,
    /// Each take scales every light's diffuse intensity by `1 ± light_jitter` and turns the
    /// lights' direction by up to `light_jitter *` [`crate::demo::LIGHT_TURN_PER_JITTER`] degrees (at most
    /// [`MAX_LIGHT_JITTER`]).
    #[serde(default)]
    pub light_jitter: f64,
    /// Where the arm rests after each placement.
    #[serde(default)]
    pub rest_pose: RestPose,
}

/// Largest `--take-jitter` (m): blocks start 14 cm apart, so with the 2 cm of `--jitter`
/// they cannot touch.
pub const MAX_TAKE_JITTER: f64 = 0.03;
/// A hesitation lasts a uniform draw from this range of fractions of the shortest rest
/// (at least one frame), well below the shortest rest.
pub const HESITATION_FRACTION: (f64, f64) = (0.2, 0.4);
/// Largest `--pixel-noise` sigma (levels).
pub const MAX_PIXEL_NOISE: f64 = 64.0;

impl Default for Variation {
    fn default() -> Self {
        Variation::none()
    }
}

impl Variation {
    /// No variation: every take identical up to the set's layout.
    pub fn none() -> Self {
        Variation {
            take_jitter: 0.0,
            rest_frames: None,
            speed: (1.0, 1.0),
            hesitation: 0.0,
            pixel_noise: 0.0,
            camera_jitter: 0.0,
            camera_tilt: 0.0,
            light_jitter: 0.0,
            rest_pose: RestPose::Home,
        }
    }

    /// `--human`: a person re-laying blocks within 1 cm, resting 1.5-4.5 s at
    /// 10 frames/s, moving 30 % slower to 30 % faster, hesitating in 30 % of the motions,
    /// behind a camera with sensor noise of sigma 2 levels.
    pub fn human() -> Self {
        Variation {
            take_jitter: 0.01,
            rest_frames: Some((15, 45)),
            speed: (0.7, 1.3),
            hesitation: 0.3,
            pixel_noise: 2.0,
            ..Variation::none()
        }
    }

    /// `--sessions`: `--human`, with each take recorded in a session of its own: the front
    /// camera moved by up to 5 mm and turned by up to 0.5 degrees, the lights 20 % brighter
    /// or dimmer, and the arm resting above each block it placed.
    pub fn sessions() -> Self {
        Variation {
            camera_jitter: 0.005,
            camera_tilt: 0.5,
            light_jitter: 0.2,
            rest_pose: RestPose::Above,
            ..Variation::human()
        }
    }

    /// Whether any variation is on.
    pub fn is_none(&self) -> bool {
        self == &Variation::none()
    }

    /// Checks every setting; the message names the `rmi demos` flag and what to give.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(DatasetError::InvalidSetting(m));
        if !(self.take_jitter.is_finite() && (0.0..=MAX_TAKE_JITTER).contains(&self.take_jitter)) {
            return bad(format!(
                "--take-jitter {}: give a distance in metres in 0..={MAX_TAKE_JITTER}",
                self.take_jitter
            ));
        }
        if let Some((a, b)) = self.rest_frames {
            if a == 0 || a > b {
                return bad(format!(
                    "--rest-frames {a}..{b}: give a range A..B of frames with 1 <= A <= B, e.g. 15..45"
                ));
            }
        }
        let (lo, hi) = crate::robot::SPEED_FACTOR_RANGE;
        let (a, b) = self.speed;
        if !(a.is_finite() && b.is_finite() && lo <= a && a <= b && b <= hi) {
            return bad(format!(
                "--speed {a}..{b}: give a range A..B of speed factors with {lo} <= A <= B <= {hi} (1 is the expert's nominal speed; the upper bound keeps the joints below the Panda's speed limit)"
            ));
        }
        if !(self.hesitation.is_finite() && (0.0..=1.0).contains(&self.hesitation)) {
            return bad(format!(
                "--hesitation {}: give a probability per primitive in 0..=1",
                self.hesitation
            ));
        }
        if !(self.pixel_noise.is_finite() && (0.0..=MAX_PIXEL_NOISE).contains(&self.pixel_noise)) {
            return bad(format!(
                "--pixel-noise {}: give a standard deviation in pixel levels in 0..={MAX_PIXEL_NOISE}",
                self.pixel_noise
            ));
        }
        for (flag, v, max, what) in [
            (
                "--camera-jitter",
                self.camera_jitter,
                MAX_CAMERA_JITTER,
                "a distance in metres",
            ),
            (
                "--camera-tilt",
                self.camera_tilt,
                MAX_CAMERA_TILT,
                "an angle in degrees",
            ),
            (
                "--light-jitter",
                self.light_jitter,
                MAX_LIGHT_JITTER,
                "a fraction of the intensity",
            ),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return bad(format!("{flag} {v}: give {what} in 0..={max}"));
            }
        }
        Ok(())
    }
}

/// The seed of take `take` of a set recorded with `seed`: every per-take draw comes from it.
pub fn take_seed(seed: u64, take: usize) -> u64 {
    // SplitMix64 of the pair: neighbouring seeds and takes give unrelated streams.
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((take as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hesitation of one primitive: a pause of `frames` frames before its motion `before_motion`
/// (0: the approach above the block, ..., 6: the way home).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hesitation {
    pub before_motion: usize,
    pub frames: usize,
}

/// Motions of the pick-and-place primitive: approach, descend, lift, carry, lower,
/// retreat, home. A hesitation comes before one of motions 1..=6 (before motion 0 it
/// would only lengthen the rest).
const PRIMITIVE_MOTIONS: usize = 7;

/// Settings of a recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordConfig {
    /// Frames per second of simulated time.
    pub frame_rate: f64,
    /// Frames of rest at the start and after each reached sub-goal.
    pub rest_frames: usize,
}

impl RecordConfig {
    /// Checks the settings; the message names the `rmi demos` flag and what to give.
    pub fn validate(&self) -> Result<()> {
        if !(self.frame_rate > 0.0 && self.frame_rate <= 100.0) {
            return Err(DatasetError::InvalidSetting(format!(
                "--fps {}: the frame rate is out of range, use (0, 100] frames/s",
                self.frame_rate
            )));
        }
        if self.rest_frames == 0 {
            return Err(DatasetError::InvalidSetting(
                "--rest-frames 0: a rest needs at least one frame".into(),
            ));
        }
        Ok(())
    }
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            frame_rate: 10.0,
            rest_frames: 30,
        }
    }
}

/// The cameras of a recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cameras {
    pub front: CameraModel,
    pub top: CameraModel,
}

/// `meta.json` of one demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoMeta {
    pub format: String,
    pub version: u32,
    /// Task id (`place3`) and the full task it was recorded from.
    pub task: String,
    pub task_spec: TaskSpec,
    pub seed: u64,
    /// Radius of the start distribution the layout was drawn from (metres).
    #[serde(alias = "jitter")]
    pub start_radius: f64,
    /// Sub-goal order: block indices and names.
    pub order: Vec<usize>,
    pub order_names: Vec<String>,
    pub frame_rate: f64,
    pub num_frames: usize,
    pub image_size: usize,
    /// Frames of the shortest rest (of every rest when the length is fixed; see `rest_lengths`).
    pub rest_frames: usize,
    /// Index of the first frame after each reached sub-goal (start of its rest).
    pub subgoal_frames: Vec<usize>,
    pub cameras: Cameras,
    pub results: Vec<SubgoalResult>,
    /// Whether every block ended within the task's tolerance of its goal.
    pub success: bool,
    /// Index of this take in its set and the seed of its draws ([`take_seed`]).
    #[serde(default)]
    pub take: usize,
    #[serde(default)]
    pub take_seed: u64,
    /// The variation settings the take was recorded with.
    #[serde(default)]
    pub variation: Variation,
    /// Frames of each rest: the opening rest, then the rest after each reached sub-goal
    /// (empty in version 1 files: every rest has `rest_frames`; see [`DemoMeta::rest_length`]).
    #[serde(default)]
    pub rest_lengths: Vec<usize>,
    /// The take's layout offset of each block from the set's layout (x, y metres).
    #[serde(default)]
    pub take_offsets: Vec<[f64; 2]>,
    /// Motion-speed factor of each executed primitive.
    #[serde(default)]
    pub speed_factors: Vec<f64>,
    /// Hesitation of each executed primitive, if any.
    #[serde(default)]
    pub hesitations: Vec<Option<Hesitation>>,
    /// The take's session: how its front camera was moved and its lights changed (zero
    /// when the variation has none). `cameras` keeps the scene's camera.
    #[serde(default)]
    pub session: SessionDraw,
}

impl DemoMeta {
    /// Frames of rest `k` (0: the opening rest, `k`: the rest after sub-goal `k`).
    pub fn rest_length(&self, k: usize) -> usize {
        self.rest_lengths
            .get(k)
            .copied()
            .unwrap_or(self.rest_frames)
    }
}

/// Records the simulation state at a fixed frame rate of simulated time.
struct Recorder {
    period: f64,
    next: f64,
    qpos: Vec<Vec<f64>>,
    time: Vec<f64>,
}

impl Observer for Recorder {
    fn on_tick(&mut self, data: &Data) -> crate::robot::Result<()> {
        if data.time() + 1e-9 >= self.next {
            self.qpos.push(data.qpos().to_vec());
            self.time.push(data.time());
            self.next += self.period;
        }
        Ok(())
    }
}

fn io(what: String) -> impl FnOnce(std::io::Error) -> IoError {
    move |e| IoError::new(what, e)
}

/// Records one demonstration of `order` from the episode `seed` into `dir` (which must
/// not exist yet), atomically, with no variation.
pub fn record_demo(
    cell: &mut Workcell,
    order: &[usize],
    seed: u64,
    cfg: &RecordConfig,
    dir: &Path,
) -> Result<DemoMeta> {
    record_take(cell, order, seed, 0, cfg, &Variation::none(), dir)
}

/// Gaussian pixel noise of one take, drawn in frame order from the take's stream.
struct PixelNoise {
    sigma: f64,
    rng: rand_chacha::ChaCha8Rng,
}

impl PixelNoise {
    fn apply(&mut self, img: &mut image::RgbImage) {
        use rand::Rng;
        if self.sigma <= 0.0 {
            return;
        }
        // rand_distr's ziggurat sampler: one standard normal per channel value, without the
        // logarithm and the sine and cosine of Box-Muller (which took 45 % of a --human
        // recording's time).
        let sigma = self.sigma as f32;
        let buf: &mut [u8] = img.as_mut();
        for v in buf.iter_mut() {
            let z: f32 = self.rng.sample(rand_distr::StandardNormal);
            // Rounds half up, as `round` does for the non-negative values left after the clamp.
            *v = ((*v as f32 + sigma * z).clamp(0.0, 255.0) + 0.5) as u8;
        }
    }
}

/// Records take `take` of a set recorded with `seed` (the set's layout) into `dir`, with
/// `variation` drawn from [`take_seed`]`(seed, take)`: the take's own layout offsets, rest
/// lengths, a speed factor and maybe a hesitation per primitive, pixel noise. With
/// [`Variation::none`] every take is the same recording as [`record_demo`]'s.
pub fn record_take(
    cell: &mut Workcell,
    order: &[usize],
    seed: u64,
    take: usize,
    cfg: &RecordConfig,
    variation: &Variation,
    dir: &Path,
) -> Result<DemoMeta> {
    variation.validate()?;
    cfg.validate()?;
    if dir.exists() {
        return Err(DatasetError::Exists {
            path: dir.to_path_buf(),
        });
    }
    let tseed = take_seed(seed, take);
    let mut draws = TakeDraws::new(tseed, variation);
    let take_offsets = draws.layout(cell.task.num_blocks(), variation.take_jitter);
    cell.reset_layout(seed, cell.start_radius(), &take_offsets)?;
    let period = 1.0 / cfg.frame_rate;
    let mut rec = Recorder {
        period,
        next: cell.data.time(),
        qpos: Vec::new(),
        time: Vec::new(),
    };
    let performed = perform(cell, order, cfg, variation, &mut draws, &mut rec)?;
    let success = cell.task.success(&cell.positions());
    let session = SessionDraw::draw(
        &mut draws.session,
        variation.camera_jitter,
        variation.camera_tilt,
        variation.light_jitter,
        SessionDraw::scene_lights(&cell.model),
    );

    // Everything goes into `<dir>.part` first and is published as `dir` when complete.
    let part = dir.with_extension("part");
    if part.exists() {
        std::fs::remove_dir_all(&part).map_err(io(format!("removing stale {}", part.display())))?;
    }
    let (poses, robot) = render_states(cell, &rec.qpos, &mut draws.noise, &session, &part)?;
    write_arrays(&part, &poses, &robot, &rec.time)?;
    let meta = DemoMeta {
        format: DEMO_FORMAT.into(),
        version: DEMO_VERSION,
        task: cell.task.id.clone(),
        task_spec: cell.task.spec.clone(),
        seed,
        start_radius: cell.start_radius(),
        order: order.to_vec(),
        order_names: order
            .iter()
            .map(|&i| cell.task.spec.blocks[i].name.clone())
            .collect(),
        frame_rate: cfg.frame_rate,
        num_frames: rec.qpos.len(),
        image_size: cell.cfg.size,
        rest_frames: performed
            .rest_lengths
            .iter()
            .copied()
            .min()
            .unwrap_or(cfg.rest_frames),
        subgoal_frames: performed.subgoal_frames,
        cameras: Cameras {
            front: cell.front_camera(),
            top: cell.top_camera(),
        },
        results: performed.results,
        success,
        take,
        take_seed: tseed,
        variation: variation.clone(),
        rest_lengths: performed.rest_lengths,
        take_offsets,
        speed_factors: performed.speed_factors,
        hesitations: performed.hesitations,
        session,
    };
    let text = serde_json::to_string_pretty(&meta)
        .map_err(|e| IoError::new("serialising meta.json", std::io::Error::other(e)))?;
    std::fs::write(part.join("meta.json"), text)
        .map_err(io(format!("writing {}", part.join("meta.json").display())))?;
    // Fsynced before the rename: a complete demonstration survives a crash of the machine too.
    crate::atomic::publish_dir(&part, dir)?;
    Ok(meta)
}

/// The random draws of one take, each variation from its own stream, so turning one
/// variation on does not change another's draws.
struct TakeDraws {
    layout: rand_chacha::ChaCha8Rng,
    rest: rand_chacha::ChaCha8Rng,
    speed: rand_chacha::ChaCha8Rng,
    pause: rand_chacha::ChaCha8Rng,
    noise: PixelNoise,
    session: rand_chacha::ChaCha8Rng,
}

impl TakeDraws {
    fn new(take_seed: u64, variation: &Variation) -> Self {
        use rand::SeedableRng;
        let stream = |k: u64| {
            rand_chacha::ChaCha8Rng::seed_from_u64(
                take_seed ^ k.wrapping_mul(0xA076_1D64_78BD_642F),
            )
        };
        TakeDraws {
            layout: stream(1),
            rest: stream(2),
            speed: stream(3),
            pause: stream(4),
            noise: PixelNoise {
                sigma: variation.pixel_noise,
                rng: stream(5),
            },
            session: stream(6),
        }
    }

    /// Each block's offset from the set's layout, up to `jitter` metres in x and y.
    fn layout(&mut self, blocks: usize, jitter: f64) -> Vec<[f64; 2]> {
        use rand::Rng;
        (0..blocks)
            .map(|_| {
                if jitter > 0.0 {
                    [
                        self.layout.random_range(-jitter..=jitter),
                        self.layout.random_range(-jitter..=jitter),
                    ]
                } else {
                    [0.0, 0.0]
                }
            })
            .collect()
    }

    /// A rest's length in frames, from `lo..=hi`.
    fn rest(&mut self, (lo, hi): (usize, usize)) -> usize {
        use rand::Rng;
        if lo == hi {
            lo
        } else {
            self.rest.random_range(lo..=hi)
        }
    }

    /// A primitive's speed factor, from `a..=b`.
    fn speed(&mut self, (a, b): (f64, f64)) -> f64 {
        use rand::Rng;
        if a == b {
            a
        } else {
            self.speed.random_range(a..=b)
        }
    }

    /// Whether a primitive hesitates (probability `p`), before which of its motions and for
    /// how many frames (a fraction of the shortest rest, `rest_lo`).
    fn hesitation(&mut self, p: f64, rest_lo: usize) -> Option<Hesitation> {
        use rand::Rng;
        (p > 0.0 && self.pause.random_bool(p)).then(|| {
            let (f0, f1) = HESITATION_FRACTION;
            let frames = (self.pause.random_range(f0..=f1) * rest_lo as f64)
                .round()
                .max(1.0);
            Hesitation {
                before_motion: self.pause.random_range(1..PRIMITIVE_MOTIONS),
                frames: frames as usize,
            }
        })
    }
}

/// What a take did: its rests, sub-goal frames, primitive outcomes, speeds and hesitations.
struct Performed {
    rest_lengths: Vec<usize>,
    subgoal_frames: Vec<usize>,
    results: Vec<SubgoalResult>,
    speed_factors: Vec<f64>,
    hesitations: Vec<Option<Hesitation>>,
}

/// The expert performs `order` on the workcell: a first rest, then each sub-goal's
/// primitive (at its drawn speed, with its hesitation) and a rest, stopping at the first
/// primitive that fails. `rec` keeps the state of every frame.
fn perform(
    cell: &mut Workcell,
    order: &[usize],
    cfg: &RecordConfig,
    variation: &Variation,
    draws: &mut TakeDraws,
    rec: &mut Recorder,
) -> Result<Performed> {
    let rests = variation
        .rest_frames
        .unwrap_or((cfg.rest_frames, cfg.rest_frames));
    let period = rec.period;
    let mut done = Performed {
        rest_lengths: vec![draws.rest(rests)],
        subgoal_frames: Vec::new(),
        results: Vec::new(),
        speed_factors: Vec::new(),
        hesitations: Vec::new(),
    };
    cell.panda
        .hold(&mut cell.data, done.rest_lengths[0] as f64 * period, rec)?;
    for &block in order {
        let factor = draws.speed(variation.speed);
        cell.panda.set_speed_factor(factor)?;
        let hesitation = draws.hesitation(variation.hesitation, rests.0);
        match hesitation {
            Some(h) => cell
                .panda
                .plan_pause(h.before_motion, h.frames as f64 * period),
            None => cell.panda.clear_pause(),
        }
        done.speed_factors.push(factor);
        done.hesitations.push(hesitation);
        let rest = draws.rest(rests);
        let r = run_order_resting(
            cell,
            &[block],
            rest as f64 * period,
            variation.rest_pose,
            rec,
        )?;
        cell.panda.clear_pause();
        cell.panda.set_speed_factor(1.0)?;
        let ok = r.iter().all(|x| x.outcome == Outcome::Done);
        done.results.extend(r);
        if !ok {
            break;
        }
        // The rest just recorded started `rest` frames before the end.
        done.rest_lengths.push(rest);
        done.subgoal_frames
            .push(rec.qpos.len().saturating_sub(rest));
    }
    Ok(done)
}

/// Renders every recorded state from a scratch copy of the simulation (positions are
/// recomputed exactly) into `part/front` and `part/top` (camera noise added); returns
/// the blocks' poses (frames, blocks, 7) and the robot's joints (frames, 9).
fn render_states(
    cell: &mut Workcell,
    states: &[Vec<f64>],
    noise: &mut PixelNoise,
    session: &SessionDraw,
    part: &Path,
) -> Result<(Array3<f64>, Array2<f64>)> {
    session.apply_lights(&mut cell.renderer)?;
    let out = render_session(cell, states, noise, session, part);
    // The workcell renders with the model's lights again, whatever happened.
    cell.renderer.set_light_gains(&[])?;
    out
}

/// [`render_states`] with the session's lights set.
fn render_session(
    cell: &mut Workcell,
    states: &[Vec<f64>],
    noise: &mut PixelNoise,
    session: &SessionDraw,
    part: &Path,
) -> Result<(Array3<f64>, Array2<f64>)> {
    for sub in ["front", "top"] {
        std::fs::create_dir_all(part.join(sub))
            .map_err(io(format!("creating {}", part.join(sub).display())))?;
    }
    let n = cell.task.num_blocks();
    let mut scratch = Data::new(&cell.model)?;
    let t = states.len();
    let mut poses = Array3::<f64>::zeros((t, n, 7));
    let mut robot = Array2::<f64>::zeros((t, 9));
    let joint_adr: Vec<usize> = (1..=7)
        .map(|k| format!("joint{k}"))
        .chain(["finger_joint1".to_string(), "finger_joint2".to_string()])
        .map(|name| {
            cell.model
                .joint(&name)
                .map(|j| cell.model.joint_qpos_adr(j))
        })
        .collect::<std::result::Result<_, _>>()?;
    let blocks: Vec<_> = (0..n)
        .map(|i| cell.model.body(&format!("block{i}")))
        .collect::<std::result::Result<_, _>>()?;
    for (f, q) in states.iter().enumerate() {
        scratch.qpos_mut().copy_from_slice(q);
        scratch.forward()?;
        session.apply_pose(&mut scratch, cell.front);
        for (cam, sub) in [(cell.front, "front"), (cell.top, "top")] {
            let frame = cell.renderer.render(&mut scratch, cam)?;
            let path = part.join(sub).join(format!("{f:06}.png"));
            let mut img = frame.to_image();
            noise.apply(&mut img);
            crate::frame_io::write_png(&path, &img).map_err(|e| {
                IoError::new(
                    format!("writing {}", path.display()),
                    std::io::Error::other(e.reason),
                )
            })?;
        }
        for (i, &b) in blocks.iter().enumerate() {
            let p = scratch.body_pos(b);
            let r = scratch.body_quat(b);
            for (k, v) in [p.x, p.y, p.z, r.w, r.i, r.j, r.k].into_iter().enumerate() {
                poses[(f, i, k)] = v;
            }
        }
        for (k, &a) in joint_adr.iter().enumerate() {
            robot[(f, k)] = q[a];
        }
    }
    Ok((poses, robot))
}

/// `poses.npy`, `robot.npy` and `time.npy` of a take.
fn write_arrays(part: &Path, poses: &Array3<f64>, robot: &Array2<f64>, time: &[f64]) -> Result<()> {
    let npy_err = |p: PathBuf| {
        move |e: ndarray_npy::WriteNpyError| {
            IoError::new(format!("writing {}", p.display()), std::io::Error::other(e))
        }
    };
    write_npy(part.join("poses.npy"), poses).map_err(npy_err(part.join("poses.npy")))?;
    write_npy(part.join("robot.npy"), robot).map_err(npy_err(part.join("robot.npy")))?;
    write_npy(part.join("time.npy"), &Array1::from(time.to_vec()))
        .map_err(npy_err(part.join("time.npy")))?;
    Ok(())
}

/// Format tag and version of `recording.json`.
pub const RECORDING_FORMAT: &str = "rmi-recording";
pub const RECORDING_VERSION: u32 = 1;

/// The settings of a whole recording (`DIR/recording.json`), written before its first take.
/// Every take is a function of these settings and its index, so a rerun of the same
/// `rmi demos` command on an interrupted recording keeps its complete takes and records
/// only the missing ones ([`Recording::open`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingManifest {
    pub format: String,
    pub version: u32,
    pub task: String,
    pub task_spec: TaskSpec,
    pub seed: u64,
    /// Radius of the start distribution the layout was drawn from (metres).
    #[serde(alias = "jitter")]
    pub start_radius: f64,
    pub per_order: usize,
    /// The sub-goal order of each take, in take order.
    pub orders: Vec<Vec<usize>>,
    pub frame_rate: f64,
    pub rest_frames: usize,
    pub variation: Variation,
}

impl RecordingManifest {
    /// The differences of `other` from `self`, by setting name (empty: the same recording).
    fn differences(&self, other: &RecordingManifest) -> Vec<String> {
        fn cmp<T: PartialEq + std::fmt::Debug>(out: &mut Vec<String>, name: &str, a: &T, b: &T) {
            if a != b {
                out.push(format!("{name} {a:?} (this command: {b:?})"));
            }
        }
        let mut out = Vec::new();
        cmp(&mut out, "task", &self.task, &other.task);
        cmp(&mut out, "--seed", &self.seed, &other.seed);
        cmp(
            &mut out,
            "--start-radius",
            &self.start_radius,
            &other.start_radius,
        );
        cmp(&mut out, "--per-order", &self.per_order, &other.per_order);
        cmp(&mut out, "--fps", &self.frame_rate, &other.frame_rate);
        cmp(
            &mut out,
            "--rest-frames",
            &self.rest_frames,
            &other.rest_frames,
        );
        cmp(&mut out, "the variation", &self.variation, &other.variation);
        if self.task == other.task && self.task_spec != other.task_spec {
            out.push("the task's definition (its file changed since)".into());
        }
        if out.is_empty() && self.orders != other.orders {
            out.push("the sub-goal orders".into());
        }
        out
    }
}

/// A recording in progress in a dataset folder: which of its takes are complete.
#[derive(Debug)]
pub struct Recording {
    pub dir: PathBuf,
    pub manifest: RecordingManifest,
    /// Whether take `k` (`demo_k`) is recorded already (and valid).
    pub complete: Vec<bool>,
}

impl Recording {
    /// Starts the recording `manifest` in `dir`, or resumes it: a folder holding the same
    /// recording (its `recording.json` equal to `manifest`) keeps each complete, valid take;
    /// a folder with another recording, or with demonstrations but no `recording.json`, is
    /// refused with what differs, so nothing recorded is ever overwritten.
    pub fn open(dir: &Path, manifest: RecordingManifest) -> Result<Recording> {
        let mpath = dir.join("recording.json");
        let takes = manifest.orders.len();
        if mpath.exists() {
            let text = std::fs::read_to_string(&mpath)
                .map_err(|e| IoError::new(format!("reading {}", mpath.display()), e))?;
            let old: RecordingManifest = serde_json::from_str(&text).map_err(|e| {
                corrupt(
                    &mpath,
                    format!("not an rmi recording manifest ({e}); pass another --out"),
                )
            })?;
            let diff = old.differences(&manifest);
            if !diff.is_empty() {
                return Err(DatasetError::OtherRecording {
                    path: dir.to_path_buf(),
                    differences: diff.join(", "),
                });
            }
            let mut complete = vec![false; takes];
            for (k, done) in complete.iter_mut().enumerate() {
                let d = dir.join(format!("demo_{k:03}"));
                if !d.exists() {
                    continue;
                }
                let demo = Demo::open(&d).map_err(|e| {
                    corrupt(
                        &d,
                        format!("a recorded take that does not read back ({e}); delete this folder and rerun to record it again"),
                    )
                })?;
                if demo.meta.take != k
                    || demo.meta.seed != manifest.seed
                    || demo.meta.order != manifest.orders[k]
                {
                    return Err(corrupt(
                        &d.join("meta.json"),
                        format!("take {} of seed {} (order {:?}), where this recording has take {k} of seed {} (order {:?}); delete this folder and rerun", demo.meta.take, demo.meta.seed, demo.meta.order, manifest.seed, manifest.orders[k]),
                    ));
                }
                *done = true;
            }
            return Ok(Recording {
                dir: dir.to_path_buf(),
                manifest,
                complete,
            });
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| IoError::new(format!("creating {}", dir.display()), e))?;
        let entries = std::fs::read_dir(dir)
            .map_err(|e| IoError::new(format!("listing {}", dir.display()), e))?;
        for e in entries {
            let e = e.map_err(|e| IoError::new(format!("listing {}", dir.display()), e))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("demo_") && !name.ends_with(".part") {
                return Err(DatasetError::Exists { path: e.path() });
            }
        }
        let text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| IoError::new("serialising recording.json", std::io::Error::other(e)))?;
        crate::atomic::write_file(&mpath, text.as_bytes())?;
        Ok(Recording {
            dir: dir.to_path_buf(),
            complete: vec![false; takes],
            manifest,
        })
    }

    /// The folder of take `k`.
    pub fn take_dir(&self, k: usize) -> PathBuf {
        self.dir.join(format!("demo_{k:03}"))
    }
}

fn corrupt(path: &Path, problem: impl Into<String>) -> DatasetError {
    DatasetError::Corrupt {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

/// One validated demonstration on disk.
#[derive(Debug, Clone)]
pub struct Demo {
    pub dir: PathBuf,
    pub meta: DemoMeta,
    /// (T, blocks, 7) block poses.
    pub poses: Array3<f64>,
    /// (T, 9) robot joints.
    pub robot: Array2<f64>,
    /// (T,) times.
    pub time: Array1<f64>,
}

impl Demo {
    /// Opens and validates one demonstration folder: meta.json, the arrays' shapes and
    /// every frame file's presence.
    pub fn open(dir: &Path) -> Result<Demo> {
        let mp = dir.join("meta.json");
        let text =
            std::fs::read_to_string(&mp).map_err(|e| corrupt(&mp, format!("cannot read: {e}")))?;
        let meta: DemoMeta =
            serde_json::from_str(&text).map_err(|e| corrupt(&mp, format!("invalid JSON: {e}")))?;
        if meta.format != DEMO_FORMAT || !(DEMO_VERSION_MIN..=DEMO_VERSION).contains(&meta.version)
        {
            return Err(corrupt(
                &mp,
                format!(
                    "format {:?} version {} (this rmi reads {DEMO_FORMAT} versions {DEMO_VERSION_MIN} to {DEMO_VERSION})",
                    meta.format, meta.version
                ),
            ));
        }
        let t = meta.num_frames;
        let n = meta.task_spec.blocks.len();
        let load3 = |name: &str| -> Result<Array3<f64>> {
            let p = dir.join(name);
            read_npy_f64(&p).map_err(|e| corrupt(&p, e))
        };
        let poses = load3("poses.npy")?;
        if poses.dim() != (t, n, 7) {
            return Err(corrupt(
                &dir.join("poses.npy"),
                format!("shape {:?}, expected ({t}, {n}, 7)", poses.shape()),
            ));
        }
        let rp = dir.join("robot.npy");
        let robot: Array2<f64> = read_npy_f64(&rp).map_err(|e| corrupt(&rp, e))?;
        if robot.dim() != (t, 9) {
            return Err(corrupt(
                &rp,
                format!("shape {:?}, expected ({t}, 9)", robot.shape()),
            ));
        }
        let tp = dir.join("time.npy");
        let time: Array1<f64> = read_npy_f64(&tp).map_err(|e| corrupt(&tp, e))?;
        if time.len() != t {
            return Err(corrupt(
                &tp,
                format!("{} entries, expected {t}", time.len()),
            ));
        }
        for sub in ["front", "top"] {
            for f in 0..t {
                let p = dir.join(sub).join(format!("{f:06}.png"));
                if !p.is_file() {
                    return Err(corrupt(
                        &p,
                        format!("missing frame ({t} frames expected from meta.json)"),
                    ));
                }
            }
        }
        Ok(Demo {
            dir: dir.to_path_buf(),
            meta,
            poses,
            robot,
            time,
        })
    }

    /// Decodes frame `f` of camera `front` or `top` as (H, W, 3) RGB.
    pub fn frame(&self, camera: &str, f: usize) -> Result<Array3<u8>> {
        let p = self.dir.join(camera).join(format!("{f:06}.png"));
        let img = crate::frame_io::read_rgb(&p).map_err(|e| corrupt(&p, e.reason))?;
        let (h, w, _) = img.dim();
        let s = self.meta.image_size;
        if (w, h) != (s, s) {
            return Err(corrupt(
                &p,
                format!("{w}x{h} pixels, meta.json says {s}x{s}"),
            ));
        }
        Ok(img)
    }

    /// All frames of one camera.
    pub fn frames(&self, camera: &str) -> Result<Vec<Array3<u8>>> {
        (0..self.meta.num_frames)
            .map(|f| self.frame(camera, f))
            .collect()
    }

    /// Block positions at frame `f`.
    pub fn positions(&self, f: usize) -> Vec<nalgebra::Vector3<f64>> {
        (0..self.poses.dim().1)
            .map(|i| {
                nalgebra::Vector3::new(
                    self.poses[(f, i, 0)],
                    self.poses[(f, i, 1)],
                    self.poses[(f, i, 2)],
                )
            })
            .collect()
    }
}

/// A folder of demonstrations of one task.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub dir: PathBuf,
    pub demos: Vec<Demo>,
}

impl Dataset {
    /// Opens and validates every `demo_NNN` folder (sorted); stale `.part` folders of an
    /// interrupted recording are skipped with a warning.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        let dir = dir.as_ref();
        let entries = std::fs::read_dir(dir)
            .map_err(|e| corrupt(dir, format!("cannot list the dataset folder: {e}")))?;
        let mut paths: Vec<PathBuf> = Vec::new();
        for e in entries {
            let e = e.map_err(|e| corrupt(dir, format!("cannot list: {e}")))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("demo_") && name.ends_with(".part") {
                tracing::warn!("skipping the unfinished recording {}", e.path().display());
            } else if name.starts_with("demo_") && e.path().is_dir() {
                paths.push(e.path());
            }
        }
        paths.sort();
        if paths.is_empty() {
            return Err(DatasetError::Empty {
                path: dir.to_path_buf(),
            });
        }
        let demos: Vec<Demo> = paths.iter().map(|p| Demo::open(p)).collect::<Result<_>>()?;
        let task = &demos[0].meta.task_spec;
        for d in &demos[1..] {
            if &d.meta.task_spec != task {
                return Err(corrupt(
                    &d.dir.join("meta.json"),
                    format!(
                        "task {:?} differs from the first demonstration's {:?}",
                        d.meta.task, demos[0].meta.task
                    ),
                ));
            }
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            demos,
        })
    }
}

/// Reads a float64 `.npy` array, first checking that the size its header claims fits in the
/// file: ndarray-npy allocates the claimed size before reading, so a corrupt header claiming
/// 10^12 elements would abort the process on the allocation instead of being an error.
fn read_npy_f64<D: ndarray::Dimension>(
    path: &Path,
) -> std::result::Result<ndarray::Array<f64, D>, String>
where
    ndarray::Array<f64, D>: ndarray_npy::ReadNpyExt,
{
    let bad = |e: String| format!("cannot read as a float64 .npy array: {e}");
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    let claimed = npy_claimed_elements(&bytes).map_err(bad)?;
    let payload = bytes
        .len()
        .saturating_sub(npy_header_len(&bytes).map_err(bad)?);
    if claimed.checked_mul(8).is_none_or(|b| b > payload) {
        return Err(bad(format!(
            "its header claims {claimed} elements, more than the {payload} bytes after it hold"
        )));
    }
    <ndarray::Array<f64, D> as ndarray_npy::ReadNpyExt>::read_npy(std::io::Cursor::new(bytes))
        .map_err(|e| bad(e.to_string()))
}

/// Length of a `.npy` file's preamble and header (format versions 1 to 3).
fn npy_header_len(b: &[u8]) -> std::result::Result<usize, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (no magic string)".into());
    }
    let (len, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (
            u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize,
            12usize,
        ),
        v => return Err(format!("unknown .npy format version {v}")),
    };
    start
        .checked_add(len)
        .filter(|&e| e <= b.len())
        .ok_or_else(|| "the .npy header is truncated".to_string())
}

/// The element count of the shape in a `.npy` header (`'shape': (a, b, ...)`).
fn npy_claimed_elements(b: &[u8]) -> std::result::Result<usize, String> {
    let end = npy_header_len(b)?;
    let preamble = if b[6] == 1 { 10 } else { 12 };
    let header =
        std::str::from_utf8(&b[preamble..end]).map_err(|_| "the .npy header is not text")?;
    let start = header
        .find("'shape':")
        .ok_or("the .npy header has no shape")?;
    let rest = &header[start + "'shape':".len()..];
    let open = rest.find('(').ok_or("the .npy shape is not a tuple")?;
    let close = rest.find(')').ok_or("the .npy shape is not a tuple")?;
    if close < open {
        return Err("the .npy shape is not a tuple".into());
    }
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .try_fold(1usize, |acc, d| {
            let d: usize = d.parse().map_err(|_| format!("bad .npy dimension {d:?}"))?;
            acc.checked_mul(d)
                .ok_or_else(|| "the .npy shape overflows".to_string())
        })
}
