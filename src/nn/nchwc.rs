//! ONNX Runtime's blocked-channel (NCHWc) CPU kernels in training graphs.
//!
//! ONNX Runtime rewrites the convolutions of an inference model into its `com.microsoft.nchwc`
//! kernels (channels in blocks of 8 or 16 lanes, weights reordered once) but only when the
//! weights are constant initializers; in a training step the weights are graph inputs, so the
//! standard-op graph runs on the slow generic kernels (grouped convolutions through im2col).
//! This module emits the same rewrite for training graphs, with the weights reordered inside
//! the graph every step, and the backward pass in the blocked layout too:
//! - activations of the trunk stay blocked: a tensor of logical shape (N, C, H, W) is stored as
//!   (N, Cp, H, W) with Cp = C rounded up to the block size B and memory order
//!   `[N][Cp/B][H][W][B]`; padded channels hold zeros. Reshaping it to (N, Cp/B, H, W, B) gives
//!   the same memory a standard 5-D view, which is how spatial ops are written on it.
//! - filters: OIHWBo for depthwise convs and convs with a plain NCHW input (the stem),
//!   OIHWBiBo otherwise (the layouts of ONNX Runtime's NCHWc transformer, `mlas/lib/reorder.cpp`).
//! - the depthwise weight gradient, which costs kh x kw passes over the activations in standard
//!   ops, is one blocked depthwise conv: x as (1, N Cp, H, W) and dy as the (N Cp, 1, Ho, Wo)
//!   filter (the same memory as dy in the blocked layout), dilated by the forward stride.
//!
//! The portable graph (standard ops only, [`super::autodiff::training_model`]) stays what is
//! exported; this lowering is what a [`super::train::Trainer`] runs when the kernels exist
//! (checked once per process by `runtime::block_size`, which runs a session: the layer above;
//! `RMI_KERNELS=portable` turns it off) and is tested against the portable graph
//! (`tests/nn_nchwc.rs`). It is an [`autodiff::Lowering`]: autodiff emits the step and asks
//! it for the forward pass and the blocked backward rules; the graph IR only holds its
//! [`Layout`] as an opaque value.

use std::collections::{HashMap, HashSet};

use super::autodiff::{self, Adam, Lowering, Portable};
use super::graph::{ConvGeometry, Emitter, Graph, Op, Tensor};
use super::onnx::{AttributeProto, ModelProto};
use crate::nn::Result;

/// The operator domain of ONNX Runtime's NCHWc kernels.
pub const DOMAIN: &str = "com.microsoft.nchwc";

/// Which kernels a training graph is lowered to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// Standard ONNX ops only (opens in any ONNX tool).
    Portable,
    /// ONNX Runtime's NCHWc CPU kernels with this channel block size.
    Blocked(i64),
}

/// The training graph on ONNX Runtime's NCHWc kernels with channel block `b`: the
/// [`Lowering`] autodiff emits a blocked step through.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Blocked(pub i64);

impl Lowering for Blocked {
    fn emit_forward(&self, g: &Graph, em: &mut Emitter) -> Result<()> {
        emit_forward_blocked(g, em, self.0)
    }

    fn backward_node(
        &self,
        g: &Graph,
        em: &mut Emitter,
        idx: usize,
        dy: &str,
        need: &[bool],
    ) -> Result<Option<Vec<Option<String>>>> {
        let node = &g.nodes[idx];
        Ok(match form(em, idx) {
            Some(Form::Elementwise) => Some(elementwise_backward_blocked(g, em, node, dy)?),
            Some(Form::Conv { blocked_input }) => Some(conv_backward_blocked(
                g,
                em,
                node,
                dy,
                need,
                None,
                blocked_input,
            )?),
            None => None,
        })
    }

    fn folded_conv_backward(
        &self,
        g: &Graph,
        em: &mut Emitter,
        bn: usize,
        conv: &super::graph::Node,
        dy: &str,
        need: &[bool],
        w_folded: &str,
    ) -> Result<Option<Vec<Option<String>>>> {
        match form(em, bn) {
            Some(Form::Conv { blocked_input }) => Ok(Some(conv_backward_blocked(
                g,
                em,
                conv,
                dy,
                need,
                Some(w_folded),
                blocked_input,
            )?)),
            _ => Ok(None),
        }
    }

    fn folded_channel_sum(
        &self,
        _g: &Graph,
        em: &mut Emitter,
        bn: usize,
        dy: &str,
        channels: i64,
    ) -> Option<String> {
        matches!(form(em, bn), Some(Form::Conv { .. }))
            .then(|| em.blocked_channel_sum(dy, channels))
    }

    fn to_home(
        &self,
        g: &Graph,
        em: &mut Emitter,
        idx: usize,
        i: usize,
        t: Tensor,
        d: String,
    ) -> String {
        let blocked = form(em, idx).is_some_and(|f| f.blocked_grad(i));
        to_home(g, em, t, d, blocked)
    }

    fn finish(&self, mut m: ModelProto) -> ModelProto {
        add_domain(&mut m);
        m
    }
}

