//! A slow float64 reference interpreter of builder graphs, in plain Rust: the oracle for
//! whole-network gradient checks (ONNX Runtime's CPU kernels are float32-only for Conv, and
//! float32 finite differences through a deep net drown in round-off and ReLU kinks).

use std::collections::HashMap;

use ndarray::{ArrayD, IxDyn};

use super::graph::{bilinear_matrix, Graph, Op, Source, Tensor};
use super::{graph_err, Error};
use crate::nn::Result;

/// Evaluates every node of `g` in float64. `feeds` gives the graph inputs by name (integers
/// and bytes as exact f64 values); `overrides` replaces parameter values (by tensor).
pub fn evaluate(
    g: &Graph,
    feeds: &HashMap<String, ArrayD<f64>>,
    overrides: &HashMap<Tensor, Vec<f64>>,
) -> Result<HashMap<Tensor, ArrayD<f64>>> {
    let mut vals: HashMap<Tensor, ArrayD<f64>> = HashMap::new();
    for (i, info) in g.tensors.iter().enumerate() {
        let t = Tensor(i);
        match info.source {
            Source::Input => {
                let v = feeds.get(&info.name).ok_or_else(|| Error::UnknownName {
                    what: "reference input".into(),
                    name: info.name.clone(),
                    known: "the feeds given".into(),
                })?;
                vals.insert(t, v.clone());
            }
            Source::Param => {
                let pv = g
                    .value(t)
                    .ok_or_else(|| graph_err("reference", "parameter without value"))?;
                let data = match overrides.get(&t) {
                    Some(d) => d.clone(),
                    None => pv.data.iter().map(|&x| x as f64).collect(),
                };
                vals.insert(t, arr(&pv.shape, data)?);
            }
            Source::Const => {
                let c = &g.consts[&t];
                let shape: Vec<usize> = c.dims.iter().map(|&d| d as usize).collect();
                let data = c
                    .raw_data
                    .chunks(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
                    .collect();
                vals.insert(t, arr(&shape, data)?);
            }
            Source::Node(_) => {}
        }
    }
    for node in &g.nodes {
        let ins: Vec<&ArrayD<f64>> = node.inputs.iter().map(|t| &vals[t]).collect();
        let y = eval_node(&node.op, &ins)?;
        let y = if y.is_standard_layout() {
            y
        } else {
            y.as_standard_layout().to_owned()
        };
        vals.insert(node.output, y);
    }
    Ok(vals)
}

fn arr(shape: &[usize], data: Vec<f64>) -> Result<ArrayD<f64>> {
    ArrayD::from_shape_vec(IxDyn(shape), data).map_err(|e| graph_err("reference", e.to_string()))
}

/// One node of the reference evaluator: the op's defining formula on f64 arrays.
fn eval_node(op: &Op, ins: &[&ArrayD<f64>]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    Ok(match op {
        Op::Conv {
            stride,
            pads,
            dilation,
            groups,
        } => conv(ins, stride, pads, dilation, groups)?,
        Op::BatchNorm { eps } => batch_norm(ins, eps)?,
        Op::Relu => x.mapv(|v| v.max(0.0)),
        Op::Relu6 => x.mapv(|v| v.clamp(0.0, 6.0)),
        Op::Add => x + ins[1],
        Op::MaxPool {
            kernel,
            stride,
            pads,
        } => max_pool(ins, kernel, stride, pads)?,
        Op::GlobalAvgPool => global_avg_pool(ins)?,
        Op::Linear => linear(ins)?,
        Op::UpsampleBilinear { out_h, out_w } => upsample_bilinear(ins, out_h, out_w)?,
        Op::Concat { axis } => {
            let views: Vec<_> = ins.iter().map(|a| a.view()).collect();
            ndarray::concatenate(ndarray::Axis(*axis as usize), &views)
                .map_err(|e| graph_err("reference", e.to_string()))?
        }
        Op::Slice { axis, start, end } => x
            .slice_axis(
                ndarray::Axis(*axis as usize),
                ndarray::Slice::from(*start as usize..*end as usize),
            )
            .to_owned(),
        Op::Reshape { shape } => {
            let mut s = vec![x.shape()[0]];
            s.extend(shape.iter().map(|&d| d as usize));
            let data: Vec<f64> = x.iter().copied().collect();
            arr(&s, data)?
        }
        Op::Transpose { perm } => {
            let p: Vec<usize> = perm.iter().map(|&v| v as usize).collect();
            x.clone()
                .permuted_axes(IxDyn(&p))
                .as_standard_layout()
                .to_owned()
        }
        Op::GatherNd => gather_nd(ins)?,
        Op::Huber { delta } => huber(ins, delta)?,
        Op::Dot => ArrayD::from_elem(
            IxDyn(&[]),
            x.iter().zip(ins[1].iter()).map(|(a, b)| a * b).sum(),
        ),
        Op::Softmax => softmax(ins)?,
        Op::Preprocess { mean, std } => preprocess(ins, mean, std)?,
    })
}

/// Direct convolution (groups, strides, dilations, pads) with optional bias.
fn conv(
    ins: &[&ArrayD<f64>],
    stride: &[i64],
    pads: &[i64],
    dilation: &[i64],
    groups: &i64,
) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let (xs, ws) = (x.shape(), ins[1].shape());
    let (n, c, h, w) = (xs[0], xs[1], xs[2], xs[3]);
    let (o, cg, kh, kw) = (ws[0], ws[1], ws[2], ws[3]);
    let g = *groups as usize;
    let og = o / g;
    let (s0, s1, d0, d1) = (
        stride[0] as isize,
        stride[1] as isize,
        dilation[0] as isize,
        dilation[1] as isize,
    );
    let ho = ((h as isize + pads[0] as isize + pads[2] as isize - d0 * (kh as isize - 1) - 1) / s0
        + 1) as usize;
    let wo = ((w as isize + pads[1] as isize + pads[3] as isize - d1 * (kw as isize - 1) - 1) / s1
        + 1) as usize;
    let xv = x
        .as_slice()
        .ok_or_else(|| graph_err("reference", "non-contiguous"))?;
    let wv = ins[1]
        .as_slice()
        .ok_or_else(|| graph_err("reference", "non-contiguous"))?;
    let bv = ins.get(2).and_then(|b| b.as_slice());
    let mut y = vec![0f64; n * o * ho * wo];
    for ni in 0..n {
        for oi in 0..o {
            let gi = oi / og;
            for yi in 0..ho {
                for xi in 0..wo {
                    let mut s = bv.map_or(0.0, |b| b[oi]);
                    for cj in 0..cg {
                        let ci = gi * cg + cj;
                        for i in 0..kh {
                            let yy = yi as isize * s0 + i as isize * d0 - pads[0] as isize;
                            if yy < 0 || yy >= h as isize {
                                continue;
                            }
                            for j in 0..kw {
                                let xx = xi as isize * s1 + j as isize * d1 - pads[1] as isize;
                                if xx < 0 || xx >= w as isize {
                                    continue;
                                }
                                s += xv[((ni * c + ci) * h + yy as usize) * w + xx as usize]
                                    * wv[((oi * cg + cj) * kh + i) * kw + j];
                            }
                        }
                    }
                    y[((ni * o + oi) * ho + yi) * wo + xi] = s;
                }
            }
        }
    }
    arr(&[n, o, ho, wo], y)
}

