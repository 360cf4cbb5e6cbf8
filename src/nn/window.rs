//! Training windows: the input crop around a pixel that determines a fully-convolutional network's output there exactly (its receptive field), so a loss at one pixel per sample trains on crops instead of whole frames.
//!
//! The Q-network's TD loss reads one pixel of the Q map per sample (the executed action), and
//! every op between the frames and the Q map is local (convs, pools, batch norm, ReLUs, adds,
//! channel concats, bilinear upsampling). The loss and every gradient are then those of the
//! network run on a crop of each frame, provided that
//! - the crop holds the pixel's receptive field (tracked exactly through the graph's ops,
//!   [`receptive_field`]), except where the crop's edge is the frame's edge, so that the
//!   zero padding the convs see is the frame's own;
//! - the crop starts at a multiple of every strided op's input step (the total stride, 8), so
//!   the strided grids and the bilinear weights of the crop are those of the frame;
//! - the crop network pads like the frame network (checked op by op by the caller).
//!
//! A window is planned once per network ([`Window::plan`]): the smallest crop size for which
//! every pixel of the frame has such a crop.

use super::graph::{Graph, Op, Tensor};

/// How far one position of a tensor reaches into the input frame along one axis: position
/// p depends on input pixels `jump p - before ..= jump p + after`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Extent {
    pub jump: i64,
    pub before: i64,
    pub after: i64,
}

impl Extent {
    const INPUT: Extent = Extent {
        jump: 1,
        before: 0,
        after: 0,
    };

    fn merge(a: Extent, b: Extent) -> Option<Extent> {
        (a.jump == b.jump).then(|| Extent {
            jump: a.jump,
            before: a.before.max(b.before),
            after: a.after.max(b.after),
        })
    }

    /// Through a window op of kernel `k`, stride `s`, dilation `d`, padding `pb` before.
    fn window(self, k: i64, s: i64, d: i64, pb: i64) -> Extent {
        Extent {
            jump: self.jump * s,
            before: self.before + self.jump * pb,
            after: self.after + self.jump * (d * (k - 1) - pb),
        }
    }
}

/// Spatial reach of a tensor: rows and columns, and the coarsest input step seen on the way
/// (crops must start at multiples of it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    pub axes: [Extent; 2],
    pub align: i64,
}

/// The receptive field of `out` (N, C, H, W) in the frames `inputs` (N, H, W, 3, through
/// `Preprocess`) or (N, C, H, W); `None` when a non-local op lies between them (a global pool,
/// a reshape, a spatial concat...) or `out` does not depend on them.
pub fn receptive_field(g: &Graph, inputs: &[Tensor], out: Tensor) -> Option<Field> {
    // None = depends on the inputs through a non-local op.
    let mut reach: Reach = inputs
        .iter()
        .map(|&t| {
            (
                t,
                Some(Field {
                    axes: [Extent::INPUT; 2],
                    align: 1,
                }),
            )
        })
        .collect();
    // Tensors that do not depend on the frames and are the same at every pixel: a 1x1 map
    // upsampled (a per-sample bias, as the pick-conditioned place network adds). Adding one
    // to a spatial map leaves its field as it is (concatenating one would not: a convolution's
    // zero padding makes it differ at the borders). The spatial input must come first.
    let mut uniform = std::collections::HashSet::new();
    for node in &g.nodes {
        if !node.inputs.iter().any(|t| reach.contains_key(t)) {
            if is_uniform_bias(g, node) {
                uniform.insert(node.output);
            }
            continue;
        }
        let f = node_field(g, node, &reach, &uniform);
        reach.insert(node.output, f);
    }
    reach.get(&out).copied().flatten()
}

/// Each frame-dependent tensor's field so far (`None`: through a non-local op).
type Reach = std::collections::HashMap<Tensor, Option<Field>>;

/// A frame-independent node that is the same at every pixel: a 1x1 map upsampled.
fn is_uniform_bias(g: &Graph, node: &super::graph::Node) -> bool {
    if let Op::UpsampleBilinear { .. } = node.op {
        let s = g.shape(node.inputs[0]);
        return s.len() == 4 && s[2] == Some(1) && s[3] == Some(1);
    }
    false
}

