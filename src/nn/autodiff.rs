//! Reverse-mode differentiation over a builder [`Graph`], emitting the backward pass as standard
//! ONNX opset-17 ops, and Adam as ONNX ops: a whole training step is one plain ONNX model.
//! The `_lowered` variants emit the same step through a [`Lowering`] (ONNX Runtime's NCHWc
//! kernels: `nn::nchwc`, a layer above this one); the rules below are those of the portable
//! graph.
//!
//! Backward recipes (each checked against central finite differences in `tests/nn_grad.rs`):
//! - Conv: weight gradient as a Conv over transposed tensors (batch as channels, dilation =
//!   forward stride), sliced to the kernel; for depthwise convs a grouped 3-D Conv with the batch
//!   as depth; 1x1 convs as MatMuls; input gradient as ConvTranspose (a flipped-kernel Conv for
//!   stride-1 depthwise convs); bias gradient a ReduceSum over N, H, W.
//! - Conv followed by batch norm: folded into one conv in training graphs (w' = w s), with
//!   the chain rule through the fold.
//! - BatchNorm (inference form, frozen statistics): dx = dy * gamma / sqrt(var + eps),
//!   dgamma = sum(dy * x_hat), dbeta = sum(dy).
//! - ReLU / ReLU6: Where on the active region; MaxPool: its Indices output and
//!   ScatterElements(reduction = add); bilinear upsampling: MatMul with the transposed
//!   interpolation matrices; GatherND: ScatterND(reduction = add) into zeros.

use std::collections::{HashMap, HashSet};

use super::graph::{
    bilinear_matrix, pool_indices_name, transpose2, ConvGeometry, Emitter, Graph, Op, Source,
    Tensor,
};
use super::onnx::{AttributeProto, ModelProto, ValueInfoProto};
use super::{graph_err, Error};
use crate::nn::Result;