/// Inference-form batch norm: (x - mean) / sqrt(var + eps) * gamma + beta per channel.
fn batch_norm(ins: &[&ArrayD<f64>], eps: &f32) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let c = x.shape()[1];
    let mut y = x.clone();
    for (idx, v) in y.indexed_iter_mut() {
        let ch = idx[1];
        let _ = c;
        *v =
            (*v - ins[3][[ch]]) / (ins[4][[ch]] + *eps as f64).sqrt() * ins[1][[ch]] + ins[2][[ch]];
    }
    Ok(y)
}

/// Max pooling over k x k windows (pads are never the maximum).
fn max_pool(ins: &[&ArrayD<f64>], kernel: &i64, stride: &i64, pads: &[i64]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let s = x.shape();
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let (k, st) = (*kernel as isize, *stride as isize);
    let ho = ((h as isize + pads[0] as isize + pads[2] as isize - k) / st + 1) as usize;
    let wo = ((w as isize + pads[1] as isize + pads[3] as isize - k) / st + 1) as usize;
    let mut y = vec![f64::NEG_INFINITY; n * c * ho * wo];
    for ni in 0..n {
        for ci in 0..c {
            for yi in 0..ho {
                for xi in 0..wo {
                    let m = &mut y[((ni * c + ci) * ho + yi) * wo + xi];
                    for i in 0..k {
                        for j in 0..k {
                            let (yy, xx) = (
                                yi as isize * st + i - pads[0] as isize,
                                xi as isize * st + j - pads[1] as isize,
                            );
                            if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
                                *m = m.max(x[[ni, ci, yy as usize, xx as usize]]);
                            }
                        }
                    }
                }
            }
        }
    }
    arr(&[n, c, ho, wo], y)
}

