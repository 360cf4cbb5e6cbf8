//! Pretrained image backbones built with the graph builder: EfficientNet-Lite0 and ResNet-50.
//!
//! Parameters are named exactly like the PyTorch state dicts they load from, so a checkpoint
//! maps onto the graph by name; [`Weights`] checks names and shapes and lists every mismatch.

pub mod efficientnet;
pub mod resnet;

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::graph::{Graph, ParamValue, Tensor};
use super::torch::StateDict;
use super::Error;
use crate::nn::Result;

/// ImageNet channel means (RGB, in [0, 1]).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB, in [0, 1]).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The backbones rmi can build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackboneKind {
    /// EfficientNet-Lite0 with ImageNet weights from its PyPI package (the CPU default).
    EfficientNetLite0,
    /// ResNet-50 in torchvision's layout (the paper's); user weights or random initialisation.
    ResNet50,
}

/// Where to cut a backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cut {
    /// The last feature map at stride 8 (the Q-network's trunk).
    Stride8,
    /// Globally average-pooled final features (N, C): the embedding phi(s).
    Pooled,
    /// ImageNet logits (N, 1000).
    Logits,
}

impl BackboneKind {
    /// All backbones, for messages.
    pub const ALL: [BackboneKind; 2] = [BackboneKind::EfficientNetLite0, BackboneKind::ResNet50];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            BackboneKind::EfficientNetLite0 => "efficientnet-lite0",
            BackboneKind::ResNet50 => "resnet50",
        }
    }

    /// Parses a command-line name.
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| Error::UnknownBackbone {
                name: name.into(),
                known: Self::ALL
                    .iter()
                    .map(|k| k.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Per-channel (mean, std) of the backbone's input normalization, on [0, 1] pixels.
    pub fn normalization(self) -> ([f32; 3], [f32; 3]) {
        match self {
            // The TensorFlow-trained Lite models take (x - 127) / 128.
            BackboneKind::EfficientNetLite0 => ([127.0 / 255.0; 3], [128.0 / 255.0; 3]),
            BackboneKind::ResNet50 => (IMAGENET_MEAN, IMAGENET_STD),
        }
    }

    /// The side of the square ImageNet evaluation input.
    pub fn input_size(self) -> u32 {
        224
    }

    /// Channels of the pooled features (the embedding's dimension).
    pub fn feature_dim(self) -> usize {
        match self {
            BackboneKind::EfficientNetLite0 => 1280,
            BackboneKind::ResNet50 => 2048,
        }
    }

    /// Channels of the stride-8 feature map.
    pub fn stride8_channels(self) -> usize {
        match self {
            BackboneKind::EfficientNetLite0 => 40,
            BackboneKind::ResNet50 => 512,
        }
    }

    /// The default pretrained weights file, if the backbone has one.
    pub fn default_weights(self) -> Option<PathBuf> {
        match self {
            BackboneKind::EfficientNetLite0 => {
                let dir = std::env::var_os("RMI_WEIGHTS_DIR")
                    .map(PathBuf::from)
                    .or_else(|| {
                        std::env::var_os("RMI_CACHE")
                            .map(|c| Path::new(&c).join("weights"))
                            .or_else(|| {
                                std::env::var_os("HOME")
                                    .map(|h| Path::new(&h).join(".cache/rmi/weights"))
                            })
                    })?;
                Some(dir.join("efficientnet-lite0.pth"))
            }
            BackboneKind::ResNet50 => None,
        }
    }

    /// Weights for this backbone: `path` if given, else the default file (which must exist);
    /// a backbone without one (ResNet-50) needs `path`: random weights are never a silent
    /// stand-in, only [`BackboneKind::random_weights`] on purpose.
    pub fn weights(self, path: Option<&Path>, seed: u64) -> Result<Weights> {
        let file = match path {
            Some(p) => p.to_path_buf(),
            None => match self.default_weights() {
                Some(p) if p.exists() => p,
                Some(p) => {
                    return Err(Error::WeightsMissing {
                        backbone: self.name().into(),
                        path: p,
                    })
                }
                None => {
                    return Err(Error::NoPretrainedWeights {
                        backbone: self.name().into(),
                    })
                }
            },
        };
        Ok(Weights::from_checkpoint(
            self.name(),
            StateDict::load(&file)?,
            seed,
        ))
    }

    /// Seeded random initialisation of this backbone, asked for on purpose (`--random-weights`).
    pub fn random_weights(self, seed: u64) -> Weights {
        Weights::random(self.name(), seed)
    }

    /// Adds the backbone on a preprocessed (N, 3, H, W) input, cut at `cut`.
    pub fn build(self, g: &mut Graph, x: Tensor, w: &mut Weights, cut: Cut) -> Result<Tensor> {
        match self {
            BackboneKind::EfficientNetLite0 => efficientnet::build(g, x, w, cut),
            BackboneKind::ResNet50 => resnet::build(g, x, w, cut),
        }
    }
}

/// How a parameter is initialised when no checkpoint supplies it.
#[derive(Debug, Clone, Copy)]
pub enum Init {
    /// He normal: N(0, 2 / fan_in), fan_in = prod(shape[1..]).
    He,
    /// Uniform(-1/sqrt(fan_in), 1/sqrt(fan_in)) with the given fan_in (PyTorch's Linear/bias).
    Uniform(usize),
    /// A constant.
    Const(f32),
}

/// The source of a network's parameter values: a checkpoint (checked by name and shape) or
/// seeded random initialisation.
#[derive(Debug)]
pub struct Weights {
    arch: String,
    checkpoint: Option<StateDict>,
    rng: ChaCha8Rng,
    used: HashSet<String>,
    missing: Vec<(String, Vec<usize>)>,
    wrong_shape: Vec<(String, Vec<usize>, Vec<usize>)>,
    share: bool,
}

impl Weights {
    /// Random initialisation with a seed.
    pub fn random(arch: &str, seed: u64) -> Self {
        Weights {
            arch: arch.into(),
            checkpoint: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
            used: HashSet::new(),
            missing: vec![],
            wrong_shape: vec![],
            share: false,
        }
    }

    /// Hands out the parameters already in the graph, by name (weight sharing between two
    /// branches built by the same code).
    pub fn shared(arch: &str) -> Self {
        Weights {
            share: true,
            ..Self::random(arch, 0)
        }
    }

    /// Values from a checkpoint; parameters it lacks are reported by [`Weights::finish`].
    pub fn from_checkpoint(arch: &str, sd: StateDict, seed: u64) -> Self {
        Weights {
            checkpoint: Some(sd),
            ..Self::random(arch, seed)
        }
    }

    /// Whether values come from a checkpoint.
    pub fn is_pretrained(&self) -> bool {
        self.checkpoint.is_some()
    }

    fn init(&mut self, shape: &[usize], init: Init) -> ParamValue {
        let n: usize = shape.iter().product();
        let data = match init {
            Init::He => {
                let fan_in: usize = shape[1..].iter().product::<usize>().max(1);
                let std = (2.0 / fan_in as f64).sqrt();
                (0..n)
                    .map(|_| {
                        // Box-Muller.
                        let u1: f64 = self.rng.random::<f64>().max(1e-12);
                        let u2: f64 = self.rng.random();
                        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos() * std) as f32
                    })
                    .collect()
            }
            Init::Uniform(fan_in) => {
                let b = 1.0 / (fan_in.max(1) as f64).sqrt();
                (0..n)
                    .map(|_| self.rng.random_range(-b..b) as f32)
                    .collect()
            }
            Init::Const(c) => vec![c; n],
        };
        ParamValue {
            shape: shape.to_vec(),
            data,
        }
    }

    /// Adds parameter `name` of `shape` to the graph, valued from the checkpoint or `init`.
    pub fn param(
        &mut self,
        g: &mut Graph,
        name: &str,
        shape: &[usize],
        init: Init,
    ) -> Result<Tensor> {
        if self.share {
            let t = g.find(name).ok_or_else(|| {
                super::graph_err("shared weights", format!("{name} is not in the graph"))
            })?;
            let want: Vec<Option<i64>> = shape.iter().map(|&d| Some(d as i64)).collect();
            if g.shape(t) != want.as_slice() {
                return Err(super::graph_err(
                    "shared weights",
                    format!("{name} has another shape"),
                ));
            }
            return Ok(t);
        }
        let from_ckpt = self.checkpoint.as_ref().map(|sd| sd.get(name).cloned());
        let value = match from_ckpt {
            None => self.init(shape, init),
            Some(Some(v)) => {
                self.used.insert(name.to_string());
                if v.shape != shape {
                    self.wrong_shape
                        .push((name.to_string(), shape.to_vec(), v.shape.clone()));
                    self.init(shape, init)
                } else {
                    v
                }
            }
            Some(None) => {
                self.missing.push((name.to_string(), shape.to_vec()));
                self.init(shape, init)
            }
        };
        g.param(name, value)
    }

    /// Conv weight (He init).
    pub fn conv(
        &mut self,
        g: &mut Graph,
        name: &str,
        o: usize,
        i: usize,
        k: usize,
    ) -> Result<Tensor> {
        self.param(g, &format!("{name}.weight"), &[o, i, k, k], Init::He)
    }

    /// Batch norm (weight, bias, running_mean, running_var) applied to `x`.
    pub fn batch_norm(&mut self, g: &mut Graph, name: &str, x: Tensor, eps: f32) -> Result<Tensor> {
        let c = g.shape(x)[1].unwrap_or(0) as usize;
        let s = self.param(g, &format!("{name}.weight"), &[c], Init::Const(1.0))?;
        let b = self.param(g, &format!("{name}.bias"), &[c], Init::Const(0.0))?;
        let m = self.param(g, &format!("{name}.running_mean"), &[c], Init::Const(0.0))?;
        let v = self.param(g, &format!("{name}.running_var"), &[c], Init::Const(1.0))?;
        g.batch_norm(x, s, b, m, v, eps)
    }

    /// Checks that the checkpoint matched: no missing tensor, no wrong shape, and (when
    /// `complete`) no tensor left unused (running counters such as `num_batches_tracked` aside).
    pub fn finish(&self, complete: bool) -> Result<()> {
        let Some(sd) = &self.checkpoint else {
            return Ok(());
        };
        let unexpected: Vec<(String, Vec<usize>)> = if complete {
            sd.tensors
                .iter()
                .filter(|(n, _)| !self.used.contains(n) && !n.ends_with("num_batches_tracked"))
                .map(|(n, v)| (n.clone(), v.shape.clone()))
                .collect()
        } else {
            vec![]
        };
        if self.missing.is_empty() && self.wrong_shape.is_empty() && unexpected.is_empty() {
            return Ok(());
        }
        let mut listing = String::new();
        for (n, s) in &self.missing {
            listing.push_str(&format!("  missing    {n} {s:?}\n"));
        }
        for (n, want, got) in &self.wrong_shape {
            listing.push_str(&format!(
                "  wrong shape {n}: architecture {want:?}, checkpoint {got:?}\n"
            ));
        }
        for (n, s) in &unexpected {
            listing.push_str(&format!("  unexpected {n} {s:?}\n"));
        }
        Err(Error::CheckpointMismatch {
            arch: self.arch.clone(),
            tensors: Box::new(super::TensorMismatch {
                missing: self.missing.clone(),
                unexpected,
                wrong_shape: self.wrong_shape.clone(),
            }),
            listing,
        })
    }
}
