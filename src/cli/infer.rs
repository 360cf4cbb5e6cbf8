//! `rmi infer`: infer a reward machine from a directory of demonstrations and write it with its prototypes and report.

use std::path::{Path, PathBuf};

use ndarray::Array3;

use crate::infer::{
    embed_demo, infer_from_features, InferenceParams, NeighbourSearch, PixelBox, ThumbnailEmbedder,
};
use crate::rm::DotOptions;
use crate::Error;

/// Infer a reward machine from recorded demonstrations.
///
/// Until the dataset reader of the demonstration recorder is wired in, DIR holds one
/// sub-directory per demonstration (sorted by name), each with its frames as PNG files
/// in `front/` (or directly inside it), sorted by name; a `top/` folder with the same
/// file names, if present, gives the top-view prototypes.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Directory of demonstrations.
    #[arg(long)]
    pub demos: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// DBSCAN epsilon_cluster (default: automatic, from the k-distances).
    #[arg(long)]
    pub eps: Option<f64>,
    /// DBSCAN min points (default: automatic, from the shortest dwell).
    #[arg(long)]
    pub min_points: Option<usize>,
    /// Labeling threshold kappa (default: automatic, the largest keeping propositions exclusive).
    #[arg(long)]
    pub kappa: Option<f64>,
    /// Reduce the embeddings to this many principal components before clustering.
    #[arg(long)]
    pub pca: Option<usize>,
    /// Cells per side of the thumbnail embedder.
    #[arg(long, default_value_t = 16)]
    pub grid: usize,
    /// Feature extractor phi: `thumbnail` (deterministic grid of mean colours, no network)
    /// or a pretrained CNN through ONNX Runtime: `efficientnet-lite0`, `resnet50`.
    #[arg(long, default_value = "thumbnail")]
    pub embedder: String,
    /// Weights of the CNN embedder (default: the backbone's pretrained file).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Crop box applied to every frame, as x,y,width,height in pixels. By default, for
    /// datasets recorded by `rmi demos`, the table region seen by the front camera
    /// (from the camera model in meta.json); otherwise the whole frame.
    #[arg(long, value_parser = parse_box, conflicts_with = "full_frame")]
    pub crop: Option<PixelBox>,
    /// Use whole frames (no default table crop).
    #[arg(long)]
    pub full_frame: bool,
    /// Shaping discount factor written into the reward machine (eq. 6-7).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Report frames with two propositions true instead of failing.
    #[arg(long)]
    pub allow_overlap: bool,
}

fn parse_box(s: &str) -> Result<PixelBox, String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("{t:?} is not a pixel count; expected x,y,width,height"))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, width, height] => Ok(PixelBox {
            x: *x,
            y: *y,
            width: *width,
            height: *height,
        }),
        _ => Err(format!(
            "expected 4 numbers x,y,width,height, found {}",
            v.len()
        )),
    }
}