/// The field of a frame-dependent node's output: one rule per op (element-wise ops keep
/// their input's, windows widen it, Add and Concat merge theirs, upsampling maps it back).
fn node_field(
    g: &Graph,
    node: &super::graph::Node,
    reach: &Reach,
    uniform: &std::collections::HashSet<Tensor>,
) -> Option<Field> {
    let reached = node.inputs.iter().filter(|t| reach.contains_key(t)).count();
    let first = node.inputs.first().and_then(|t| reach.get(t).copied());
    let weight_shape = |i: usize| node.inputs.get(i).map(|&t| g.shape(t).to_vec());
    match (&node.op, first) {
        (_, None) | (_, Some(None)) => None,
        (Op::Preprocess { .. } | Op::BatchNorm { .. } | Op::Relu | Op::Relu6, Some(Some(f)))
            if reached == 1 =>
        {
            Some(f)
        }
        (
            Op::Conv {
                stride,
                pads,
                dilation,
                ..
            },
            Some(Some(f)),
        ) if reached == 1 => weight_shape(1).and_then(|ws| {
            let (kh, kw) = (ws.get(2).copied().flatten()?, ws.get(3).copied().flatten()?);
            strided(
                f,
                [
                    f.axes[0].window(kh, stride[0], dilation[0], pads[0]),
                    f.axes[1].window(kw, stride[1], dilation[1], pads[1]),
                ],
                *stride,
            )
        }),
        (
            Op::MaxPool {
                kernel,
                stride,
                pads,
            },
            Some(Some(f)),
        ) => strided(
            f,
            [
                f.axes[0].window(*kernel, *stride, 1, pads[0]),
                f.axes[1].window(*kernel, *stride, 1, pads[1]),
            ],
            [*stride; 2],
        ),
        (Op::Add, _) | (Op::Concat { axis: 1 }, _) => merged_field(node, reach, uniform),
        (Op::UpsampleBilinear { out_h, out_w }, Some(Some(f))) => {
            let s = g.shape(node.inputs[0]);
            let (ih, iw) = (s.get(2).copied().flatten()?, s.get(3).copied().flatten()?);
            upsampled(f, [ih, iw], [*out_h, *out_w])
        }
        _ => None,
    }
}

/// An Add's or a channel Concat's field: every input must be spatial, on the same grid (an
/// Add's may also be uniform, which leaves the field as it is).
fn merged_field(
    node: &super::graph::Node,
    reach: &Reach,
    uniform: &std::collections::HashSet<Tensor>,
) -> Option<Field> {
    let all: Option<Vec<Field>> = node
        .inputs
        .iter()
        .filter(|t| !(node.op == Op::Add && uniform.contains(t)))
        .map(|t| reach.get(t).copied().flatten())
        .collect();
    all.and_then(|fs| {
        fs.iter().skip(1).try_fold(fs[0], |a, b| {
            Some(Field {
                axes: [
                    Extent::merge(a.axes[0], b.axes[0])?,
                    Extent::merge(a.axes[1], b.axes[1])?,
                ],
                align: a.align.max(b.align),
            })
        })
    })
}

/// A field after a strided op: crops must then start at multiples of the input step times
/// the stride.
fn strided(f: Field, axes: [Extent; 2], stride: [i64; 2]) -> Option<Field> {
    let align = f
        .align
        .max(f.axes[0].jump * stride[0])
        .max(f.axes[1].jump * stride[1]);
    Some(Field { axes, align })
}

/// Through half-pixel bilinear upsampling by an integer factor that divides the step: an
/// output pixel u reads source cells floor((u + 0.5) / f - 0.5) and the next one.
fn upsampled(f: Field, inp: [i64; 2], out: [i64; 2]) -> Option<Field> {
    let mut axes = f.axes;
    for a in 0..2 {
        if inp[a] <= 0 || out[a] % inp[a] != 0 {
            return None;
        }
        let fac = out[a] / inp[a];
        let e = f.axes[a];
        if e.jump % fac != 0 {
            return None;
        }
        let j2 = e.jump / fac;
        // Source cell i0 >= (u + 0.5) / f - 1.5, i1 <= (u + 0.5) / f + 0.5; in input pixels
        // (times jump): before + ceil(1.5 jump - 0.5 j2), after + ceil(0.5 jump + 0.5 j2).
        axes[a] = Extent {
            jump: j2,
            before: e.before + (3 * e.jump - j2 + 1) / 2,
            after: e.after + (e.jump + j2 + 1) / 2,
        };
    }
    Some(Field {
        axes,
        align: f.align,
    })
}

/// A planned training window: crops of `size` out of frames of `full`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Window {
    pub full: [usize; 2],
    pub size: [usize; 2],
    pub field: Field,
}

