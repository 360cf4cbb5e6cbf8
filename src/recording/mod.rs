//! Demonstration recordings as sequences of RGB frames, whatever made them: rmi datasets, folders of PNG/JPEG frames, video files (through ffmpeg) and robomimic-style HDF5 files.
//!
//! [`Recording::open`] looks at a path and tells its format ([`Format`]):
//!
//! - a folder of folders, one per demonstration (sorted by name), each holding its frames
//!   as PNG or JPEG files in `front/` or directly inside it, in name order: a dataset of
//!   `rmi demos` when the folders have a `meta.json` (validated, and giving the task and
//!   the front camera, so the default crop), otherwise frames from any tool;
//! - a video file (mp4, webm, mkv, mov, avi, ...), one demonstration, or a folder of
//!   video files, one demonstration each in name order; decoded by Debian's `ffmpeg`
//!   ([`video`]);
//! - an HDF5 file in robomimic's layout, `data/demo_<k>/obs/<camera>_image` of shape
//!   `(T, H, W, 3)` uint8, one demonstration per `demo_<k>` in order of `k`, the camera
//!   picked by `image_key` ([`robomimic`]).
//!
//! Names are ordered "naturally": digit runs compare as numbers, so `frame_2.png` comes
//! before `frame_10.png` and `demo_2` before `demo_10` (zero-padded names keep their order).
//! Frames are decoded one demonstration at a time ([`Recording::demos`]); every frame of a
//! recording must have the size of its first frame. Every problem is an [`Error`] naming the
//! file (and frame) and what to do about it.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use ndarray::Array3;

use crate::demo::DemoMeta;

pub mod robomimic;
pub mod video;

/// File extensions read as frames of an image folder.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];
/// File extensions read as videos (through ffmpeg).
pub const VIDEO_EXTENSIONS: &[&str] = &[
    "mp4", "m4v", "mov", "mkv", "webm", "avi", "mpg", "mpeg", "ogv", "wmv", "flv", "ts",
];
/// File extensions read as HDF5 (any file starting with HDF5's signature is, too).
pub const HDF5_EXTENSIONS: &[&str] = &["hdf5", "h5", "he5"];

const FORMATS_HELP: &str = "rmi reads a dataset of `rmi demos`, a folder of folders of PNG/JPEG frames (one folder per demonstration), a video file or a folder of video files (one per demonstration), or a robomimic-style HDF5 file";

/// `Result` with this module's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of reading recordings: each names the file (and the frame) and what to do.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: no such file or folder; {FORMATS_HELP}", path.display())]
    NotFound { path: PathBuf },
    #[error("{}: no demonstrations found (expected demo_NNN folders of frames, video files or an HDF5 file; record some with `rmi demos --task TASK --out {}`)", path.display(), path.display())]
    Empty { path: PathBuf },
    #[error("{}: {problem}; {fix}", path.display())]
    Layout {
        path: PathBuf,
        problem: String,
        fix: String,
    },
    #[error("{}: not a readable image ({reason}); replace or remove the file", path.display())]
    Image { path: PathBuf, reason: String },
    #[error("{frame_name} is {got_width}x{got_height} pixels, but {first} is {width}x{height}: every frame of a recording must have one size; resize them to one size (e.g. ffmpeg -i IN -vf scale={width}:{height} OUT)")]
    MixedSizes {
        /// The frame: its file, or its video or HDF5 dataset and index.
        frame_name: String,
        got_width: usize,
        got_height: usize,
        first: String,
        width: usize,
        height: usize,
    },
    #[error("{source_name} has {frames} frames; inference needs at least {needed} per demonstration (a rest, a motion and a rest need many more)")]
    TooFewFrames {
        source_name: String,
        frames: usize,
        needed: usize,
    },
    #[error("{}: reading videos needs ffmpeg, which was not found on PATH ({reason}); install it (apt-get install ffmpeg; bash scripts/setup.sh does) or convert the video to a folder of PNG frames", path.display())]
    FfmpegMissing { path: PathBuf, reason: String },
    #[error("{}: ffmpeg could not decode the video ({problem}); check that the file plays (ffprobe {}) or re-encode it (ffmpeg -i IN -c:v libx264 OUT.mp4)", path.display(), path.display())]
    Video { path: PathBuf, problem: String },
    #[error("{}: {problem}; {fix}", path.display())]
    Hdf5 {
        path: PathBuf,
        problem: String,
        fix: String,
    },
    #[error("{}: {group} has no dataset {key:?}; it has {}; pass one of the camera images with --image-key", path.display(), keys_text(.keys))]
    MissingImageKey {
        path: PathBuf,
        group: String,
        key: String,
        keys: Vec<String>,
    },
    #[error(transparent)]
    Io(#[from] crate::io_error::IoError),
    /// An rmi recording (a folder with meta.json) that is damaged.
    #[error(transparent)]
    Demo(#[from] crate::demo::DatasetError),
}

fn keys_text(keys: &[String]) -> String {
    if keys.is_empty() {
        "no datasets".into()
    } else {
        keys.join(", ")
    }
}

/// How a recording is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// A dataset of `rmi demos` (meta.json, front/ and top/ PNG frames).
    RmiDataset,
    /// Folders of PNG or JPEG frames from another tool, one per demonstration.
    ImageFolders,
    /// Video files decoded by ffmpeg, one per demonstration.
    Videos,
    /// A robomimic-style HDF5 file.
    Hdf5,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::RmiDataset => "an rmi dataset",
            Format::ImageFolders => "folders of image frames",
            Format::Videos => "video files",
            Format::Hdf5 => "a robomimic HDF5 file",
        })
    }
}

