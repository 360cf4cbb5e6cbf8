//! The fully-convolutional Q-network of the paper (DQRM's pixel-wise action values): trunk =
//! backbone to its stride-8 stage, two convolutions down to one channel, bilinear upsampling
//! to the input size; the TD loss (Huber) only at the executed action's pixel. The place
//! variant also sees the goal prototype image: both images go through the shared trunk and
//! their feature maps are concatenated before the head; pick-conditioned, it also sees what
//! was picked ([`pick_descriptor`]), as a per-sample bias of the head's first convolution.

use std::path::Path;

use ndarray::ArrayView3;
use ort::value::DynValue;

use super::autodiff::Adam;
use super::backbone::{BackboneKind, Cut, Init, Weights};
use super::graph::{DType, Graph, Op, Padding, Tensor};
use super::runtime::{read_f32, tensor_f32, tensor_i64, tensor_u8, Model, SessionOptions};
use super::train::Trainer;
use super::window::{receptive_field, Window};
use super::Error;
use crate::nn::Result;

/// Input names of the Q-network's models.
pub const IMAGE: &str = "image";
/// The goal prototype image of the place variant.
pub const GOAL: &str = "goal";
/// The picked patch of a pick-conditioned place network, float (N, [`PICK_FEATURES`]).
pub const PICK: &str = "pick";
/// Side in pixels of the square patch around the pick pixel that [`pick_descriptor`] reads.
pub const PICK_PATCH: usize = 16;
/// [`pick_descriptor`] averages the patch over `PICK_CELLS` x `PICK_CELLS` cells.
pub const PICK_CELLS: usize = 4;
/// The gain on the [`pick_descriptor`] at the place network's input (its linear map starts
/// scaled down by as much, so the network starts as on the raw descriptor). With Adam, whose
/// steps do not depend on the gradient's scale, an input gain G moves that layer's output G
/// times faster: it is the pick map's learning rate, 32 times the rest's. At gain 1 the
/// Place-2 place maps after pre-training did not depend on the pick at all (the same
/// candidate won after either block's pick, so the greedy place sent one block to the
/// other's goal); at 32 each pick's own goal wins by about the DQfD margin
/// (`examples/place_probe.rs`).
pub const PICK_GAIN: f32 = 32.0;
/// Length of a [`pick_descriptor`]: an RGB mean per cell.
pub const PICK_FEATURES: usize = PICK_CELLS * PICK_CELLS * 3;
/// Executed actions as (row, column) pixels, int64 (N, 2).
pub const ACTION: &str = "action";
/// TD targets r + gamma max Q', float (N).
pub const TARGET: &str = "target";
/// The Q map output, float (N, H, W).
pub const Q: &str = "q";

/// The Q-network's architecture and training constants.
#[derive(Debug, Clone, PartialEq)]
pub struct QNetConfig {
    /// The trunk's backbone.
    pub backbone: BackboneKind,
    /// Input image height and width (multiples of 8).
    pub height: usize,
    pub width: usize,
    /// The fixed batch size of training steps.
    pub batch: usize,
    /// The place variant (current image + goal prototype).
    pub place: bool,
    /// Channels of the head's first (3x3) convolution.
    pub hidden: usize,
    /// Huber threshold of the TD loss.
    pub huber_delta: f32,
    /// Seed of the head's (and, without pretrained weights, the trunk's) initialisation.
    pub seed: u64,
    /// Load the backbone's pretrained trunk weights (else seeded random initialisation).
    pub pretrained: bool,
    /// Start the head's last (1x1) convolution at zero, so the Q map is 0 everywhere on every
    /// frame until training moves it (the agent's choice: a randomly initialised output
    /// layer on pretrained features starts at values of several units, far outside the
    /// RM's returns, and a one-pixel loss corrects them only where it is taken).
    pub zero_output: bool,
    /// The stride of the map the head's last (1x1) convolution computes: 8, the trunk's
    /// stage; 4, 2 or 1: the first convolution's output is upsampled bilinearly to that
    /// stride before its ReLU. The Q map is that map upsampled bilinearly to the input, so
    /// its maxima lie on that grid: at stride 8 the greedy pixel can be up to 4 pixels
    /// (about 1 cm on the table) from any pixel the network prefers.
    pub head_stride: usize,
    /// The place variant also sees what the pick took: the [`pick_descriptor`] of the pick
    /// pixel, through a learned linear map, added to every cell of the head's first
    /// convolution (before its ReLU). Without it the place map cannot tell which block is
    /// in the gripper: the receptive field of a place pixel (about 100 pixels) rarely holds
    /// the pick, and where one state has several goal candidates (Place-2's two blocks)
    /// the same frame, goal and place pixel are good after one pick and useless after the
    /// other. Off, the network is the paper's.
    pub pick_conditioned: bool,
}

