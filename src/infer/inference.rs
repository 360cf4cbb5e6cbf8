//! The folder `rmi infer` writes as one loadable artefact ([`Inference`]), and [`InferredLabeler`], which labels new frames exactly as inference did.
//!
//! A folder holds `inference.json` (format, version, task, the embedder phi with its
//! weights' SHA-256, the crop, the prototype image files), `rm.json`, `labeling.json`
//! (prototypes in clustering space, kappa, PCA) and `prototypes/u{i}_front.png`
//! (`u{i}_top.png` when the recording has a top camera). [`Inference::save`] writes each
//! file atomically and `inference.json` last, so a folder with an `inference.json` is
//! complete; [`Inference::load`] validates everything and names the file of every problem.
//! [`infer_dataset_dir`] runs inference on a recording (any [`Recording`]) and returns the artefact.

use std::path::{Path, PathBuf};

use ndarray::{Array3, ArrayView3};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::labeling::LabelingFunction;
use super::pipeline::{
    align_takes, embed_demo_filled, infer_from_features, learn_mask, take_tone, Fill,
    InferenceResult, MASK_GRID, MIN_FRAMES,
};
use super::tone::{Tone, TONE_GRID};
use super::transient::TransientMask;
use super::{Embedder, Error, InferenceParams, PixelBox, ThumbnailEmbedder};
use crate::nn::backbone::BackboneKind;
use crate::nn::embedder::CnnEmbedder;
use crate::recording::{OpenOptions, Recording};
use crate::rm::{PropositionId, RewardMachine, StateId};

/// The `format` field of `inference.json`.
pub const INFERENCE_FORMAT: &str = "rmi.inference";
/// The `inference.json` version this build writes and reads.
pub const INFERENCE_VERSION: u32 = 1;
/// The artefact's index file.
pub const INFERENCE_FILE: &str = "inference.json";
/// The reward machine ([`RewardMachine::to_json`]).
pub const RM_FILE: &str = "rm.json";
/// The labeling function ([`LabelingFunction`] as JSON).
pub const LABELING_FILE: &str = "labeling.json";
/// Frames per embedder call when labeling (inference's default batch).
const LABEL_BATCH: usize = 32;
/// What to do about a broken artefact.
const RERUN: &str = "re-run rmi infer --demos DIR --out FOLDER to write the folder again";

/// How phi was computed, enough to rebuild it exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum EmbedderSpec {
    /// [`ThumbnailEmbedder`] with `grid x grid` cells.
    Thumbnail { grid: usize },
    /// A CNN backbone (`efficientnet-lite0`, `resnet50`) with the weights file it used and that file's SHA-256 (hex).
    Cnn {
        backbone: String,
        weights: PathBuf,
        sha256: String,
        /// The Gaussian low-pass before the backbone, its standard deviation in pixels
        /// (0: none; [`CnnEmbedder::with_blur`]).
        #[serde(default, skip_serializing_if = "is_zero")]
        blur: f32,
    },
    /// A CNN backbone with no weights file: its seeded random initialisation (seed 0,
    /// [`CnnEmbedder::random`]), asked for with `--random-weights`.
    RandomCnn {
        backbone: String,
        #[serde(default, skip_serializing_if = "is_zero")]
        blur: f32,
    },
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

impl EmbedderSpec {
    /// The spec of the embedder `rmi infer --embedder NAME [--weights F | --random-weights]
    /// [--grid G]` uses (resolving the backbone's default pretrained weights path and
    /// hashing the file). A backbone without bundled weights needs `weights`, or `random`
    /// on purpose.
    pub fn resolve(
        name: &str,
        weights: Option<&Path>,
        random: bool,
        grid: usize,
    ) -> crate::infer::Result<Self> {
        if name == "thumbnail" {
            ThumbnailEmbedder::new(grid)?;
            if weights.is_some() || random {
                return Err(Error::InvalidParameter {
                    name: "embedder",
                    value: "thumbnail".into(),
                    reason: "the thumbnail embedder has no weights: --weights and --random-weights are for a CNN embedder".into(),
                });
            }
            return Ok(EmbedderSpec::Thumbnail { grid });
        }
        let kind = BackboneKind::parse(name)?;
        if random {
            if weights.is_some() {
                return Err(Error::InvalidParameter {
                    name: "weights",
                    value: "--weights with --random-weights".into(),
                    reason: "a weights file and a random initialisation exclude each other".into(),
                });
            }
            return Ok(EmbedderSpec::RandomCnn {
                backbone: kind.name().into(),
                blur: 0.0,
            });
        }
        let file = match weights {
            Some(p) => p.to_path_buf(),
            None => match kind.default_weights() {
                Some(p) if p.exists() => p,
                Some(p) => {
                    return Err(crate::nn::Error::WeightsMissing {
                        backbone: kind.name().into(),
                        path: p,
                    }
                    .into())
                }
                None => {
                    return Err(crate::nn::Error::NoPretrainedWeights {
                        backbone: kind.name().into(),
                    }
                    .into())
                }
            },
        };
        let sha256 = sha256_file(&file).map_err(|e| {
            crate::io_error::IoError::new(format!("reading checkpoint {}", file.display()), e)
        })?;
        let weights = std::path::absolute(&file).map_err(|e| {
            crate::io_error::IoError::new(format!("resolving {}", file.display()), e)
        })?;
        Ok(EmbedderSpec::Cnn {
            backbone: kind.name().into(),
            weights,
            sha256,
            blur: 0.0,
        })
    }

    /// The same embedder with a Gaussian low-pass of `sigma` pixels before its backbone
    /// (`rmi infer --cnn-blur`; 0: none). Only a CNN has one.
    pub fn with_blur(self, sigma: f32) -> crate::infer::Result<Self> {
        if sigma == 0.0 {
            return Ok(self);
        }
        crate::nn::embedder::check_blur(sigma)?;
        match self {
            EmbedderSpec::Thumbnail { .. } => Err(Error::InvalidParameter {
                name: "cnn-blur",
                value: sigma.to_string(),
                reason: "the thumbnail embedder averages each cell already: --cnn-blur is for a CNN embedder (--embedder efficientnet-lite0 or resnet50)".into(),
            }),
            EmbedderSpec::Cnn {
                backbone,
                weights,
                sha256,
                ..
            } => Ok(EmbedderSpec::Cnn {
                backbone,
                weights,
                sha256,
                blur: sigma,
            }),
            EmbedderSpec::RandomCnn { backbone, .. } => {
                Ok(EmbedderSpec::RandomCnn { backbone, blur: sigma })
            }
        }
    }

