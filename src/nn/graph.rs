//! The graph builder: a typed, shape-checked list of the ops the networks need, exported to ONNX.
//!
//! A [`Graph`] holds inputs, parameters (named tensors with values, e.g. from a checkpoint),
//! constants and nodes in topological order. Shapes are tracked statically except for a
//! symbolic batch size (`None`, written as `N` in the ONNX file). [`Graph::to_onnx`] writes the
//! inference model (parameters as initializers); [`crate::nn::autodiff`] appends the backward
//! pass and Adam to the same forward emission.

use std::collections::HashMap;

use super::onnx::{
    data_type, AttributeProto, GraphProto, ModelProto, NodeProto, TensorProto, ValueInfoProto,
};
use super::{graph_err, Error};
use crate::nn::Result;

/// A dimension: `Some(n)` fixed, `None` the symbolic batch size.
pub type Dim = Option<i64>;

/// Element type of a tensor in a graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// 32-bit float (all activations and parameters).
    F32,
    /// 64-bit integer (indices).
    I64,
    /// 8-bit unsigned integer (raw RGB frames).
    U8,
}

impl DType {
    fn onnx(self) -> i32 {
        match self {
            DType::F32 => data_type::FLOAT,
            DType::I64 => data_type::INT64,
            DType::U8 => data_type::UINT8,
        }
    }
}

/// A handle to a tensor of a [`Graph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Tensor(pub(crate) usize);

/// What produced a tensor.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Source {
    Input,
    Param,
    Const,
    Node(usize),
}

/// Static facts about a tensor.
#[derive(Debug, Clone)]
pub(crate) struct TensorInfo {
    pub name: String,
    pub shape: Vec<Dim>,
    pub dtype: DType,
    pub source: Source,
}

/// A parameter's value: a contiguous row-major f32 array.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamValue {
    /// Shape (row-major).
    pub shape: Vec<usize>,
    /// Values, `shape.iter().product()` of them.
    pub data: Vec<f32>,
}

/// Padding of a convolution or pooling window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Padding {
    /// Explicit `[top, left, bottom, right]`.
    Explicit([i64; 4]),
    /// `k / 2` on every side (PyTorch's usual symmetric padding).
    Symmetric,
    /// TensorFlow's "SAME": output = ceil(input / stride), extra padding at the bottom/right.
    Same,
}

/// The ops of the builder. Composite ops (BatchNorm, Huber loss, bilinear upsampling) are
/// one node here and several ONNX nodes once emitted.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// `Conv`: inputs x, w and optionally b.
    Conv {
        stride: [i64; 2],
        pads: [i64; 4],
        dilation: [i64; 2],
        groups: i64,
    },
    /// Inference-form `BatchNormalization`: inputs x, scale, bias, mean, var.
    BatchNorm { eps: f32 },
    /// `Relu`.
    Relu,
    /// ReLU6 = `Clip(x, 0, 6)`.
    Relu6,
    /// Elementwise sum of two tensors of the same shape.
    Add,
    /// `MaxPool` (square window).
    MaxPool {
        kernel: i64,
        stride: i64,
        pads: [i64; 4],
    },
    /// `GlobalAveragePool` followed by a flatten to (N, C).
    GlobalAvgPool,
    /// `Gemm`: y = x w^T + b with x (N, K), w (M, K), b (M).
    Linear,
    /// Bilinear upsampling (half-pixel centres) to a fixed size, as two MatMuls with fixed
    /// interpolation matrices.
    UpsampleBilinear { out_h: i64, out_w: i64 },
    /// `Concat` along an axis.
    Concat { axis: i64 },
    /// `Slice` of one axis.
    Slice { axis: i64, start: i64, end: i64 },
    /// `Reshape` to fixed trailing dimensions, keeping the batch dimension.
    Reshape { shape: Vec<i64> },
    /// `Transpose`.
    Transpose { perm: Vec<i64> },
    /// Per-sample `GatherND`: data (N, ...), indices (N, k) int64 index `data[n][idx[n]]`.
    GatherNd,
    /// Mean Huber loss of pred (N) against target (N).
    Huber { delta: f32 },
    /// sum(x * r) over all elements, r a fixed tensor of x's shape: a scalar (a linear probe
    /// loss, used by gradient checks).
    Dot,
    /// `Softmax` along the last axis (not differentiable here).
    Softmax,
    /// Frames to network input: u8 (N, H, W, 3) to float (N, 3, H, W), `(x / 255 - mean) / std`.
    Preprocess { mean: [f32; 3], std: [f32; 3] },
}

impl Op {
    /// The op's name as it appears in errors.
    pub fn name(&self) -> &'static str {
        match self {
            Op::Conv { .. } => "Conv",
            Op::BatchNorm { .. } => "BatchNorm",
            Op::Relu => "Relu",
            Op::Relu6 => "Relu6",
            Op::Add => "Add",
            Op::MaxPool { .. } => "MaxPool",
            Op::GlobalAvgPool => "GlobalAvgPool",
            Op::Linear => "Linear",
            Op::UpsampleBilinear { .. } => "UpsampleBilinear",
            Op::Concat { .. } => "Concat",
            Op::Slice { .. } => "Slice",
            Op::Reshape { .. } => "Reshape",
            Op::Transpose { .. } => "Transpose",
            Op::GatherNd => "GatherNd",
            Op::Huber { .. } => "Huber",
            Op::Dot => "Dot",
            Op::Softmax => "Softmax",
            Op::Preprocess { .. } => "Preprocess",
        }
    }
}

/// One node of the graph.
#[derive(Debug, Clone)]
pub struct Node {
    pub(crate) op: Op,
    pub(crate) inputs: Vec<Tensor>,
    pub(crate) output: Tensor,
    pub(crate) name: String,
}

/// A network under construction.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    pub(crate) tensors: Vec<TensorInfo>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) inputs: Vec<Tensor>,
    pub(crate) params: Vec<Tensor>,
    pub(crate) values: HashMap<Tensor, ParamValue>,
    pub(crate) consts: HashMap<Tensor, TensorProto>,
    pub(crate) outputs: Vec<(String, Tensor)>,
    names: HashMap<String, Tensor>,
    scope: Vec<String>,
}

fn fmt_shape(s: &[Dim]) -> String {
    let v: Vec<String> = s
        .iter()
        .map(|d| d.map_or("N".to_string(), |n| n.to_string()))
        .collect();
    format!("[{}]", v.join(", "))
}