impl Default for QNetConfig {
    fn default() -> Self {
        QNetConfig {
            backbone: BackboneKind::EfficientNetLite0,
            height: 256,
            width: 256,
            batch: 16,
            place: false,
            hidden: 64,
            huber_delta: 1.0,
            seed: 0,
            pretrained: true,
            zero_output: false,
            head_stride: 8,
            pick_conditioned: false,
        }
    }
}

/// What a pick at `pick` (row, column) takes from `frame` (H, W, 3): the mean colour of each
/// of [`PICK_CELLS`]^2 cells of the [`PICK_PATCH`]-pixel square centred on it (shifted to
/// stay inside the frame), scaled to [-0.5, 0.5], cell by cell, channels last.
///
/// It is computed on the host from the whole frame, not from the trunk's features, because
/// training steps run on windows around the place pixel ([`QNetwork::windowed_trainer`]),
/// which need not contain the pick; a block's top face is about 16 pixels wide at 256x256.
pub fn pick_descriptor(frame: ArrayView3<'_, u8>, pick: (usize, usize)) -> Vec<f32> {
    let (h, w, _) = frame.dim();
    let side = PICK_PATCH.min(h).min(w);
    let origin = |p: usize, n: usize| p.saturating_sub(side / 2).min(n - side);
    let (r0, c0) = (origin(pick.0, h), origin(pick.1, w));
    let mut out = vec![0f32; PICK_FEATURES];
    let mut counts = [0usize; PICK_CELLS * PICK_CELLS];
    for r in 0..side {
        for c in 0..side {
            let cell = (r * PICK_CELLS / side) * PICK_CELLS + c * PICK_CELLS / side;
            counts[cell] += 1;
            for ch in 0..3 {
                out[cell * 3 + ch] += frame[[r0 + r, c0 + c, ch]] as f32;
            }
        }
    }
    for (cell, &n) in counts.iter().enumerate() {
        for ch in 0..3 {
            out[cell * 3 + ch] = out[cell * 3 + ch] / (255.0 * n.max(1) as f32) - 0.5;
        }
    }
    out
}

/// The [`PICK`] input of one sample: its [`pick_descriptor`] times [`PICK_GAIN`].
pub fn pick_input(frame: ArrayView3<'_, u8>, pick: (usize, usize)) -> Vec<f32> {
    let mut d = pick_descriptor(frame, pick);
    d.iter_mut().for_each(|x| *x *= PICK_GAIN);
    d
}

/// A Q-network graph with its loss, ready to export forward and training models.
#[derive(Debug)]
pub struct QNetwork {
    cfg: QNetConfig,
    graph: Graph,
    loss: Tensor,
    trainable: Vec<Tensor>,
    /// The frame inputs and the upsampled Q map (N, 1, H, W): the span of the receptive field.
    frames: Vec<Tensor>,
    upsampled: Tensor,
}