/// Options of [`Recording::open`].
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// The HDF5 dataset of each demonstration's `obs` group to read (`agentview_image`;
    /// `agentview` means the same). Without it, the only `*_image` dataset there is.
    /// Refused for other formats.
    pub image_key: Option<String>,
}

/// Where one demonstration's frames are.
#[derive(Clone, Debug)]
enum Source {
    /// Frame files in name order, and the folder of the top-view frames of the same names.
    Images {
        dir: PathBuf,
        files: Vec<PathBuf>,
        top: Option<PathBuf>,
    },
    Video {
        file: PathBuf,
    },
    Hdf5 {
        file: PathBuf,
        dataset: String,
    },
}

/// A recording: its format, its demonstrations' sources and, for an rmi dataset, the
/// first demonstration's metadata.
#[derive(Clone, Debug)]
pub struct Recording {
    path: PathBuf,
    format: Format,
    meta: Option<DemoMeta>,
    demos: Vec<Source>,
}

impl Recording {
    /// Finds the format of `path` and lists its demonstrations, validating every
    /// demonstration of an rmi dataset (its meta.json, arrays and frame files). Frames are
    /// not decoded yet.
    pub fn open(path: impl AsRef<Path>, opts: &OpenOptions) -> crate::recording::Result<Recording> {
        let path = path.as_ref();
        if !path.exists() {
            return Err(Error::NotFound {
                path: path.to_path_buf(),
            });
        }
        let rec = if path.is_file() {
            Self::open_file(path, opts)?
        } else {
            Self::open_dir(path)?
        };
        if rec.format != Format::Hdf5 && opts.image_key.is_some() {
            return Err(Error::Layout {
                path: path.to_path_buf(),
                problem: format!(
                    "--image-key applies to HDF5 files only, and this recording is {}",
                    rec.format
                ),
                fix: "leave --image-key out".into(),
            });
        }
        Ok(rec)
    }

    fn open_file(path: &Path, opts: &OpenOptions) -> crate::recording::Result<Recording> {
        if has_extension(path, HDF5_EXTENSIONS) || robomimic::has_signature(path) {
            let demos = robomimic::list(path, opts.image_key.as_deref())?;
            return Ok(Recording {
                path: path.to_path_buf(),
                format: Format::Hdf5,
                meta: None,
                demos: demos
                    .into_iter()
                    .map(|dataset| Source::Hdf5 {
                        file: path.to_path_buf(),
                        dataset,
                    })
                    .collect(),
            });
        }
        if has_extension(path, VIDEO_EXTENSIONS) {
            return Ok(Recording {
                path: path.to_path_buf(),
                format: Format::Videos,
                meta: None,
                demos: vec![Source::Video {
                    file: path.to_path_buf(),
                }],
            });
        }
        Err(Error::Layout {
            path: path.to_path_buf(),
            problem: "not a format rmi reads (by its name and contents)".into(),
            fix: format!(
                "{FORMATS_HELP} (videos: .{}; HDF5: .{})",
                VIDEO_EXTENSIONS.join(", ."),
                HDF5_EXTENSIONS.join(", .")
            ),
        })
    }