    /// Checks what can be checked without building the network: the backbone name and, for
    /// a CNN with weights, that the file exists and has the recorded checksum.
    pub fn verify(&self) -> crate::infer::Result<()> {
        match self {
            EmbedderSpec::Thumbnail { grid } => {
                ThumbnailEmbedder::new(*grid)?;
            }
            EmbedderSpec::Cnn {
                backbone,
                weights,
                sha256,
                blur,
            } => {
                BackboneKind::parse(backbone)?;
                crate::nn::embedder::check_blur(*blur)?;
                let found = sha256_file(weights).map_err(|e| Error::WeightsUnreadable {
                    path: weights.clone(),
                    reason: e.to_string(),
                })?;
                if !found.eq_ignore_ascii_case(sha256) {
                    return Err(Error::WeightsChecksum {
                        path: weights.clone(),
                        recorded: sha256.clone(),
                        found,
                    });
                }
            }
            EmbedderSpec::RandomCnn { backbone, blur } => {
                BackboneKind::parse(backbone)?;
                crate::nn::embedder::check_blur(*blur)?;
            }
        }
        Ok(())
    }

    /// Rebuilds the embedder; a CNN's weights file must exist and have the recorded
    /// checksum, else an error naming the file, both checksums and what to do.
    pub fn build(&self) -> crate::infer::Result<Box<dyn Embedder>> {
        self.verify()?;
        Ok(match self {
            EmbedderSpec::Thumbnail { grid } => Box::new(ThumbnailEmbedder::new(*grid)?),
            EmbedderSpec::Cnn {
                backbone,
                weights,
                blur,
                ..
            } => Box::new(
                CnnEmbedder::new(BackboneKind::parse(backbone)?, Some(weights))?
                    .with_blur(*blur)?,
            ),
            EmbedderSpec::RandomCnn { backbone, blur } => {
                Box::new(CnnEmbedder::random(BackboneKind::parse(backbone)?)?.with_blur(*blur)?)
            }
        })
    }

    /// Length of phi(s), known without building the embedder.
    pub fn dim(&self) -> crate::infer::Result<usize> {
        Ok(match self {
            EmbedderSpec::Thumbnail { grid } => 3 * grid * grid,
            EmbedderSpec::Cnn { backbone, .. } | EmbedderSpec::RandomCnn { backbone, .. } => {
                BackboneKind::parse(backbone)?.feature_dim()
            }
        })
    }

    /// A short description, e.g. `thumbnail 16x16`.
    pub fn describe(&self) -> String {
        match self {
            EmbedderSpec::Thumbnail { grid } => format!("thumbnail {grid}x{grid}"),
            EmbedderSpec::Cnn {
                backbone,
                weights,
                blur,
                ..
            } => format!("{backbone} ({}){}", weights.display(), blur_text(*blur)),
            EmbedderSpec::RandomCnn { backbone, blur } => {
                format!("{backbone} (random initialisation){}", blur_text(*blur))
            }
        }
    }
}

fn blur_text(sigma: f32) -> String {
    if sigma > 0.0 {
        format!(", blurred by {sigma} px")
    } else {
        String::new()
    }
}

/// SHA-256 of a file's contents, lower-case hex.
fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// The prototype frame of one state: the front camera's (what phi saw, uncropped) and the
/// top-down camera's at the same instant, when recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct PrototypeImages {
    pub front: Array3<u8>,
    pub top: Option<Array3<u8>>,
}

/// Everything inference produced that an agent needs to label new frames exactly as inference did.
#[derive(Clone, Debug)]
pub struct Inference {
    pub format_version: u32,
    /// Task id and spec of the demonstrations (from their meta.json), when recorded by rmi.
    pub task: Option<String>,
    pub task_spec: Option<crate::task::TaskSpec>,
    pub rm: RewardMachine,
    pub labeling: LabelingFunction,
    pub embedder: EmbedderSpec,
    pub crop: Option<PixelBox>,
    /// In state order: prototype i is state u_i's (proposition p_i).
    pub prototypes: Vec<PrototypeImages>,
    /// Step 0's transient mask and the frame (uncropped) that fills its cells, when
    /// inference masked cells: every frame is filled so before it is embedded.
    pub transient_mask: Option<MaskFill>,
    /// Step 0's tone reference: the thumbnail ([`TONE_GRID`] cells a side) of the
    /// recording's first frame, cropped, whose colours every take was mapped onto; the
    /// labeler maps each episode's colours onto it the same way. `None`: step 0's tone
    /// was off.
    pub tone_reference: Option<Vec<f32>>,
    /// Step 0's alignment reference: the recording's first frame (uncropped), when
    /// inference read some take shifted ([`super::align`]); the labeler reads each episode
    /// at the shift that brings its first frame onto it. `None`: no camera moved, or the
    /// step was off.
    pub align_reference: Option<Array3<u8>>,
}

/// A transient mask with its reference frame.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskFill {
    pub mask: TransientMask,
    /// The uncropped frame (the recording's first) whose pixels fill the masked cells.
    pub reference: Array3<u8>,
}

/// `inference.json`'s record of the mask.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MaskFile {
    grid: usize,
    cells: Vec<usize>,
    reference: String,
}

/// Where the folder keeps the mask's reference frame, relative to it.
const MASK_REFERENCE_FILE: &str = "mask_reference.png";

/// Where the folder keeps the alignment's reference frame, relative to it.
const ALIGN_REFERENCE_FILE: &str = "align_reference.png";

/// `inference.json`.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct IndexFile {
    format: String,
    version: u32,
    task: Option<String>,
    task_spec: Option<crate::task::TaskSpec>,
    embedder: EmbedderSpec,
    crop: Option<PixelBox>,
    rm: String,
    labeling: String,
    /// In state order.
    prototypes: Vec<PrototypeFiles>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    transient_mask: Option<MaskFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tone_reference: Option<Vec<f32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    align_reference: Option<String>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PrototypeFiles {
    front: String,
    top: Option<String>,
}

/// Where the folder keeps state `u<i>`'s front prototype, relative to it.
pub(super) fn front_file(i: usize) -> String {
    format!("prototypes/u{i}_front.png")
}

fn top_file(i: usize) -> String {
    format!("prototypes/u{i}_top.png")
}

fn artifact(path: PathBuf, problem: impl Into<String>, fix: impl Into<String>) -> Error {
    Error::Artifact {
        path,
        problem: problem.into(),
        fix: fix.into(),
    }
}