impl Kernels {
    /// The lowering autodiff emits these kernels' graphs through.
    pub(crate) fn lowering(self) -> Box<dyn Lowering> {
        match self {
            Kernels::Portable => Box::new(Portable),
            Kernels::Blocked(b) => Box::new(Blocked(b)),
        }
    }
}

/// [`autodiff::training_model`] on `kernels`.
pub fn training_model(
    g: &Graph,
    loss: Tensor,
    trainable: &[Tensor],
    adam: Adam,
    kernels: Kernels,
) -> Result<ModelProto> {
    autodiff::training_model_lowered(g, loss, trainable, adam, kernels.lowering().as_ref())
}

/// [`autodiff::gradient_model`] on `kernels`.
pub fn gradient_model(
    g: &Graph,
    loss: Tensor,
    wrt: &[Tensor],
    kernels: Kernels,
) -> Result<ModelProto> {
    autodiff::gradient_model_lowered(g, loss, wrt, kernels.lowering().as_ref())
}

/// [`autodiff::forward_model_with_param_inputs`] on `kernels`.
pub fn forward_model_with_param_inputs(
    g: &Graph,
    params: &[Tensor],
    kernels: Kernels,
) -> Result<ModelProto> {
    autodiff::forward_model_with_param_inputs_lowered(g, params, kernels.lowering().as_ref())
}

/// Adds the opset imports of the NCHWc and rmi's fused-kernel domains when a model uses
/// their ops.
pub(crate) fn add_domain(m: &mut ModelProto) {
    for domain in [DOMAIN, super::fused::DOMAIN] {
        let uses = m
            .graph
            .as_ref()
            .is_some_and(|g| g.node.iter().any(|n| n.domain == domain));
        if uses && !m.opset_import.iter().any(|o| o.domain == domain) {
            m.opset_import.push(super::onnx::OperatorSetIdProto {
                domain: domain.into(),
                version: 1,
            });
        }
    }
}

fn round_up(c: i64, b: i64) -> i64 {
    (c + b - 1) / b * b
}

/// How a node of the builder graph ran in a blocked training graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Form {
    /// A conv with a blocked input (`true`) or a plain NCHW input (`false`), blocked output.
    Conv { blocked_input: bool },
    /// An elementwise op (ReLU, ReLU6, Add) on blocked tensors.
    Elementwise,
}

impl Form {
    /// Whether the backward pass gives input `i`'s gradient in the blocked layout (parameters'
    /// gradients are always in their logical layouts).
    pub(crate) fn blocked_grad(&self, i: usize) -> bool {
        match *self {
            Form::Elementwise => true,
            Form::Conv { blocked_input } => i == 0 && blocked_input,
        }
    }
}

/// Layout bookkeeping of a blocked emission.
#[derive(Debug, Default)]
pub(crate) struct Layout {
    /// The block size.
    pub b: i64,
    /// Tensors whose primary form is blocked, named [`blk_name`] (their gradients are
    /// blocked too).
    pub home: HashSet<Tensor>,
    /// Blocked copies (`ReorderInput`) of NCHW tensors a blocked conv consumed.
    pub aliases: HashMap<Tensor, String>,
    /// Blocked tensors whose NCHW form (under the builder's name) was emitted.
    pub nchw_ready: HashSet<Tensor>,
    /// Nodes that ran blocked.
    pub nodes: HashMap<usize, Form>,
}

/// Name of the blocked form of a builder tensor.
fn blk_name(g: &Graph, t: Tensor) -> String {
    format!("{}@nchwc", g.name(t))
}

fn channels(g: &Graph, t: Tensor) -> i64 {
    g.shape(t).get(1).copied().flatten().unwrap_or(0)
}