/// Adam's hyperparameters (Kingma and Ba); the learning rate is a graph input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adam {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for Adam {
    fn default() -> Self {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Name of the gradient output for parameter/input `name` in a gradient model.
pub fn grad_name(name: &str) -> String {
    format!("grad.{name}")
}

/// Names of a parameter's Adam state and of its updated outputs in a training model.
pub fn adam_names(name: &str) -> [String; 6] {
    [
        format!("adam_m.{name}"),
        format!("adam_v.{name}"),
        format!("{name}.new"),
        format!("adam_m.{name}.new"),
        format!("adam_v.{name}.new"),
        grad_name(name),
    ]
}

/// Name of the step-number input of a training model (a float scalar, 1 for the first step).
pub const STEP: &str = "adam.step";
/// Name of the learning-rate input of a training model (a float scalar).
pub const LR: &str = "adam.lr";
/// Name of the loss output of gradient and training models.
pub const LOSS: &str = "loss";

fn validate_wrt(g: &Graph, loss: Tensor, wrt: &[Tensor]) -> Result<()> {
    if !g.shape(loss).is_empty() {
        return Err(graph_err(
            "autodiff",
            format!("the loss {} must be a scalar", g.name(loss)),
        ));
    }
    for &p in wrt {
        if !matches!(g.info(p).source, Source::Param | Source::Input) {
            return Err(graph_err(
                "autodiff",
                format!("{} is neither a parameter nor an input", g.name(p)),
            ));
        }
    }
    Ok(())
}

/// A model computing the loss and its gradient with respect to `wrt` (parameters or float
/// inputs). Parameters in `wrt` become graph inputs (so they can be varied), the others stay
/// initializers. Outputs: [`LOSS`] and `grad.<name>` per entry of `wrt`.
pub fn gradient_model(g: &Graph, loss: Tensor, wrt: &[Tensor]) -> Result<ModelProto> {
    gradient_model_lowered(g, loss, wrt, &Portable)
}

/// [`gradient_model`] emitted through `lowering`.
pub(crate) fn gradient_model_lowered(
    g: &Graph,
    loss: Tensor,
    wrt: &[Tensor],
    lowering: &dyn Lowering,
) -> Result<ModelProto> {
    validate_wrt(g, loss, wrt)?;
    let mut em = Emitter::new(g);
    let wrt_set: HashSet<Tensor> = wrt.iter().copied().collect();
    let mut inputs: Vec<ValueInfoProto> = g.inputs().iter().map(|&t| em.value_info(t)).collect();
    for &p in g.params() {
        if wrt_set.contains(&p) {
            inputs.push(em.value_info(p));
        } else {
            em.initializer_param(p);
        }
    }
    lowering.emit_forward(g, &mut em)?;
    let grads = emit_backward(g, &mut em, loss, wrt, lowering)?;
    let mut outputs = vec![];
    em.identity(g.name(loss), LOSS);
    outputs.push(em.value_info_named(LOSS, loss));
    for &p in wrt {
        let gname = grad_name(g.name(p));
        match grads.get(&p) {
            Some(src) => em.identity(src, &gname),
            None => {
                // The loss does not depend on p: its gradient is zero.
                let z = zeros_like(&mut em, g.name(p));
                em.identity(&z, &gname);
            }
        }
        outputs.push(em.value_info_named(&gname, p));
    }
    Ok(lowering.finish(em.finish(inputs, outputs)))
}

/// A training-step model: forward, backward and one Adam update of the trainable parameters.
///
/// Inputs: the graph inputs (the batch), each trainable parameter `p`, its Adam state
/// `adam_m.p`, `adam_v.p`, the step number [`STEP`] and learning rate [`LR`] (float scalars).
/// Outputs: [`LOSS`], `p.new`, `adam_m.p.new`, `adam_v.p.new`. Frozen parameters stay
/// initializers.
///
/// The update (Kingma and Ba, Algorithm 1): m' = b1 m + (1 - b1) g, v' = b2 v + (1 - b2) g^2,
/// p' = p - lr (m' / (1 - b1^t)) / (sqrt(v' / (1 - b2^t)) + eps).
pub fn training_model(
    g: &Graph,
    loss: Tensor,
    trainable: &[Tensor],
    adam: Adam,
) -> Result<ModelProto> {
    training_model_lowered(g, loss, trainable, adam, &Portable)
}

/// [`training_model`] emitted through `lowering` (the same step on ONNX Runtime's NCHWc
/// kernels with `nn::nchwc`'s lowering).
pub(crate) fn training_model_lowered(
    g: &Graph,
    loss: Tensor,
    trainable: &[Tensor],
    adam: Adam,
    lowering: &dyn Lowering,
) -> Result<ModelProto> {
    validate_wrt(g, loss, trainable)?;
    for &p in trainable {
        if g.info(p).source != Source::Param {
            return Err(graph_err(
                "training_model",
                format!("{} is not a parameter", g.name(p)),
            ));
        }
    }
    let mut em = Emitter::new(g);
    let tset: HashSet<Tensor> = trainable.iter().copied().collect();
    let mut inputs: Vec<ValueInfoProto> = g.inputs().iter().map(|&t| em.value_info(t)).collect();
    for &p in g.params() {
        if tset.contains(&p) {
            let [m, v, ..] = adam_names(g.name(p));
            inputs.push(em.value_info(p));
            inputs.push(em.value_info_named(&m, p));
            inputs.push(em.value_info_named(&v, p));
        } else {
            em.initializer_param(p);
        }
    }
    inputs.push(ValueInfoProto::tensor(
        STEP,
        super::onnx::data_type::FLOAT,
        &[],
    ));
    inputs.push(ValueInfoProto::tensor(
        LR,
        super::onnx::data_type::FLOAT,
        &[],
    ));
    lowering.emit_forward(g, &mut em)?;
    let grads = emit_backward(g, &mut em, loss, trainable, lowering)?;

    em.identity(g.name(loss), LOSS);
    let mut outputs = vec![em.value_info_named(LOSS, loss)];
    let b1 = em.scalar(adam.beta1 as f64);
    let b2 = em.scalar(adam.beta2 as f64);
    let omb1 = em.scalar(1.0 - adam.beta1 as f64);
    let omb2 = em.scalar(1.0 - adam.beta2 as f64);
    let one = em.scalar(1.0);
    let eps = em.scalar(adam.eps as f64);
    // Bias corrections: lr_t = lr / (1 - b1^t), and 1 / (1 - b2^t) applied to v'.
    let b1t = em.op("Pow", &[&b1, STEP], vec![]);
    let b2t = em.op("Pow", &[&b2, STEP], vec![]);
    let c1 = em.op("Sub", &[&one, &b1t], vec![]);
    let c2 = em.op("Sub", &[&one, &b2t], vec![]);
    let lr_t = em.op("Div", &[LR, &c1], vec![]);
    for &p in trainable {
        let name = g.name(p).to_string();
        let [m, v, p_new, m_new, v_new, _] = adam_names(&name);
        let gr = match grads.get(&p) {
            Some(s) => s.clone(),
            None => zeros_like(&mut em, &name),
        };
        let t1 = em.op("Mul", &[&b1, &m], vec![]);
        let t2 = em.op("Mul", &[&omb1, &gr], vec![]);
        em.node_to("Add", &[&t1, &t2], &[&m_new], vec![]);
        let g2 = em.op("Mul", &[&gr, &gr], vec![]);
        let t3 = em.op("Mul", &[&b2, &v], vec![]);
        let t4 = em.op("Mul", &[&omb2, &g2], vec![]);
        em.node_to("Add", &[&t3, &t4], &[&v_new], vec![]);
        let vh = em.op("Div", &[&v_new, &c2], vec![]);
        let sq = em.op("Sqrt", &[&vh], vec![]);
        let den = em.op("Add", &[&sq, &eps], vec![]);
        let r = em.op("Div", &[&m_new, &den], vec![]);
        let upd = em.op("Mul", &[&r, &lr_t], vec![]);
        em.node_to("Sub", &[&name, &upd], &[&p_new], vec![]);
        outputs.push(em.value_info_named(&p_new, p));
        outputs.push(em.value_info_named(&m_new, p));
        outputs.push(em.value_info_named(&v_new, p));
    }
    Ok(lowering.finish(em.finish(inputs, outputs)))
}

/// A lowering of the graphs this module emits to other kernels: the forward pass it emits,
/// and the backward rules it replaces. Autodiff knows only this interface; the NCHWc
/// lowering (`nn::nchwc`) implements it in the layer above, and [`Portable`] is the
/// standard-op graph itself. `idx` is a node's index in [`Graph::nodes`].
pub(crate) trait Lowering {
    /// Emits the training-form forward pass (batch norms folded, pool indices kept).
    fn emit_forward(&self, g: &Graph, em: &mut Emitter) -> Result<()> {
        g.emit_forward(em, true)
    }
    /// The gradients of node `idx`'s inputs in the lowered form, or `None` where the
    /// portable rule ([`backward_node`]) applies.
    fn backward_node(
        &self,
        _g: &Graph,
        _em: &mut Emitter,
        _idx: usize,
        _dy: &str,
        _need: &[bool],
    ) -> Result<Option<Vec<Option<String>>>> {
        Ok(None)
    }
    /// The gradients of the conv of a conv + batch norm pair folded into it (`bn` is the
    /// batch norm's index, `w_folded` the folded weight), or `None` for the portable rule.
    // The backward-rule arguments (graph, emitter, node, dy, need) plus the folded pair's
    // three: a struct for them would only move the list.
    #[allow(clippy::too_many_arguments)]
    fn folded_conv_backward(
        &self,
        _g: &Graph,
        _em: &mut Emitter,
        _bn: usize,
        _conv: &super::graph::Node,
        _dy: &str,
        _need: &[bool],
        _w_folded: &str,
    ) -> Result<Option<Vec<Option<String>>>> {
        Ok(None)
    }
    /// The per-channel sum of `dy` (the folded pair's bias gradient) when the lowered form
    /// stores `dy` differently, or `None` for a standard ReduceSum over N, H and W.
    fn folded_channel_sum(
        &self,
        _g: &Graph,
        _em: &mut Emitter,
        _bn: usize,
        _dy: &str,
        _channels: i64,
    ) -> Option<String> {
        None
    }
    /// The gradient `d` of input `i` (tensor `t`) of node `idx`, brought to `t`'s layout.
    fn to_home(
        &self,
        _g: &Graph,
        _em: &mut Emitter,
        _idx: usize,
        _i: usize,
        _t: Tensor,
        d: String,
    ) -> String {
        d
    }
    /// Completes an emitted model (e.g. the opset imports of the lowering's op domains).
    fn finish(&self, m: ModelProto) -> ModelProto {
        m
    }
}

/// The standard-op graph: no lowering.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Portable;

impl Lowering for Portable {}

fn zeros_like(em: &mut Emitter, x: &str) -> String {
    let s = em.op("Shape", &[x], vec![]);
    let zero = em.scalar(0.0);
    em.op("Expand", &[&zero, &s], vec![])
}

/// Emits the backward pass of `loss` and returns, for each tensor of `wrt` the loss depends
/// on, the name of its gradient.
pub(crate) fn emit_backward(
    g: &Graph,
    em: &mut Emitter,
    loss: Tensor,
    wrt: &[Tensor],
    lowering: &dyn Lowering,
) -> Result<HashMap<Tensor, String>> {
    // Which tensors carry gradient: the wrt set and everything computed from it.
    let mut needs: HashSet<Tensor> = wrt.iter().copied().collect();
    for node in &g.nodes {
        if node.inputs.iter().any(|t| needs.contains(t)) {
            needs.insert(node.output);
        }
    }
    let mut grads: HashMap<Tensor, String> = HashMap::new();
    em.tag = "bw.";
    let one = em.scalar(1.0);
    grads.insert(loss, one);
    for (idx, node) in g.nodes.iter().enumerate().rev() {
        let Some(dy) = grads.get(&node.output).cloned() else {
            continue;
        };
        let need: Vec<bool> = node.inputs.iter().map(|t| needs.contains(t)).collect();
        if !need.iter().any(|&b| b) {
            continue;
        }
        em.tag = "bw.";
        let dx = match em.folded.get(&idx).cloned() {
            Some(f) => backward_folded(g, em, &f, idx, node, &dy, &needs, lowering)?,
            None => match lowering.backward_node(g, em, idx, &dy, &need)? {
                Some(dx) => dx,
                None => backward_node(g, em, node, &dy, &need, None)?,
            },
        };

        let (node, need) = match em.folded.get(&idx) {
            // The folded pair's gradients belong to the conv's inputs and the BN parameters.
            Some(f) => {
                let conv = &g.nodes[f.conv];
                let mut ins = conv.inputs.clone();
                ins.extend_from_slice(&node.inputs[1..]);
                let need: Vec<bool> = ins.iter().map(|t| needs.contains(t)).collect();
                (
                    std::borrow::Cow::Owned(super::graph::Node {
                        op: node.op.clone(),
                        inputs: ins,
                        output: node.output,
                        name: node.name.clone(),
                    }),
                    need,
                )
            }
            None => (std::borrow::Cow::Borrowed(node), need),
        };
        for (i, d) in dx.into_iter().enumerate() {
            let (Some(d), true) = (d, need[i]) else {
                continue;
            };
            let t = node.inputs[i];
            let d = lowering.to_home(g, em, idx, i, t, d);
            let acc = match grads.remove(&t) {
                Some(prev) => em.op("Add", &[&prev, &d], vec![]),
                None => d,
            };
            grads.insert(t, acc);
        }
    }
    Ok(wrt
        .iter()
        .filter_map(|t| grads.get(t).map(|s| (*t, s.clone())))
        .collect())
}

fn no_grad(node: &super::graph::Node, detail: &str) -> Error {
    Error::NoGradient {
        op: node.op.name().into(),
        node: node.name.clone(),
        detail: detail.into(),
    }
}

pub(crate) fn backward_node(
    g: &Graph,
    em: &mut Emitter,
    node: &super::graph::Node,
    dy: &str,
    need: &[bool],
    w_override: Option<&str>,
) -> Result<Vec<Option<String>>> {
    let r = Rule {
        g,
        node,
        dy,
        need,
        w_override,
    };
    let mut out: Vec<Option<String>> = vec![None; node.inputs.len()];
    match &node.op {
        Op::Conv { .. } => conv(&r, em, &mut out)?,
        Op::BatchNorm { eps } => batch_norm(&r, em, &mut out, eps)?,
        Op::Relu => relu(&r, em, &mut out)?,
        Op::Relu6 => relu6(&r, em, &mut out)?,
        Op::Add => add(&r, em, &mut out)?,
        Op::MaxPool { .. } => max_pool(&r, em, &mut out)?,
        Op::GlobalAvgPool => global_avg_pool(&r, em, &mut out)?,
        Op::Linear => linear(&r, em, &mut out)?,
        Op::UpsampleBilinear { out_h, out_w } => upsample_bilinear(&r, em, &mut out, out_h, out_w)?,
        Op::Concat { axis } => concat(&r, em, &mut out, axis)?,
        Op::Slice { axis, start, end } => slice(&r, em, &mut out, axis, start, end)?,
        Op::Reshape { .. } => reshape(&r, em, &mut out)?,
        Op::Transpose { perm } => transpose(&r, em, &mut out, perm)?,
        Op::GatherNd => gather_nd(&r, em, &mut out)?,
        Op::Huber { delta } => huber(&r, em, &mut out, delta)?,
        Op::Dot => dot(&r, em, &mut out)?,
        Op::Softmax | Op::Preprocess { .. } => {
            return Err(no_grad(node, "this op is for inference only"));
        }
    }
    Ok(out)
}

/// What a gradient rule sees of its node: the graph, the node, the name of dL/dy, which
/// inputs need a gradient, and the name that replaces a conv's weight (when the rule runs
/// on a folded conv + batch norm).
struct Rule<'a> {
    g: &'a Graph,
    node: &'a super::graph::Node,
    dy: &'a str,
    need: &'a [bool],
    w_override: Option<&'a str>,
}

