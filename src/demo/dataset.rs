//! Demonstration datasets on disk: the recorder (an observer of the control loop), the writer (atomic per demo) and the validating reader.
//!
//! Layout of a dataset folder:
//! ```text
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
use ndarray_npy::{read_npy, write_npy};
use serde::{Deserialize, Serialize};

use super::expert::{run_order, SubgoalResult};
use crate::env::{Outcome, Workcell};
use crate::render::CameraModel;
use crate::robot::Observer;
use crate::sim::Data;
use crate::task::TaskSpec;
use crate::{Error, Result};

/// Format tag and version of `meta.json`.
pub const DEMO_FORMAT: &str = "rmi-demo";
pub const DEMO_VERSION: u32 = 1;

/// Settings of a recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordConfig {
    /// Frames per second of simulated time.
    pub frame_rate: f64,
    /// Frames of rest at the start and after each reached sub-goal.
    pub rest_frames: usize,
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
    pub jitter: f64,
    /// Sub-goal order: block indices and names.
    pub order: Vec<usize>,
    pub order_names: Vec<String>,
    pub frame_rate: f64,
    pub num_frames: usize,
    pub image_size: usize,
    pub rest_frames: usize,
    /// Index of the first frame after each reached sub-goal (start of its rest).
    pub subgoal_frames: Vec<usize>,
    pub cameras: Cameras,
    pub results: Vec<SubgoalResult>,
    /// Whether every block ended within the task's tolerance of its goal.
    pub success: bool,
}

/// Records the simulation state at a fixed frame rate of simulated time.
struct Recorder {
    period: f64,
    next: f64,
    qpos: Vec<Vec<f64>>,
    time: Vec<f64>,
}

impl Observer for Recorder {
    fn on_tick(&mut self, data: &Data) -> Result<()> {
        if data.time() + 1e-9 >= self.next {
            self.qpos.push(data.qpos().to_vec());
            self.time.push(data.time());
            self.next += self.period;
        }
        Ok(())
    }
}

fn io(what: String) -> impl FnOnce(std::io::Error) -> Error {
    move |e| Error::io(what, e)
}