impl Emitter<'_> {
    /// The layout bookkeeping. Only the blocked emission ([`emit_forward_blocked`], which sets
    /// it up, and the backward rules of the nodes it emitted) calls this: anything else is a
    /// broken invariant.
    fn layout(&mut self) -> &mut Layout {
        self.lowering
            .as_mut()
            .and_then(|l| l.downcast_mut::<Layout>())
            .expect("NCHWc layout used outside a blocked emission")
    }

    /// The layout bookkeeping when this emission is blocked.
    fn blocked_layout(&self) -> Option<&Layout> {
        self.lowering
            .as_ref()
            .and_then(|l| l.downcast_ref::<Layout>())
    }

    /// A node of the NCHWc domain with fresh output; returns its name.
    pub(crate) fn nchwc_op(
        &mut self,
        op: &str,
        inputs: &[&str],
        attrs: Vec<AttributeProto>,
    ) -> String {
        let out = self.fresh(op);
        self.nchwc_node_to(op, inputs, &out, attrs);
        out
    }

    pub(crate) fn nchwc_node_to(
        &mut self,
        op: &str,
        inputs: &[&str],
        out: &str,
        attrs: Vec<AttributeProto>,
    ) {
        self.node_to(op, inputs, &[out], attrs);
        if let Some(n) = self.nodes.last_mut() {
            n.domain = DOMAIN.into();
        }
    }

    /// A node of rmi's fused-kernel domain ([`super::fused`]) with fresh output.
    pub(crate) fn fused_op(
        &mut self,
        op: &str,
        inputs: &[&str],
        attrs: Vec<AttributeProto>,
    ) -> String {
        let out = self.op(op, inputs, attrs);
        if let Some(n) = self.nodes.last_mut() {
            n.domain = super::fused::DOMAIN.into();
        }
        out
    }

    /// NCHW (N, c, H, W) to blocked; channels are zero-padded to a multiple of 4 first
    /// (`ReorderInput` takes multiples of 4 only).
    pub(crate) fn reorder_input(&mut self, x: &str, c: i64) -> String {
        let x = if c % 4 != 0 {
            let p = self.const_i64(&[0, 0, 0, 0, 0, round_up(c, 4) - c, 0, 0], &[8]);
            self.op("Pad", &[x, &p], vec![])
        } else {
            x.to_string()
        };
        self.nchwc_op("ReorderInput", &[&x], vec![])
    }

    /// Blocked to NCHW with `c` logical channels.
    pub(crate) fn reorder_output(&mut self, x: &str, c: i64) -> String {
        self.nchwc_op(
            "ReorderOutput",
            &[x],
            vec![AttributeProto::int("channels", c)],
        )
    }

    /// Makes the NCHW form of a blocked tensor available under its builder name.
    pub(crate) fn ensure_nchw(&mut self, t: Tensor) {
        let g = self.g;
        let Some(l) = self.blocked_layout() else {
            return;
        };
        if !l.home.contains(&t) || l.nchw_ready.contains(&t) {
            return;
        }
        let src = blk_name(g, t);
        let c = channels(g, t);
        self.nchwc_node_to(
            "ReorderOutput",
            &[&src],
            g.name(t),
            vec![AttributeProto::int("channels", c)],
        );
        self.layout().nchw_ready.insert(t);
    }

    /// The blocked form of `t`: its own name when it is blocked, else a `ReorderInput` of its
    /// NCHW form (emitted once).
    fn blocked_of(&mut self, t: Tensor) -> String {
        let g = self.g;
        let l = self.layout();
        if l.home.contains(&t) {
            return blk_name(g, t);
        }
        if let Some(n) = l.aliases.get(&t) {
            return n.clone();
        }
        let n = self.reorder_input(g.name(t), channels(g, t));
        self.layout().aliases.insert(t, n.clone());
        n
    }

    /// Zero-pads axis 0 (and axis 1 when `i_to` is set) of a 4-D filter.
    fn pad_filter(&mut self, w: &str, o: i64, o_to: i64, i: i64, i_to: i64) -> String {
        if o == o_to && i == i_to {
            return w.to_string();
        }
        let p = self.const_i64(&[0, 0, 0, 0, o_to - o, i_to - i, 0, 0], &[8]);
        self.op("Pad", &[w, &p], vec![])
    }

    /// Filter (o, i, kh, kw) in ONNX Runtime's OIHWBo layout (depthwise, NCHW input).
    pub(crate) fn filter_bo(&mut self, w: &str, o: i64, i: i64, kh: i64, kw: i64) -> String {
        let b = self.layout().b;
        let op = round_up(o, b);
        let w = self.pad_filter(w, o, op, i, i);
        let s5 = self.const_i64(&[op / b, b, i, kh, kw], &[5]);
        let r = self.op("Reshape", &[&w, &s5], vec![]);
        let t = self.op(
            "Transpose",
            &[&r],
            vec![AttributeProto::ints("perm", &[0, 2, 3, 4, 1])],
        );
        let s4 = self.const_i64(&[op, i, kh, kw], &[4]);
        self.op("Reshape", &[&t, &s4], vec![])
    }

    /// Filter (o, i, kh, kw) in ONNX Runtime's OIHWBiBo layout (blocked input and output).
    pub(crate) fn filter_bibo(&mut self, w: &str, o: i64, i: i64, kh: i64, kw: i64) -> String {
        let b = self.layout().b;
        let (op, ip) = (round_up(o, b), round_up(i, b));
        let w = self.pad_filter(w, o, op, i, ip);
        let s6 = self.const_i64(&[op / b, b, ip / b, b, kh, kw], &[6]);
        let r = self.op("Reshape", &[&w, &s6], vec![]);
        let t = self.op(
            "Transpose",
            &[&r],
            vec![AttributeProto::ints("perm", &[0, 2, 4, 5, 3, 1])],
        );
        let s4 = self.const_i64(&[op, ip, kh, kw], &[4]);
        self.op("Reshape", &[&t, &s4], vec![])
    }

    /// A bias (o) zero-padded to the blocked channel count.
    fn pad_bias(&mut self, bias: &str, o: i64) -> String {
        let b = self.layout().b;
        let op = round_up(o, b);
        if op == o {
            return bias.to_string();
        }
        let p = self.const_i64(&[0, op - o], &[2]);
        self.op("Pad", &[bias, &p], vec![])
    }

    /// The per-channel sum over N, H, W of a blocked (N, Cp, H, W) tensor, cut to `c`
    /// channels: a bias gradient.
    pub(crate) fn blocked_channel_sum(&mut self, dy: &str, c: i64) -> String {
        let b = self.layout().b;
        // When dy is the masked output of a fused kernel, that kernel sums it while it is in
        // cache (a DepthwiseGradX holds `block` and `channels` already).
        let fused = super::fused::DOMAIN;
        if let Some(n) = self.nodes.iter_mut().rev().find(|n| {
            n.domain == fused
                && n.output.len() == 1
                && n.output[0] == dy
                && (n.op_type == "ReluGrad"
                    || n.op_type == "DepthwiseGradX"
                        && n.input.len() == 3
                        && n.attribute.iter().any(|a| a.name == "channels" && a.i == c))
        }) {
            let sums = format!("{dy}_sums");
            n.output.push(sums.clone());
            if n.op_type == "ReluGrad" {
                n.attribute.push(AttributeProto::int("block", b));
                n.attribute.push(AttributeProto::int("channels", c));
            }
            return sums;
        }
        self.fused_op(
            "ChannelSum",
            &[dy],
            vec![
                AttributeProto::int("block", b),
                AttributeProto::int("channels", c),
            ],
        )
    }

    /// Folds a ReLU mask (`y`, `attrs`) into the DepthwiseGradX that produced `dy`, when
    /// nothing else reads `dy`; returns the masked gradient's name.
    fn fuse_mask(&mut self, dy: &str, y: &str, attrs: &[AttributeProto]) -> Option<String> {
        let fused = super::fused::DOMAIN;
        let p = self.nodes.iter().rposition(|n| {
            n.domain == fused
                && n.op_type == "DepthwiseGradX"
                && n.input.len() == 2
                && n.output == [dy]
        })?;
        if self.nodes.iter().any(|n| n.input.iter().any(|i| i == dy)) {
            return None;
        }
        let masked = self.fresh("masked");
        let n = &mut self.nodes[p];
        n.input.push(y.to_string());
        n.attribute.extend(attrs.iter().cloned());
        n.output[0] = masked.clone();
        Some(masked)
    }

    /// Slices the first `len[k]` entries of axes `axes[k]` (nothing when already that size is
    /// not known here: callers pass only axes that need it).
    fn cut(&mut self, x: &str, len: &[i64], axes: &[i64]) -> String {
        let st = self.const_i64(&vec![0; len.len()], &[len.len() as i64]);
        let en = self.const_i64(len, &[len.len() as i64]);
        let ax = self.const_i64(axes, &[axes.len() as i64]);
        self.op("Slice", &[x, &st, &en, &ax], vec![])
    }
}