impl Inference {
    /// Writes `inference.json`, `rm.json`, `labeling.json` and `prototypes/*.png` into `dir`
    /// (created if missing). Each file is written to a temporary name and renamed;
    /// `inference.json` comes last, so it is present only once the rest is complete.
    pub fn save(&self, dir: &Path) -> crate::infer::Result<()> {
        if self.format_version != INFERENCE_VERSION {
            return Err(artifact(
                dir.join(INFERENCE_FILE),
                format!(
                    "refusing to write version {}: this rmi writes version {INFERENCE_VERSION}",
                    self.format_version
                ),
                "set format_version to INFERENCE_VERSION",
            ));
        }
        if let Some((file, problem)) = self.problem() {
            return Err(artifact(
                dir.join(file),
                format!("refusing to write an inconsistent inference: {problem}"),
                "build the Inference from one InferenceResult",
            ));
        }
        let protos = dir.join("prototypes");
        std::fs::create_dir_all(&protos).map_err(|e| {
            crate::io_error::IoError::new(format!("creating {}", protos.display()), e)
        })?;
        write_atomic(&dir.join(RM_FILE), self.rm.to_json().as_bytes())?;
        write_atomic(
            &dir.join(LABELING_FILE),
            serde_json::to_string(&self.labeling)
                .expect("plain data")
                .as_bytes(),
        )?;
        let mut files = Vec::with_capacity(self.prototypes.len());
        for (i, p) in self.prototypes.iter().enumerate() {
            let front = front_file(i);
            write_atomic(&dir.join(&front), &png_bytes(&p.front, &dir.join(&front))?)?;
            let top = match &p.top {
                Some(t) => {
                    let name = top_file(i);
                    write_atomic(&dir.join(&name), &png_bytes(t, &dir.join(&name))?)?;
                    Some(name)
                }
                None => None,
            };
            files.push(PrototypeFiles { front, top });
        }
        let transient_mask = match &self.transient_mask {
            Some(m) => {
                let path = dir.join(MASK_REFERENCE_FILE);
                write_atomic(&path, &png_bytes(&m.reference, &path)?)?;
                Some(MaskFile {
                    grid: m.mask.grid,
                    cells: m.mask.cells.clone(),
                    reference: MASK_REFERENCE_FILE.into(),
                })
            }
            None => None,
        };
        let align_reference = match &self.align_reference {
            Some(frame) => {
                let path = dir.join(ALIGN_REFERENCE_FILE);
                write_atomic(&path, &png_bytes(frame, &path)?)?;
                Some(ALIGN_REFERENCE_FILE.to_string())
            }
            None => None,
        };
        let index = IndexFile {
            format: INFERENCE_FORMAT.into(),
            version: self.format_version,
            task: self.task.clone(),
            task_spec: self.task_spec.clone(),
            embedder: self.embedder.clone(),
            crop: self.crop,
            rm: RM_FILE.into(),
            labeling: LABELING_FILE.into(),
            prototypes: files,
            transient_mask,
            tone_reference: self.tone_reference.clone(),
            align_reference,
        };
        Ok(write_atomic(
            &dir.join(INFERENCE_FILE),
            serde_json::to_string_pretty(&index)
                .expect("plain data")
                .as_bytes(),
        )?)
    }

    /// Reads and validates a folder written by [`save`](Self::save): format and version,
    /// the embedder's weights and checksum, rm.json and labeling.json and their agreement
    /// (one prototype per state, state u_i with proposition p_i, dimensions matching the
    /// PCA and the embedder), and the prototype PNGs (present, of one size, holding the
    /// crop). Every problem is an error naming the file and what to do. Numbers are read
    /// correctly rounded, so the labeling function is the saved one bit for bit.
    pub fn load(dir: &Path) -> crate::infer::Result<Self> {
        let index_path = dir.join(INFERENCE_FILE);
        let text = std::fs::read_to_string(&index_path).map_err(|e| {
            let fix = if dir.join(RM_FILE).is_file() {
                "the folder was written by an older rmi infer without it; re-run rmi infer --demos DIR --out FOLDER"
            } else {
                "write the folder with rmi infer --demos DIR --out FOLDER"
            };
            artifact(index_path.clone(), format!("cannot read it ({e})"), fix)
        })?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| artifact(index_path.clone(), format!("not valid JSON ({e})"), RERUN))?;
        let format = value.get("format").and_then(|v| v.as_str()).unwrap_or("");
        let version = value.get("version").and_then(|v| v.as_u64()).unwrap_or(0);
        if format != INFERENCE_FORMAT || version != u64::from(INFERENCE_VERSION) {
            return Err(artifact(
                index_path,
                format!(
                    "format {format:?} version {version}; this rmi reads {INFERENCE_FORMAT:?} version {INFERENCE_VERSION}"
                ),
                "re-run rmi infer with this rmi",
            ));
        }
        let index: IndexFile = from_json_exact(&text)
            .map_err(|e| artifact(index_path.clone(), format!("bad field: {e}"), RERUN))?;
        for name in [&index.rm, &index.labeling]
            .into_iter()
            .chain(index.prototypes.iter().map(|p| &p.front))
            .chain(index.prototypes.iter().filter_map(|p| p.top.as_ref()))
            .chain(index.transient_mask.iter().map(|m| &m.reference))
            .chain(index.align_reference.iter())
        {
            check_relative(name).map_err(|problem| artifact(index_path.clone(), problem, RERUN))?;
        }
        index.embedder.verify().map_err(|e| match e {
            // These name the weights file, both checksums and what to do.
            Error::WeightsChecksum { .. } | Error::WeightsUnreadable { .. } => e,
            other => artifact(
                index_path.clone(),
                format!("its embedder cannot be rebuilt ({other})"),
                RERUN,
            ),
        })?;

        let rm_path = dir.join(&index.rm);
        let rm_text = std::fs::read_to_string(&rm_path)
            .map_err(|e| artifact(rm_path.clone(), format!("cannot read it ({e})"), RERUN))?;
        let rm = RewardMachine::from_json(&rm_text)
            .map_err(|e| artifact(rm_path.clone(), e.to_string(), RERUN))?;
        let lab_path = dir.join(&index.labeling);
        let lab_text = std::fs::read_to_string(&lab_path)
            .map_err(|e| artifact(lab_path.clone(), format!("cannot read it ({e})"), RERUN))?;
        let labeling: LabelingFunction = from_json_exact(&lab_text).map_err(|e| {
            artifact(
                lab_path.clone(),
                format!("not a labeling function ({e})"),
                RERUN,
            )
        })?;