impl Window {
    /// The smallest crop (per axis, a multiple of the field's alignment) that holds every
    /// pixel's receptive field as described in the module doc; `None` when only the whole
    /// frame does (or the output is not at the input's resolution).
    pub fn plan(field: Field, full: [usize; 2]) -> Option<Window> {
        let align = usize::try_from(field.align).ok()?.max(1);
        let mut size = [0; 2];
        for a in 0..2 {
            let e = field.axes[a];
            if e.jump != 1 || !full[a].is_multiple_of(align) {
                return None;
            }
            size[a] = (align..full[a])
                .step_by(align)
                .find(|&s| (0..full[a]).all(|u| offset(e, align, full[a], s, u).is_some()))?;
        }
        Some(Window { full, size, field })
    }

    /// The crop's (row, column) start for an output pixel (row, column).
    pub fn offset(&self, pixel: (usize, usize)) -> (usize, usize) {
        let align = self.field.align.max(1) as usize;
        let at = |a: usize, u: usize| {
            offset(self.field.axes[a], align, self.full[a], self.size[a], u)
                .unwrap_or_else(|| self.full[a] - self.size[a])
        };
        (at(0, pixel.0), at(1, pixel.1))
    }
}

/// The aligned start of a crop of `s` out of `full` for pixel `u`, closest to centring it.
fn offset(e: Extent, align: usize, full: usize, s: usize, u: usize) -> Option<usize> {
    let (u, b, r) = (u as i64, e.before, e.after);
    (0..=full - s)
        .step_by(align)
        .filter(|&o| {
            let (o, end) = (o as i64, (o + s) as i64);
            (o == 0 || u - b >= o) && (end == full as i64 || u + r < end)
        })
        .min_by_key(|&o| (o as i64 + s as i64 / 2 - u).abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::graph::{DType, Padding, ParamValue};

    fn conv(g: &mut Graph, x: Tensor, name: &str, c: usize, k: usize, s: i64) -> Tensor {
        let w = g
            .param(
                name,
                ParamValue {
                    shape: vec![c, c, k, k],
                    data: vec![0.0; c * c * k * k],
                },
            )
            .unwrap();
        g.conv(x, w, None, s, Padding::Same, 1).unwrap()
    }

    #[test]
    fn extents_follow_strides_paddings_and_upsampling() {
        let mut g = Graph::new();
        let x = g
            .input("x", DType::F32, &[Some(1), Some(2), Some(64), Some(64)])
            .unwrap();
        // k3 s2 TF-same on an even size pads (0, 1): rows 2p .. 2p + 2.
        let a = conv(&mut g, x, "a", 2, 3, 2);
        let f = receptive_field(&g, &[x], a).unwrap();
        assert_eq!(
            f.axes[0],
            Extent {
                jump: 2,
                before: 0,
                after: 2
            }
        );
        assert_eq!(f.align, 2);
        // then k3 s1 (pads 1, 1): one step of 2 each way more.
        let b = conv(&mut g, a, "b", 2, 3, 1);
        let f = receptive_field(&g, &[x], b).unwrap();
        assert_eq!(
            f.axes[1],
            Extent {
                jump: 2,
                before: 2,
                after: 4
            }
        );
        // Upsampling by 2 back to the input grid: before + ceil(3 - 0.5), after + ceil(1.5).
        let u = g.upsample_bilinear(b, 64, 64).unwrap();
        let f = receptive_field(&g, &[x], u).unwrap();
        assert_eq!(
            f.axes[0],
            Extent {
                jump: 1,
                before: 5,
                after: 6
            }
        );
        let w = Window::plan(f, [64, 64]).unwrap();
        assert_eq!(w.size[0] % 2, 0);
        assert!(w.size[0] < 64);
        // A global pool is not local.
        let p = g.global_avg_pool(b).unwrap();
        assert!(receptive_field(&g, &[x], p).is_none());
    }

    #[test]
    fn every_pixel_gets_an_aligned_crop_holding_its_field() {
        let e = Extent {
            jump: 1,
            before: 46,
            after: 56,
        };
        let field = Field {
            axes: [e, e],
            align: 8,
        };
        let w = Window::plan(field, [256, 256]).unwrap();
        assert!(w.size[0] <= 128, "{w:?}");
        for u in 0..256 {
            let (o, _) = w.offset((u, 0));
            assert_eq!(o % 8, 0);
            assert!(o + w.size[0] <= 256);
            let (o, end) = (o as i64, (o + w.size[0]) as i64);
            let u = u as i64;
            assert!(o == 0 || u - 46 >= o, "pixel {u} in crop {o}..{end}");
            assert!(end == 256 || u + 56 < end, "pixel {u} in crop {o}..{end}");
        }
        // A field as large as the frame leaves no smaller window.
        let big = Extent {
            jump: 1,
            before: 200,
            after: 200,
        };
        assert!(Window::plan(
            Field {
                axes: [big, big],
                align: 8
            },
            [256, 256]
        )
        .is_none());
    }
}