/// Whether a conv can run blocked (plain, groups 1, or depthwise; no dilation), and if so
/// whether it is depthwise.
fn conv_kind(k: &ConvGeometry) -> Option<bool> {
    if k.dilation != [1, 1] {
        return None;
    }
    match k.groups {
        1 => Some(false),
        _ if k.depthwise() && k.o == k.c => Some(true),
        _ => None,
    }
}

/// Emits the forward pass of a training graph with the trunk blocked (see the module doc).
/// Nodes that cannot run blocked are emitted in standard form on NCHW tensors.
pub(crate) fn emit_forward_blocked(g: &Graph, em: &mut Emitter, b: i64) -> Result<()> {
    em.lowering = Some(Box::new(Layout {
        b,
        ..Default::default()
    }));
    for c in g.consts.values() {
        em.inits.push(c.clone());
    }
    let pairs = g.conv_bn_pairs();
    let convs: HashSet<usize> = pairs.values().copied().collect();
    let mut consumers: HashMap<Tensor, Vec<usize>> = HashMap::new();
    for (i, n) in g.nodes.iter().enumerate() {
        for &t in &n.inputs {
            consumers.entry(t).or_default().push(i);
        }
    }
    let outputs: HashSet<Tensor> = g.outputs.iter().map(|(_, t)| *t).collect();
    let mut fused: HashSet<usize> = HashSet::new();
    for (i, node) in g.nodes.iter().enumerate() {
        if convs.contains(&i) || fused.contains(&i) {
            continue;
        }
        let conv_idx = match (&node.op, pairs.get(&i)) {
            (Op::Conv { .. }, _) => Some(i),
            (Op::BatchNorm { .. }, Some(&ci)) => Some(ci),
            _ => None,
        };
        if let Some(ci) = conv_idx {
            if emit_conv_blocked(g, em, i, ci, &consumers, &outputs, &mut fused)? {
                continue;
            }
            // Not blockable: standard form on NCHW tensors.
            for &t in &g.nodes[ci].inputs {
                em.ensure_nchw(t);
            }
            if ci == i {
                super::graph::emit_node(g, node, em, true)?;
            } else {
                g.emit_folded(em, ci, i)?;
            }
            continue;
        }
        let home = &em.layout().home;
        let all_blocked = !node.inputs.is_empty() && node.inputs.iter().all(|t| home.contains(t));
        if all_blocked && matches!(node.op, Op::Relu | Op::Relu6 | Op::Add) {
            let ins: Vec<String> = node.inputs.iter().map(|&t| blk_name(g, t)).collect();
            let ins: Vec<&str> = ins.iter().map(|s| s.as_str()).collect();
            let y = blk_name(g, node.output);
            match node.op {
                Op::Relu => em.node_to("Relu", &ins, &[&y], vec![]),
                Op::Relu6 => {
                    let lo = em.scalar(0.0);
                    let hi = em.scalar(6.0);
                    em.node_to("Clip", &[ins[0], &lo, &hi], &[&y], vec![]);
                }
                _ => em.node_to("Add", &ins, &[&y], vec![]),
            }
            let l = em.layout();
            l.home.insert(node.output);
            l.nodes.insert(i, Form::Elementwise);
            continue;
        }
        for &t in &node.inputs {
            em.ensure_nchw(t);
        }
        super::graph::emit_node(g, node, em, true)?;
    }
    for &t in &outputs {
        em.ensure_nchw(t);
    }
    Ok(())
}

