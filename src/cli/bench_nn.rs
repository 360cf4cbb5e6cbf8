//! `rmi bench nn`: Q-network training-step time against its forward time (same run, same
//! machine, the ratio is the figure), and the image embedder's frames per second.

use std::time::Instant;

use ndarray::Array3;

use super::median;
use rmi::embed::Embedder;
use rmi::nn::backbone::BackboneKind;
use rmi::nn::embedder::CnnEmbedder;
use rmi::nn::nchwc::Kernels;
use rmi::nn::qnet::{QNetConfig, QNetwork, IMAGE};
use rmi::nn::runtime::SessionOptions;
use rmi::Result;

/// Arguments of `rmi bench nn`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi bench nn --backbone resnet50 --skip-portable --reps 2")]
pub struct Args {
    /// Image side (square) of the Q-network and embedder inputs.
    #[arg(long, default_value_t = 256)]
    pub size: usize,
    /// Batch size.
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    /// Timed repetitions of each measurement (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Backbone of the Q-network trunk and the embedder.
    #[arg(long, default_value = "efficientnet-lite0")]
    pub backbone: String,
    /// ONNX Runtime intra-op threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Do not also time the training step as the portable (standard-op) graph.
    #[arg(long)]
    pub skip_portable: bool,
}

fn time<E, F>(reps: usize, mut f: F) -> Result<f64>
where
    rmi::Error: From<E>,
    F: FnMut() -> std::result::Result<(), E>,
{
    f()?; // warm-up
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64());
    }
    Ok(median(t))
}

/// Runs the benchmark and prints its figures: the Q-network's forward pass, its training
/// step on whole frames and on windows (and as the portable graph), then the embedder.
pub fn run(args: Args) -> Result<()> {
    let kind = BackboneKind::parse(&args.backbone)?;
    let kernels = Kernels::from_env()?;
    let opts = SessionOptions {
        threads: args.threads,
        optimize: true,
        kernels: Some(kernels),
    };
    let (n, s) = (args.batch, args.size);
    let cfg = QNetConfig {
        backbone: kind,
        height: s,
        width: s,
        batch: n,
        pretrained: kind == BackboneKind::EfficientNetLite0,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None)?;
    let input = Synthetic::new(n, s);
    let t = step_timings(&args, &net, &input, &opts, kernels)?;
    let kname = match kernels {
        Kernels::Blocked(b) => format!("ONNX Runtime NCHWc kernels, block {b}"),
        Kernels::Portable => "standard ONNX ops".to_string(),
    };
    println!(
        "Q-network ({}, {s}x{s}, batch {n}), medians of 3 rounds of {} runs, training on {kname}:",
        kind.name(),
        args.reps
    );
    t.print();
    embedder_rate(&args, kind, &input)
}

/// A deterministic batch: frames of colour ramps, actions spread over the frame, targets.
struct Synthetic {
    frames: Vec<Array3<u8>>,
    actions: Vec<(usize, usize)>,
    targets: Vec<f32>,
}

impl Synthetic {
    fn new(n: usize, s: usize) -> Self {
        let frames = (0..n)
            .map(|i| {
                Array3::from_shape_fn((s, s, 3), |(y, x, c)| {
                    ((y * 3 + x * 5 + c * 70 + i * 11) % 256) as u8
                })
            })
            .collect();
        Synthetic {
            frames,
            actions: (0..n).map(|i| ((i * 37) % s, (i * 91) % s)).collect(),
            targets: (0..n).map(|i| (i as f32 * 0.1).sin()).collect(),
        }
    }

    fn views(&self) -> Vec<ndarray::ArrayView3<'_, u8>> {
        self.frames.iter().map(|f| f.view()).collect()
    }
}

/// Medians (seconds) of the forward pass, the training-form forward, the whole-frame and the
/// windowed training step, and the per-round ratios of the steps to the forward pass.
struct StepTimings {
    forward: f64,
    forward_training_form: f64,
    step: f64,
    windowed: f64,
    ratio: f64,
    windowed_ratio: f64,
    window: Option<[usize; 2]>,
    portable: Option<f64>,
}