impl Rule<'_> {
    /// The name of tensor `t` in the emitted graph.
    fn name(&self, t: Tensor) -> String {
        if let (Some(w), Op::Conv { .. }) = (self.w_override, &self.node.op) {
            if self.node.inputs.get(1) == Some(&t) {
                return w.to_string();
            }
        }
        self.g.name(t).to_string()
    }
}

/// The gradient rule of Conv: the bias gradient sums dy; dx is the transposed convolution of dy and dW the
/// correlation of x with dy, emitted as a per-sample MatMul for 1x1 kernels and as blocked
/// depthwise or dense convolutions otherwise.
fn conv(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (g, node, dy, need) = (r.g, r.node, r.dy, r.need);
    let k = ConvGeometry::of(g, node)?;
    let (groups, dilation) = (&k.groups, &k.dilation);
    if node.inputs.len() == 3 && need[2] {
        let axes = em.const_i64(&[0, 2, 3], &[3]);
        out[2] = Some(em.op(
            "ReduceSum",
            &[dy, &axes],
            vec![AttributeProto::int("keepdims", 0)],
        ));
    }
    em.tag = if k.kh == 1 && k.kw == 1 {
        "bw.pointwise."
    } else if *groups > 1 {
        "bw.depthwise."
    } else {
        "bw.dense."
    };
    if k.pointwise() {
        conv_pointwise(r, em, out, &k);
        return Ok(());
    }
    let depthwise = *groups == k.c && k.o == k.c && k.c > 1 && *dilation == [1, 1];
    if depthwise {
        if need[0] {
            out[0] = Some(depthwise_conv_dx(r, em, &k));
        }
        em.tag = "bw.depthwise.dW.";
        if !need[1] {
            return Ok(());
        }
    }
    if need[0] && !depthwise {
        em.tag = "bw.dense.dX.";
        out[0] = Some(dense_conv_dx(r, em, &k)?);
    }
    if need[1] {
        out[1] = Some(conv_dw(r, em, &k)?);
    }
    Ok(())
}