/// Emits conv node `ci` (with its folded batch norm `i` when `i != ci`) blocked, fusing a
/// following ReLU/ReLU6 that is the only consumer. Returns false when it cannot run blocked.
fn emit_conv_blocked(
    g: &Graph,
    em: &mut Emitter,
    i: usize,
    ci: usize,
    consumers: &HashMap<Tensor, Vec<usize>>,
    outputs: &HashSet<Tensor>,
    fused: &mut HashSet<usize>,
) -> Result<bool> {
    let conv = &g.nodes[ci];
    let k = ConvGeometry::of(g, conv)?;
    let Some(depthwise) = conv_kind(&k) else {
        return Ok(false);
    };
    let b = em.layout().b;
    let x = conv.inputs[0];
    let (c, o, kh, kw) = (k.c, k.o, k.kh, k.kw);
    let wi = g.shape(conv.inputs[1])[1].unwrap_or(0);
    let x_blocked = em.layout().home.contains(&x);
    let blocked_input = if x_blocked {
        true
    } else if !depthwise && c < b {
        false // the stem: NCHW input, OIHWBo filter
    } else {
        true // reordered below
    };
    let xin = if blocked_input {
        em.blocked_of(x)
    } else {
        em.ensure_nchw(x);
        g.name(x).to_string()
    };
    // Weights and bias (the folded batch norm's when there is one).
    let (w, bias) = if i != ci {
        let f = g.emit_fold_params(em, ci, i)?;
        (f.0, Some(f.1))
    } else {
        (
            g.name(conv.inputs[1]).to_string(),
            conv.inputs.get(2).map(|&t| g.name(t).to_string()),
        )
    };
    let wb = if depthwise || !blocked_input {
        em.filter_bo(&w, o, wi, kh, kw)
    } else {
        em.filter_bibo(&w, o, wi, kh, kw)
    };
    let bias = bias.map(|bn| em.pad_bias(&bn, o));
    let out_t = g.nodes[i].output;
    let mut attrs = vec![
        AttributeProto::ints("strides", &k.stride),
        AttributeProto::ints("pads", &k.pads),
        AttributeProto::int("group", if depthwise { round_up(c, b) } else { k.groups }),
    ];
    let (final_t, sum) = fuse_epilogue(g, em, out_t, consumers, outputs, fused, &mut attrs);
    let y = blk_name(g, final_t);
    let mut ins: Vec<&str> = vec![&xin, &wb];
    match (&bias, &sum) {
        (Some(bn), _) => ins.push(bn),
        (None, Some(_)) => ins.push(""), // the optional bias, absent
        (None, None) => {}
    }
    if let Some(sb) = &sum {
        ins.push(sb);
    }
    em.nchwc_node_to("Conv", &ins, &y, attrs);
    let l = em.layout();
    l.home.insert(out_t);
    l.home.insert(final_t);
    l.nodes.insert(i, Form::Conv { blocked_input });
    Ok(true)
}

/// The conv's fused epilogue: a single ReLU/ReLU6 consumer of `out_t` becomes the conv's
/// activation (pushed onto `attrs`); a single residual Add whose other input is already
/// blocked becomes its Sum input (as ONNX Runtime fuses inference models). Marks the
/// consumer fused and returns the tensor the conv now writes, with the Sum input's name.
fn fuse_epilogue(
    g: &Graph,
    em: &mut Emitter,
    out_t: Tensor,
    consumers: &HashMap<Tensor, Vec<usize>>,
    outputs: &HashSet<Tensor>,
    fused: &mut HashSet<usize>,
    attrs: &mut Vec<AttributeProto>,
) -> (Tensor, Option<String>) {
    let (Some([k]), false) = (
        consumers.get(&out_t).map(|v| v.as_slice()),
        outputs.contains(&out_t),
    ) else {
        return (out_t, None);
    };
    let next = &g.nodes[*k];
    match next.op {
        Op::Relu6 => {
            attrs.push(AttributeProto::string("activation", "Clip"));
            attrs.push(AttributeProto::floats("activation_params", &[0.0, 6.0]));
        }
        Op::Relu => attrs.push(AttributeProto::string("activation", "Relu")),
        _ => {}
    }
    let skip = match next.op {
        Op::Add if next.inputs[0] == out_t && next.inputs[1] != out_t => Some(next.inputs[1]),
        Op::Add if next.inputs[1] == out_t && next.inputs[0] != out_t => Some(next.inputs[0]),
        _ => None,
    };
    let sum = skip
        .filter(|s| em.layout().home.contains(s) && g.shape(*s) == g.shape(out_t))
        .map(|s| blk_name(g, s));
    if !matches!(next.op, Op::Relu6 | Op::Relu) && sum.is_none() {
        return (out_t, None);
    }
    fused.insert(*k);
    em.layout().nodes.insert(*k, Form::Elementwise);
    (next.output, sum)
}