/// Records one demonstration of `order` from the episode `seed` into `dir` (which must
/// not exist yet), atomically.
pub fn record_demo(
    cell: &mut Workcell,
    order: &[usize],
    seed: u64,
    cfg: &RecordConfig,
    dir: &Path,
) -> Result<DemoMeta> {
    if !(cfg.frame_rate > 0.0 && cfg.frame_rate <= 100.0) {
        return Err(Error::Usage(format!(
            "frame rate {} is out of range: use (0, 100] frames/s",
            cfg.frame_rate
        )));
    }
    if dir.exists() {
        return Err(Error::Usage(format!(
            "{} exists already: refusing to overwrite a recorded demonstration",
            dir.display()
        )));
    }
    cell.reset(seed)?;
    let period = 1.0 / cfg.frame_rate;
    let mut rec = Recorder {
        period,
        next: cell.data.time(),
        qpos: Vec::new(),
        time: Vec::new(),
    };
    let rest = cfg.rest_frames as f64 * period;
    cell.panda.hold(&mut cell.data, rest, &mut rec)?;
    let mut subgoal_frames = Vec::new();
    let mut results = Vec::new();
    for &block in order {
        let r = run_order(cell, &[block], rest, &mut rec)?;
        let ok = r.iter().all(|x| x.outcome == Outcome::Done);
        results.extend(r);
        if !ok {
            break;
        }
        // The rest just recorded started rest_frames frames before the end.
        subgoal_frames.push(rec.qpos.len().saturating_sub(cfg.rest_frames));
    }
    let positions = cell.positions();
    let success = cell.task.success(&positions);

    // Render every recorded state from a scratch copy (positions are recomputed exactly).
    let part = dir.with_extension("part");
    if part.exists() {
        std::fs::remove_dir_all(&part).map_err(io(format!("removing stale {}", part.display())))?;
    }
    for sub in ["front", "top"] {
        std::fs::create_dir_all(part.join(sub))
            .map_err(io(format!("creating {}", part.join(sub).display())))?;
    }
    let mut scratch = Data::new(&cell.model)?;
    let n = cell.task.num_blocks();
    let t = rec.qpos.len();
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
    for (f, q) in rec.qpos.iter().enumerate() {
        scratch.qpos_mut().copy_from_slice(q);
        scratch.forward()?;
        for (cam, sub) in [(cell.front, "front"), (cell.top, "top")] {
            let frame = cell.renderer.render(&mut scratch, cam)?;
            let path = part.join(sub).join(format!("{f:06}.png"));
            frame
                .to_image()
                .save_with_format(&path, image::ImageFormat::Png)
                .map_err(|e| Error::Usage(format!("cannot write {}: {e}", path.display())))?;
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
    let npy_err = |p: PathBuf| {
        move |e: ndarray_npy::WriteNpyError| {
            Error::Usage(format!("cannot write {}: {e}", p.display()))
        }
    };
    write_npy(part.join("poses.npy"), &poses).map_err(npy_err(part.join("poses.npy")))?;
    write_npy(part.join("robot.npy"), &robot).map_err(npy_err(part.join("robot.npy")))?;
    write_npy(part.join("time.npy"), &Array1::from(rec.time.clone()))
        .map_err(npy_err(part.join("time.npy")))?;
    let meta = DemoMeta {
        format: DEMO_FORMAT.into(),
        version: DEMO_VERSION,
        task: cell.task.id.clone(),
        task_spec: cell.task.spec.clone(),
        seed,
        jitter: cell.cfg.jitter,
        order: order.to_vec(),
        order_names: order
            .iter()
            .map(|&i| cell.task.spec.blocks[i].name.clone())
            .collect(),
        frame_rate: cfg.frame_rate,
        num_frames: t,
        image_size: cell.cfg.size,
        rest_frames: cfg.rest_frames,
        subgoal_frames,
        cameras: Cameras {
            front: cell.front_camera(),
            top: cell.top_camera(),
        },
        results,
        success,
    };
    let text = serde_json::to_string_pretty(&meta)
        .map_err(|e| Error::Usage(format!("serialising meta.json: {e}")))?;
    std::fs::write(part.join("meta.json"), text)
        .map_err(io(format!("writing {}", part.join("meta.json").display())))?;
    std::fs::rename(&part, dir).map_err(io(format!(
        "renaming {} to {}",
        part.display(),
        dir.display()
    )))?;
    Ok(meta)
}

/// Errors of datasets: always the exact file and what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {problem}")]
    Corrupt { path: PathBuf, problem: String },
    #[error("{path}: no demonstrations found (expected demo_NNN folders; record some with `rmi demos --task TASK --out {path}`)")]
    Empty { path: PathBuf },
}

impl From<DatasetError> for Error {
    fn from(e: DatasetError) -> Self {
        Error::Usage(e.to_string())
    }
}

fn corrupt(path: &Path, problem: impl Into<String>) -> Error {
    DatasetError::Corrupt {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
    .into()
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
        if meta.format != DEMO_FORMAT || meta.version != DEMO_VERSION {
            return Err(corrupt(
                &mp,
                format!(
                    "format {:?} version {} (this rmi reads {DEMO_FORMAT} version {DEMO_VERSION})",
                    meta.format, meta.version
                ),
            ));
        }
        let t = meta.num_frames;
        let n = meta.task_spec.blocks.len();
        let load3 = |name: &str| -> Result<Array3<f64>> {
            let p = dir.join(name);
            read_npy(&p)
                .map_err(|e| corrupt(&p, format!("cannot read as a float64 .npy array: {e}")))
        };
        let poses = load3("poses.npy")?;
        if poses.dim() != (t, n, 7) {
            return Err(corrupt(
                &dir.join("poses.npy"),
                format!("shape {:?}, expected ({t}, {n}, 7)", poses.shape()),
            ));
        }
        let rp = dir.join("robot.npy");
        let robot: Array2<f64> = read_npy(&rp)
            .map_err(|e| corrupt(&rp, format!("cannot read as a float64 .npy array: {e}")))?;
        if robot.dim() != (t, 9) {
            return Err(corrupt(
                &rp,
                format!("shape {:?}, expected ({t}, 9)", robot.shape()),
            ));
        }
        let tp = dir.join("time.npy");
        let time: Array1<f64> = read_npy(&tp)
            .map_err(|e| corrupt(&tp, format!("cannot read as a float64 .npy array: {e}")))?;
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
        let img = image::open(&p)
            .map_err(|e| corrupt(&p, format!("cannot decode PNG: {e}")))?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let s = self.meta.image_size;
        if (w, h) != (s, s) {
            return Err(corrupt(
                &p,
                format!("{w}x{h} pixels, meta.json says {s}x{s}"),
            ));
        }
        Ok(Array3::from_shape_vec((h, w, 3), img.into_raw()).expect("RGB buffer"))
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
            }
            .into());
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