/// dx and dW of a 1x1 conv, a per-sample MatMul y_n = W x_n over (C, H W):
/// dx_n = W^T dy_n, dW = sum_n dy_n x_n^T.
fn conv_pointwise(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>], k: &ConvGeometry) {
    let (node, dy, need) = (r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    let (x, w) = (node.inputs[0], node.inputs[1]);
    let (c, h, wd, o) = (k.c, k.h, k.w, k.o);
    let xr_shape = em.const_i64(&[0, c, h * wd], &[3]);
    let dyr_shape = em.const_i64(&[0, o, h * wd], &[3]);
    let dyr = em.op("Reshape", &[dy, &dyr_shape], vec![]);
    let w2 = em.const_i64(&[o, c], &[2]);
    if need[0] {
        let wr = em.op("Reshape", &[&name(w), &w2], vec![]);
        let wt = em.op(
            "Transpose",
            &[&wr],
            vec![AttributeProto::ints("perm", &[1, 0])],
        );
        let dx = em.op("MatMul", &[&wt, &dyr], vec![]);
        let sh = em.op("Shape", &[&name(x)], vec![]);
        out[0] = Some(em.op("Reshape", &[&dx, &sh], vec![]));
    }
    if need[1] {
        let xr = em.op("Reshape", &[&name(x), &xr_shape], vec![]);
        let xt = em.op(
            "Transpose",
            &[&xr],
            vec![AttributeProto::ints("perm", &[0, 2, 1])],
        );
        let m = em.op("MatMul", &[&dyr, &xt], vec![]); // (N, O, C)
        let ax = em.const_i64(&[0], &[1]);
        let r = em.op(
            "ReduceSum",
            &[&m, &ax],
            vec![AttributeProto::int("keepdims", 0)],
        );
        let ws4 = em.const_i64(&[o, c, 1, 1], &[4]);
        out[1] = Some(em.op("Reshape", &[&r, &ws4], vec![]));
    }
}

/// dx of a depthwise conv: for stride 1 the same conv of dy with the flipped kernel and
/// mirrored padding (its adjoint), else a grouped ConvTranspose.
fn depthwise_conv_dx(r: &Rule<'_>, em: &mut Emitter, k: &ConvGeometry) -> String {
    let (stride, pads) = (&k.stride, &k.pads);
    let dy = r.dy;
    let name = |t: Tensor| r.name(t);
    let w = r.node.inputs[1];
    let (c, h, wd, kh, kw, ho, wo) = (k.c, k.h, k.w, k.kh, k.kw, k.ho, k.wo);
    if *stride == [1, 1] {
        // Adjoint of a stride-1 depthwise conv: the same conv of dy with the
        // flipped kernel and mirrored padding.
        let st = em.const_i64(&[kh - 1, kw - 1], &[2]);
        let en = em.const_i64(&[-kh - 1, -kw - 1], &[2]);
        let ax = em.const_i64(&[2, 3], &[2]);
        let steps = em.const_i64(&[-1, -1], &[2]);
        let wf = em.op("Slice", &[&name(w), &st, &en, &ax, &steps], vec![]);
        em.op(
            "Conv",
            &[dy, &wf],
            vec![
                AttributeProto::ints(
                    "pads",
                    &[
                        kh - 1 - pads[0],
                        kw - 1 - pads[1],
                        kh - 1 - pads[2],
                        kw - 1 - pads[3],
                    ],
                ),
                AttributeProto::int("group", c),
            ],
        )
    } else {
        let full_h = (ho - 1) * stride[0] - pads[0] - pads[2] + kh;
        let full_w = (wo - 1) * stride[1] - pads[1] - pads[3] + kw;
        em.op(
            "ConvTranspose",
            &[dy, &name(w)],
            vec![
                AttributeProto::ints("strides", stride),
                AttributeProto::ints("pads", pads),
                AttributeProto::int("group", c),
                AttributeProto::ints("output_padding", &[h - full_h, wd - full_w]),
            ],
        )
    }
}

/// dx of a dense (or grouped) conv: ConvTranspose of dy with the forward geometry.
fn dense_conv_dx(r: &Rule<'_>, em: &mut Emitter, k: &ConvGeometry) -> Result<String> {
    let (stride, pads, dilation, groups) = (&k.stride, &k.pads, &k.dilation, &k.groups);
    let (node, dy) = (r.node, r.dy);
    let name = |t: Tensor| r.name(t);
    let w = node.inputs[1];
    let (h, wd, kh, kw, ho, wo) = (k.h, k.w, k.kh, k.kw, k.ho, k.wo);
    let full_h = (ho - 1) * stride[0] - pads[0] - pads[2] + dilation[0] * (kh - 1) + 1;
    let full_w = (wo - 1) * stride[1] - pads[1] - pads[3] + dilation[1] * (kw - 1) + 1;
    let (oph, opw) = (h - full_h, wd - full_w);
    if oph < 0 || opw < 0 || oph >= stride[0].max(dilation[0]) || opw >= stride[1].max(dilation[1])
    {
        return Err(no_grad(
            node,
            "the input size is not reachable by ConvTranspose",
        ));
    }
    Ok(em.op(
        "ConvTranspose",
        &[dy, &name(w)],
        vec![
            AttributeProto::ints("strides", stride),
            AttributeProto::ints("pads", pads),
            AttributeProto::ints("dilations", dilation),
            AttributeProto::int("group", *groups),
            AttributeProto::ints("output_padding", &[oph, opw]),
        ],
    ))
}

/// dW of a dense or depthwise conv: dW[o, c, i, j] = sum_{n, y, x} dy[n, o, y, x]
/// xpad[n, c, s y + d i, s x + d j], a Conv of x with dy as the kernel, dilated by the stride.
fn conv_dw(r: &Rule<'_>, em: &mut Emitter, k: &ConvGeometry) -> Result<String> {
    let (stride, pads, dilation, groups) = (&k.stride, &k.pads, &k.dilation, &k.groups);
    let (node, dy) = (r.node, r.dy);
    let name = |t: Tensor| r.name(t);
    let x = node.inputs[0];
    let (c, h, wd, o, kh, kw, ho, wo) = (k.c, k.h, k.w, k.o, k.kh, k.kw, k.ho, k.wo);
    // x with channels and batch swapped, so that the Conv sums over the batch.
    let attrs = vec![
        AttributeProto::ints("strides", dilation),
        AttributeProto::ints("pads", pads),
        AttributeProto::ints("dilations", stride),
    ];
    let r_h = (h + pads[0] + pads[2] - stride[0] * (ho - 1) - 1) / dilation[0] + 1;
    let r_w = (wd + pads[1] + pads[3] - stride[1] * (wo - 1) - 1) / dilation[1] + 1;
    let gw = if *groups == 1 {
        let xt = em.op(
            "Transpose",
            &[&name(x)],
            vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
        );
        let dyt = em.op(
            "Transpose",
            &[dy],
            vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
        );
        let r = em.op("Conv", &[&xt, &dyt], attrs); // (C, O, r_h, r_w)
        let r = crop_kernel(em, &r, r_h, r_w, kh, kw);
        em.op(
            "Transpose",
            &[&r],
            vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
        )
    } else if *groups == c && o == c {
        // Depthwise: a 3-D Conv with the batch as depth, so that the kernel (dy,
        // depth N) sums over samples: input (1, C, N, Hp, Wp), kernel (C, 1, N, Ho, Wo),
        // groups C, dilation (1, stride), output (1, C, 1, r_h, r_w).
        let xt = em.op(
            "Transpose",
            &[&name(x)],
            vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
        );
        let a0 = em.const_i64(&[0], &[1]);
        let x5 = em.op("Unsqueeze", &[&xt, &a0], vec![]);
        let dyt = em.op(
            "Transpose",
            &[dy],
            vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
        );
        let a1 = em.const_i64(&[1], &[1]);
        let dy5 = em.op("Unsqueeze", &[&dyt, &a1], vec![]);
        let r = em.op(
            "Conv",
            &[&x5, &dy5],
            vec![
                AttributeProto::ints("strides", &[1, dilation[0], dilation[1]]),
                AttributeProto::ints("pads", &[0, pads[0], pads[1], 0, pads[2], pads[3]]),
                AttributeProto::ints("dilations", &[1, stride[0], stride[1]]),
                AttributeProto::int("group", c),
            ],
        );
        let s4 = em.const_i64(&[c, 1, r_h, r_w], &[4]);
        let r = em.op("Reshape", &[&r, &s4], vec![]);
        crop_kernel(em, &r, r_h, r_w, kh, kw)
    } else {
        return Err(no_grad(
            node,
            "weight gradients exist for groups = 1 and depthwise convs only",
        ));
    };
    Ok(gw)
}

/// The gradient rule of inference-form BatchNorm: dx = dy gamma / sigma, dgamma = sum dy (x - mean) / sigma,
/// dbeta = sum dy; the running statistics are frozen.
fn batch_norm(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>], eps: &f32) -> Result<()> {
    let (g, node, dy, need) = (r.g, r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    let [x, gamma, _beta, mean, var] = [0, 1, 2, 3, 4].map(|i| name(node.inputs[i]));
    if need[3] || need[4] {
        return Err(no_grad(
            node,
            "running statistics are frozen (inference-form batch norm)",
        ));
    }
    let c = g.shape(node.inputs[0])[1].unwrap_or(0);
    let e = em.scalar(*eps as f64);
    let ve = em.op("Add", &[&var, &e], vec![]);
    let sd = em.op("Sqrt", &[&ve], vec![]);
    let inv = em.op("Reciprocal", &[&sd], vec![]);
    let s4 = em.const_i64(&[1, c, 1, 1], &[4]);
    let axes = em.const_i64(&[0, 2, 3], &[3]);
    if need[0] {
        let sc = em.op("Mul", &[&gamma, &inv], vec![]);
        let sc4 = em.op("Reshape", &[&sc, &s4], vec![]);
        out[0] = Some(em.op("Mul", &[dy, &sc4], vec![]));
    }
    if need[1] {
        let m4 = em.op("Reshape", &[&mean, &s4], vec![]);
        let xc = em.op("Sub", &[&x, &m4], vec![]);
        let p = em.op("Mul", &[dy, &xc], vec![]);
        let t = em.op(
            "ReduceSum",
            &[&p, &axes],
            vec![AttributeProto::int("keepdims", 0)],
        );
        out[1] = Some(em.op("Mul", &[&t, &inv], vec![]));
    }
    if need[2] {
        out[2] = Some(em.op(
            "ReduceSum",
            &[dy, &axes],
            vec![AttributeProto::int("keepdims", 0)],
        ));
    }
    Ok(())
}

/// The gradient rule of Relu: dx = dy where y > 0.
fn relu(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy) = (r.node, r.dy);
    let y = r.name(node.output);
    let zero = em.scalar(0.0);
    let m = em.op("Greater", &[&y, &zero], vec![]);
    out[0] = Some(em.op("Where", &[&m, dy, &zero], vec![]));
    Ok(())
}

