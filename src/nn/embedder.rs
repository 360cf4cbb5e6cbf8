//! The CNN image embedder phi(s): globally pooled backbone features of frames, with the
//! backbone's own preprocessing (the paper's "Extracting Feature Representations").

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ndarray::{Array2, ArrayView3};

use super::backbone::{BackboneKind, Cut};
use super::graph::{DType, Graph};
use super::runtime::{read_f32, tensor_u8, Model, SessionOptions};
use super::Error;
use crate::embed::Embedder;
use crate::nn::Result;

/// Smallest frame side the backbones accept (five stride-2 stages).
pub const MIN_SIDE: usize = 32;

/// Pooled features of a pretrained backbone, one model per frame size (built on first use).
pub struct CnnEmbedder {
    kind: BackboneKind,
    weights: Option<PathBuf>,
    /// Seeded random initialisation instead of weights, asked for on purpose.
    random: bool,
    models: HashMap<(usize, usize), Model>,
    /// Standard deviation, in pixels, of the Gaussian low-pass before the backbone (0: none).
    blur: f32,
    /// Frames per ONNX Runtime call.
    pub batch: usize,
    opts: SessionOptions,
}

impl std::fmt::Debug for CnnEmbedder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CnnEmbedder")
            .field("kind", &self.kind)
            .field("batch", &self.batch)
            .finish()
    }
}

impl CnnEmbedder {
    /// An embedder over `kind` with `weights` (default: the backbone's pretrained file).
    /// The weights are checked now, so a bad file fails here rather than at the first frame.
    pub fn new(kind: BackboneKind, weights: Option<&Path>) -> Result<Self> {
        Self::build(kind, weights, false)
    }

    /// An embedder over `kind` with seeded random weights (seed 0), on purpose
    /// (`--random-weights`): never what a missing weights file silently gives.
    pub fn random(kind: BackboneKind) -> Result<Self> {
        Self::build(kind, None, true)
    }

    fn build(kind: BackboneKind, weights: Option<&Path>, random: bool) -> Result<Self> {
        let e = CnnEmbedder {
            kind,
            weights: weights.map(Path::to_path_buf),
            random,
            models: HashMap::new(),
            blur: 0.0,
            batch: 16,
            opts: SessionOptions::default(),
        };
        e.graph(64, 64)?;
        Ok(e)
    }

    /// The same embedder with a Gaussian low-pass of `sigma` pixels (0: none) on each
    /// colour channel before the backbone (after its normalisation; the frame's edge padded
    /// with the normalisation's mean colour). Why: a pretrained CNN's pooled features move
    /// with a sub-pixel shift of the view (its strided layers alias), and a low-pass before
    /// them makes such a shift a small change (Zhang, "Making Convolutional Networks
    /// Shift-Invariant Again", 2019).
    pub fn with_blur(mut self, sigma: f32) -> Result<Self> {
        check_blur(sigma)?;
        self.blur = sigma;
        self.models.clear();
        Ok(self)
    }

    /// The backbone.
    pub fn kind(&self) -> BackboneKind {
        self.kind
    }

    /// The embedding graph for (h, w) frames: u8 (N, h, w, 3) to features (N, dim).
    pub fn graph(&self, h: usize, w: usize) -> Result<Graph> {
        let mut g = Graph::new();
        let frames = g.input(
            "frames",
            DType::U8,
            &[None, Some(h as i64), Some(w as i64), Some(3)],
        )?;
        let (mean, std) = self.kind.normalization();
        let mut x = g.preprocess(frames, mean, std)?;
        if self.blur > 0.0 {
            let (k, taps) = gaussian_taps(self.blur);
            let kernel: Vec<f32> = (0..3)
                .flat_map(|_| taps.iter().flat_map(|a| taps.iter().map(move |b| a * b)))
                .collect();
            let w = g.constant_f32("blur_kernel", &[3, 1, k, k], &kernel)?;
            x = g.conv(x, w, None, 1, super::graph::Padding::Symmetric, 3)?;
        }
        let mut wts = if self.random {
            self.kind.random_weights(0)
        } else {
            self.kind.weights(self.weights.as_deref(), 0)?
        };
        let f = self.kind.build(&mut g, x, &mut wts, Cut::Pooled)?;
        wts.finish(false)?;
        g.output("features", f);
        Ok(g)
    }

    fn model(&mut self, h: usize, w: usize) -> Result<&mut Model> {
        if !self.models.contains_key(&(h, w)) {
            let g = self.graph(h, w)?;
            let m = Model::load(&g.to_onnx()?.to_bytes(), &self.opts)?;
            self.models.insert((h, w), m);
        }
        Ok(self.models.get_mut(&(h, w)).expect("inserted above"))
    }
}

/// The largest low-pass accepted, in pixels.
pub const MAX_BLUR: f32 = 8.0;

/// A low-pass's standard deviation must be a number in `[0, MAX_BLUR]` pixels.
pub fn check_blur(sigma: f32) -> Result<()> {
    if sigma.is_finite() && (0.0..=MAX_BLUR).contains(&sigma) {
        return Ok(());
    }
    Err(Error::InputShape {
        name: "cnn-blur".into(),
        expected: format!("a standard deviation in pixels from 0 (none) to {MAX_BLUR}"),
        got: sigma.to_string(),
    })
}

/// The normalised 1-D Gaussian of standard deviation `sigma`, `2 ceil(3 sigma) + 1` taps.
fn gaussian_taps(sigma: f32) -> (usize, Vec<f32>) {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let taps: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = taps.iter().sum();
    ((2 * r + 1) as usize, taps.iter().map(|t| t / sum).collect())
}

impl Embedder for CnnEmbedder {
    fn dim(&self) -> usize {
        self.kind.feature_dim()
    }

    fn embed(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
    ) -> std::result::Result<Array2<f32>, crate::embed::Error> {
        self.embed_frames(frames).map_err(crate::embed::Error::new)
    }
}

impl CnnEmbedder {
    /// [`Embedder::embed`] with this module's error type.
    pub fn embed_frames(&mut self, frames: &[ArrayView3<'_, u8>]) -> Result<Array2<f32>> {
        let dim = self.dim();
        let Some(first) = frames.first() else {
            return Ok(Array2::zeros((0, dim)));
        };
        let (h, w, _) = first.dim();
        for (i, f) in frames.iter().enumerate() {
            let (fh, fw, c) = f.dim();
            if (fh, fw) != (h, w) || c != 3 || h < MIN_SIDE || w < MIN_SIDE {
                return Err(Error::InputShape {
                    name: format!("frame {i}"),
                    expected: format!("({h}, {w}, 3) like frame 0, sides >= {MIN_SIDE}"),
                    got: format!("({fh}, {fw}, {c})"),
                });
            }
        }
        let mut out = Vec::with_capacity(frames.len() * dim);
        let batch = self.batch.max(1);
        for chunk in frames.chunks(batch) {
            let mut data = Vec::with_capacity(chunk.len() * h * w * 3);
            for f in chunk {
                data.extend(f.iter().copied());
            }
            let x = tensor_u8(&[chunk.len(), h, w, 3], data)?;
            let m = self.model(h, w)?;
            let r = m.run(vec![("frames".into(), &x)])?;
            let v = r
                .get("features")
                .ok_or_else(|| super::graph_err("CnnEmbedder", "no features output"))?;
            out.extend(read_f32(v)?.1);
        }
        Array2::from_shape_vec((frames.len(), dim), out)
            .map_err(|e| super::graph_err("CnnEmbedder", e.to_string()))
    }
}