/// Three rounds, each timing the forward, the training-form forward and the steps in blocks
/// of back-to-back runs (warm, as each runs in a loop); machine noise that drifts between
/// blocks is evened out by taking the median of the per-round figures and ratios. Then the
/// portable graph's step, once.
fn step_timings(
    args: &Args,
    net: &QNetwork,
    input: &Synthetic,
    opts: &SessionOptions,
    kernels: Kernels,
) -> Result<StepTimings> {
    let views = input.views();
    let (actions, targets) = (&input.actions, &input.targets);
    let batch = net.batch(&views, None, None, actions, targets)?;
    let feeds: Vec<(&str, &ort::value::DynValue)> =
        batch.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let mut fwd = net.forward_model(opts)?;
    let image = batch
        .iter()
        .find(|(k, _)| k == IMAGE)
        .map(|(_, v)| v)
        .ok_or_else(|| rmi::Error::Usage("no image input".into()))?;
    let (mut fwd_dyn, pvals) = training_form_forward(net, opts, kernels)?;
    let mut tr = net.trainer(1e-4, opts)?;
    // The step a Q-network trains with: crops around each action (the same loss and
    // gradients), cropping included in the time.
    let mut wt = net.windowed_trainer(1e-4, opts)?;
    let window = wt.window().map(|w| w.size);
    let mut run_fwd = || {
        fwd.run(vec![(IMAGE.to_string(), image)])
            .map(|_| ())
            .map_err(rmi::Error::from)
    };
    let mut run_fwd_dyn = || {
        // (The training-form forward also computes the cheap TD loss: feed the whole batch.)
        let mut ins: Vec<(String, &ort::value::DynValue)> =
            batch.iter().map(|(k, v)| (k.clone(), v)).collect();
        ins.extend(pvals.iter().map(|(k, v)| (k.clone(), v)));
        fwd_dyn.run(ins).map(|_| ()).map_err(rmi::Error::from)
    };
    let (mut tf, mut td, mut ts, mut ratios) = (vec![], vec![], vec![], vec![]);
    let (mut tw, mut wratios) = (vec![], vec![]);
    for _ in 0..3 {
        let f = time(args.reps, &mut run_fwd)?;
        let d = time(args.reps, &mut run_fwd_dyn)?;
        let st = time(args.reps, || tr.step(&feeds).map(|_| ()))?;
        let w = time(args.reps, || {
            wt.step(net, &views, None, None, actions, targets)
                .map(|_| ())
        })?;
        tf.push(f);
        td.push(d);
        ts.push(st);
        tw.push(w);
        ratios.push(st / f);
        wratios.push(w / f);
    }
    drop(tr);
    drop(wt);
    // The same step as the portable standard-op graph (what `training_model` exports).
    let portable = if kernels == Kernels::Portable || args.skip_portable {
        None
    } else {
        let popts = SessionOptions {
            kernels: Some(Kernels::Portable),
            ..opts.clone()
        };
        let mut tp = net.trainer(1e-4, &popts)?;
        Some(time(args.reps, || tp.step(&feeds).map(|_| ()))?)
    };
    Ok(StepTimings {
        forward: median(tf),
        forward_training_form: median(td),
        step: median(ts),
        windowed: median(tw),
        ratio: median(ratios),
        windowed_ratio: median(wratios),
        window,
        portable,
    })
}

/// The forward pass with parameters as inputs, the kernels a training step runs (ONNX
/// Runtime cannot pre-pack or fuse weights that change every step), and the parameters'
/// values to feed it.
fn training_form_forward(
    net: &QNetwork,
    opts: &SessionOptions,
    kernels: Kernels,
) -> Result<(rmi::nn::runtime::Model, Vec<(String, ort::value::DynValue)>)> {
    let mut g = net.graph().clone();
    g.retain_outputs(|k| k == rmi::nn::qnet::Q);
    let proto = rmi::nn::nchwc::forward_model_with_param_inputs(&g, net.trainable(), kernels)?;
    let model = rmi::nn::runtime::Model::load(&proto.to_bytes(), opts)?;
    let mut pvals = Vec::new();
    for &p in net.trainable() {
        let v = g
            .value(p)
            .ok_or_else(|| rmi::Error::Usage("parameter without value".into()))?;
        pvals.push((
            g.name(p).to_string(),
            rmi::nn::runtime::tensor_f32(&v.shape, v.data.clone())?,
        ));
    }
    Ok((model, pvals))
}

impl StepTimings {
    fn print(&self) {
        println!(
            "  forward pass           {:>7.1} ms  (inference model: constant weights, fused and pre-packed)",
            self.forward * 1e3
        );
        println!(
            "  forward, training form {:>7.1} ms  (weights as inputs, batch norm folded: the step's kernels)",
            self.forward_training_form * 1e3
        );
        println!(
            "  training step          {:>7.1} ms  (whole frames: forward + backward + Adam, all parameters trainable)",
            self.step * 1e3
        );
        let wname = self
            .window
            .map_or("whole frames: no smaller window".to_string(), |[h, w]| {
                format!("{h}x{w} training windows: the same loss and gradients")
            });
        println!(
            "  training step, windows {:>7.1} ms  ({wname}; cropping included)",
            self.windowed * 1e3
        );
        if let Some(tp) = self.portable {
            println!(
                "  training step, portable graph {:>6.1} ms  (standard ops only; {:.2}x the lowered step)",
                tp * 1e3,
                tp / self.step
            );
        }
        println!(
            "  step / forward         {:>7.2}  (whole frames; median of the 3 rounds' ratios)",
            self.ratio
        );
        println!(
            "  windowed step / forward {:>6.2}  (goal <= 3.5: the step QNetwork::windowed_trainer runs)",
            self.windowed_ratio
        );
        println!(
            "  step / training-form forward {:>5.2}",
            self.step / self.forward_training_form
        );
    }
}

/// The embedder's frames/s on the same batch. Timing only: a backbone without bundled
/// weights (ResNet-50) runs randomly initialised.
fn embedder_rate(args: &Args, kind: BackboneKind, input: &Synthetic) -> Result<()> {
    let n = args.batch;
    let s = args.size;
    let mut emb = match kind {
        BackboneKind::EfficientNetLite0 => CnnEmbedder::new(kind, None)?,
        _ => CnnEmbedder::random(kind)?,
    };
    emb.batch = n;
    let views = input.views();
    let t_emb = time(args.reps, || emb.embed_frames(&views).map(|_| ()))?;
    println!(
        "Embedder ({}, {s}x{s}, batch {n}, dim {}):",
        kind.name(),
        emb.dim()
    );
    println!(
        "  {:>9.1} frames/s  ({:.1} ms per batch)",
        n as f64 / t_emb,
        t_emb * 1e3
    );
    Ok(())
}