/// Output size of a convolution/pool window along one axis.
fn window_out(len: i64, k: i64, s: i64, d: i64, pad: i64) -> i64 {
    (len + pad - d * (k - 1) - 1) / s + 1
}

/// TF "SAME" padding (before, after) for one axis.
fn same_pads(len: i64, k: i64, s: i64, d: i64) -> (i64, i64) {
    let out = (len + s - 1) / s;
    let total = ((out - 1) * s + d * (k - 1) + 1 - len).max(0);
    (total / 2, total - total / 2)
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Prefixes the names of nodes built inside `f` with `scope/` (for readable ONNX files).
    pub fn scoped<T>(&mut self, scope: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        self.scope.push(scope.to_string());
        let r = f(self);
        self.scope.pop();
        r
    }

    fn add_tensor(
        &mut self,
        name: String,
        shape: Vec<Dim>,
        dtype: DType,
        source: Source,
    ) -> Result<Tensor> {
        if self.names.contains_key(&name) {
            return Err(graph_err(
                "graph",
                format!("the name {name:?} is used twice"),
            ));
        }
        let t = Tensor(self.tensors.len());
        self.names.insert(name.clone(), t);
        self.tensors.push(TensorInfo {
            name,
            shape,
            dtype,
            source,
        });
        Ok(t)
    }

    pub(crate) fn info(&self, t: Tensor) -> &TensorInfo {
        &self.tensors[t.0]
    }

    /// The static shape of a tensor (`None` = batch).
    pub fn shape(&self, t: Tensor) -> &[Dim] {
        &self.tensors[t.0].shape
    }

    /// The ONNX name of a tensor.
    pub fn name(&self, t: Tensor) -> &str {
        &self.tensors[t.0].name
    }

    /// The tensor called `name`, if any.
    pub fn find(&self, name: &str) -> Option<Tensor> {
        self.names.get(name).copied()
    }

    /// (node name, output tensor) of every node, in order (for debugging and reports).
    pub fn nodes_debug(&self) -> Vec<(String, Tensor)> {
        self.nodes
            .iter()
            .map(|n| (n.name.clone(), n.output))
            .collect()
    }

    /// The graph's parameters, in creation order.
    pub fn params(&self) -> &[Tensor] {
        &self.params
    }

    /// The graph's inputs, in creation order.
    pub fn inputs(&self) -> &[Tensor] {
        &self.inputs
    }

    /// The named graph outputs.
    pub fn outputs(&self) -> &[(String, Tensor)] {
        &self.outputs
    }

    /// Keeps only the outputs whose name passes `keep` (a forward-only graph of one head).
    pub fn retain_outputs(&mut self, mut keep: impl FnMut(&str) -> bool) {
        self.outputs.retain(|(k, _)| keep(k));
    }

    /// The current value of a parameter.
    pub fn value(&self, p: Tensor) -> Option<&ParamValue> {
        self.values.get(&p)
    }

    /// Replaces a parameter's value (same shape required).
    pub fn set_value(&mut self, p: Tensor, v: ParamValue) -> Result<()> {
        let old = self
            .values
            .get(&p)
            .ok_or_else(|| graph_err("set_value", "not a parameter"))?;
        if old.shape != v.shape || v.data.len() != v.shape.iter().product::<usize>() {
            return Err(graph_err(
                "set_value",
                format!(
                    "{}: shape {:?} given for {:?}",
                    self.name(p),
                    v.shape,
                    old.shape
                ),
            ));
        }
        self.values.insert(p, v);
        Ok(())
    }

    /// A graph input of element type `dtype` and shape `shape` (`None` = batch).
    pub fn input(&mut self, name: &str, dtype: DType, shape: &[Dim]) -> Result<Tensor> {
        let t = self.add_tensor(name.to_string(), shape.to_vec(), dtype, Source::Input)?;
        self.inputs.push(t);
        Ok(t)
    }

    /// A named f32 parameter with an initial value.
    pub fn param(&mut self, name: &str, value: ParamValue) -> Result<Tensor> {
        if value.data.len() != value.shape.iter().product::<usize>() {
            return Err(graph_err(
                "param",
                format!(
                    "{name}: {} values for shape {:?}",
                    value.data.len(),
                    value.shape
                ),
            ));
        }
        let shape = value.shape.iter().map(|&d| Some(d as i64)).collect();
        let t = self.add_tensor(name.to_string(), shape, DType::F32, Source::Param)?;
        self.params.push(t);
        self.values.insert(t, value);
        Ok(t)
    }

    /// A constant f32 tensor (not a parameter: never trained, never in checkpoints).
    pub fn constant_f32(&mut self, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
        let t = self.add_tensor(
            name.to_string(),
            dims.iter().map(|&d| Some(d)).collect(),
            DType::F32,
            Source::Const,
        )?;
        self.consts.insert(t, TensorProto::f32(name, &dims, data));
        Ok(t)
    }

    /// Marks `t` as a graph output called `name`.
    pub fn output(&mut self, name: &str, t: Tensor) {
        self.outputs.push((name.to_string(), t));
    }

    fn node(
        &mut self,
        op: Op,
        inputs: Vec<Tensor>,
        shape: Vec<Dim>,
        dtype: DType,
    ) -> Result<Tensor> {
        let idx = self.nodes.len();
        let mut name = self.scope.join("/");
        if !name.is_empty() {
            name.push('/');
        }
        name.push_str(&format!("{}_{idx}", op.name()));
        let out = self.add_tensor(name.clone(), shape, dtype, Source::Node(idx))?;
        self.nodes.push(Node {
            op,
            inputs,
            output: out,
            name,
        });
        Ok(out)
    }

    fn expect_rank(&self, op: &str, t: Tensor, rank: usize) -> Result<()> {
        let s = self.shape(t);
        if s.len() != rank {
            return Err(graph_err(
                op,
                format!(
                    "{} has shape {}, expected rank {rank}",
                    self.name(t),
                    fmt_shape(s)
                ),
            ));
        }
        Ok(())
    }

    fn fixed(&self, op: &str, t: Tensor, axis: usize) -> Result<i64> {
        self.shape(t)[axis].ok_or_else(|| {
            graph_err(
                op,
                format!("{} needs a fixed size on axis {axis}", self.name(t)),
            )
        })
    }

    /// Convolution (NCHW) with weight (O, C/groups, kh, kw) and optional bias (O).
    pub fn conv(
        &mut self,
        x: Tensor,
        w: Tensor,
        b: Option<Tensor>,
        stride: i64,
        padding: Padding,
        groups: i64,
    ) -> Result<Tensor> {
        self.conv_dilated(x, w, b, stride, padding, groups, 1)
    }

    /// [`Graph::conv`] with a dilation.
    #[allow(clippy::too_many_arguments)]
    pub fn conv_dilated(
        &mut self,
        x: Tensor,
        w: Tensor,
        b: Option<Tensor>,
        stride: i64,
        padding: Padding,
        groups: i64,
        dilation: i64,
    ) -> Result<Tensor> {
        self.expect_rank("Conv", x, 4)?;
        self.expect_rank("Conv", w, 4)?;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
        let c = self.fixed("Conv", x, 1)?;
        let (h, wd) = (self.fixed("Conv", x, 2)?, self.fixed("Conv", x, 3)?);
        let (o, cg, kh, kw) = (
            ws[0].unwrap_or(0),
            ws[1].unwrap_or(0),
            ws[2].unwrap_or(0),
            ws[3].unwrap_or(0),
        );
        if groups < 1 || c % groups != 0 || o % groups != 0 || cg * groups != c {
            return Err(graph_err(
                "Conv",
                format!(
                    "input {} {} does not fit weight {} {} with groups {groups}",
                    self.name(x),
                    fmt_shape(&xs),
                    self.name(w),
                    fmt_shape(&ws)
                ),
            ));
        }
        if let Some(b) = b {
            if self.shape(b) != [Some(o)] {
                return Err(graph_err(
                    "Conv",
                    format!(
                        "bias {} has shape {}, expected [{o}]",
                        self.name(b),
                        fmt_shape(self.shape(b))
                    ),
                ));
            }
        }
        let pads = match padding {
            Padding::Explicit(p) => p,
            Padding::Symmetric => {
                let (ph, pw) = (dilation * (kh - 1) / 2, dilation * (kw - 1) / 2);
                [ph, pw, ph, pw]
            }
            Padding::Same => {
                let (t, bt) = same_pads(h, kh, stride, dilation);
                let (l, r) = same_pads(wd, kw, stride, dilation);
                [t, l, bt, r]
            }
        };
        let ho = window_out(h, kh, stride, dilation, pads[0] + pads[2]);
        let wo = window_out(wd, kw, stride, dilation, pads[1] + pads[3]);
        if ho < 1 || wo < 1 {
            return Err(graph_err(
                "Conv",
                format!("input {} is too small for the kernel", fmt_shape(&xs)),
            ));
        }
        let mut ins = vec![x, w];
        ins.extend(b);
        let op = Op::Conv {
            stride: [stride; 2],
            pads,
            dilation: [dilation; 2],
            groups,
        };
        self.node(
            op,
            ins,
            vec![xs[0], Some(o), Some(ho), Some(wo)],
            DType::F32,
        )
    }

    /// Inference-form batch normalization with per-channel scale, bias, running mean and variance.
    pub fn batch_norm(
        &mut self,
        x: Tensor,
        scale: Tensor,
        bias: Tensor,
        mean: Tensor,
        var: Tensor,
        eps: f32,
    ) -> Result<Tensor> {
        self.expect_rank("BatchNorm", x, 4)?;
        let c = self.fixed("BatchNorm", x, 1)?;
        for t in [scale, bias, mean, var] {
            if self.shape(t) != [Some(c)] {
                return Err(graph_err(
                    "BatchNorm",
                    format!(
                        "{} has shape {}, expected [{c}]",
                        self.name(t),
                        fmt_shape(self.shape(t))
                    ),
                ));
            }
        }
        let s = self.shape(x).to_vec();
        self.node(
            Op::BatchNorm { eps },
            vec![x, scale, bias, mean, var],
            s,
            DType::F32,
        )
    }

    /// ReLU.
    pub fn relu(&mut self, x: Tensor) -> Result<Tensor> {
        let s = self.shape(x).to_vec();
        self.node(Op::Relu, vec![x], s, DType::F32)
    }

    /// ReLU6 = min(max(x, 0), 6).
    pub fn relu6(&mut self, x: Tensor) -> Result<Tensor> {
        let s = self.shape(x).to_vec();
        self.node(Op::Relu6, vec![x], s, DType::F32)
    }

    /// Elementwise sum of two tensors of the same shape.
    pub fn add(&mut self, a: Tensor, b: Tensor) -> Result<Tensor> {
        if self.shape(a) != self.shape(b) {
            return Err(graph_err(
                "Add",
                format!(
                    "shapes {} and {} differ",
                    fmt_shape(self.shape(a)),
                    fmt_shape(self.shape(b))
                ),
            ));
        }
        let s = self.shape(a).to_vec();
        self.node(Op::Add, vec![a, b], s, DType::F32)
    }

    /// Max pooling with a square window and symmetric padding `pad`.
    pub fn max_pool(&mut self, x: Tensor, kernel: i64, stride: i64, pad: i64) -> Result<Tensor> {
        self.expect_rank("MaxPool", x, 4)?;
        let s = self.shape(x).to_vec();
        let (h, w) = (self.fixed("MaxPool", x, 2)?, self.fixed("MaxPool", x, 3)?);
        let ho = window_out(h, kernel, stride, 1, 2 * pad);
        let wo = window_out(w, kernel, stride, 1, 2 * pad);
        self.node(
            Op::MaxPool {
                kernel,
                stride,
                pads: [pad; 4],
            },
            vec![x],
            vec![s[0], s[1], Some(ho), Some(wo)],
            DType::F32,
        )
    }

    /// Global average pooling to (N, C).
    pub fn global_avg_pool(&mut self, x: Tensor) -> Result<Tensor> {
        self.expect_rank("GlobalAvgPool", x, 4)?;
        let s = self.shape(x).to_vec();
        self.node(Op::GlobalAvgPool, vec![x], vec![s[0], s[1]], DType::F32)
    }

    /// Fully connected layer y = x w^T + b, x (N, K), w (M, K), b (M).
    pub fn linear(&mut self, x: Tensor, w: Tensor, b: Tensor) -> Result<Tensor> {
        self.expect_rank("Linear", x, 2)?;
        self.expect_rank("Linear", w, 2)?;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
        if xs[1] != ws[1] || self.shape(b) != [ws[0]] {
            return Err(graph_err(
                "Linear",
                format!(
                    "x {} w {} b {} do not fit",
                    fmt_shape(&xs),
                    fmt_shape(&ws),
                    fmt_shape(self.shape(b))
                ),
            ));
        }
        self.node(Op::Linear, vec![x, w, b], vec![xs[0], ws[0]], DType::F32)
    }

    /// Bilinear upsampling (align_corners = false) of (N, C, H, W) to (N, C, out_h, out_w).
    pub fn upsample_bilinear(&mut self, x: Tensor, out_h: i64, out_w: i64) -> Result<Tensor> {
        self.expect_rank("UpsampleBilinear", x, 4)?;
        self.fixed("UpsampleBilinear", x, 2)?;
        self.fixed("UpsampleBilinear", x, 3)?;
        let s = self.shape(x).to_vec();
        self.node(
            Op::UpsampleBilinear { out_h, out_w },
            vec![x],
            vec![s[0], s[1], Some(out_h), Some(out_w)],
            DType::F32,
        )
    }

    /// Concatenation along `axis` (not the batch axis).
    pub fn concat(&mut self, xs: &[Tensor], axis: i64) -> Result<Tensor> {
        let first = *xs.first().ok_or_else(|| graph_err("Concat", "no inputs"))?;
        let mut s = self.shape(first).to_vec();
        let a = axis as usize;
        if axis < 1 || a >= s.len() {
            return Err(graph_err(
                "Concat",
                format!("axis {axis} out of range for {}", fmt_shape(&s)),
            ));
        }
        let mut total = 0;
        for &x in xs {
            let xs_ = self.shape(x);
            if xs_.len() != s.len() || xs_.iter().enumerate().any(|(i, d)| i != a && *d != s[i]) {
                return Err(graph_err(
                    "Concat",
                    format!(
                        "{} and {} differ off axis {axis}",
                        fmt_shape(&s),
                        fmt_shape(xs_)
                    ),
                ));
            }
            total += self.fixed("Concat", x, a)?;
        }
        s[a] = Some(total);
        self.node(Op::Concat { axis }, xs.to_vec(), s, DType::F32)
    }

    /// `x[..., start:end, ...]` along `axis` (not the batch axis).
    pub fn slice(&mut self, x: Tensor, axis: i64, start: i64, end: i64) -> Result<Tensor> {
        let mut s = self.shape(x).to_vec();
        let a = axis as usize;
        if axis < 1 || a >= s.len() {
            return Err(graph_err(
                "Slice",
                format!("axis {axis} out of range for {}", fmt_shape(&s)),
            ));
        }
        let len = self.fixed("Slice", x, a)?;
        if !(0 <= start && start < end && end <= len) {
            return Err(graph_err(
                "Slice",
                format!("range {start}..{end} outside 0..{len}"),
            ));
        }
        s[a] = Some(end - start);
        self.node(Op::Slice { axis, start, end }, vec![x], s, DType::F32)
    }

    /// Reshape keeping the batch axis: (N, ...) to (N, shape...).
    pub fn reshape(&mut self, x: Tensor, shape: &[i64]) -> Result<Tensor> {
        let s = self.shape(x).to_vec();
        let n: i64 = s[1..].iter().map(|d| d.unwrap_or(-1)).product();
        let m: i64 = shape.iter().product();
        if n != m || shape.iter().any(|&d| d < 1) {
            return Err(graph_err(
                "Reshape",
                format!("{} cannot become [N, {shape:?}]", fmt_shape(&s)),
            ));
        }
        let mut out = vec![s[0]];
        out.extend(shape.iter().map(|&d| Some(d)));
        self.node(
            Op::Reshape {
                shape: shape.to_vec(),
            },
            vec![x],
            out,
            DType::F32,
        )
    }

    /// Axis permutation.
    pub fn transpose(&mut self, x: Tensor, perm: &[i64]) -> Result<Tensor> {
        let s = self.shape(x).to_vec();
        let mut seen = vec![false; s.len()];
        if perm.len() != s.len()
            || perm.iter().any(|&p| {
                p < 0 || p as usize >= s.len() || std::mem::replace(&mut seen[p as usize], true)
            })
        {
            return Err(graph_err(
                "Transpose",
                format!("{perm:?} is not a permutation of {} axes", s.len()),
            ));
        }
        let out = perm.iter().map(|&p| s[p as usize]).collect();
        self.node(
            Op::Transpose {
                perm: perm.to_vec(),
            },
            vec![x],
            out,
            DType::F32,
        )
    }

    /// Per-sample gather: data (N, d1, ..., dk, rest...), indices int64 (N, k); out (N, rest...).
    pub fn gather_nd(&mut self, data: Tensor, indices: Tensor) -> Result<Tensor> {
        let (ds, is) = (self.shape(data).to_vec(), self.shape(indices).to_vec());
        if self.info(indices).dtype != DType::I64 || is.len() != 2 {
            return Err(graph_err(
                "GatherNd",
                "indices must be int64 of shape (N, k)",
            ));
        }
        let k = self.fixed("GatherNd", indices, 1)? as usize;
        if k + 1 > ds.len() || ds[0] != is[0] {
            return Err(graph_err(
                "GatherNd",
                format!(
                    "indices {} do not fit data {}",
                    fmt_shape(&is),
                    fmt_shape(&ds)
                ),
            ));
        }
        let mut out = vec![ds[0]];
        out.extend_from_slice(&ds[1 + k..]);
        self.node(Op::GatherNd, vec![data, indices], out, DType::F32)
    }

    /// Mean Huber loss (threshold `delta`) of pred (N) against target (N): a scalar.
    pub fn huber_loss(&mut self, pred: Tensor, target: Tensor, delta: f32) -> Result<Tensor> {
        if self.shape(pred).len() != 1 || self.shape(pred) != self.shape(target) {
            return Err(graph_err(
                "Huber",
                format!(
                    "pred {} and target {} must both be (N)",
                    fmt_shape(self.shape(pred)),
                    fmt_shape(self.shape(target))
                ),
            ));
        }
        self.node(Op::Huber { delta }, vec![pred, target], vec![], DType::F32)
    }

    /// sum(x * r): a scalar; `r` must have x's (fixed) shape.
    pub fn dot(&mut self, x: Tensor, r: Tensor) -> Result<Tensor> {
        if self.shape(x) != self.shape(r) || self.shape(x).iter().any(|d| d.is_none()) {
            return Err(graph_err(
                "Dot",
                format!(
                    "{} and {} must have the same fixed shape",
                    fmt_shape(self.shape(x)),
                    fmt_shape(self.shape(r))
                ),
            ));
        }
        self.node(Op::Dot, vec![x, r], vec![], DType::F32)
    }

    /// Softmax over the last axis.
    pub fn softmax(&mut self, x: Tensor) -> Result<Tensor> {
        let s = self.shape(x).to_vec();
        self.node(Op::Softmax, vec![x], s, DType::F32)
    }

    /// Frames u8 (N, H, W, 3) to normalized float (N, 3, H, W).
    pub fn preprocess(&mut self, frames: Tensor, mean: [f32; 3], std: [f32; 3]) -> Result<Tensor> {
        let s = self.shape(frames).to_vec();
        if self.info(frames).dtype != DType::U8 || s.len() != 4 || s[3] != Some(3) {
            return Err(graph_err("Preprocess", "frames must be u8 (N, H, W, 3)"));
        }
        self.node(
            Op::Preprocess { mean, std },
            vec![frames],
            vec![s[0], Some(3), s[1], s[2]],
            DType::F32,
        )
    }

    /// Indices of the nodes the named outputs depend on.
    fn needed_nodes(&self) -> std::collections::HashSet<usize> {
        let mut needed = std::collections::HashSet::new();
        let mut stack: Vec<Tensor> = self.outputs.iter().map(|(_, t)| *t).collect();
        while let Some(t) = stack.pop() {
            if let Source::Node(i) = self.info(t).source {
                if needed.insert(i) {
                    stack.extend(self.nodes[i].inputs.iter().copied());
                }
            }
        }
        needed
    }

    /// Writes the inference model: the inputs and parameters the named outputs depend on
    /// (parameters as initializers), and the outputs.
    pub fn to_onnx(&self) -> Result<ModelProto> {
        let needed = self.needed_nodes();
        let used: std::collections::HashSet<Tensor> = needed
            .iter()
            .flat_map(|&i| self.nodes[i].inputs.iter().copied())
            .chain(self.outputs.iter().map(|(_, t)| *t))
            .collect();
        let mut em = Emitter::new(self);
        for p in &self.params {
            if used.contains(p) {
                em.initializer_param(*p);
            }
        }
        for (t, c) in &self.consts {
            if used.contains(t) {
                em.inits.push(c.clone());
            }
        }
        for (i, node) in self.nodes.iter().enumerate() {
            if needed.contains(&i) {
                emit_node(self, node, &mut em, false)?;
            }
        }
        let inputs = self
            .inputs
            .iter()
            .filter(|t| used.contains(t))
            .map(|&t| em.value_info(t))
            .collect();
        let mut outputs = Vec::new();
        for (name, t) in &self.outputs {
            em.identity(self.name(*t), name);
            outputs.push(em.value_info_named(name, *t));
        }
        Ok(em.finish(inputs, outputs))
    }

    /// Emits every node's forward ONNX nodes (and the constants). With `keep_pool_indices`,
    /// MaxPool also outputs its argmax indices (needed by the backward pass).
    pub(crate) fn emit_forward(&self, em: &mut Emitter, keep_pool_indices: bool) -> Result<()> {
        for c in self.consts.values() {
            em.inits.push(c.clone());
        }
        let pairs = if keep_pool_indices {
            self.conv_bn_pairs()
        } else {
            HashMap::new()
        };
        let convs: std::collections::HashSet<usize> = pairs.values().copied().collect();
        for (i, node) in self.nodes.iter().enumerate() {
            if convs.contains(&i) {
                continue; // emitted folded, with its batch norm
            }
            if let Some(&ci) = pairs.get(&i) {
                self.emit_folded(em, ci, i)?;
            } else {
                emit_node(self, node, em, keep_pool_indices)?;
            }
        }
        Ok(())
    }

    /// (batch norm node, conv node) pairs where a bias-free conv feeds only a batch norm: in
    /// training graphs these run as one conv with w' = w * s and b' = beta - mean * s,
    /// s = gamma / sqrt(var + eps) (the batch norm's inference form folded into the conv).
    pub(crate) fn conv_bn_pairs(&self) -> HashMap<usize, usize> {
        let mut uses: HashMap<Tensor, usize> = HashMap::new();
        for n in &self.nodes {
            for &t in &n.inputs {
                *uses.entry(t).or_default() += 1;
            }
        }
        for (_, t) in &self.outputs {
            *uses.entry(*t).or_default() += 1;
        }
        let mut pairs = HashMap::new();
        for (j, n) in self.nodes.iter().enumerate() {
            if !matches!(n.op, Op::BatchNorm { .. }) {
                continue;
            }
            if let Source::Node(i) = self.info(n.inputs[0]).source {
                let c = &self.nodes[i];
                if matches!(c.op, Op::Conv { .. })
                    && c.inputs.len() == 2
                    && uses.get(&c.output) == Some(&1)
                {
                    pairs.insert(j, i);
                }
            }
        }
        pairs
    }

    pub(crate) fn emit_folded(&self, em: &mut Emitter, ci: usize, bj: usize) -> Result<()> {
        let (w_folded, bf) = self.emit_fold_params(em, ci, bj)?;
        let (conv, bn) = (&self.nodes[ci], &self.nodes[bj]);
        let Op::Conv {
            stride,
            pads,
            dilation,
            groups,
        } = &conv.op
        else {
            return Err(graph_err("fold", "not a conv + batch norm pair"));
        };
        em.node_to(
            "Conv",
            &[self.name(conv.inputs[0]), &w_folded, &bf],
            &[self.name(bn.output)],
            vec![
                AttributeProto::ints("strides", stride),
                AttributeProto::ints("pads", pads),
                AttributeProto::ints("dilations", dilation),
                AttributeProto::int("group", *groups),
            ],
        );
        Ok(())
    }

    /// Emits the folded weight w' = w s and bias b' = beta - mean s of a conv + batch norm
    /// pair, records them in `em.folded` and returns (w', b').
    pub(crate) fn emit_fold_params(
        &self,
        em: &mut Emitter,
        ci: usize,
        bj: usize,
    ) -> Result<(String, String)> {
        let (conv, bn) = (&self.nodes[ci], &self.nodes[bj]);
        let (Op::Conv { .. }, Op::BatchNorm { eps }) = (&conv.op, &bn.op) else {
            return Err(graph_err("fold", "not a conv + batch norm pair"));
        };
        let [_, gamma, beta, mean, var] =
            [0, 1, 2, 3, 4].map(|k| self.name(bn.inputs[k]).to_string());
        let o = self.shape(conv.inputs[1])[0].unwrap_or(0);
        let e = em.scalar(*eps as f64);
        let ve = em.op("Add", &[&var, &e], vec![]);
        let sd = em.op("Sqrt", &[&ve], vec![]);
        let inv = em.op("Reciprocal", &[&sd], vec![]);
        let sc = em.op("Mul", &[&gamma, &inv], vec![]);
        let s4s = em.const_i64(&[o, 1, 1, 1], &[4]);
        let scale4 = em.op("Reshape", &[&sc, &s4s], vec![]);
        let w_folded = em.op("Mul", &[self.name(conv.inputs[1]), &scale4], vec![]);
        let ms = em.op("Mul", &[&mean, &sc], vec![]);
        let bf = em.op("Sub", &[&beta, &ms], vec![]);
        em.folded.insert(
            bj,
            FoldedBn {
                conv: ci,
                w_folded: w_folded.clone(),
                scale4,
                inv,
            },
        );
        Ok((w_folded, bf))
    }
}