/// The gradient rule of Relu6: dx = dy where 0 < y < 6.
fn relu6(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy) = (r.node, r.dy);
    let y = r.name(node.output);
    // The mask 0 < x < 6 read from y = clip(x, 0, 6), so that x feeds only the Clip
    // and ONNX Runtime can fuse it into the producing Conv.
    let zero = em.scalar(0.0);
    let six = em.scalar(6.0);
    let a = em.op("Greater", &[&y, &zero], vec![]);
    let b = em.op("Less", &[&y, &six], vec![]);
    let m = em.op("And", &[&a, &b], vec![]);
    let mf = em.op(
        "Cast",
        &[&m],
        vec![AttributeProto::int(
            "to",
            super::onnx::data_type::FLOAT as i64,
        )],
    );
    out[0] = Some(em.op("Mul", &[dy, &mf], vec![]));
    Ok(())
}

/// The gradient rule of Add: both inputs receive dy.
fn add(r: &Rule<'_>, _em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let dy = r.dy;
    out[0] = Some(dy.to_string());
    out[1] = Some(dy.to_string());
    Ok(())
}

/// The gradient rule of MaxPool: dy scattered back to each window's argmax.
fn max_pool(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy) = (r.node, r.dy);
    let name = |t: Tensor| r.name(t);
    let y = r.name(node.output);
    let x = name(node.inputs[0]);
    let idx = pool_indices_name(&y);
    let flat = em.const_i64(&[-1], &[1]);
    let zx = zeros_like(em, &x);
    let zf = em.op("Reshape", &[&zx, &flat], vec![]);
    let idf = em.op("Reshape", &[&idx, &flat], vec![]);
    let dyf = em.op("Reshape", &[dy, &flat], vec![]);
    let s = em.op(
        "ScatterElements",
        &[&zf, &idf, &dyf],
        vec![
            AttributeProto::int("axis", 0),
            AttributeProto::string("reduction", "add"),
        ],
    );
    let sh = em.op("Shape", &[&x], vec![]);
    out[0] = Some(em.op("Reshape", &[&s, &sh], vec![]));
    Ok(())
}