        let mut prototypes = Vec::with_capacity(index.prototypes.len());
        for p in &index.prototypes {
            prototypes.push(PrototypeImages {
                front: read_prototype(&dir.join(&p.front))?,
                top: match &p.top {
                    Some(t) => Some(read_prototype(&dir.join(t))?),
                    None => None,
                },
            });
        }
        let transient_mask = match index.transient_mask {
            Some(m) => {
                let mask = TransientMask {
                    grid: m.grid,
                    cells: m.cells,
                };
                mask.check().map_err(|problem| {
                    artifact(
                        index_path.clone(),
                        format!("transient_mask: {problem}"),
                        RERUN,
                    )
                })?;
                Some(MaskFill {
                    mask,
                    reference: read_prototype(&dir.join(&m.reference))?,
                })
            }
            None => None,
        };
        let align_reference = match &index.align_reference {
            Some(name) => Some(read_prototype(&dir.join(name))?),
            None => None,
        };
        let inference = Inference {
            format_version: index.version,
            task: index.task,
            task_spec: index.task_spec,
            rm,
            labeling,
            embedder: index.embedder,
            crop: index.crop,
            prototypes,
            transient_mask,
            tone_reference: index.tone_reference,
            align_reference,
        };
        if let Some((file, problem)) = inference.problem() {
            let path = match file.as_str() {
                RM_FILE => rm_path,
                LABELING_FILE => lab_path,
                INFERENCE_FILE => index_path,
                other => dir.join(other),
            };
            return Err(artifact(path, problem, RERUN));
        }
        Ok(inference)
    }

    /// The first disagreement between the parts, as (file it shows in, problem).
    fn problem(&self) -> Option<(String, String)> {
        self.machine_problem()
            .or_else(|| self.labeling_problem())
            .or_else(|| self.image_problem())
            .or_else(|| self.tone_problem())
            .or_else(|| self.align_problem())
    }

    /// The alignment reference is a frame of the prototypes' size, read with a crop.
    fn align_problem(&self) -> Option<(String, String)> {
        let r = self.align_reference.as_ref()?;
        if self.crop.is_none() {
            return Some((
                INFERENCE_FILE.into(),
                "align_reference is given but crop is not: a shifted take is read in a crop".into(),
            ));
        }
        let p = self.prototypes.first()?;
        (r.dim() != p.front.dim()).then(|| {
            (
                ALIGN_REFERENCE_FILE.into(),
                format!(
                    "a {:?} frame, the prototypes are {:?}",
                    r.shape(),
                    p.front.shape()
                ),
            )
        })
    }

    /// The tone reference is a thumbnail of [`TONE_GRID`] cells a side, values in [0, 1].
    fn tone_problem(&self) -> Option<(String, String)> {
        let r = self.tone_reference.as_ref()?;
        let n = 3 * TONE_GRID * TONE_GRID;
        if r.len() != n {
            return Some((
                INFERENCE_FILE.into(),
                format!(
                    "tone_reference holds {} values; a {TONE_GRID}x{TONE_GRID} thumbnail has {n}",
                    r.len()
                ),
            ));
        }
        if let Some(v) = r.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Some((
                INFERENCE_FILE.into(),
                format!("tone_reference holds {v}, outside a colour's [0, 1]"),
            ));
        }
        None
    }

    /// One prototype image and one proposition per state, state u_i labelled p_i.
    fn machine_problem(&self) -> Option<(String, String)> {
        let n = self.rm.num_states();
        if self.prototypes.len() != n {
            return Some((
                INFERENCE_FILE.into(),
                format!(
                    "it lists {} prototype images, but rm.json has {n} states (one per state)",
                    self.prototypes.len()
                ),
            ));
        }
        if self.rm.propositions().len() != n {
            return Some((
                RM_FILE.into(),
                format!(
                    "{} propositions for {n} states; an inferred machine has one proposition per state",
                    self.rm.propositions().len()
                ),
            ));
        }
        for (u, s) in self.rm.states() {
            if s.proposition != Some(PropositionId(u.0)) {
                return Some((
                    RM_FILE.into(),
                    format!(
                        "state u{} has proposition {:?}; in an inferred machine state u_i has p_i",
                        u.0,
                        s.proposition.map(|p| p.0)
                    ),
                ));
            }
        }
        None
    }

    /// The labeling function: one prototype per state, in the clustering space of the
    /// embedder (through the PCA if any), finite, and a positive finite kappa.
    fn labeling_problem(&self) -> Option<(String, String)> {
        let n = self.rm.num_states();
        let l = &self.labeling;
        if l.prototypes.len() != n {
            return Some((
                LABELING_FILE.into(),
                format!(
                    "it has {} prototypes, but rm.json has {n} states (one per state)",
                    l.prototypes.len()
                ),
            ));
        }
        if !(l.kappa.is_finite() && l.kappa > 0.0) {
            return Some((
                LABELING_FILE.into(),
                format!("kappa = {} is not a positive finite number", l.kappa),
            ));
        }
        let dim = match self.embedder.dim() {
            Ok(d) => d,
            Err(e) => return Some((INFERENCE_FILE.into(), format!("its embedder: {e}"))),
        };
        let space = match &l.pca {
            Some(p) if p.input_dim() != dim => {
                return Some((
                    LABELING_FILE.into(),
                    format!(
                        "its PCA takes {}-dimensional input, but the embedder {} gives {dim}",
                        p.input_dim(),
                        self.embedder.describe()
                    ),
                ))
            }
            Some(p) => p.dim(),
            None => dim,
        };
        for (i, p) in l.prototypes.iter().enumerate() {
            if p.len() != space {
                return Some((
                    LABELING_FILE.into(),
                    format!(
                        "prototype {i} has {} values; the clustering space has {space} ({})",
                        p.len(),
                        match &l.pca {
                            Some(_) => "the PCA's output".to_string(),
                            None => format!("phi of {}", self.embedder.describe()),
                        }
                    ),
                ));
            }
            if p.iter().any(|v| !v.is_finite()) {
                return Some((
                    LABELING_FILE.into(),
                    format!("prototype {i} has a non-finite value"),
                ));
            }
        }
        None
    }

    /// The prototype images: frames of one size per camera, which the crop fits.
    fn image_problem(&self) -> Option<(String, String)> {
        let first = &self.prototypes[0];
        for (i, p) in self.prototypes.iter().enumerate() {
            if p.front.dim() != first.front.dim() {
                return Some((
                    front_file(i),
                    format!(
                        "it is {}x{} pixels, prototypes/u0_front.png {}x{}; the prototypes are frames of one size",
                        p.front.dim().1,
                        p.front.dim().0,
                        first.front.dim().1,
                        first.front.dim().0
                    ),
                ));
            }
        }
        let tops: Vec<(usize, &Array3<u8>)> = self
            .prototypes
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.top.as_ref().map(|t| (i, t)))
            .collect();
        if let Some(&(i0, t0)) = tops.first() {
            for &(i, t) in &tops {
                if t.dim() != t0.dim() {
                    return Some((
                        top_file(i),
                        format!(
                            "it is {}x{} pixels, prototypes/u{i0}_top.png {}x{}; the prototypes are frames of one size",
                            t.dim().1,
                            t.dim().0,
                            t0.dim().1,
                            t0.dim().0
                        ),
                    ));
                }
            }
        }
        if let Some(c) = self.crop {
            if let Err(e) = c.apply(first.front.view()) {
                return Some((
                    INFERENCE_FILE.into(),
                    format!("its crop does not fit the prototype frames: {e}"),
                ));
            }
        }
        None
    }

    /// The labeling function L(s) of eq. 5 on front frames, with the embedder rebuilt from
    /// its spec (a CNN's weights checked against the recorded checksum), accepting frames
    /// of the prototypes' size only.
    pub fn labeler(&self) -> crate::infer::Result<InferredLabeler> {
        let frame_shape = self.prototypes.first().map(|p| {
            let (h, w, _) = p.front.dim();
            (h, w)
        });
        let mut labeler = InferredLabeler::new(
            self.embedder.build()?,
            self.crop,
            self.labeling.clone(),
            frame_shape,
        )?;
        if let Some(r) = &self.tone_reference {
            labeler = labeler.with_tone_reference(ndarray::Array1::from(r.clone()));
        }
        if let Some(r) = &self.align_reference {
            labeler = labeler.with_align_reference(r.clone());
        }
        match &self.transient_mask {
            Some(m) => labeler.with_mask(m.clone()),
            None => Ok(labeler),
        }
    }

    /// The front-camera prototype image of state u (the uncropped frame).
    pub fn front_prototype(&self, u: StateId) -> Option<&Array3<u8>> {
        self.prototypes.get(u.0).map(|p| &p.front)
    }

    /// The top-down prototype image of state u (None when the recording had no top camera).
    pub fn top_prototype(&self, u: StateId) -> Option<&Array3<u8>> {
        self.prototypes.get(u.0).and_then(|p| p.top.as_ref())
    }
}