/// The geometry of a conv node: batch (when fixed), channels, sizes, kernel, stride, pads,
/// dilation, groups.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ConvGeometry {
    pub(crate) n: Option<i64>,
    pub(crate) c: i64,
    pub(crate) o: i64,
    pub(crate) h: i64,
    pub(crate) w: i64,
    pub(crate) ho: i64,
    pub(crate) wo: i64,
    pub(crate) kh: i64,
    pub(crate) kw: i64,
    pub(crate) stride: [i64; 2],
    pub(crate) pads: [i64; 4],
    pub(crate) dilation: [i64; 2],
    pub(crate) groups: i64,
}

impl ConvGeometry {
    pub(crate) fn of(g: &Graph, node: &Node) -> Result<ConvGeometry> {
        let Op::Conv {
            stride,
            pads,
            dilation,
            groups,
        } = node.op.clone()
        else {
            return Err(graph_err("ConvGeometry", "not a conv"));
        };
        let d = |t: Tensor, i: usize| g.shape(t)[i].unwrap_or(0);
        let (x, w, y) = (node.inputs[0], node.inputs[1], node.output);
        Ok(ConvGeometry {
            n: g.shape(x)[0],
            c: d(x, 1),
            o: d(w, 0),
            h: d(x, 2),
            w: d(x, 3),
            ho: d(y, 2),
            wo: d(y, 3),
            kh: d(w, 2),
            kw: d(w, 3),
            stride,
            pads,
            dilation,
            groups,
        })
    }