/// The standard-op rule of a conv, for the cases the blocked rules do not cover: dy is converted
/// to NCHW once, x's NCHW form is made available, the result is NCHW.
struct Fallback<'a> {
    node: &'a super::graph::Node,
    dy: &'a str,
    w_override: Option<&'a str>,
    dy_nchw: Option<String>,
}

impl Fallback<'_> {
    fn grad(
        &mut self,
        g: &Graph,
        em: &mut Emitter,
        which: usize,
        o: i64,
    ) -> Result<Option<String>> {
        let dy = self.dy;
        let d = self
            .dy_nchw
            .get_or_insert_with(|| em.reorder_output(dy, o))
            .clone();
        let mut need = vec![false; self.node.inputs.len()];
        need[which] = true;
        em.ensure_nchw(self.node.inputs[0]);
        let r = super::autodiff::backward_node(g, em, self.node, &d, &need, self.w_override)?;
        Ok(r.into_iter().nth(which).flatten())
    }
}

/// The conv's backward pass with a blocked `dy`: gradients for [x, w, b] (x's in the form the
/// forward consumed it: blocked when `blocked_input`; w and b in their logical layouts).
/// `w_override` names the weight the forward used (a folded batch norm's w').
pub(crate) fn conv_backward_blocked(
    g: &Graph,
    em: &mut Emitter,
    node: &super::graph::Node,
    dy: &str,
    need: &[bool],
    w_override: Option<&str>,
    blocked_input: bool,
) -> Result<Vec<Option<String>>> {
    let k = ConvGeometry::of(g, node)?;
    let (x, w) = (node.inputs[0], node.inputs[1]);
    let wname = w_override
        .map(str::to_string)
        .unwrap_or_else(|| g.name(w).to_string());
    let mut fallback = Fallback {
        node,
        dy,
        w_override,
        dy_nchw: None,
    };
    let mut out: Vec<Option<String>> = vec![None; node.inputs.len()];
    if out.len() == 3 && need[2] {
        out[2] = Some(em.blocked_channel_sum(dy, k.o));
    }
    if need[1] {
        em.tag = "bw.nchwc.dW.";
        let b = em.layout().b;
        out[1] = if k.groups == 1 && blocked_input {
            let xb = em.blocked_of(x);
            Some(dense_dw(em, &xb, dy, &k))
        } else if k.groups == 1 && k.c < b {
            Some(stem_dw(em, g.name(x), dy, &k))
        } else if k.depthwise() && blocked_input && k.n.is_some() {
            let xb = em.blocked_of(x);
            Some(depthwise_dw(em, &xb, dy, &k))
        } else {
            fallback.grad(g, em, 1, k.o)?
        };
    }
    if need[0] {
        em.tag = "bw.nchwc.dX.";
        let m = k.mirrored();
        out[0] = if !blocked_input {
            fallback.grad(g, em, 0, k.o)?
        } else if k.pointwise() {
            let wt = em.op(
                "Transpose",
                &[&wname],
                vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
            );
            let wb = em.filter_bibo(&wt, k.c, k.o, 1, 1);
            Some(em.nchwc_op("Conv", &[dy, &wb], vec![]))
        } else if k.depthwise() && (k.stride != [1, 1] || m[0] >= 0 && m[1] >= 0) {
            Some(depthwise_dx(em, &wname, dy, &k))
        } else if k.groups == 1 && k.stride == [1, 1] && m.iter().all(|&p| p >= 0) {
            let wt = em.op(
                "Transpose",
                &[&wname],
                vec![AttributeProto::ints("perm", &[1, 0, 2, 3])],
            );
            let wf = flip(em, &wt, k.kh, k.kw);
            let wb = em.filter_bibo(&wf, k.c, k.o, k.kh, k.kw);
            Some(em.nchwc_op("Conv", &[dy, &wb], vec![AttributeProto::ints("pads", &m)]))
        } else {
            fallback
                .grad(g, em, 0, k.o)?
                .map(|dx| em.reorder_input(&dx, k.c))
        };
    }
    Ok(out)
}