/// File names inside the artefact are relative and stay inside it.
fn check_relative(name: &str) -> Result<(), String> {
    let p = Path::new(name);
    if name.is_empty()
        || p.is_absolute()
        || p.components()
            .any(|c| !matches!(c, std::path::Component::Normal(_)))
    {
        return Err(format!(
            "file name {name:?} is not a plain path inside the folder"
        ));
    }
    Ok(())
}

fn read_prototype(path: &Path) -> crate::infer::Result<Array3<u8>> {
    crate::frame_io::read_rgb(path).map_err(|e| {
        artifact(
            path.to_path_buf(),
            format!("cannot read the prototype image ({})", e.reason),
            RERUN,
        )
    })
}

fn png_bytes(frame: &Array3<u8>, path: &Path) -> crate::infer::Result<Vec<u8>> {
    let img = crate::frame_io::rgb_image(frame).ok_or_else(|| {
        crate::infer::Error::Output(format!(
            "{}: a prototype image has shape {:?}; expected (H, W, 3)",
            path.display(),
            frame.dim()
        ))
    })?;
    crate::frame_io::png_bytes(&img)
        .map_err(|e| crate::infer::Error::Output(format!("encoding {}: {e}", path.display())))
}

/// Writes `bytes` to a temporary file next to `path` and renames it over `path`.
pub(crate) use crate::atomic::write_file as write_atomic;