    pub(crate) fn depthwise(&self) -> bool {
        self.groups == self.c && self.groups > 1
    }

    pub(crate) fn pointwise(&self) -> bool {
        self.kh == 1
            && self.kw == 1
            && self.stride == [1, 1]
            && self.pads == [0; 4]
            && self.groups == 1
    }

    /// Padding of the stride-1 conv with the flipped kernel that is the input gradient.
    pub(crate) fn mirrored(&self) -> [i64; 4] {
        let [pt, pl, pb, pr] = self.pads;
        [
            self.kh - 1 - pt,
            self.kw - 1 - pl,
            self.kh - 1 - pb,
            self.kw - 1 - pr,
        ]
    }
}

/// The name of MaxPool's indices output for a node output `y`.
pub(crate) fn pool_indices_name(y: &str) -> String {
    format!("{y}.argmax")
}

/// Bilinear (half-pixel, clamped) interpolation matrix of shape (out, inp), row-major.
pub fn bilinear_matrix(inp: usize, out: usize) -> Vec<f32> {
    let mut m = vec![0f32; out * inp];
    let scale = inp as f64 / out as f64;
    for i in 0..out {
        let src = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (inp - 1) as f64);
        let i0 = src.floor() as usize;
        let i1 = (i0 + 1).min(inp - 1);
        let w = src - i0 as f64;
        m[i * inp + i0] += (1.0 - w) as f32;
        m[i * inp + i1] += w as f32;
    }
    m
}