/// Weight gradient of the stem (a plain NCHW x with fewer channels than a block): its im2col,
/// (N, C kh kw, Ho, Wo), comes out of one blocked conv with a constant one-hot filter (ONNX
/// Runtime's fast path, far cheaper than kh kw strided slices), and the weight gradient is then
/// that of a 1x1 conv on it.
fn stem_dw(em: &mut Emitter, x: &str, dy: &str, k: &ConvGeometry) -> String {
    let taps = k.c * k.kh * k.kw;
    let mut onehot = vec![0f32; (taps * taps) as usize];
    for t in 0..taps {
        onehot[(t * taps + t) as usize] = 1.0;
    }
    let f = em.const_f32(&onehot, &[taps, k.c, k.kh, k.kw]);
    let fb = em.filter_bo(&f, taps, k.c, k.kh, k.kw);
    let cols = em.nchwc_op(
        "Conv",
        &[x, &fb],
        vec![
            AttributeProto::ints("strides", &k.stride),
            AttributeProto::ints("pads", &k.pads),
        ],
    );
    let one = ConvGeometry {
        c: taps,
        h: k.ho,
        w: k.wo,
        kh: 1,
        kw: 1,
        stride: [1, 1],
        pads: [0; 4],
        ..*k
    };
    let r = dense_dw(em, &cols, dy, &one);
    let s = em.const_i64(&[k.o, k.c, k.kh, k.kw], &[4]);
    em.op("Reshape", &[&r, &s], vec![])
}

/// Weight gradient of a depthwise conv, dW[c, i, j] = sum_n,y,x dy[n, c, y, x]
/// xpad[n, c, s y + i, s x + j]: a blocked depthwise conv over the N Cp planes of x with dy as
/// the filter (the same memory as dy in the blocked layout), dilated by the stride, then a sum
/// over N.
fn depthwise_dw(em: &mut Emitter, x: &str, dy: &str, k: &ConvGeometry) -> String {
    let b = em.layout().b;
    let (n, cp) = (k.n.unwrap_or(1), round_up(k.c, b));
    let s1 = em.const_i64(&[1, n * cp, k.h, k.w], &[4]);
    let x1 = em.op("Reshape", &[x, &s1], vec![]);
    let s2 = em.const_i64(&[n * cp, 1, k.ho, k.wo], &[4]);
    let f = em.op("Reshape", &[dy, &s2], vec![]);
    let rh = k.h + k.pads[0] + k.pads[2] - k.stride[0] * (k.ho - 1);
    let rw = k.w + k.pads[1] + k.pads[3] - k.stride[1] * (k.wo - 1);
    let r = em.nchwc_op(
        "Conv",
        &[&x1, &f],
        vec![
            AttributeProto::ints("pads", &k.pads),
            AttributeProto::ints("dilations", &k.stride),
            AttributeProto::int("group", n * cp),
        ],
    );
    let r = em.reorder_output(&r, n * cp);
    let s3 = em.const_i64(&[n, cp, rh, rw], &[4]);
    let r = em.op("Reshape", &[&r, &s3], vec![]);
    let a0 = em.const_i64(&[0], &[1]);
    let r = em.op(
        "ReduceSum",
        &[&r, &a0],
        vec![AttributeProto::int("keepdims", 0)],
    );
    let r = em.cut(&r, &[k.c, k.kh, k.kw], &[0, 1, 2]);
    let s = em.const_i64(&[k.c, 1, k.kh, k.kw], &[4]);
    em.op("Reshape", &[&r, &s], vec![])
}

/// Input gradient of a depthwise conv: the stride-1 blocked conv of dy with the flipped kernel;
/// with a stride, rmi's `DepthwiseGradX` kernel ([`super::fused`]).
fn depthwise_dx(em: &mut Emitter, w: &str, dy: &str, k: &ConvGeometry) -> String {
    let b = em.layout().b;
    if k.stride != [1, 1] {
        return em.fused_op(
            "DepthwiseGradX",
            &[dy, w],
            vec![
                AttributeProto::ints("kernel_shape", &[k.kh, k.kw]),
                AttributeProto::ints("strides", &k.stride),
                AttributeProto::ints("pads", &k.pads),
                AttributeProto::int("block", b),
                AttributeProto::int("channels", k.c),
                AttributeProto::ints("size", &[k.h, k.w]),
            ],
        );
    }
    let wf = flip(em, w, k.kh, k.kw);
    let wb = em.filter_bo(&wf, k.c, 1, k.kh, k.kw);
    em.nchwc_op(
        "Conv",
        &[dy, &wb],
        vec![
            AttributeProto::ints("pads", &k.mirrored()),
            AttributeProto::int("group", round_up(k.c, b)),
        ],
    )
}

