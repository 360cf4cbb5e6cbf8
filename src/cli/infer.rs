//! `rmi infer`: infer a reward machine from a directory of demonstrations and write it with its prototypes and report (the loadable [`Inference`] folder).

use std::path::PathBuf;

use rmi::infer::{
    infer_dataset_dir, write_inference_dir, InferConfig, InferenceParams, NeighbourSearch, PixelBox,
};

/// Infer a reward machine from recorded demonstrations.
///
/// PATH is a dataset of `rmi demos`, or a recording from another tool
/// ([`rmi::recording`]): a folder with one sub-folder of PNG/JPEG frames per
/// demonstration (in `front/` or directly inside it, in name order; a `top/` folder with
/// the same file names gives the top-view prototypes), a video file or a folder of video
/// files (one per demonstration, decoded by ffmpeg), or a robomimic-style HDF5 file
/// (`data/demo_<k>/obs/<camera>_image`, the camera picked by `--image-key`).
#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi infer --demos out/place2/demos --out out/place2/rm")]
pub struct Args {
    /// The demonstrations: a dataset folder, a folder of frame folders, a video file or a
    /// folder of videos, or an HDF5 file.
    #[arg(long)]
    pub demos: PathBuf,
    /// The camera of an HDF5 recording: the dataset `obs/KEY` of each demonstration
    /// (`agentview_image`, or `agentview`); by default the only `*_image` there is.
    #[arg(long)]
    pub image_key: Option<String>,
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
    /// Step 4b: merge one sub-goal's clusters of different takes while their means are
    /// closer than min(C D, max(S, D/2)), with this C (default 1: D, the smallest sub-goal
    /// change). 1.414 keeps takes laid out 2 cm apart in one state, where the default
    /// splits them, at the risk of merging two sub-goals (docs/robustness.md#the-merge-cap,
    /// docs/inference.md).
    #[arg(long, value_name = "C")]
    pub merge_cap: Option<f64>,
    /// Step 0 off: embed the frames as they are, without masking the image cells that
    /// change at one rest and again at the next (a demonstrator's arm resting in view;
    /// docs/inference.md#the-transient-mask).
    #[arg(long)]
    pub no_transient_mask: bool,
    /// Step 0's tone off: embed every take's colours as they are, without mapping them
    /// onto the first take's (takes under other light; docs/inference.md#the-takes-tone).
    #[arg(long)]
    pub no_take_tone: bool,
    /// Step 0's alignment off: read every take's frames where they are, without shifting
    /// them onto the first take's view (a camera moved between takes;
    /// docs/inference.md#the-takes-alignment).
    #[arg(long)]
    pub no_take_align: bool,
    /// Cells per side of the thumbnail embedder.
    #[arg(long, default_value_t = 16)]
    pub grid: usize,
    /// A CNN embedder's Gaussian low-pass before its backbone, as a standard deviation in
    /// pixels (0: none). It makes the pooled features vary less with a sub-pixel move of the
    /// view (docs/inference.md#the-embedder-phi).
    #[arg(long, value_name = "SIGMA", default_value_t = 0.0)]
    pub cnn_blur: f32,
    /// Feature extractor phi: `thumbnail` (deterministic grid of mean colours, no network)
    /// or a pretrained CNN through ONNX Runtime: `efficientnet-lite0`, `resnet50`.
    #[arg(long, default_value = "thumbnail")]
    pub embedder: String,
    /// Weights of the CNN embedder (default: the backbone's pretrained file; resnet50 has
    /// none bundled and needs this, or --random-weights).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// A randomly initialised CNN embedder, on purpose (instead of pretrained weights).
    #[arg(long, conflicts_with = "weights")]
    pub random_weights: bool,
    /// Crop box applied to every frame, as x,y,width,height in pixels (of the recording's
    /// frames). By default, for datasets recorded by `rmi demos`, the table region seen by
    /// the front camera (from the camera model in meta.json); for recordings from other
    /// tools (no camera metadata), the whole frame.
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
    /// Neighbour search of the clustering: `auto` (a KD-tree up to 16 dimensions, the exact
    /// projected index above), `kd-tree`, `projected` or `brute-force` (the quadratic
    /// reference; every choice gives the same result).
    #[arg(long, value_parser = parse_search, default_value = "auto")]
    pub neighbours: NeighbourSearch,
}

fn parse_search(s: &str) -> Result<NeighbourSearch, String> {
    match s {
        "auto" => Ok(NeighbourSearch::Auto),
        "kd-tree" => Ok(NeighbourSearch::KdTree),
        "projected" => Ok(NeighbourSearch::Projected),
        "brute-force" => Ok(NeighbourSearch::BruteForce),
        _ => Err(format!(
            "{s:?} is not a neighbour search; expected auto, kd-tree, projected or brute-force"
        )),
    }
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

/// Runs `rmi infer`.
pub fn run(args: Args) -> rmi::Result<()> {
    let cfg = InferConfig {
        embedder: args.embedder.clone(),
        weights: args.weights.clone(),
        random_weights: args.random_weights,
        cnn_blur: args.cnn_blur,
        grid: args.grid,
        params: InferenceParams {
            eps: args.eps,
            min_points: args.min_points,
            kappa: args.kappa,
            pca_dim: args.pca,
            search: args.neighbours,
            gamma: args.gamma,
            allow_overlap: args.allow_overlap,
            crop: args.crop,
            batch_size: 32,
            merge_cap: args.merge_cap,
            transient_mask: !args.no_transient_mask,
            take_tone: !args.no_take_tone,
            take_align: !args.no_take_align,
        },
        full_frame: args.full_frame,
        image_key: args.image_key.clone(),
    };
    let (result, inference) = infer_dataset_dir(&args.demos, &cfg)?;
    write_inference_dir(&args.out, &result, &inference, &cfg.params)?;
    print!("{}", result.report());
    println!("wrote {}", args.out.display());
    Ok(())
}