/// Transpose of a row-major (r, c) matrix.
pub(crate) fn transpose2(m: &[f32], r: usize, c: usize) -> Vec<f32> {
    let mut t = vec![0f32; m.len()];
    for i in 0..r {
        for j in 0..c {
            t[j * r + i] = m[i * c + j];
        }
    }
    t
}

/// Emits `node` as standard ONNX ops under the builder's names (pool indices kept for a
/// training graph's backward pass).
pub(crate) fn emit_node(
    g: &Graph,
    node: &Node,
    em: &mut Emitter,
    keep_pool_indices: bool,
) -> Result<()> {
    let ins: Vec<String> = node.inputs.iter().map(|&t| g.name(t).to_string()).collect();
    let ins: Vec<&str> = ins.iter().map(|s| s.as_str()).collect();
    let y = g.name(node.output).to_string();
    match &node.op {
        Op::Relu6 => {
            let lo = em.scalar(0.0);
            let hi = em.scalar(6.0);
            em.node_to("Clip", &[ins[0], &lo, &hi], &[&y], vec![]);
        }
        Op::MaxPool {
            kernel,
            stride,
            pads,
        } => emit_max_pool(em, &ins, &y, *kernel, *stride, pads, keep_pool_indices),
        Op::GlobalAvgPool => {
            let p = em.op("GlobalAveragePool", &ins, vec![]);
            em.node_to(
                "Flatten",
                &[&p],
                &[&y],
                vec![AttributeProto::int("axis", 1)],
            );
        }
        Op::UpsampleBilinear { out_h, out_w } => {
            let s = g.shape(node.inputs[0]);
            let (h, w) = (s[2].unwrap_or(1) as usize, s[3].unwrap_or(1) as usize);
            emit_upsample_bilinear(em, ins[0], &y, (h, w), (*out_h, *out_w));
        }
        Op::Slice { axis, start, end } => {
            let st = em.const_i64(&[*start], &[1]);
            let en = em.const_i64(&[*end], &[1]);
            let ax = em.const_i64(&[*axis], &[1]);
            em.node_to("Slice", &[ins[0], &st, &en, &ax], &[&y], vec![]);
        }
        Op::Reshape { shape } => {
            let mut full = vec![0i64];
            full.extend_from_slice(shape);
            let sh = em.const_i64(&full, &[full.len() as i64]);
            em.node_to("Reshape", &[ins[0], &sh], &[&y], vec![]);
        }
        Op::GatherNd => {
            let full = em.batch_indices(ins[0], ins[1]);
            em.node_to("GatherND", &[ins[0], &full], &[&y], vec![]);
        }
        Op::Huber { delta } => emit_huber(em, ins[0], ins[1], &y, *delta),
        Op::Dot => {
            let m = em.op("Mul", &ins, vec![]);
            em.node_to(
                "ReduceSum",
                &[&m],
                &[&y],
                vec![AttributeProto::int("keepdims", 0)],
            );
        }
        Op::Preprocess { mean, std } => emit_preprocess(em, ins[0], &y, mean, std),
        standard => {
            let Some((op_type, attrs)) = standard_op(standard) else {
                return Err(Error::Graph {
                    op: format!("{standard:?}"),
                    detail: "the op has no ONNX lowering".into(),
                });
            };
            em.node_to(op_type, &ins, &[&y], attrs);
        }
    }
    Ok(())
}