    fn open_dir(path: &Path) -> crate::recording::Result<Recording> {
        let (dirs, files) = entries(path)?;
        let dirs: Vec<PathBuf> = dirs
            .into_iter()
            .filter(|d| {
                let unfinished = name_of(d).ends_with(".part");
                if unfinished {
                    tracing::warn!("skipping the unfinished recording {}", d.display());
                }
                !unfinished
            })
            .collect();
        let videos: Vec<PathBuf> = files
            .iter()
            .filter(|f| has_extension(f, VIDEO_EXTENSIONS))
            .cloned()
            .collect();
        let images = files
            .iter()
            .filter(|f| has_extension(f, IMAGE_EXTENSIONS))
            .count();
        let hdf5: Vec<&PathBuf> = files
            .iter()
            .filter(|f| has_extension(f, HDF5_EXTENSIONS))
            .collect();
        if !dirs.is_empty() && !videos.is_empty() {
            return Err(Error::Layout {
                path: path.to_path_buf(),
                problem: format!(
                    "holds both demonstration folders ({}, ...) and video files ({}, ...)",
                    name_of(&dirs[0]),
                    name_of(&videos[0])
                ),
                fix: "keep one kind of recording per folder".into(),
            });
        }
        if !videos.is_empty() {
            return Ok(Recording {
                path: path.to_path_buf(),
                format: Format::Videos,
                meta: None,
                demos: videos
                    .into_iter()
                    .map(|file| Source::Video { file })
                    .collect(),
            });
        }
        if dirs.is_empty() {
            return Err(no_demonstration_folders(
                path,
                images,
                hdf5.first().copied(),
            ));
        }
        // Folders of frames; those with a meta.json were recorded by rmi and are validated.
        let mut meta = None;
        let mut recorded = 0;
        let mut demos = Vec::with_capacity(dirs.len());
        for d in &dirs {
            let (source, demo_meta) = image_folder(d)?;
            if let Some(m) = demo_meta {
                meta.get_or_insert(m);
                recorded += 1;
            }
            demos.push(source);
        }
        Ok(Recording {
            path: path.to_path_buf(),
            format: if recorded > 0 {
                Format::RmiDataset
            } else {
                Format::ImageFolders
            },
            meta,
            demos,
        })
    }