/// Parses JSON reading every fractional or exponent number with Rust's correctly rounded
/// `f64` parser. serde_json's own (without its `float_roundtrip` feature, which rmi does not
/// turn on) is one ulp off for about one number in eight, so the labeling function read back
/// would not be the one inference used.
fn from_json_exact<T: DeserializeOwned>(text: &str) -> Result<T, String> {
    const MARK: &str = "\u{1}f64:";
    let b = text.as_bytes();
    let mut out = Vec::with_capacity(b.len() + b.len() / 4);
    let (mut i, mut in_string) = (0, false);
    while i < b.len() {
        let c = b[i];
        if in_string {
            out.push(c);
            if c == b'\\' && i + 1 < b.len() {
                out.push(b[i + 1]);
                i += 1;
            } else if c == b'"' {
                in_string = false;
            }
            i += 1;
        } else if c == b'"' {
            in_string = true;
            out.push(c);
            i += 1;
        } else if c == b'-' || c.is_ascii_digit() {
            let start = i;
            while i < b.len() && matches!(b[i], b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E') {
                i += 1;
            }
            let token = &b[start..i];
            if token.iter().any(|t| matches!(t, b'.' | b'e' | b'E')) {
                out.extend_from_slice(b"\"\\u0001f64:");
                out.extend_from_slice(token);
                out.push(b'"');
            } else {
                out.extend_from_slice(token);
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    fn restore(v: &mut serde_json::Value) -> Result<(), String> {
        match v {
            serde_json::Value::String(s) if s.starts_with(MARK) => {
                let t = &s[MARK.len()..];
                let x: f64 = t.parse().map_err(|_| format!("{t:?} is not a number"))?;
                *v = serde_json::Number::from_f64(x)
                    .ok_or_else(|| format!("{t:?} is not a finite number"))?
                    .into();
            }
            serde_json::Value::Array(a) => a.iter_mut().try_for_each(restore)?,
            serde_json::Value::Object(o) => o.values_mut().try_for_each(restore)?,
            _ => {}
        }
        Ok(())
    }
    // Syntax errors with positions in the file as written.
    serde_json::from_str::<serde_json::Value>(text).map_err(|e| e.to_string())?;
    let mut value: serde_json::Value = serde_json::from_slice(&out).map_err(|e| e.to_string())?;
    restore(&mut value)?;
    serde_json::from_value(value).map_err(|e| e.to_string())
}

/// L(s) of eq. 5 on the environment's front frame: crop, phi, (PCA), distances to the prototypes, kappa.
pub struct InferredLabeler {
    embedder: Box<dyn Embedder>,
    crop: Option<PixelBox>,
    labeling: LabelingFunction,
    frame_shape: Option<(usize, usize)>,
    /// How [`crate::env::Labeler::labels_in`] decides (the environment's loop).
    mode: super::LabelingMode,
    /// Step 0's mask and its reference frame, cropped: masked cells of every frame are
    /// filled from it before embedding, as inference filled the demonstrations'.
    mask: Option<(TransientMask, Array3<u8>)>,
    /// Step 0's tone reference (a thumbnail), when inference mapped takes onto it.
    tone_reference: Option<ndarray::Array1<f32>>,
    /// The current take's map onto the reference ([`Self::begin_take`]).
    tone: Option<Tone>,
    /// Step 0's alignment reference (the recording's first frame, uncropped), when
    /// inference read takes shifted.
    align_reference: Option<Array3<u8>>,
    /// Where the current take is read ([`Self::begin_take`]; `None`: at the crop).
    take_crop: Option<PixelBox>,
}

impl std::fmt::Debug for InferredLabeler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InferredLabeler")
            .field("dim", &self.embedder.dim())
            .field("crop", &self.crop)
            .field("states", &self.labeling.prototypes.len())
            .field("kappa", &self.labeling.kappa)
            .field("frame_shape", &self.frame_shape)
            .finish()
    }
}

impl InferredLabeler {
    /// A labeler from its parts; `frame_shape` (height, width), when given, is the only
    /// frame size accepted (the size inference ran on). The embedder's dimension must be
    /// the labeling function's input dimension.
    pub fn new(
        embedder: Box<dyn Embedder>,
        crop: Option<PixelBox>,
        labeling: LabelingFunction,
        frame_shape: Option<(usize, usize)>,
    ) -> crate::infer::Result<Self> {
        let dim = embedder.dim();
        let input = match &labeling.pca {
            Some(p) => p.input_dim(),
            None => labeling.prototypes.first().map_or(dim, Vec::len),
        };
        if input != dim {
            return Err(Error::LabelerDim {
                embedder: dim,
                labeling: input,
            });
        }
        Ok(InferredLabeler {
            embedder,
            crop,
            labeling,
            frame_shape,
            mode: super::LabelingMode::default(),
            mask: None,
            tone_reference: None,
            tone: None,
            align_reference: None,
            take_crop: None,
        })
    }

    /// The labeler mapping the colours of each take it is shown ([`Self::begin_take`])
    /// onto the thumbnail `reference`'s, as inference mapped every take onto its first
    /// ([`super::tone`]).
    pub fn with_tone_reference(mut self, reference: ndarray::Array1<f32>) -> Self {
        self.tone_reference = Some(reference);
        self
    }

    /// The labeler reading each take it is shown ([`Self::begin_take`]) at the shift that
    /// brings the take's first frame onto `reference` (the recording's first frame,
    /// uncropped), as inference read every take ([`super::align`]). Without a crop there
    /// is nothing to shift, and this does nothing.
    pub fn with_align_reference(mut self, reference: Array3<u8>) -> Self {
        if self.crop.is_some() {
            self.align_reference = Some(reference);
        }
        self
    }

    /// Starts a new take (an episode, a recorded demonstration) whose first front frame is
    /// `first`. With an alignment reference, every frame labelled until the next take is
    /// read at the shift that brings `first` onto it (none when one camera took both);
    /// with a tone reference, its colours are mapped by the fit of `first`, so read, onto
    /// the reference (none when they share a light). Without either, nothing changes.
    pub fn begin_take(&mut self, first: ArrayView3<'_, u8>) -> crate::infer::Result<()> {
        if self.tone_reference.is_none() && self.align_reference.is_none() {
            return Ok(());
        }
        let (h, w, c) = first.dim();
        if c != 3 || self.frame_shape.is_some_and(|s| s != (h, w)) {
            let (eh, ew) = self.frame_shape.unwrap_or((h, w));
            return Err(Error::LabelFrameShape {
                frame: 0,
                got: vec![h, w, c],
                expected: vec![eh, ew, 3],
            });
        }
        self.take_crop = match (&self.align_reference, self.crop) {
            // Estimated over the whole view, as inference estimated it.
            (Some(reference), Some(base)) => super::align::inner_region(w, h)
                .and_then(|probe| super::align::estimate(first, reference.view(), probe))
                .and_then(|s| s.clamped(base, w, h).apply(base, w, h)),
            _ => None,
        };
        let Some(reference) = &self.tone_reference else {
            return Ok(());
        };
        let first = match self.view_crop() {
            Some(b) => b.apply(first)?,
            None => first,
        };
        let t = ThumbnailEmbedder::new(TONE_GRID)?.embed_frames(&[first])?;
        self.tone = Tone::fit(t.row(0), reference.view());
        Ok(())
    }

    /// Where the current take's frames are read: the crop, at the take's shift.
    fn view_crop(&self) -> Option<PixelBox> {
        self.take_crop.or(self.crop)
    }

    /// The region of the frame the current take is read in (the crop, moved by step 0's
    /// alignment; `None`: whole frames).
    pub fn take_region(&self) -> Option<PixelBox> {
        self.view_crop()
    }

    /// The map the current take's colours are labelled with (`None`: as they are).
    pub fn tone(&self) -> Option<Tone> {
        self.tone
    }

    /// The labeler filling `fill`'s masked cells of every frame from its reference frame
    /// before embedding (the frames inference saw were filled so). The reference must be
    /// of the frame size the labeler accepts.
    pub fn with_mask(mut self, fill: MaskFill) -> crate::infer::Result<Self> {
        let (h, w, _) = fill.reference.dim();
        if self.frame_shape.is_some_and(|s| s != (h, w)) {
            let (eh, ew) = self.frame_shape.unwrap_or((h, w));
            return Err(Error::LabelFrameShape {
                frame: 0,
                got: fill.reference.shape().to_vec(),
                expected: vec![eh, ew, 3],
            });
        }
        let reference = match self.crop {
            Some(c) => c.apply(fill.reference.view())?.to_owned(),
            None => fill.reference,
        };
        self.mask = (!fill.mask.is_empty()).then_some((fill.mask, reference));
        Ok(self)
    }

    /// The labeler deciding by `mode` in the environment's loop
    /// ([`crate::env::Labeler::labels_in`]; the default is the transition test).
    pub fn with_mode(mut self, mode: super::LabelingMode) -> Self {
        self.mode = mode;
        self
    }

    /// How it decides in the environment's loop.
    pub fn mode(&self) -> super::LabelingMode {
        self.mode
    }

    /// The projected feature `phi(s)` of one front frame (the clustering space).
    pub fn feature(
        &mut self,
        front: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<ndarray::Array1<f64>> {
        let mut out = ndarray::Array1::zeros(0);
        let labeling = &self.labeling;
        let crop = self.view_crop();
        embed_frames(
            self.embedder.as_mut(),
            crop,
            self.tone.as_ref(),
            self.mask.as_ref().map(|(mask, reference)| Fill {
                mask,
                reference: reference.view(),
            }),
            self.frame_shape,
            &[front],
            |phi| out = labeling.project(phi.mapv(f64::from).view()),
        )?;
        Ok(out)
    }

    /// The propositions the machine `rm` reads in state `u` from a front frame: eq. 5's
    /// [`Self::label_frame`], or with the transition test the proposition of the
    /// successor of `u` the frame has moved to ([`LabelingFunction::transition`]), else `u`'s
    /// own. A state without a proposition (none linked) falls back to eq. 5.
    pub fn label_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        front: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<Vec<PropositionId>> {
        let from = rm.state(u).ok().and_then(|s| s.proposition);
        let (super::LabelingMode::Transition, Some(from)) = (self.mode, from) else {
            return self.label_frame(front);
        };
        let to: Vec<PropositionId> = rm
            .outgoing(u)
            .map_err(|e| Error::Output(format!("the reward machine: {e}")))?
            .into_iter()
            .filter(|(v, _)| *v != u)
            .filter_map(|(_, t)| t.guard.as_proposition())
            .collect();
        let x = self.feature(front)?;
        Ok(vec![self
            .labeling
            .transition(x.view(), from, &to)
            .unwrap_or(from)])
    }

    /// The state of `rm` other than `u` whose configuration a front frame shows: the
    /// transition test's share from `u`'s prototype toward every other state's, the one
    /// with the least residual among those at 0.9 or more ([`LabelingFunction::scene_match`]).
    /// `None` when `u` has no proposition or no state passes.
    pub fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        front: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<Option<StateId>> {
        let Some(from) = rm.state(u).ok().and_then(|s| s.proposition) else {
            return Ok(None);
        };
        let others: Vec<PropositionId> = rm
            .states()
            .filter(|(v, _)| *v != u)
            .filter_map(|(_, s)| s.proposition)
            .collect();
        if others.is_empty() {
            return Ok(None);
        }
        let x = self.feature(front)?;
        Ok(self
            .labeling
            .scene_match(x.view(), from, &others)
            .and_then(|p| rm.state_of_proposition(p)))
    }

    /// The labeling function applied to phi(s).
    pub fn labeling(&self) -> &LabelingFunction {
        &self.labeling
    }

    /// `L(s)` of one front frame (H, W, 3), rows top-down.
    pub fn label_frame(
        &mut self,
        front: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<Vec<PropositionId>> {
        Ok(self
            .label_frames(&[front])?
            .pop()
            .expect("one frame in, one label set out"))
    }

    /// Batched version for many frames (demonstrations), same results. Frames go to the
    /// embedder 32 at a time, as inference embedded each demonstration, so one call per
    /// demonstration reproduces inference's phi(s) bit for bit for every embedder; the
    /// thumbnail's phi does not depend on batching at all, a CNN's only to float rounding.
    pub fn label_frames(
        &mut self,
        fronts: &[ArrayView3<'_, u8>],
    ) -> crate::infer::Result<Vec<Vec<PropositionId>>> {
        let mut out = Vec::with_capacity(fronts.len());
        let labeling = &self.labeling;
        let crop = self.view_crop();
        embed_frames(
            self.embedder.as_mut(),
            crop,
            self.tone.as_ref(),
            self.mask.as_ref().map(|(mask, reference)| Fill {
                mask,
                reference: reference.view(),
            }),
            self.frame_shape,
            fronts,
            |phi| out.push(labeling.label_embedding(phi)),
        )?;
        Ok(out)
    }

    /// `||phi(s) - phi(s_i*)||` (in the clustering space) of one front frame, for every proposition.
    pub fn distances(&mut self, front: ArrayView3<'_, u8>) -> crate::infer::Result<Vec<f64>> {
        let x = self.feature(front)?;
        Ok(self.labeling.distances(x.view()))
    }
}

/// Checks, crops and embeds frames in batches, handing each embedding row to `each`.
fn embed_frames(
    embedder: &mut dyn Embedder,
    crop: Option<PixelBox>,
    tone: Option<&Tone>,
    fill: Option<Fill<'_>>,
    frame_shape: Option<(usize, usize)>,
    fronts: &[ArrayView3<'_, u8>],
    mut each: impl FnMut(ndarray::ArrayView1<'_, f32>),
) -> crate::infer::Result<()> {
    for (i, f) in fronts.iter().enumerate() {
        let (h, w, c) = f.dim();
        if c != 3 || frame_shape.is_some_and(|s| s != (h, w)) {
            let (eh, ew) = frame_shape.unwrap_or((h, w));
            return Err(Error::LabelFrameShape {
                frame: i,
                got: vec![h, w, c],
                expected: vec![eh, ew, 3],
            });
        }
    }
    let dim = embedder.dim();
    for chunk in fronts.chunks(LABEL_BATCH) {
        let e = super::pipeline::embed_batch(chunk, embedder, crop, tone, fill, dim)?;
        e.rows().into_iter().for_each(&mut each);
    }
    Ok(())
}

impl crate::env::Labeler for InferredLabeler {
    /// `L(s)` of `obs.front_rgb`; `info` (poses, evaluation only) is never read.
    fn labels(
        &mut self,
        obs: &crate::env::Observation,
        _info: &crate::env::Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        self.label_frame(obs.front_rgb.view())
            .map_err(|e| crate::env::Error::Labeler(Box::new(e)))
    }

    /// [`InferredLabeler::label_in`] on `obs.front_rgb`; `info` is never read.
    fn labels_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &crate::env::Observation,
        _info: &crate::env::Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        self.label_in(rm, u, obs.front_rgb.view())
            .map_err(|e| crate::env::Error::Labeler(Box::new(e)))
    }

    /// [`InferredLabeler::begin_take`] on the episode's first front frame.
    fn begin_episode(&mut self, obs: &crate::env::Observation) -> crate::env::Result<()> {
        self.begin_take(obs.front_rgb.view())
            .map_err(|e| crate::env::Error::Labeler(Box::new(e)))
    }

    /// [`InferredLabeler::scene_state`] on `obs.front_rgb`; `info` is never read.
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &crate::env::Observation,
        _info: &crate::env::Info,
    ) -> crate::env::Result<Option<StateId>> {
        InferredLabeler::scene_state(self, rm, u, obs.front_rgb.view())
            .map_err(|e| crate::env::Error::Labeler(Box::new(e)))
    }
}

/// What [`infer_dataset_dir`] runs: `rmi infer`'s options without the command line.
#[derive(Clone, Debug)]
pub struct InferConfig {
    /// phi: `thumbnail`, `efficientnet-lite0` or `resnet50`.
    pub embedder: String,
    /// Weights of a CNN embedder (default: the backbone's pretrained file).
    pub weights: Option<PathBuf>,
    /// A CNN embedder randomly initialised, on purpose (excludes `weights`).
    pub random_weights: bool,
    /// Cells per side of the thumbnail embedder.
    pub grid: usize,
    /// A CNN embedder's Gaussian low-pass before its backbone, in pixels (0: none).
    pub cnn_blur: f32,
    /// The inference parameters. `params.crop: None` means the default crop: for datasets
    /// recorded by `rmi demos`, the table region seen by the front camera; otherwise (or
    /// with `full_frame`) the whole frame.
    pub params: InferenceParams,
    /// Whole frames, no default table crop (ignored when `params.crop` is given).
    pub full_frame: bool,
    /// The camera of an HDF5 recording (`obs/<key>`); see [`OpenOptions::image_key`].
    pub image_key: Option<String>,
}

impl Default for InferConfig {
    fn default() -> Self {
        InferConfig {
            embedder: "thumbnail".into(),
            weights: None,
            random_weights: false,
            grid: 16,
            cnn_blur: 0.0,
            params: InferenceParams::default(),
            full_frame: false,
            image_key: None,
        }
    }
}

/// Infers the reward machine from a recording, as `rmi infer --demos PATH` does, and
/// returns the result with the artefact an agent needs ([`Inference`]).
///
/// PATH is anything [`Recording::open`] reads: a dataset of `rmi demos` (validated first;
/// it gives the task and the default crop, the table seen by its front camera), folders
/// of PNG/JPEG frames, video files or a robomimic-style HDF5 file (`cfg.image_key`). A
/// recording without rmi's camera metadata is cropped by `params.crop` or not at all.
/// Each demonstration's frames are decoded, cropped and embedded in turn; the prototype
/// frames are read again at the end (with the top-view frame of the same name, when the
/// recording has a `top/` folder).
pub fn infer_dataset_dir(
    demos: &Path,
    cfg: &InferConfig,
) -> crate::infer::Result<(InferenceResult, Inference)> {
    let recording = Recording::open(
        demos,
        &OpenOptions {
            image_key: cfg.image_key.clone(),
        },
    )?;
    if recording.is_empty() {
        return Err(Error::EmptyDataset);
    }
    let meta = recording.meta();
    let params = InferenceParams {
        crop: match (cfg.params.crop, cfg.full_frame) {
            (Some(b), _) => Some(b),
            (None, true) => None,
            (None, false) => meta.map(|m| super::crop::table_box(&m.cameras.front)),
        },
        ..cfg.params.clone()
    };
    let spec = EmbedderSpec::resolve(
        &cfg.embedder,
        cfg.weights.as_deref(),
        cfg.random_weights,
        cfg.grid,
    )?
    .with_blur(cfg.cnn_blur)?;
    let mut embedder = spec.build()?;
    // Step 0's thumbnails: a thumbnail embedder's own phi, else a thumbnail beside it.
    let (mask_grid, phi_is_thumbnail) = match spec {
        EmbedderSpec::Thumbnail { grid } => (grid, true),
        _ => (MASK_GRID, false),
    };
    let mut thumbnail = ThumbnailEmbedder::new(mask_grid)?;
    let mut features = Vec::with_capacity(recording.len());
    let mut thumbs = Vec::with_capacity(recording.len());
    let mut tones = Vec::with_capacity(recording.len());
    // Step 0's alignment: every take's first frame against the recording's first.
    let firsts: Vec<Array3<u8>> = (0..recording.len())
        .map(|d| recording.frame(d, 0))
        .collect::<Result<_, _>>()?;
    let first = &firsts[0];
    let views_of = {
        let views: Vec<ArrayView3<'_, u8>> = firsts.iter().map(|f| f.view()).collect();
        align_takes(&views, params.crop, params.take_align)
    };
    let align_reference = views_of
        .shifts
        .iter()
        .any(|s| !s.is_zero())
        .then(|| first.clone());
    let params = InferenceParams {
        crop: views_of.base,
        ..params
    };
    let tone_reference = match params.take_tone {
        true => {
            let cropped = match params.crop {
                Some(c) => c.apply(first.view())?,
                None => first.view(),
            };
            let t = ThumbnailEmbedder::new(TONE_GRID)?.embed_frames(&[cropped])?;
            Some(t.row(0).to_vec())
        }
        false => None,
    };
    for (d, frames) in recording.demos().enumerate() {
        let frames = frames?;
        if frames.len() < MIN_FRAMES {
            return Err(recording.too_few_frames(d, frames.len(), MIN_FRAMES).into());
        }
        let crop = views_of.crop(d);
        tones.push(match params.take_tone {
            true => take_tone(frames[0].view(), crop, first.view(), params.crop)?,
            false => None,
        });
        let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
        features.push(embed_demo_filled(
            d,
            &views,
            embedder.as_mut(),
            crop,
            tones[d].as_ref(),
            None,
            params.batch_size,
        )?);
        if params.transient_mask && !phi_is_thumbnail {
            thumbs.push(embed_demo_filled(
                d,
                &views,
                &mut thumbnail,
                crop,
                tones[d].as_ref(),
                None,
                params.batch_size,
            )?);
        }
    }
    let mut mask_fill = None;
    let mut found = None;
    if params.transient_mask {
        found = learn_mask(
            if phi_is_thumbnail { &features } else { &thumbs },
            mask_grid,
        );
    }
    if let Some((mask, _)) = found.as_ref().filter(|(m, _)| !m.is_empty()) {
        let reference = first.clone();
        let cropped = match params.crop {
            Some(c) => c.apply(reference.view())?.to_owned(),
            None => reference.clone(),
        };
        if phi_is_thumbnail {
            // A thumbnail of the filled frames is the thumbnail with the reference's cells.
            let row = features[0].row(0).to_owned();
            for f in &mut features {
                mask.fill_thumbnails(f, row.view());
            }
        } else {
            let fill = Fill {
                mask,
                reference: cropped.view(),
            };
            for (d, frames) in recording.demos().enumerate() {
                let frames = frames?;
                let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
                features[d] = embed_demo_filled(
                    d,
                    &views,
                    embedder.as_mut(),
                    views_of.crop(d),
                    tones[d].as_ref(),
                    Some(fill),
                    params.batch_size,
                )?;
            }
        }
        mask_fill = Some(MaskFill {
            mask: mask.clone(),
            reference,
        });
    }
    let mut result = infer_from_features(&features, &params)?;
    result.set_mask(found);
    result.tones = tones;
    result.shifts = views_of.shifts;
    let mut prototypes = Vec::with_capacity(result.prototypes.len());
    for p in &result.prototypes {
        prototypes.push(PrototypeImages {
            front: recording.frame(p.demo, p.frame)?,
            top: recording.top_frame(p.demo, p.frame)?,
        });
    }
    let inference = Inference {
        format_version: INFERENCE_VERSION,
        task: meta.map(|m| m.task.clone()),
        task_spec: meta.map(|m| m.task_spec.clone()),
        rm: result.rm.clone(),
        labeling: result.labeling.clone(),
        embedder: spec,
        crop: params.crop,
        prototypes,
        transient_mask: mask_fill,
        tone_reference,
        align_reference,
    };
    Ok((result, inference))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_json_reads_every_float_bit_for_bit() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let values: Vec<f64> = (0..4000)
            .map(|k| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let v = (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                v * 10f64.powi(k % 9 - 4)
            })
            .chain([0.0, -0.0, 1.0, 1e-300, 5e-324, f64::MAX, -2.5e10])
            .collect();
        let text = serde_json::to_string(&serde_json::json!({
            "values": values, "n": 3, "s": "a \"1.5\" \\ 2e3", "nested": [[0.1, -7.25e-8]]
        }))
        .unwrap();
        #[derive(Deserialize)]
        struct T {
            values: Vec<f64>,
            n: u32,
            s: String,
            nested: Vec<Vec<f64>>,
        }
        let t: T = from_json_exact(&text).unwrap();
        assert_eq!(t.values.len(), values.len());
        for (a, b) in t.values.iter().zip(&values) {
            assert_eq!(a.to_bits(), b.to_bits(), "{b:e}");
        }
        assert_eq!((t.n, t.s.as_str()), (3, "a \"1.5\" \\ 2e3"));
        assert_eq!(t.nested, vec![vec![0.1, -7.25e-8]]);
        assert!(from_json_exact::<T>("{\"values\": [1.0,]}").is_err());
    }

    #[test]
    fn file_names_stay_inside_the_folder() {
        assert!(check_relative("prototypes/u0_front.png").is_ok());
        for bad in ["", "/etc/passwd", "../x.png", "prototypes/../../x"] {
            assert!(check_relative(bad).is_err(), "{bad}");
        }
    }
}