/// The ops that are one standard ONNX op on the node's own inputs: its type and attributes
/// (`None`: [`emit_node`] composes the op).
fn standard_op(op: &Op) -> Option<(&'static str, Vec<AttributeProto>)> {
    Some(match op {
        Op::Conv {
            stride,
            pads,
            dilation,
            groups,
        } => (
            "Conv",
            vec![
                AttributeProto::ints("strides", stride),
                AttributeProto::ints("pads", pads),
                AttributeProto::ints("dilations", dilation),
                AttributeProto::int("group", *groups),
            ],
        ),
        Op::BatchNorm { eps } => (
            "BatchNormalization",
            vec![AttributeProto::float("epsilon", *eps)],
        ),
        Op::Relu => ("Relu", vec![]),
        Op::Add => ("Add", vec![]),
        Op::Linear => ("Gemm", vec![AttributeProto::int("transB", 1)]),
        Op::Concat { axis } => ("Concat", vec![AttributeProto::int("axis", *axis)]),
        Op::Transpose { perm } => ("Transpose", vec![AttributeProto::ints("perm", perm)]),
        Op::Softmax => ("Softmax", vec![AttributeProto::int("axis", -1)]),
        Op::Relu6
        | Op::MaxPool { .. }
        | Op::GlobalAvgPool
        | Op::UpsampleBilinear { .. }
        | Op::Slice { .. }
        | Op::Reshape { .. }
        | Op::GatherNd
        | Op::Huber { .. }
        | Op::Dot
        | Op::Preprocess { .. } => return None,
    })
}