/// The gradient rule of GlobalAvgPool: dy / (H W), broadcast over each channel's plane.
fn global_avg_pool(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (g, node, dy) = (r.g, r.node, r.dy);
    let name = |t: Tensor| r.name(t);
    let x = name(node.inputs[0]);
    let xs = g.shape(node.inputs[0]);
    let hw = (xs[2].unwrap_or(1) * xs[3].unwrap_or(1)) as f64;
    let k = em.scalar(1.0 / hw);
    let d = em.op("Mul", &[dy, &k], vec![]);
    let ax = em.const_i64(&[2, 3], &[2]);
    let d = em.op("Unsqueeze", &[&d, &ax], vec![]);
    let sh = em.op("Shape", &[&x], vec![]);
    out[0] = Some(em.op("Expand", &[&d, &sh], vec![]));
    Ok(())
}

/// The gradient rule of Linear (y = x W^T + b): dx = dy W, dW = dy^T x, db = sum dy.
fn linear(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy, need) = (r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    let (x, w) = (name(node.inputs[0]), name(node.inputs[1]));
    if need[0] {
        out[0] = Some(em.op("MatMul", &[dy, &w], vec![]));
    }
    if need[1] {
        out[1] = Some(em.op("Gemm", &[dy, &x], vec![AttributeProto::int("transA", 1)]));
    }
    if need[2] {
        let ax = em.const_i64(&[0], &[1]);
        out[2] = Some(em.op(
            "ReduceSum",
            &[dy, &ax],
            vec![AttributeProto::int("keepdims", 0)],
        ));
    }
    Ok(())
}