/// The mean over H and W per channel.
fn global_avg_pool(ins: &[&ArrayD<f64>]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let s = x.shape();
    let (n, c) = (s[0], s[1]);
    let hw = (s[2] * s[3]) as f64;
    let mut y = vec![0f64; n * c];
    for (idx, v) in x.indexed_iter() {
        y[idx[0] * c + idx[1]] += v / hw;
    }
    arr(&[n, c], y)
}

/// y = x W^T + b.
fn linear(ins: &[&ArrayD<f64>]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let (n, k) = (x.shape()[0], x.shape()[1]);
    let m = ins[1].shape()[0];
    let mut y = vec![0f64; n * m];
    for i in 0..n {
        for j in 0..m {
            y[i * m + j] = ins[2][[j]] + (0..k).map(|l| x[[i, l]] * ins[1][[j, l]]).sum::<f64>();
        }
    }
    arr(&[n, m], y)
}

/// Bilinear upsampling as the two interpolation matrices: y = A_h x A_w^T.
fn upsample_bilinear(ins: &[&ArrayD<f64>], out_h: &i64, out_w: &i64) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let s = x.shape();
    let (n, c, h, w) = (s[0], s[1], s[2], s[3]);
    let (oh, ow) = (*out_h as usize, *out_w as usize);
    let (ah, aw) = (bilinear_matrix(h, oh), bilinear_matrix(w, ow));
    let mut y = vec![0f64; n * c * oh * ow];
    for ni in 0..n {
        for ci in 0..c {
            // t = x Aw^T (h, ow), then y = Ah t.
            let mut t = vec![0f64; h * ow];
            for a in 0..h {
                for j in 0..ow {
                    t[a * ow + j] = (0..w)
                        .map(|b| x[[ni, ci, a, b]] * aw[j * w + b] as f64)
                        .sum();
                }
            }
            for i in 0..oh {
                for j in 0..ow {
                    y[((ni * c + ci) * oh + i) * ow + j] =
                        (0..h).map(|a| ah[i * h + a] as f64 * t[a * ow + j]).sum();
                }
            }
        }
    }
    arr(&[n, c, oh, ow], y)
}

/// GatherND with batch indices: row i of the output is x[i][idx[i, 0]]...[idx[i, k-1]].
fn gather_nd(ins: &[&ArrayD<f64>]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let idx = ins[1];
    let (n, k) = (idx.shape()[0], idx.shape()[1]);
    let rest: Vec<usize> = x.shape()[1 + k..].to_vec();
    let m: usize = rest.iter().product();
    let mut y = Vec::with_capacity(n * m);
    for i in 0..n {
        let mut sub = x.index_axis(ndarray::Axis(0), i).to_owned();
        for j in 0..k {
            sub = sub
                .index_axis(ndarray::Axis(0), idx[[i, j]] as usize)
                .to_owned();
        }
        y.extend(sub.iter().copied());
    }
    let mut s = vec![n];
    s.extend(rest);
    arr(&s, y)
}

/// The mean Huber loss of predictions against targets.
fn huber(ins: &[&ArrayD<f64>], delta: &f32) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let d = *delta as f64;
    let n = x.len() as f64;
    let l: f64 = x
        .iter()
        .zip(ins[1].iter())
        .map(|(p, t)| {
            let a = (p - t).abs();
            if a <= d {
                0.5 * a * a
            } else {
                d * (a - 0.5 * d)
            }
        })
        .sum::<f64>()
        / n;
    Ok(ArrayD::from_elem(IxDyn(&[]), l))
}

/// Softmax over the last axis, max-subtracted.
fn softmax(ins: &[&ArrayD<f64>]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let mut y = x.clone();
    for mut row in y.rows_mut() {
        let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        row.mapv_inplace(|v| (v - m).exp());
        let s: f64 = row.sum();
        row.mapv_inplace(|v| v / s);
    }
    Ok(y)
}

/// NHWC u8-range frames to normalised NCHW: (x - 255 mean) / (255 std) per channel.
fn preprocess(ins: &[&ArrayD<f64>], mean: &[f32], std: &[f32]) -> Result<ArrayD<f64>> {
    let x = ins[0];
    let t = x
        .clone()
        .permuted_axes(IxDyn(&[0, 3, 1, 2]))
        .as_standard_layout()
        .to_owned();
    let mut y = t;
    for (idx, v) in y.indexed_iter_mut() {
        let c = idx[1];
        *v = (*v - mean[c] as f64 * 255.0) * (1.0 / (std[c] as f64 * 255.0));
    }
    Ok(y)
}