    /// The path it was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn format(&self) -> Format {
        self.format
    }

    /// The first recorded demonstration's metadata (task, cameras): rmi datasets only.
    pub fn meta(&self) -> Option<&DemoMeta> {
        self.meta.as_ref()
    }

    /// Number of demonstrations.
    pub fn len(&self) -> usize {
        self.demos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.demos.is_empty()
    }

    /// Where demonstration `d` is, for messages: its folder, video file or HDF5 dataset.
    pub fn demo_name(&self, d: usize) -> String {
        match &self.demos[d] {
            Source::Images { dir, .. } => dir.display().to_string(),
            Source::Video { file } => file.display().to_string(),
            Source::Hdf5 { file, dataset } => format!("{}:{dataset}", file.display()),
        }
    }

    /// Where frame `t` of demonstration `d` is, for messages.
    fn frame_name(&self, d: usize, t: usize) -> String {
        match &self.demos[d] {
            Source::Images { files, .. } => files[t].display().to_string(),
            _ => format!("{} frame {t}", self.demo_name(d)),
        }
    }

    /// Decodes every frame of demonstration `d`, (H, W, 3) RGB, rows top-down, checking
    /// that they all have one size.
    pub fn read_demo(&self, d: usize) -> crate::recording::Result<Vec<Array3<u8>>> {
        let frames = match &self.demos[d] {
            Source::Images { files, .. } => files
                .iter()
                .map(|f| read_image(f))
                .collect::<crate::recording::Result<Vec<_>>>()?,
            Source::Video { file } => video::decode(file)?,
            Source::Hdf5 { file, dataset } => robomimic::read(file, dataset)?,
        };
        if let Some(first) = frames.first() {
            let (h, w, _) = first.dim();
            check_sizes(
                &frames,
                (h, w),
                || self.frame_name(d, 0),
                |t| self.frame_name(d, t),
            )?;
        }
        Ok(frames)
    }

    /// Every demonstration's frames, one demonstration at a time, each checked to have
    /// the size of the first demonstration's first frame.
    pub fn demos(&self) -> impl Iterator<Item = crate::recording::Result<Vec<Array3<u8>>>> + '_ {
        let mut size: Option<(usize, usize)> = None;
        (0..self.len()).map(move |d| {
            let frames = self.read_demo(d)?;
            if let Some(f) = frames.first() {
                let (h, w, _) = f.dim();
                let want = *size.get_or_insert((h, w));
                check_sizes(
                    &frames,
                    want,
                    || self.frame_name(0, 0),
                    |t| self.frame_name(d, t),
                )?;
            }
            Ok(frames)
        })
    }

    /// Frame `t` of demonstration `d` (for prototypes: a video is decoded again).
    pub fn frame(&self, d: usize, t: usize) -> crate::recording::Result<Array3<u8>> {
        match &self.demos[d] {
            Source::Images { files, .. } => match files.get(t) {
                Some(f) => read_image(f),
                None => Err(self.no_frame(d, t, files.len())),
            },
            Source::Video { file } => {
                let mut frames = video::decode(file)?;
                let n = frames.len();
                if t < n {
                    Ok(frames.swap_remove(t))
                } else {
                    Err(self.no_frame(d, t, n))
                }
            }
            Source::Hdf5 { file, dataset } => robomimic::read_frame(file, dataset, t),
        }
    }

    fn no_frame(&self, d: usize, t: usize, n: usize) -> crate::recording::Error {
        Error::Layout {
            path: PathBuf::from(self.demo_name(d)),
            problem: format!("has {n} frames, no frame {t}"),
            fix: "the recording changed while it was read; read it again".into(),
        }
    }

    /// The top-down frame recorded with frame `t` of demonstration `d`: the file of the
    /// same name in the demonstration's `top/` folder, when there is one.
    pub fn top_frame(&self, d: usize, t: usize) -> crate::recording::Result<Option<Array3<u8>>> {
        let Source::Images {
            files,
            top: Some(top),
            ..
        } = &self.demos[d]
        else {
            return Ok(None);
        };
        let Some(name) = files.get(t).and_then(|f| f.file_name()) else {
            return Ok(None);
        };
        let p = top.join(name);
        if p.is_file() {
            read_image(&p).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The error for a demonstration with too few frames, naming it.
    pub fn too_few_frames(
        &self,
        d: usize,
        frames: usize,
        needed: usize,
    ) -> crate::recording::Error {
        Error::TooFewFrames {
            source_name: self.demo_name(d),
            frames,
            needed,
        }
    }
}

fn check_sizes(
    frames: &[Array3<u8>],
    (h, w): (usize, usize),
    first: impl Fn() -> String,
    name: impl Fn(usize) -> String,
) -> Result<(), Error> {
    for (t, f) in frames.iter().enumerate() {
        let (fh, fw, _) = f.dim();
        if (fh, fw) != (h, w) {
            return Err(Error::MixedSizes {
                frame_name: name(t),
                got_width: fw,
                got_height: fh,
                first: first(),
                width: w,
                height: h,
            });
        }
    }
    Ok(())
}

/// Reads a PNG or JPEG file as an (H, W, 3) RGB array, rows top-down, as
/// [`crate::frame_io::read_rgb`] converts it (gray converted, transparency refused).
pub fn read_image(path: &Path) -> crate::recording::Result<Array3<u8>> {
    crate::frame_io::read_rgb(path).map_err(|e| Error::Image {
        path: e.path,
        reason: e.reason,
    })
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn has_extension(p: &Path, exts: &[&str]) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

/// Why a folder with no demonstration folders and no videos is not a recording: loose image
/// files, HDF5 files (pass the file itself), or nothing at all.
fn no_demonstration_folders(path: &Path, images: usize, hdf5: Option<&PathBuf>) -> Error {
    if images > 0 {
        return Error::Layout {
            path: path.to_path_buf(),
            problem: format!("holds {images} image files but no demonstration folders"),
            fix: "put each demonstration's frames in a folder of its own (DIR/demo_000/000000.png, DIR/demo_001/...) and pass DIR".into(),
        };
    }
    if let Some(h) = hdf5 {
        return Error::Layout {
            path: path.to_path_buf(),
            problem: "holds HDF5 files, not demonstration folders".into(),
            fix: format!("pass the HDF5 file itself (--demos {})", h.display()),
        };
    }
    Error::Empty {
        path: path.to_path_buf(),
    }
}

/// One demonstration folder of frames (in it, or in its `front/` folder; `top/` beside), and
/// its metadata when rmi recorded it (a `meta.json`, validated).
fn image_folder(d: &Path) -> crate::recording::Result<(Source, Option<crate::demo::DemoMeta>)> {
    let meta = if d.join("meta.json").exists() {
        Some(crate::demo::Demo::open(d)?.meta)
    } else {
        None
    };
    let front = d.join("front");
    let frame_dir = if front.is_dir() {
        front
    } else {
        d.to_path_buf()
    };
    let (_, files) = entries(&frame_dir)?;
    let files: Vec<PathBuf> = files
        .into_iter()
        .filter(|f| has_extension(f, IMAGE_EXTENSIONS))
        .collect();
    if files.is_empty() {
        return Err(Error::Layout {
            path: d.to_path_buf(),
            problem: "no PNG or JPEG frames in this demonstration folder (nor in a front/ folder inside it)".into(),
            fix: "add its frames or remove the folder".into(),
        });
    }
    let top = Some(d.join("top")).filter(|t| t.is_dir());
    Ok((
        Source::Images {
            dir: frame_dir,
            files,
            top,
        },
        meta,
    ))
}

/// The sub-folders and files of `dir` in natural name order, hidden entries left out.
fn entries(dir: &Path) -> crate::recording::Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| crate::io_error::IoError::new(format!("reading {}", dir.display()), e))?;
    let (mut dirs, mut files) = (Vec::new(), Vec::new());
    for entry in rd {
        let p = entry
            .map_err(|e| crate::io_error::IoError::new(format!("reading {}", dir.display()), e))?
            .path();
        if name_of(&p).starts_with('.') {
            continue;
        }
        if p.is_dir() {
            dirs.push(p);
        } else if p.is_file() {
            files.push(p);
        }
    }
    let by_name = |a: &PathBuf, b: &PathBuf| natural_cmp(&name_of(a), &name_of(b));
    dirs.sort_by(by_name);
    files.sort_by(by_name);
    Ok((dirs, files))
}