/// MaxPool, with its Indices output (named [`pool_indices_name`]) when the backward pass
/// needs it.
fn emit_max_pool(
    em: &mut Emitter,
    ins: &[&str],
    y: &str,
    kernel: i64,
    stride: i64,
    pads: &[i64],
    keep_pool_indices: bool,
) {
    let idx = pool_indices_name(y);
    let outs: Vec<&str> = if keep_pool_indices {
        vec![y, &idx]
    } else {
        vec![y]
    };
    em.node_to(
        "MaxPool",
        ins,
        &outs,
        vec![
            AttributeProto::ints("kernel_shape", &[kernel, kernel]),
            AttributeProto::ints("strides", &[stride, stride]),
            AttributeProto::ints("pads", pads),
        ],
    );
}

/// Bilinear upsampling of `x` (H, W) = `hw` to `out`: y = Ah x Aw^T, as x @ Aw^T,
/// transpose, @ Ah^T, transpose.
fn emit_upsample_bilinear(em: &mut Emitter, x: &str, y: &str, hw: (usize, usize), out: (i64, i64)) {
    let ((h, w), (out_h, out_w)) = (hw, out);
    let (ah, aw) = (
        bilinear_matrix(h, out_h as usize),
        bilinear_matrix(w, out_w as usize),
    );
    let awt = em.const_f32(&transpose2(&aw, out_w as usize, w), &[w as i64, out_w]);
    let aht = em.const_f32(&transpose2(&ah, out_h as usize, h), &[h as i64, out_h]);
    let t = em.op("MatMul", &[x, &awt], vec![]);
    let t = em.op(
        "Transpose",
        &[&t],
        vec![AttributeProto::ints("perm", &[0, 1, 3, 2])],
    );
    let t = em.op("MatMul", &[&t, &aht], vec![]);
    em.node_to(
        "Transpose",
        &[&t],
        &[y],
        vec![AttributeProto::ints("perm", &[0, 1, 3, 2])],
    );
}

/// The mean Huber loss: with a = |pred - target| and q = min(a, delta), l = q (a - q / 2).
fn emit_huber(em: &mut Emitter, pred: &str, target: &str, y: &str, delta: f32) {
    let d = em.op("Sub", &[pred, target], vec![]);
    let a = em.op("Abs", &[&d], vec![]);
    let dl = em.scalar(delta as f64);
    let q = em.op("Min", &[&a, &dl], vec![]);
    let half = em.scalar(0.5);
    let hq = em.op("Mul", &[&q, &half], vec![]);
    let r = em.op("Sub", &[&a, &hq], vec![]);
    let l = em.op("Mul", &[&q, &r], vec![]);
    em.node_to(
        "ReduceMean",
        &[&l],
        &[y],
        vec![AttributeProto::int("keepdims", 0)],
    );
}

/// NHWC u8 frames to normalised NCHW floats: (x - 255 mean) / (255 std) per channel.
fn emit_preprocess(em: &mut Emitter, x: &str, y: &str, mean: &[f32], std: &[f32]) {
    let f = em.op(
        "Cast",
        &[x],
        vec![AttributeProto::int("to", data_type::FLOAT as i64)],
    );
    let t = em.op(
        "Transpose",
        &[&f],
        vec![AttributeProto::ints("perm", &[0, 3, 1, 2])],
    );
    let m: Vec<f32> = mean.iter().map(|m| m * 255.0).collect();
    let s: Vec<f32> = std.iter().map(|s| 1.0 / (s * 255.0)).collect();
    let mc = em.const_f32(&m, &[1, 3, 1, 1]);
    let sc = em.const_f32(&s, &[1, 3, 1, 1]);
    let c = em.op("Sub", &[&t, &mc], vec![]);
    em.node_to("Mul", &[&c, &sc], &[y], vec![]);
}