/// The gradient rule of UpsampleBilinear (y = A_h x A_w^T): dx = A_h^T dy A_w.
fn upsample_bilinear(
    r: &Rule<'_>,
    em: &mut Emitter,
    out: &mut [Option<String>],
    out_h: &i64,
    out_w: &i64,
) -> Result<()> {
    let (g, node, dy) = (r.g, r.node, r.dy);
    let s = g.shape(node.inputs[0]);
    let (h, w) = (s[2].unwrap_or(1) as usize, s[3].unwrap_or(1) as usize);
    let (oh, ow) = (*out_h as usize, *out_w as usize);
    // y = Ah x Aw^T, so dx = Ah^T dy Aw.
    let ah = em.const_f32(&bilinear_matrix(h, oh), &[oh as i64, h as i64]);
    let aw = em.const_f32(&bilinear_matrix(w, ow), &[ow as i64, w as i64]);
    let _ = transpose2; // the forward pass uses the transposes
    let t = em.op(
        "Transpose",
        &[dy],
        vec![AttributeProto::ints("perm", &[0, 1, 3, 2])],
    );
    let t = em.op("MatMul", &[&t, &ah], vec![]); // (N, C, OW, H)
    let t = em.op(
        "Transpose",
        &[&t],
        vec![AttributeProto::ints("perm", &[0, 1, 3, 2])],
    );
    out[0] = Some(em.op("MatMul", &[&t, &aw], vec![]));
    Ok(())
}

/// The gradient rule of Concat: each input receives its slice of dy.
fn concat(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>], axis: &i64) -> Result<()> {
    let (g, node, dy, need) = (r.g, r.node, r.dy, r.need);
    let mut start = 0;
    for (i, &t) in node.inputs.iter().enumerate() {
        let len = g.shape(t)[*axis as usize].unwrap_or(0);
        if need[i] {
            let st = em.const_i64(&[start], &[1]);
            let en = em.const_i64(&[start + len], &[1]);
            let ax = em.const_i64(&[*axis], &[1]);
            out[i] = Some(em.op("Slice", &[dy, &st, &en, &ax], vec![]));
        }
        start += len;
    }
    Ok(())
}

/// The gradient rule of Slice: dy padded back to the input's shape.
fn slice(
    r: &Rule<'_>,
    em: &mut Emitter,
    out: &mut [Option<String>],
    axis: &i64,
    start: &i64,
    end: &i64,
) -> Result<()> {
    let (g, node, dy) = (r.g, r.node, r.dy);
    let s = g.shape(node.inputs[0]);
    let rank = s.len();
    let len = s[*axis as usize].unwrap_or(0);
    let mut pads = vec![0i64; 2 * rank];
    pads[*axis as usize] = *start;
    pads[rank + *axis as usize] = len - end;
    let p = em.const_i64(&pads, &[2 * rank as i64]);
    out[0] = Some(em.op("Pad", &[dy, &p], vec![]));
    Ok(())
}

/// The gradient rule of Reshape: dy reshaped to the input's shape.
fn reshape(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy) = (r.node, r.dy);
    let name = |t: Tensor| r.name(t);
    let sh = em.op("Shape", &[&name(node.inputs[0])], vec![]);
    out[0] = Some(em.op("Reshape", &[dy, &sh], vec![]));
    Ok(())
}

/// The gradient rule of Transpose: dy under the inverse permutation.
fn transpose(
    r: &Rule<'_>,
    em: &mut Emitter,
    out: &mut [Option<String>],
    perm: &[i64],
) -> Result<()> {
    let dy = r.dy;
    let mut inv = vec![0i64; perm.len()];
    for (i, &p) in perm.iter().enumerate() {
        inv[p as usize] = i as i64;
    }
    out[0] = Some(em.op("Transpose", &[dy], vec![AttributeProto::ints("perm", &inv)]));
    Ok(())
}

/// The gradient rule of GatherNd: dy added back at the gathered positions.
fn gather_nd(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy, need) = (r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    if need[1] {
        return Err(no_grad(node, "indices are not differentiable"));
    }
    let data = name(node.inputs[0]);
    let full = em.batch_indices(&data, &name(node.inputs[1]));
    let z = zeros_like(em, &data);
    out[0] = Some(em.op(
        "ScatterND",
        &[&z, &full, dy],
        vec![AttributeProto::string("reduction", "add")],
    ));
    Ok(())
}