/// Natural order: runs of ASCII digits compare as numbers (then by length, so `07`
/// after `7`), everything else character by character.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut a, mut b) = (a, b);
    loop {
        match (a.chars().next(), b.chars().next()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(x), Some(y)) if x.is_ascii_digit() && y.is_ascii_digit() => {
                let da = a.len() - a.trim_start_matches(|c: char| c.is_ascii_digit()).len();
                let db = b.len() - b.trim_start_matches(|c: char| c.is_ascii_digit()).len();
                let (na, nb) = (&a[..da], &b[..db]);
                let (ta, tb) = (na.trim_start_matches('0'), nb.trim_start_matches('0'));
                let ord = ta
                    .len()
                    .cmp(&tb.len())
                    .then_with(|| ta.cmp(tb))
                    .then_with(|| na.len().cmp(&nb.len()));
                if ord != Ordering::Equal {
                    return ord;
                }
                a = &a[da..];
                b = &b[db..];
            }
            (Some(x), Some(y)) => {
                if x != y {
                    return x.cmp(&y);
                }
                a = &a[x.len_utf8()..];
                b = &b[y.len_utf8()..];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_compares_numbers_as_numbers() {
        let mut v = vec![
            "frame_10.png",
            "frame_2.png",
            "frame_1.png",
            "frame_02.png",
            "a",
            "demo_0",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "a",
                "demo_0",
                "frame_1.png",
                "frame_2.png",
                "frame_02.png",
                "frame_10.png"
            ]
        );
        let padded: Vec<String> = (0..120).map(|i| format!("{i:06}.png")).collect();
        let mut sorted = padded.clone();
        sorted.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(sorted, padded);
    }
}