/// Accumulates ONNX nodes and initializers with fresh names.
pub(crate) struct Emitter<'g> {
    pub g: &'g Graph,
    pub nodes: Vec<NodeProto>,
    pub inits: Vec<TensorProto>,
    counter: usize,
    scalars: HashMap<u64, String>,
    /// Batch norms folded into their conv (by BN node index): names of the folded weight
    /// w' = w * s, the scale s = gamma / sqrt(var + eps) and 1 / sqrt(var + eps).
    pub folded: HashMap<usize, FoldedBn>,
    /// Prefix of the names of nodes emitted next (e.g. "dW." in weight gradients), so that
    /// profiles show which part of a training step a node belongs to.
    pub tag: &'static str,
    /// State of the lowering pass emitting this graph (the NCHWc layout bookkeeping of
    /// `nn::nchwc`, above this module): the IR keeps it without knowing its type.
    pub(crate) lowering: Option<Box<dyn std::any::Any>>,
}

/// Names emitted for a conv + batch norm pair folded into one conv.
#[derive(Debug, Clone)]
pub(crate) struct FoldedBn {
    pub conv: usize,
    pub w_folded: String,
    pub scale4: String,
    pub inv: String,
}

impl<'g> Emitter<'g> {
    pub fn new(g: &'g Graph) -> Self {
        Emitter {
            g,
            nodes: Vec::new(),
            inits: Vec::new(),
            counter: 0,
            scalars: HashMap::new(),
            folded: HashMap::new(),
            tag: "",
            lowering: None,
        }
    }

    pub fn fresh(&mut self, hint: &str) -> String {
        self.counter += 1;
        format!("_{hint}_{}", self.counter)
    }

    pub fn node_to(
        &mut self,
        op: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: Vec<AttributeProto>,
    ) {
        let fresh = self.fresh(op);
        let name = format!("{}{fresh}", self.tag);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            name,
            op_type: op.to_string(),
            attribute: attrs,
            ..Default::default()
        });
    }

    /// A node with one fresh output; returns its name.
    pub fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        let out = self.fresh(op);
        self.node_to(op, inputs, &[&out], attrs);
        out
    }

    pub fn const_i64(&mut self, data: &[i64], dims: &[i64]) -> String {
        let n = self.fresh("c");
        self.inits.push(TensorProto::i64(&n, dims, data));
        n
    }

    pub fn const_f32(&mut self, data: &[f32], dims: &[i64]) -> String {
        let n = self.fresh("c");
        self.inits.push(TensorProto::f32(&n, dims, data));
        n
    }

    /// A float scalar constant (shared between uses).
    pub fn scalar(&mut self, v: f64) -> String {
        let key = v.to_bits();
        if let Some(n) = self.scalars.get(&key) {
            return n.clone();
        }
        let n = self.const_f32(&[v as f32], &[]);
        self.scalars.insert(key, n.clone());
        n
    }

    pub fn identity(&mut self, from: &str, to: &str) {
        self.node_to("Identity", &[from], &[to], vec![]);
    }

    /// (N, k) per-sample indices into data (N, ...) made into full GatherND indices (N, k + 1).
    pub fn batch_indices(&mut self, data: &str, idx: &str) -> String {
        let shape = self.op(
            "Shape",
            &[data],
            vec![
                AttributeProto::int("start", 0),
                AttributeProto::int("end", 1),
            ],
        );
        let zero = self.const_i64(&[0], &[]);
        let one = self.const_i64(&[1], &[]);
        let n = self.op("Squeeze", &[&shape], vec![]);
        let r = self.op("Range", &[&zero, &n, &one], vec![]);
        let ax = self.const_i64(&[1], &[1]);
        let col = self.op("Unsqueeze", &[&r, &ax], vec![]);
        self.op("Concat", &[&col, idx], vec![AttributeProto::int("axis", 1)])
    }

    pub fn initializer_param(&mut self, p: Tensor) {
        let v = &self.g.values[&p];
        let dims: Vec<i64> = v.shape.iter().map(|&d| d as i64).collect();
        self.inits
            .push(TensorProto::f32(self.g.name(p), &dims, &v.data));
    }

    pub fn value_info(&self, t: Tensor) -> ValueInfoProto {
        self.value_info_named(self.g.name(t), t)
    }

    pub fn value_info_named(&self, name: &str, t: Tensor) -> ValueInfoProto {
        let info = self.g.info(t);
        let dims: Vec<std::result::Result<i64, String>> = info
            .shape
            .iter()
            .map(|d| d.ok_or_else(|| "N".to_string()))
            .collect();
        ValueInfoProto::tensor(name, info.dtype.onnx(), &dims)
    }

    pub fn finish(self, inputs: Vec<ValueInfoProto>, outputs: Vec<ValueInfoProto>) -> ModelProto {
        ModelProto::new(GraphProto {
            node: self.nodes,
            name: "rmi".into(),
            initializer: self.inits,
            input: inputs,
            output: outputs,
            ..Default::default()
        })
    }
}

impl From<prost::DecodeError> for Error {
    fn from(e: prost::DecodeError) -> Self {
        graph_err("decode", e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_padding_matches_tensorflow() {
        // 224 with k3 s2: output 112, total padding 1, all of it after.
        assert_eq!(same_pads(224, 3, 2, 1), (0, 1));
        // 112 with k5 s2: output 56, total padding 3, split 1 / 2.
        assert_eq!(same_pads(112, 5, 2, 1), (1, 2));
        // Stride 1 keeps the size with symmetric padding.
        assert_eq!(same_pads(28, 5, 1, 1), (2, 2));
    }

    #[test]
    fn interpolation_rows_sum_to_one() {
        for (i, o) in [(4, 8), (32, 256), (5, 3)] {
            let m = bilinear_matrix(i, o);
            assert!(m
                .chunks(i)
                .all(|r| (r.iter().sum::<f32>() - 1.0).abs() < 1e-6));
        }
    }
}