/// The gradient rule of the mean Huber loss: d/dpred = clip(pred - target, -delta, delta) / N.
fn huber(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>], delta: &f32) -> Result<()> {
    let (node, dy, need) = (r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    if need[1] {
        return Err(no_grad(node, "targets are not differentiable"));
    }
    // d/dpred mean(huber(pred - target)) = clip(pred - target, -delta, delta) / N.
    let (p, t) = (name(node.inputs[0]), name(node.inputs[1]));
    let d = em.op("Sub", &[&p, &t], vec![]);
    let lo = em.scalar(-(*delta as f64));
    let hi = em.scalar(*delta as f64);
    let c = em.op("Clip", &[&d, &lo, &hi], vec![]);
    let sz = em.op("Size", &[&d], vec![]);
    let szf = em.op(
        "Cast",
        &[&sz],
        vec![AttributeProto::int(
            "to",
            super::onnx::data_type::FLOAT as i64,
        )],
    );
    let c = em.op("Div", &[&c, &szf], vec![]);
    out[0] = Some(em.op("Mul", &[&c, dy], vec![]));
    Ok(())
}

/// The gradient rule of the element-wise product: dx = r dy, dr = x dy.
fn dot(r: &Rule<'_>, em: &mut Emitter, out: &mut [Option<String>]) -> Result<()> {
    let (node, dy, need) = (r.node, r.dy, r.need);
    let name = |t: Tensor| r.name(t);
    let (x, r) = (name(node.inputs[0]), name(node.inputs[1]));
    if need[0] {
        out[0] = Some(em.op("Mul", &[&r, dy], vec![]));
    }
    if need[1] {
        out[1] = Some(em.op("Mul", &[&x, dy], vec![]));
    }
    Ok(())
}

/// Crops a (A, B, r_h, r_w) weight-gradient tensor to the kernel size (kh, kw).
fn crop_kernel(em: &mut Emitter, r: &str, r_h: i64, r_w: i64, kh: i64, kw: i64) -> String {
    if r_h == kh && r_w == kw {
        return r.to_string();
    }
    let st = em.const_i64(&[0, 0], &[2]);
    let en = em.const_i64(&[kh, kw], &[2]);
    let ax = em.const_i64(&[2, 3], &[2]);
    em.op("Slice", &[r, &st, &en, &ax], vec![])
}

/// Backward pass of a conv + batch norm pair folded into one conv (see
/// [`Graph::conv_bn_pairs`]): with w' = w s, b' = beta - mean s and dW', db' the folded conv's
/// gradients, dW = dW' s, dbeta = db', dgamma = (sum(dW' w) - db' mean) / sqrt(var + eps).
/// Returns gradients for [x, w, gamma, beta, mean, var].
#[allow(clippy::too_many_arguments)]
fn backward_folded(
    g: &Graph,
    em: &mut Emitter,
    f: &super::graph::FoldedBn,
    bn_idx: usize,
    bn: &super::graph::Node,
    dy: &str,
    needs: &HashSet<Tensor>,
    lowering: &dyn Lowering,
) -> Result<Vec<Option<String>>> {
    let conv = &g.nodes[f.conv];
    let (x, w) = (conv.inputs[0], conv.inputs[1]);
    let [gamma, beta, mean, var] = [1, 2, 3, 4].map(|k| bn.inputs[k]);
    if needs.contains(&mean) || needs.contains(&var) {
        return Err(no_grad(
            bn,
            "running statistics are frozen (inference-form batch norm)",
        ));
    }
    let (nx, nw, ng, nb) = (
        needs.contains(&x),
        needs.contains(&w),
        needs.contains(&gamma),
        needs.contains(&beta),
    );
    let need = [nx, nw || ng];
    let cg = match lowering.folded_conv_backward(g, em, bn_idx, conv, dy, &need, &f.w_folded)? {
        Some(cg) => cg,
        None => backward_node(g, em, conv, dy, &need, Some(&f.w_folded))?,
    };
    let mut out = vec![None; 6];
    out[0] = cg[0].clone();
    let db = if nb || ng {
        let k = ConvGeometry::of(g, conv)?;
        Some(match lowering.folded_channel_sum(g, em, bn_idx, dy, k.o) {
            Some(sum) => sum,
            None => {
                let axes = em.const_i64(&[0, 2, 3], &[3]);
                em.op(
                    "ReduceSum",
                    &[dy, &axes],
                    vec![AttributeProto::int("keepdims", 0)],
                )
            }
        })
    } else {
        None
    };
    if let Some(dwp) = &cg[1] {
        if nw {
            out[1] = Some(em.op("Mul", &[dwp, &f.scale4], vec![]));
        }
        if ng {
            let p = em.op("Mul", &[dwp, g.name(w)], vec![]);
            let ax = em.const_i64(&[1, 2, 3], &[3]);
            let sw = em.op(
                "ReduceSum",
                &[&p, &ax],
                vec![AttributeProto::int("keepdims", 0)],
            );
            let dbm = em.op("Mul", &[db.as_deref().unwrap_or(""), g.name(mean)], vec![]);
            let ds = em.op("Sub", &[&sw, &dbm], vec![]);
            out[2] = Some(em.op("Mul", &[&ds, &f.inv], vec![]));
        }
    }
    if nb {
        out[3] = db;
    }
    Ok(out)
}

/// The forward pass exactly as a training model computes it (same folded batch norms, same
/// parameters-as-inputs convs), with `params` as graph inputs and the graph's named outputs:
/// the reference against which a training step's cost is measured on equal kernels.
pub fn forward_model_with_param_inputs(g: &Graph, params: &[Tensor]) -> Result<ModelProto> {
    forward_model_with_param_inputs_lowered(g, params, &Portable)
}

/// [`forward_model_with_param_inputs`] emitted through `lowering`.
pub(crate) fn forward_model_with_param_inputs_lowered(
    g: &Graph,
    params: &[Tensor],
    lowering: &dyn Lowering,
) -> Result<ModelProto> {
    let mut em = Emitter::new(g);
    let pset: HashSet<Tensor> = params.iter().copied().collect();
    let mut inputs: Vec<ValueInfoProto> = g.inputs().iter().map(|&t| em.value_info(t)).collect();
    for &p in g.params() {
        if pset.contains(&p) {
            inputs.push(em.value_info(p));
        } else {
            em.initializer_param(p);
        }
    }
    lowering.emit_forward(g, &mut em)?;
    let mut outputs = Vec::new();
    for (name, t) in g.outputs() {
        em.identity(g.name(*t), name);
        outputs.push(em.value_info_named(name, *t));
    }
    Ok(lowering.finish(em.finish(inputs, outputs)))
}