/// Weight gradient of a groups-1 conv from blocked x and dy: dW[o, c, i, j] = sum_n,y,x
/// dy[n, o, y, x] xpad[n, c, s y + i, s x + j]. Each kernel tap's (strided) window of x is cut
/// from x's padded 5-D view (N, Cb, H, W, B) and the windows are stacked, so that one batched
/// MatMul against dy covers all taps.
fn dense_dw(em: &mut Emitter, x: &str, dy: &str, k: &ConvGeometry) -> String {
    let b = em.layout().b;
    let (cp, op) = (round_up(k.c, b), round_up(k.o, b));
    let (cb, ob, hw, taps) = (cp / b, op / b, k.ho * k.wo, k.kh * k.kw);
    let [sh, sw] = k.stride;
    let s5 = em.const_i64(&[0, cb, k.h, k.w, b], &[5]);
    let xv = em.op("Reshape", &[x, &s5], vec![]);
    let xp = if k.pads == [0; 4] {
        xv
    } else {
        let [pt, pl, pb, pr] = k.pads;
        let p = em.const_i64(&[0, 0, pt, pl, 0, 0, 0, pb, pr, 0], &[10]);
        em.op("Pad", &[&xv, &p], vec![])
    };
    let mut wins = Vec::new();
    for i in 0..k.kh {
        for j in 0..k.kw {
            let win = if taps == 1 && k.stride == [1, 1] && k.pads == [0; 4] {
                xp.clone()
            } else {
                let st = em.const_i64(&[i, j], &[2]);
                let en = em.const_i64(&[i + sh * (k.ho - 1) + 1, j + sw * (k.wo - 1) + 1], &[2]);
                let ax = em.const_i64(&[2, 3], &[2]);
                let steps = em.const_i64(&[sh, sw], &[2]);
                em.op("Slice", &[&xp, &st, &en, &ax, &steps], vec![])
            };
            let s = em.const_i64(&[0, cb, 1, hw, b], &[5]);
            wins.push(em.op("Reshape", &[&win, &s], vec![]));
        }
    }
    let refs: Vec<&str> = wins.iter().map(|s| s.as_str()).collect();
    let xs = if refs.len() == 1 {
        wins[0].clone()
    } else {
        em.op("Concat", &refs, vec![AttributeProto::int("axis", 2)])
    }; // (N, Cb, T, HW, B)
    let a1 = em.const_i64(&[1], &[1]);
    let x6 = em.op("Unsqueeze", &[&xs, &a1], vec![]); // (N, 1, Cb, T, HW, B)
    let s6 = em.const_i64(&[0, ob, 1, 1, hw, b], &[6]);
    let d6 = em.op("Reshape", &[dy, &s6], vec![]);
    let d6 = em.op(
        "Transpose",
        &[&d6],
        vec![AttributeProto::ints("perm", &[0, 1, 2, 3, 5, 4])],
    ); // (N, Ob, 1, 1, B, HW)
    let m = em.op("MatMul", &[&d6, &x6], vec![]); // (N, Ob, Cb, T, Bo, Bi)
    let a0 = em.const_i64(&[0], &[1]);
    let r = em.op(
        "ReduceSum",
        &[&m, &a0],
        vec![AttributeProto::int("keepdims", 0)],
    );
    let r = em.op(
        "Transpose",
        &[&r],
        vec![AttributeProto::ints("perm", &[0, 3, 1, 4, 2])],
    ); // (Ob, Bo, Cb, Bi, T)
    let s4 = em.const_i64(&[op, cp, k.kh, k.kw], &[4]);
    let r = em.op("Reshape", &[&r, &s4], vec![]);
    em.cut(&r, &[k.o, k.c], &[0, 1])
}

/// A 4-D filter flipped along both spatial axes.
fn flip(em: &mut Emitter, w: &str, kh: i64, kw: i64) -> String {
    let st = em.const_i64(&[kh - 1, kw - 1], &[2]);
    let en = em.const_i64(&[-kh - 1, -kw - 1], &[2]);
    let ax = em.const_i64(&[2, 3], &[2]);
    let steps = em.const_i64(&[-1, -1], &[2]);
    em.op("Slice", &[w, &st, &en, &ax, &steps], vec![])
}

/// Backward of an elementwise node that ran blocked: gradients of its (blocked) inputs.
pub(crate) fn elementwise_backward_blocked(
    g: &Graph,
    em: &mut Emitter,
    node: &super::graph::Node,
    dy: &str,
) -> Result<Vec<Option<String>>> {
    em.tag = "bw.nchwc.";
    let y = blk_name(g, node.output);
    Ok(match node.op {
        // One pass each (rmi's fused kernels) instead of Greater, Less, And, Cast and Mul;
        // none when dy comes from a strided depthwise input gradient, which masks its rows.
        Op::Relu | Op::Relu6 => {
            let attrs = match node.op {
                Op::Relu6 => vec![AttributeProto::float("max", 6.0)],
                _ => vec![],
            };
            let d = match em.fuse_mask(dy, &y, &attrs) {
                Some(d) => d,
                None => em.fused_op("ReluGrad", &[dy, &y], attrs),
            };
            vec![Some(d)]
        }
        Op::Add => vec![Some(dy.to_string()), Some(dy.to_string())],
        _ => {
            return Err(super::graph_err(
                "nchwc",
                format!("{} has no blocked backward", node.op.name()),
            ))
        }
    })
}

/// Converts a gradient of `t` computed in one layout (`blocked`) to `t`'s primary layout.
pub(crate) fn to_home(g: &Graph, em: &mut Emitter, t: Tensor, d: String, blocked: bool) -> String {
    let home = em.blocked_layout().is_some_and(|l| l.home.contains(&t));
    match (blocked, home) {
        (true, false) => em.reorder_output(&d, channels(g, t)),
        (false, true) => em.reorder_input(&d, channels(g, t)),
        _ => d,
    }
}

/// The form a node ran in, when the graph was lowered.
pub(crate) fn form(em: &Emitter, idx: usize) -> Option<Form> {
    em.blocked_layout().and_then(|l| l.nodes.get(&idx)).copied()
}