fn sorted_entries(dir: &Path, want_dirs: bool) -> crate::Result<Vec<PathBuf>> {
    let rd =
        std::fs::read_dir(dir).map_err(|e| Error::io(format!("reading {}", dir.display()), e))?;
    let mut v = Vec::new();
    for entry in rd {
        let p = entry
            .map_err(|e| Error::io(format!("reading {}", dir.display()), e))?
            .path();
        let is_png = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if (want_dirs && p.is_dir()) || (!want_dirs && p.is_file() && is_png) {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

fn frame_dir(demo: &Path) -> PathBuf {
    let front = demo.join("front");
    if front.is_dir() {
        front
    } else {
        demo.to_path_buf()
    }
}

/// Reads a PNG as an (H, W, 3) RGB array, rows top-down.
pub fn read_png(path: &Path) -> crate::Result<Array3<u8>> {
    let img = image::open(path)
        .map_err(|e| {
            Error::Usage(format!(
                "{}: not a readable image ({e}); re-record this demonstration",
                path.display()
            ))
        })?
        .to_rgb8();
    let (w, h) = img.dimensions();
    Array3::from_shape_vec((h as usize, w as usize, 3), img.into_raw())
        .map_err(|e| Error::Usage(format!("{}: bad image buffer ({e})", path.display())))
}

fn write(path: &Path, text: &str) -> crate::Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(format!("writing {}", path.display()), e))
}

fn save_png(frame: &Array3<u8>, path: &Path) -> crate::Result<()> {
    let (h, w, _) = frame.dim();
    let img = image::RgbImage::from_raw(w as u32, h as u32, frame.iter().copied().collect())
        .ok_or_else(|| {
            Error::Usage(format!(
                "{}: frame buffer has the wrong size",
                path.display()
            ))
        })?;
    img.save(path)
        .map_err(|e| Error::Usage(format!("writing {}: {e}", path.display())))
}

/// Opens (and so validates) every demonstration written by `rmi demos` (those with a
/// meta.json; plain folders of PNGs have none) and returns the first one's front camera: the
/// default crop comes from it. A broken demonstration is an error naming the file, never a
/// silent fall-back to the full frame.
fn recorded_front_camera(
    demo_dirs: &[PathBuf],
) -> crate::Result<Option<crate::render::CameraModel>> {
    let mut camera = None;
    for d in demo_dirs {
        if d.join("meta.json").exists() {
            let demo = crate::demo::Demo::open(d)?;
            camera.get_or_insert(demo.meta.cameras.front);
        }
    }
    Ok(camera)
}

/// Runs `rmi infer`.
pub fn run(args: Args) -> crate::Result<()> {
    let demo_dirs = sorted_entries(&args.demos, true)?;
    if demo_dirs.is_empty() {
        return Err(crate::infer::Error::EmptyDataset.into());
    }
    let camera = recorded_front_camera(&demo_dirs)?;
    let params = InferenceParams {
        eps: args.eps,
        min_points: args.min_points,
        kappa: args.kappa,
        pca_dim: args.pca,
        search: NeighbourSearch::Auto,
        gamma: args.gamma,
        allow_overlap: args.allow_overlap,
        crop: match (args.crop, args.full_frame) {
            (Some(b), _) => Some(b),
            (None, true) => None,
            (None, false) => camera.as_ref().map(crate::infer::crop::table_box),
        },
        batch_size: 32,
    };
    let mut embedder: Box<dyn crate::infer::Embedder> = match args.embedder.as_str() {
        "thumbnail" => Box::new(ThumbnailEmbedder::new(args.grid)?),
        name => Box::new(crate::nn::embedder::CnnEmbedder::new(
            crate::nn::backbone::BackboneKind::parse(name)?,
            args.weights.as_deref(),
        )?),
    };
    let mut features = Vec::new();
    let mut frame_files = Vec::new();
    for (d, dir) in demo_dirs.iter().enumerate() {
        let files = sorted_entries(&frame_dir(dir), false)?;
        let frames: Vec<Array3<u8>> = files
            .iter()
            .map(|f| read_png(f))
            .collect::<crate::Result<_>>()?;
        let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
        if frames.len() < crate::infer::pipeline::MIN_FRAMES {
            return Err(crate::infer::Error::TooFewFrames {
                demo: d,
                frames: frames.len(),
                needed: crate::infer::pipeline::MIN_FRAMES,
            }
            .into());
        }
        features.push(embed_demo(
            d,
            &views,
            embedder.as_mut(),
            params.crop,
            params.batch_size,
        )?);
        frame_files.push(files);
    }
    let result = infer_from_features(&features, &params)?;

    std::fs::create_dir_all(args.out.join("prototypes"))
        .map_err(|e| Error::io(format!("creating {}", args.out.display()), e))?;
    write(&args.out.join("rm.json"), &result.rm.to_json())?;
    write(
        &args.out.join("rm.txt"),
        &result.rm.to_reward_machines_text()?,
    )?;
    let dot_path = args.out.join("rm.dot");
    write(&dot_path, &result.rm.to_dot(DotOptions::default()))?;
    let picture = std::process::Command::new("dot")
        .arg("-Tpng")
        .arg(&dot_path)
        .arg("-o")
        .arg(args.out.join("rm.png"))
        .status();
    if !picture.is_ok_and(|s| s.success()) {
        eprintln!(
            "note: Graphviz `dot` is not available; rm.png was not drawn (rm.dot is written)"
        );
    }
    for (i, p) in result.prototypes.iter().enumerate() {
        let front = &frame_files[p.demo][p.frame];
        save_png(
            &read_png(front)?,
            &args.out.join(format!("prototypes/u{i}_front.png")),
        )?;
        if let Some(name) = front.file_name() {
            let top = demo_dirs[p.demo].join("top").join(name);
            if top.is_file() {
                save_png(
                    &read_png(&top)?,
                    &args.out.join(format!("prototypes/u{i}_top.png")),
                )?;
            }
        }
    }
    let params_json = serde_json::json!({ "requested": params, "chosen": result.params });
    write(
        &args.out.join("params.json"),
        &serde_json::to_string_pretty(&params_json).expect("plain data"),
    )?;
    write(
        &args.out.join("labeling.json"),
        &serde_json::to_string(&result.labeling).expect("plain data"),
    )?;
    let report = result.report();
    write(&args.out.join("report.txt"), &report)?;
    print!("{report}");
    println!("wrote {}", args.out.display());
    Ok(())
}