impl QNetwork {
    /// Builds the network; `weights` overrides the backbone's default trunk weights
    /// (`Some` of a missing file is an error; ResNet-50 without weights is random).
    pub fn new(cfg: QNetConfig, weights: Option<&Path>) -> Result<Self> {
        check_config(&cfg)?;
        let mut g = Graph::new();
        let (h, w) = (cfg.height as i64, cfg.width as i64);
        let n = Some(cfg.batch as i64);
        let (feats, frames) = trunks(&mut g, &cfg, weights)?;
        let y = head(&mut g, &cfg, feats)?;
        let upsampled = g.upsample_bilinear(y, h, w)?;
        let q = g.reshape(upsampled, &[h, w])?;
        g.output(Q, q);
        let action = g.input(ACTION, DType::I64, &[n, Some(2)])?;
        let target = g.input(TARGET, DType::F32, &[n])?;
        let qa = g.gather_nd(q, action)?;
        let loss = g.huber_loss(qa, target, cfg.huber_delta)?;
        // All parameters train (pretrained trunk included) except frozen BN statistics.
        let trainable = g
            .params()
            .iter()
            .copied()
            .filter(|&p| {
                let n = g.name(p);
                !n.ends_with("running_mean") && !n.ends_with("running_var")
            })
            .collect();
        Ok(QNetwork {
            cfg,
            graph: g,
            loss,
            trainable,
            frames,
            upsampled,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &QNetConfig {
        &self.cfg
    }

    /// The graph (parameters hold the current values).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Mutable graph, e.g. to write trained values back.
    pub fn graph_mut(&mut self) -> &mut Graph {
        &mut self.graph
    }

    /// The scalar TD loss tensor.
    pub fn loss(&self) -> Tensor {
        self.loss
    }

    /// The trainable parameters.
    pub fn trainable(&self) -> &[Tensor] {
        &self.trainable
    }

    /// The forward model (inputs image[, goal]; output q), parameters as initializers.
    pub fn forward_model(&self, opts: &SessionOptions) -> Result<Model> {
        let mut g = self.graph.clone();
        g.outputs.retain(|(n, _)| n == Q);
        Model::load(&g.to_onnx()?.to_bytes(), opts)
    }

    /// A trainer of all trainable parameters with Adam, on whole frames (the same steps cost
    /// a quarter or less on training windows: [`QNetwork::windowed_trainer`]).
    pub fn trainer(&self, lr: f32, opts: &SessionOptions) -> Result<Trainer> {
        Trainer::new(
            &self.graph,
            self.loss,
            &self.trainable,
            Adam::default(),
            lr,
            opts,
        )
    }

    /// The training window of this network: the crop around each executed action that
    /// determines its TD loss exactly (see [`super::window`]); `None` when only the whole
    /// frame does.
    pub fn window(&self) -> Option<Window> {
        let field = receptive_field(&self.graph, &self.frames, self.upsampled)?;
        Window::plan(field, [self.cfg.height, self.cfg.width])
    }

    /// A trainer whose steps run on training windows ([`QNetwork::window`]) instead of whole
    /// frames: the same loss and gradients (to float rounding) for a fraction of the cost.
    /// Without a window it trains on whole frames.
    ///
    /// ```no_run
    /// use ndarray::Array3;
    /// use rmi::nn::qnet::{QNetConfig, QNetwork};
    /// use rmi::nn::runtime::SessionOptions;
    ///
    /// # fn main() -> rmi::Result<()> {
    /// let cfg = QNetConfig { batch: 2, ..QNetConfig::default() }; // 256x256, Lite0
    /// let mut net = QNetwork::new(cfg, None)?;
    /// let mut tr = net.windowed_trainer(1e-4, &SessionOptions::default())?;
    /// let frames = vec![Array3::<u8>::zeros((256, 256, 3)); 2];
    /// let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
    /// // Executed pick pixels (row, column) and their TD targets r + gamma max Q'.
    /// let loss = tr.step(&net, &views, None, None, &[(10, 200), (128, 5)], &[1.0, 0.0])?;
    /// println!("TD loss {loss}, window {:?}", tr.window().map(|w| w.size));
    /// tr.trainer().write_back(net.graph_mut())?; // the frame network for acting
    /// # Ok(())
    /// # }
    /// ```
    pub fn windowed_trainer(&self, lr: f32, opts: &SessionOptions) -> Result<WindowedTrainer> {
        let crop = self.crop_network()?;
        let trainer = match &crop {
            Some((c, _)) => c.trainer(lr, opts)?,
            None => self.trainer(lr, opts)?,
        };
        Ok(WindowedTrainer { trainer, crop })
    }

    /// The same network for frames of `height` x `width` and a batch of `batch`, with this
    /// one's current parameter values (by name): e.g. a batch-1 network for acting.
    pub fn resized(&self, height: usize, width: usize, batch: usize) -> Result<QNetwork> {
        let cfg = QNetConfig {
            height,
            width,
            batch,
            pretrained: false,
            ..self.cfg.clone()
        };
        let mut other = QNetwork::new(cfg, None)?;
        other.copy_params_from(&self.graph)?;
        Ok(other)
    }

    /// Sets every parameter to the value of the parameter of the same name in `g`.
    pub fn copy_params_from(&mut self, g: &Graph) -> Result<()> {
        for &p in &self.graph.params().to_vec() {
            let name = self.graph.name(p).to_string();
            let v = g.find(&name).and_then(|t| g.value(t)).ok_or_else(|| {
                super::graph_err("QNetwork::copy_params_from", format!("{name} missing"))
            })?;
            self.graph.set_value(p, v.clone())?;
        }
        Ok(())
    }

    /// The network at the window's size with this one's parameters (by name), and the
    /// window; `None` without a window or when the crop network would pad or stride
    /// differently, op by op.
    fn crop_network(&self) -> Result<Option<(QNetwork, Window)>> {
        let Some(window) = self.window() else {
            return Ok(None);
        };
        let crop = self.resized(window.size[0], window.size[1], self.cfg.batch)?;
        let geometry = |g: &Graph| -> Vec<Op> {
            g.nodes
                .iter()
                .filter(|n| matches!(n.op, Op::Conv { .. } | Op::MaxPool { .. }))
                .map(|n| n.op.clone())
                .collect()
        };
        Ok((geometry(&crop.graph) == geometry(&self.graph)).then_some((crop, window)))
    }

    /// Frames (each (H, W, 3)) as the u8 image tensor, checking count and size.
    pub fn frames_tensor(&self, name: &str, frames: &[ArrayView3<'_, u8>]) -> Result<DynValue> {
        self.check_frames(name, frames)?;
        let (h, w, n) = (self.cfg.height, self.cfg.width, self.cfg.batch);
        let mut data = Vec::with_capacity(n * h * w * 3);
        for f in frames {
            data.extend(f.iter().copied());
        }
        tensor_u8(&[n, h, w, 3], data)
    }

    fn check_frames(&self, name: &str, frames: &[ArrayView3<'_, u8>]) -> Result<()> {
        let (h, w, n) = (self.cfg.height, self.cfg.width, self.cfg.batch);
        if frames.len() != n {
            return Err(Error::InputShape {
                name: name.into(),
                expected: format!("{n} frames (the batch size)"),
                got: format!("{}", frames.len()),
            });
        }
        for (i, f) in frames.iter().enumerate() {
            if f.dim() != (h, w, 3) {
                return Err(Error::InputShape {
                    name: format!("{name} frame {i}"),
                    expected: format!("({h}, {w}, 3)"),
                    got: format!("{:?}", f.dim()),
                });
            }
        }
        Ok(())
    }

    /// Checks a training step's inputs (what [`QNetwork::batch`] takes) without copying them.
    fn check_batch(
        &self,
        images: &[ArrayView3<'_, u8>],
        goals: Option<&[ArrayView3<'_, u8>]>,
        picks: Option<&[(usize, usize)]>,
        actions: &[(usize, usize)],
        targets: &[f32],
    ) -> Result<()> {
        let n = self.cfg.batch;
        self.check_frames(IMAGE, images)?;
        self.check_picks(picks)?;
        match (self.cfg.place, goals) {
            (true, Some(gs)) => self.check_frames(GOAL, gs)?,
            (true, None) => {
                return Err(Error::InputShape {
                    name: GOAL.into(),
                    expected: "goal prototype frames (place network)".into(),
                    got: "none".into(),
                })
            }
            (false, Some(_)) => {
                return Err(Error::InputShape {
                    name: GOAL.into(),
                    expected: "no goal frames (not a place network)".into(),
                    got: "goal frames".into(),
                })
            }
            (false, None) => {}
        }
        if actions.len() != n || targets.len() != n {
            return Err(Error::InputShape {
                name: "actions/targets".into(),
                expected: format!("{n} each"),
                got: format!("{} and {}", actions.len(), targets.len()),
            });
        }
        for &(r, c) in actions {
            if r >= self.cfg.height || c >= self.cfg.width {
                return Err(Error::InputShape {
                    name: ACTION.into(),
                    expected: format!("pixels inside {}x{}", self.cfg.height, self.cfg.width),
                    got: format!("({r}, {c})"),
                });
            }
        }
        Ok(())
    }

    /// The named inputs of a training step: images (and goals for the place variant, pick
    /// pixels for a pick-conditioned one), executed actions (row, column) and TD targets.
    pub fn batch(
        &self,
        images: &[ArrayView3<'_, u8>],
        goals: Option<&[ArrayView3<'_, u8>]>,
        picks: Option<&[(usize, usize)]>,
        actions: &[(usize, usize)],
        targets: &[f32],
    ) -> Result<Vec<(String, DynValue)>> {
        self.check_batch(images, goals, picks, actions, targets)?;
        let p = match picks {
            Some(ps) => Some(self.picks_tensor(images, ps)?),
            None => None,
        };
        self.assemble(images, goals, p, actions, targets)
    }

    /// Whether this network takes [`PICK`] descriptors (a pick-conditioned place network).
    pub fn takes_picks(&self) -> bool {
        self.cfg.place && self.cfg.pick_conditioned
    }

    fn check_picks(&self, picks: Option<&[(usize, usize)]>) -> Result<()> {
        match (self.takes_picks(), picks) {
            (true, Some(ps)) if ps.len() == self.cfg.batch => Ok(()),
            (false, None) => Ok(()),
            (want, got) => Err(Error::InputShape {
                name: PICK.into(),
                expected: if want {
                    format!(
                        "{} pick pixels (a pick-conditioned place network)",
                        self.cfg.batch
                    )
                } else {
                    "no pick pixels (not a pick-conditioned place network)".into()
                },
                got: got.map_or("none".into(), |p| format!("{} pick pixels", p.len())),
            }),
        }
    }

    /// The [`PICK`] tensor of picks at `picks` (row, column) on `frames`: one
    /// [`pick_descriptor`] per sample.
    pub fn picks_tensor(
        &self,
        frames: &[ArrayView3<'_, u8>],
        picks: &[(usize, usize)],
    ) -> Result<DynValue> {
        self.check_picks(Some(picks))?;
        let data: Vec<f32> = frames
            .iter()
            .zip(picks)
            .flat_map(|(f, &p)| pick_input(f.view(), p))
            .collect();
        tensor_f32(&[picks.len(), PICK_FEATURES], data)
    }

    /// The named inputs of a step from checked parts.
    fn assemble(
        &self,
        images: &[ArrayView3<'_, u8>],
        goals: Option<&[ArrayView3<'_, u8>]>,
        picks: Option<DynValue>,
        actions: &[(usize, usize)],
        targets: &[f32],
    ) -> Result<Vec<(String, DynValue)>> {
        let n = self.cfg.batch;
        let mut out = vec![(IMAGE.to_string(), self.frames_tensor(IMAGE, images)?)];
        if let Some(gs) = goals {
            out.push((GOAL.to_string(), self.frames_tensor(GOAL, gs)?));
        }
        if let Some(p) = picks {
            out.push((PICK.to_string(), p));
        }
        let a: Vec<i64> = actions
            .iter()
            .flat_map(|&(r, c)| [r as i64, c as i64])
            .collect();
        out.push((ACTION.to_string(), tensor_i64(&[n, 2], a)?));
        out.push((TARGET.to_string(), tensor_f32(&[n], targets.to_vec())?));
        Ok(out)
    }
}

/// The sizes a Q-network supports: sides multiples of 8, at least 32; a batch; a head
/// stride of 1, 2, 4 or 8.
fn check_config(cfg: &QNetConfig) -> Result<()> {
    if !cfg.height.is_multiple_of(8)
        || !cfg.width.is_multiple_of(8)
        || cfg.height < 32
        || cfg.width < 32
        || cfg.batch == 0
        || ![1, 2, 4, 8].contains(&cfg.head_stride)
    {
        return Err(Error::InputShape {
            name: "Q-network config".into(),
            expected:
                "height and width multiples of 8, at least 32; batch >= 1; head stride 1, 2, 4 or 8"
                    .into(),
            got: format!(
                "{}x{}, batch {}, head stride {}",
                cfg.height, cfg.width, cfg.batch, cfg.head_stride
            ),
        });
    }
    Ok(())
}

/// The image input(s) and the trunk's stride-8 features: the observation's, and with the
/// place variant the goal image's through the same trunk parameters, concatenated.
fn trunks(
    g: &mut Graph,
    cfg: &QNetConfig,
    weights: Option<&Path>,
) -> Result<(Tensor, Vec<Tensor>)> {
    let (h, w) = (cfg.height as i64, cfg.width as i64);
    let n = Some(cfg.batch as i64);
    let shape = [n, Some(h), Some(w), Some(3)];
    let (mean, std) = cfg.backbone.normalization();
    let mut wts = match (weights, cfg.pretrained) {
        (Some(p), _) => cfg.backbone.weights(Some(p), cfg.seed)?,
        (None, true) => cfg.backbone.weights(None, cfg.seed)?,
        (None, false) => Weights::random(cfg.backbone.name(), cfg.seed),
    };
    let image = g.input(IMAGE, DType::U8, &shape)?;
    let x = g.preprocess(image, mean, std)?;
    // Trunk parameters are created once and shared by both images of the place variant.
    let mut feats = g.scoped("trunk", |g| {
        cfg.backbone.build(g, x, &mut wts, Cut::Stride8)
    })?;
    wts.finish(false)?;
    let mut frames = vec![image];
    if cfg.place {
        let goal = g.input(GOAL, DType::U8, &shape)?;
        frames.push(goal);
        let gx = g.preprocess(goal, mean, std)?;
        let gf = g.scoped("goal_trunk", |g| share_trunk(g, cfg, gx))?;
        feats = g.concat(&[feats, gf], 1)?;
    }
    Ok((feats, frames))
}

/// The head on the trunk's features: a 3x3 convolution (plus, with the pick-conditioned
/// place variant, a per-sample bias from the pick descriptor), upsampled to the head
/// stride, ReLU, and a 1x1 convolution to one Q-value per cell.
fn head(g: &mut Graph, cfg: &QNetConfig, feats: Tensor) -> Result<Tensor> {
    let n = Some(cfg.batch as i64);
    let c = g.shape(feats)[1].unwrap_or(0) as usize;
    let mut hw = Weights::random("Q-network head", cfg.seed ^ 0x5eed);
    let w1 = hw.param(g, "head.conv1.weight", &[cfg.hidden, c, 3, 3], Init::He)?;
    let b1 = hw.param(g, "head.conv1.bias", &[cfg.hidden], Init::Uniform(c * 9))?;
    let out_init = if cfg.zero_output {
        Init::Const(0.0)
    } else {
        Init::Uniform(cfg.hidden)
    };
    let w2 = hw.param(g, "head.conv2.weight", &[1, cfg.hidden, 1, 1], out_init)?;
    let b2 = hw.param(g, "head.conv2.bias", &[1], out_init)?;
    let mut y = g.conv(feats, w1, Some(b1), 1, Padding::Symmetric, 1)?;
    if cfg.place && cfg.pick_conditioned {
        // The same bias on every cell: (N, D) -> (N, hidden) -> (N, hidden, 1, 1),
        // spread over the map by upsampling its single cell.
        let pick = g.input(PICK, DType::F32, &[n, Some(PICK_FEATURES as i64)])?;
        let wp = hw.param(
            g,
            "head.pick.weight",
            &[cfg.hidden, PICK_FEATURES],
            // Scaled down by the gain: the map starts as it would on the raw descriptor.
            Init::Uniform(PICK_FEATURES * (PICK_GAIN * PICK_GAIN) as usize),
        )?;
        let bp = hw.param(g, "head.pick.bias", &[cfg.hidden], Init::Const(0.0))?;
        let p = g.linear(pick, wp, bp)?;
        let p = g.reshape(p, &[cfg.hidden as i64, 1, 1])?;
        let (fh, fw) = (g.shape(y)[2].unwrap_or(0), g.shape(y)[3].unwrap_or(0));
        let p = g.upsample_bilinear(p, fh, fw)?;
        y = g.add(y, p)?;
    }
    if cfg.head_stride < 8 {
        let f = (8 / cfg.head_stride) as i64;
        let (fh, fw) = (g.shape(y)[2].unwrap_or(0), g.shape(y)[3].unwrap_or(0));
        y = g.upsample_bilinear(y, fh * f, fw * f)?;
    }
    let y = g.relu(y)?;
    let y = g.conv(y, w2, Some(b2), 1, Padding::Symmetric, 1)?;
    Ok(y)
}

/// Runs the trunk again on `x` with the parameters already in the graph (the place network's
/// goal branch shares the trunk's weights).
fn share_trunk(g: &mut Graph, cfg: &QNetConfig, x: Tensor) -> Result<Tensor> {
    let mut w = Weights::shared(cfg.backbone.name());
    cfg.backbone.build(g, x, &mut w, Cut::Stride8)
}

/// Reads the Q map (N, H, W) of a forward model's output.
pub fn q_map(out: &std::collections::HashMap<String, DynValue>) -> Result<(Vec<usize>, Vec<f32>)> {
    let v = out
        .get(Q)
        .ok_or_else(|| super::graph_err("QNetwork", "no q output"))?;
    read_f32(v)
}

/// Training steps of a Q-network on training windows: each sample's frames are cropped around
/// its executed action (the crop network shares the frame network's parameters by name).
#[derive(Debug)]
pub struct WindowedTrainer {
    trainer: Trainer,
    /// The crop network and its window (`None`: steps on whole frames).
    crop: Option<(QNetwork, Window)>,
}

impl WindowedTrainer {
    /// The window steps run on (`None`: whole frames).
    pub fn window(&self) -> Option<&Window> {
        self.crop.as_ref().map(|(_, w)| w)
    }

    /// The underlying trainer (its parameters are the frame network's, by name).
    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    /// The underlying trainer, mutable (to restore a checkpoint's optimiser state).
    pub fn trainer_mut(&mut self) -> &mut Trainer {
        &mut self.trainer
    }

    /// One Adam step on whole frames (as [`QNetwork::batch`] takes them); returns the loss.
    pub fn step(
        &mut self,
        net: &QNetwork,
        images: &[ArrayView3<'_, u8>],
        goals: Option<&[ArrayView3<'_, u8>]>,
        picks: Option<&[(usize, usize)]>,
        actions: &[(usize, usize)],
        targets: &[f32],
    ) -> Result<f32> {
        let batch = self.batch(net, images, goals, picks, actions, targets)?;
        let refs: Vec<(&str, &DynValue)> = batch.iter().map(|(k, v)| (k.as_str(), v)).collect();
        self.trainer.step(&refs)
    }

    /// The named inputs of one step: the whole-frame batch of `net`, or its crops.
    pub fn batch(
        &self,
        net: &QNetwork,
        images: &[ArrayView3<'_, u8>],
        goals: Option<&[ArrayView3<'_, u8>]>,
        picks: Option<&[(usize, usize)]>,
        actions: &[(usize, usize)],
        targets: &[f32],
    ) -> Result<Vec<(String, DynValue)>> {
        let Some((crop, w)) = &self.crop else {
            return net.batch(images, goals, picks, actions, targets);
        };
        // Validate against the frame network first (sizes, counts, pixels inside).
        net.check_batch(images, goals, picks, actions, targets)?;
        // What was picked is read from the whole frame: the pick need not lie in the window.
        let pick = match picks {
            Some(ps) => Some(net.picks_tensor(images, ps)?),
            None => None,
        };
        let offsets: Vec<(usize, usize)> = actions.iter().map(|&a| w.offset(a)).collect();
        let [sh, sw] = w.size;
        let cut = |frames: &[ArrayView3<'_, u8>]| -> Vec<ndarray::Array3<u8>> {
            frames
                .iter()
                .zip(&offsets)
                .map(|(f, &(oy, ox))| {
                    f.slice(ndarray::s![oy..oy + sh, ox..ox + sw, ..])
                        .to_owned()
                })
                .collect()
        };
        let ci = cut(images);
        let cg = goals.map(cut);
        let iv: Vec<ArrayView3<'_, u8>> = ci.iter().map(|a| a.view()).collect();
        let gv: Option<Vec<ArrayView3<'_, u8>>> =
            cg.as_ref().map(|g| g.iter().map(|a| a.view()).collect());
        let local: Vec<(usize, usize)> = actions
            .iter()
            .zip(&offsets)
            .map(|(&(r, c), &(oy, ox))| (r - oy, c - ox))
            .collect();
        crop.assemble(&iv, gv.as_deref(), pick, &local, targets)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn the_pick_descriptor_tells_what_lies_under_the_pick() {
        // A grey table with a red and a blue 16-pixel block.
        let mut f = Array3::<u8>::from_elem((64, 64, 3), 128);
        for (r0, c0, rgb) in [(8usize, 8usize, [220u8, 30, 30]), (40, 40, [30, 30, 220])] {
            for r in r0..r0 + 16 {
                for c in c0..c0 + 16 {
                    for ch in 0..3 {
                        f[[r, c, ch]] = rgb[ch];
                    }
                }
            }
        }
        let red = pick_descriptor(f.view(), (16, 16));
        let blue = pick_descriptor(f.view(), (48, 48));
        assert_eq!(red.len(), PICK_FEATURES);
        let v = |x: u8| x as f32 / 255.0 - 0.5;
        assert!(
            red.chunks(3).all(|c| c == [v(220), v(30), v(30)]),
            "{red:?}"
        );
        assert!(
            blue.chunks(3).all(|c| c == [v(30), v(30), v(220)]),
            "{blue:?}"
        );
        // Half on the block: the cells on it are red, the others table grey.
        let half = pick_descriptor(f.view(), (16, 24));
        assert_eq!(&half[0..3], &[v(220), v(30), v(30)]);
        assert_eq!(&half[9..12], &[v(128); 3]);
        // At a corner the patch shifts inside the frame instead of reading outside it.
        assert_eq!(
            pick_descriptor(f.view(), (0, 0)),
            pick_descriptor(f.view(), (8, 8))
        );
        assert_eq!(
            pick_descriptor(f.view(), (63, 63)),
            pick_descriptor(f.view(), (56, 56))
        );
    }
}
