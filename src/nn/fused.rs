//! rmi's fused CPU kernels for blocked training graphs (the ONNX Runtime custom-op domain `ai.rmi`).
//!
//! ONNX has no op for "the gradient where 0 < y < 6": in standard ops a ReLU6 backward mask is
//! Greater, Less, And, Cast and Mul, five passes over an activation-sized tensor (ONNX Runtime's
//! Cast is single-threaded), and a bias gradient over a blocked tensor is two ReduceSums and
//! three reshapes. These kernels, registered with every session rmi opens, do each in one
//! multi-threaded pass (ONNX Runtime's own intra-op thread pool, through
//! `KernelContext_ParallelFor`). They are used only by the NCHWc lowering ([`super::nchwc`])
//! of the graphs a [`super::train::Trainer`] runs; exported training graphs stay standard ONNX.
//! Written here rather than taken from a crate: no crate offers ONNX Runtime kernels, and each
//! is a loop over the blocked layout that the compiler vectorises (no `unsafe`).
//!
//! - `ai.rmi.ReluGrad(dy, y) -> dx [, s]`, attribute `max` (optional): dx = dy * (y > 0)
//!   (ReLU), or dy * (0 < y < max) (ReLU6 with `max` = 6): the mask multiplies, so a NaN in dy
//!   stays NaN as in the standard-op rule. With a second output and attributes `block` and
//!   `channels`, also dx's channel sums as `ChannelSum` gives them (a bias gradient).
//! - `ai.rmi.ChannelSum(x) -> s`, attributes `block` B and `channels` c: for x of shape
//!   (N, Cp, H, W) in the blocked memory order `[N][Cp/B][H][W][B]`, `s[k]` = sum over n, h, w of
//!   channel k < c.
//! - `ai.rmi.DepthwiseGradX(dy, w [, y]) -> dx [, s]`: the input gradient of a strided
//!   depthwise conv (attributes `kernel_shape`, `strides`, `pads` as the forward conv's,
//!   `block`, `channels` and the input's `size` [H, W]) from blocked dy to blocked dx, w in
//!   its logical (C, 1, kh, kw) layout. With y it also applies the mask of the ReLU (attribute
//!   `max`: ReLU6) that produced the conv's input, and with a second output sums the result
//!   per channel, as `ReluGrad` would. In ONNX Runtime's kernels it is a stride-1 conv over
//!   dy zero-inserted by a single-threaded Pad: s^2 times the multiply-adds and a pass over an
//!   s^2-size tensor. (Stride-1 input gradients and all depthwise weight gradients stay on
//!   ONNX Runtime's blocked convs, which measured faster than this portable Rust.)
use std::sync::{Mutex, MutexGuard};

use ort::operator::{
    ComputeContext, Kernel, KernelContext, Operator, OperatorDomain, OperatorInput, OperatorOutput,
    ShapeInferenceContext,
};
use ort::value::{Shape, SymbolicDimensions, TensorElementType, ValueRef, ValueType};

/// The operator domain of rmi's fused kernels.
pub const DOMAIN: &str = "ai.rmi";

/// Elements per parallel task of the elementwise kernels (128 KiB of f32).
const CHUNK: usize = 1 << 15;

/// The domain with all of rmi's fused kernels, for a session builder.
pub(crate) fn domain() -> ort::Result<OperatorDomain> {
    OperatorDomain::new(DOMAIN)?
        .add(ReluGradOp)?
        .add(ChannelSumOp)?
        .add(DepthwiseGradXOp)
}

/// The channel block sizes these kernels are compiled for: those of ONNX Runtime's NCHWc
/// kernels (8 with AVX2, 16 with AVX-512); the lowering runs only on these
/// ([`super::runtime::block_size`]).
pub(crate) const BLOCKS: [i64; 2] = [8, 16];

/// A float tensor type of the given dims (-1: unknown) for shape inference.
fn f32_type(dims: Vec<i64>) -> ValueType {
    let rank = dims.len();
    ValueType::Tensor {
        ty: TensorElementType::Float32,
        shape: Shape::new(dims),
        dimension_symbols: SymbolicDimensions::empty(rank),
    }
}

/// The dims of input `i` when ONNX Runtime knows its rank (an unknown shape reads as rank 0).
fn known_dims(ctx: &ShapeInferenceContext, i: usize) -> Option<Vec<i64>> {
    match ctx.inputs().get(i) {
        Some(ValueType::Tensor { shape, .. }) if !shape.is_empty() => Some(shape.to_vec()),
        _ => None,
    }
}

fn lock<'a, T>(m: &'a Mutex<T>) -> MutexGuard<'a, T> {
    // A poisoned lock only means another task panicked; the data is still this task's.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn input<'a>(ctx: &'a ComputeContext, i: usize, op: &str) -> ort::Result<ValueRef<'a>> {
    ctx.input(i)?
        .ok_or_else(|| ort::Error::new(format!("{DOMAIN}.{op}: input {i} is missing")))
}

struct ReluGradOp;

struct ReluGrad {
    max: Option<f32>,
    /// (block, channels) of the optional second output, dx's blocked channel sums.
    sums: Option<(usize, usize)>,
}

impl Operator for ReluGradOp {
    type Kernel<'a> = ReluGrad;

    fn name(&self) -> &str {
        "ReluGrad"
    }

    fn inputs(&self) -> impl IntoIterator<Item = OperatorInput> {
        [
            OperatorInput::required(TensorElementType::Float32),
            OperatorInput::required(TensorElementType::Float32),
        ]
    }

    fn outputs(&self) -> impl IntoIterator<Item = OperatorOutput> {
        [
            OperatorOutput::required(TensorElementType::Float32),
            OperatorOutput::optional(TensorElementType::Float32),
        ]
    }

    fn create_kernel<'a>(&self, k: &KernelContext<'a>) -> ort::Result<ReluGrad> {
        let sums = match (k.get::<i64>("block"), k.get::<i64>("channels")) {
            (None, None) => None,
            (Some(b), Some(c)) => Some((
                positive(b, "ReluGrad", "block")?,
                positive(c, "ReluGrad", "channels")?,
            )),
            _ => {
                return Err(ort::Error::new(format!(
                    "{DOMAIN}.ReluGrad: attributes block and channels go together"
                )))
            }
        };
        Ok(ReluGrad {
            max: k.get::<f32>("max"),
            sums,
        })
    }

    fn infer_shape(&self, ctx: &mut ShapeInferenceContext) -> ort::Result<()> {
        if let Some(d) = known_dims(ctx, 0) {
            ctx.set_output(0, &f32_type(d))?;
        }
        // (The optional sums output is left to the kernel: the shape-inference context does not
        // say whether a node has it, and typing a missing output aborts ONNX Runtime.)
        Ok(())
    }
}

impl Kernel for ReluGrad {
    fn compute(&mut self, ctx: &ComputeContext) -> ort::Result<()> {
        let (dy, y) = (input(ctx, 0, "ReluGrad")?, input(ctx, 1, "ReluGrad")?);
        let (shape, dy) = dy.try_extract_tensor::<f32>()?;
        let (yshape, y) = y.try_extract_tensor::<f32>()?;
        if shape != yshape {
            return Err(ort::Error::new(format!(
                "{DOMAIN}.ReluGrad: dy has shape {shape:?} but y has {yshape:?}"
            )));
        }
        let with_sums = ctx.num_outputs()? > 1;
        let blocks = match (with_sums, self.sums) {
            (false, _) => None,
            (true, Some((b, c))) => Some((Blocks::of(shape, b, c, "ReluGrad")?, b, c)),
            (true, None) => {
                return Err(ort::Error::new(format!(
                    "{DOMAIN}.ReluGrad: the channel sums need attributes block and channels"
                )))
            }
        };
        let mut out = ctx
            .output(0, shape.to_vec())?
            .ok_or_else(|| ort::Error::new(format!("{DOMAIN}.ReluGrad: no output")))?;
        let (_, dx) = out.try_extract_tensor_mut::<f32>()?;
        let max = self.max;
        let apply = |d: &mut [f32], at: usize| {
            let (g, v) = (&dy[at..], &y[at..]);
            match max {
                Some(hi) => mask(d, g, v, |v| v > 0.0 && v < hi),
                None => mask(d, g, v, |v| v > 0.0),
            }
        };
        let Some((blk, b, c)) = blocks else {
            let parts: Vec<Mutex<&mut [f32]>> = dx.chunks_mut(CHUNK).map(Mutex::new).collect();
            return ctx.par_for(parts.len(), 0, |i| apply(&mut lock(&parts[i]), i * CHUNK));
        };
        // One task per (sample, channel block) plane: masked, then summed while in cache.
        let mut partial = vec![0f32; blk.n * blk.cp];
        {
            let parts: Vec<Mutex<(&mut [f32], &mut [f32])>> = dx
                .chunks_mut(blk.plane.max(1))
                .zip(partial.chunks_mut(b))
                .map(Mutex::new)
                .collect();
            ctx.par_for(parts.len(), 0, |t| {
                let mut guard = lock(&parts[t]);
                let (d, p) = &mut *guard;
                apply(d, t * blk.plane);
                lane_sums(d, p);
            })?;
        }
        write_sums(ctx, 1, &partial, blk.cp, c, "ReluGrad")
    }
}

/// The blocked geometry of an (N, Cp, H, W) tensor.
#[derive(Clone, Copy)]
struct Blocks {
    n: usize,
    cp: usize,
    h: usize,
    w: usize,
    /// Elements of one (sample, channel block) plane: H W B.
    plane: usize,
}

impl Blocks {
    fn of(shape: &[i64], b: usize, c: usize, op: &str) -> ort::Result<Blocks> {
        let dims: Vec<usize> = shape.iter().map(|&d| d.max(0) as usize).collect();
        let [n, cp, h, w] = dims[..] else {
            return Err(ort::Error::new(format!(
                "{DOMAIN}.{op}: input must be 4-D (N, Cp, H, W), got {shape:?}"
            )));
        };
        if cp % b != 0 || c > cp {
            return Err(ort::Error::new(format!(
                "{DOMAIN}.{op}: {cp} channels are not whole blocks of {b} holding {c}"
            )));
        }
        Ok(Blocks {
            n,
            cp,
            h,
            w,
            plane: h * w * b,
        })
    }
}

fn positive(v: i64, op: &str, name: &str) -> ort::Result<usize> {
    usize::try_from(v).ok().filter(|&v| v > 0).ok_or_else(|| {
        ort::Error::new(format!(
            "{DOMAIN}.{op}: attribute {name} must be a positive integer"
        ))
    })
}

/// A required positive integer attribute of node `op`.
fn positive_attr(k: &KernelContext<'_>, op: &str, name: &str) -> ort::Result<usize> {
    let v = k.get::<i64>(name).ok_or_else(|| {
        ort::Error::new(format!(
            "{DOMAIN}.{op}: attribute {name} must be a positive integer"
        ))
    })?;
    positive(v, op, name)
}

/// Output `idx` = the first `c` channels of the per-sample partial sums (N rows of Cp).
fn write_sums(
    ctx: &ComputeContext,
    idx: usize,
    partial: &[f32],
    cp: usize,
    c: usize,
    op: &str,
) -> ort::Result<()> {
    let mut out = ctx
        .output(idx, vec![c as i64])?
        .ok_or_else(|| ort::Error::new(format!("{DOMAIN}.{op}: no output {idx}")))?;
    let (_, s) = out.try_extract_tensor_mut::<f32>()?;
    s.fill(0.0);
    for row in partial.chunks_exact(cp) {
        for (o, v) in s.iter_mut().zip(row) {
            *o += v;
        }
    }
    Ok(())
}

#[inline(always)]
fn mask(d: &mut [f32], g: &[f32], v: &[f32], pass: impl Fn(f32) -> bool) {
    for ((o, &g), &v) in d.iter_mut().zip(g).zip(v) {
        *o = g * f32::from(u8::from(pass(v)));
    }
}

struct ChannelSumOp;

struct ChannelSum {
    block: usize,
    channels: usize,
}

impl Operator for ChannelSumOp {
    type Kernel<'a> = ChannelSum;

    fn name(&self) -> &str {
        "ChannelSum"
    }

    fn inputs(&self) -> impl IntoIterator<Item = OperatorInput> {
        [OperatorInput::required(TensorElementType::Float32)]
    }

    fn outputs(&self) -> impl IntoIterator<Item = OperatorOutput> {
        [OperatorOutput::required(TensorElementType::Float32)]
    }

    fn infer_shape(&self, ctx: &mut ShapeInferenceContext) -> ort::Result<()> {
        if let Ok(c) = ctx.attr::<i64>("channels") {
            ctx.set_output(0, &f32_type(vec![c]))?;
        }
        Ok(())
    }

    fn create_kernel<'a>(&self, k: &KernelContext<'a>) -> ort::Result<ChannelSum> {
        Ok(ChannelSum {
            block: positive_attr(k, "ChannelSum", "block")?,
            channels: positive_attr(k, "ChannelSum", "channels")?,
        })
    }
}

impl Kernel for ChannelSum {
    fn compute(&mut self, ctx: &ComputeContext) -> ort::Result<()> {
        let x = input(ctx, 0, "ChannelSum")?;
        let (shape, x) = x.try_extract_tensor::<f32>()?;
        let (b, c) = (self.block, self.channels);
        let blk = Blocks::of(shape, b, c, "ChannelSum")?;
        // One task per (sample, channel block): a contiguous H W B run of memory.
        let mut partial = vec![0f32; blk.n * blk.cp];
        {
            let parts: Vec<Mutex<&mut [f32]>> = partial.chunks_mut(b).map(Mutex::new).collect();
            ctx.par_for(parts.len(), 0, |t| {
                let src = &x[t * blk.plane..(t + 1) * blk.plane];
                lane_sums(src, &mut lock(&parts[t]));
            })?;
        }
        write_sums(ctx, 0, &partial, blk.cp, c, "ChannelSum")
    }
}

/// Rows of `out.len()` lanes summed per lane.
fn lane_sums(src: &[f32], out: &mut [f32]) {
    match out.len() {
        16 => lane_sums_n::<16>(src, out),
        8 => lane_sums_n::<8>(src, out),
        _ => lane_sums_dyn(src, out),
    }
}

/// Rows of B lanes summed per lane, in groups of 64 rows (a shorter chain of f32 additions).
fn lane_sums_n<const B: usize>(src: &[f32], out: &mut [f32]) {
    let mut total = [0f32; B];
    for group in src.chunks(64 * B) {
        let mut acc = [0f32; B];
        for row in group.chunks_exact(B) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += v;
            }
        }
        for (t, a) in total.iter_mut().zip(acc) {
            *t += a;
        }
    }
    out.copy_from_slice(&total);
}

fn lane_sums_dyn(src: &[f32], out: &mut [f32]) {
    let b = out.len();
    out.fill(0.0);
    let mut acc = vec![0f32; b];
    for group in src.chunks(64 * b) {
        acc.fill(0.0);
        for row in group.chunks_exact(b) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += v;
            }
        }
        for (t, a) in out.iter_mut().zip(&acc) {
            *t += a;
        }
    }
}

/// Geometry of a depthwise conv for its input-gradient kernel.
#[derive(Clone, Copy, Debug)]
struct Depthwise {
    k: [usize; 2],
    s: [usize; 2],
    /// Padding before and after rows and columns: top, left, bottom, right.
    pads: [usize; 4],
    block: usize,
    channels: usize,
    /// The forward conv's input size.
    size: [usize; 2],
}

impl Depthwise {
    fn taps(&self) -> usize {
        self.k[0] * self.k[1]
    }

    /// The output size of the forward conv.
    fn out_size(&self) -> Option<[usize; 2]> {
        let [h, w] = self.size;
        let (ph, pw) = (
            h + self.pads[0] + self.pads[2],
            w + self.pads[1] + self.pads[3],
        );
        (ph >= self.k[0] && pw >= self.k[1]).then(|| {
            [
                (ph - self.k[0]) / self.s[0] + 1,
                (pw - self.k[1]) / self.s[1] + 1,
            ]
        })
    }

    /// For kernel column `kx`, the output columns ox whose input column ox s + kx - pad lies
    /// in 0..w, as a range lo..hi, and the input column of ox = lo.
    fn cols(&self, kx: usize, wo: usize) -> (usize, usize, usize) {
        let (s, p) = (self.s[1] as i64, self.pads[1] as i64);
        let (kx, w, wo) = (kx as i64, self.size[1] as i64, wo as i64);
        let lo = if p > kx { (p - kx + s - 1) / s } else { 0 };
        let last = w - 1 + p - kx;
        let hi = if last < 0 { 0 } else { (last / s + 1).min(wo) };
        let lo = lo.min(hi);
        (lo as usize, hi as usize, (lo * s + kx - p).max(0) as usize)
    }
}

struct DepthwiseGradXOp;

struct DepthwiseGradX {
    g: Depthwise,
    /// `max` of the fused ReLU mask (with input y).
    max: Option<f32>,
}

impl Operator for DepthwiseGradXOp {
    type Kernel<'a> = DepthwiseGradX;

    fn name(&self) -> &str {
        "DepthwiseGradX"
    }

    fn inputs(&self) -> impl IntoIterator<Item = OperatorInput> {
        [
            OperatorInput::required(TensorElementType::Float32),
            OperatorInput::required(TensorElementType::Float32),
            OperatorInput::optional(TensorElementType::Float32),
        ]
    }

    fn outputs(&self) -> impl IntoIterator<Item = OperatorOutput> {
        [
            OperatorOutput::required(TensorElementType::Float32),
            OperatorOutput::optional(TensorElementType::Float32),
        ]
    }

    fn infer_shape(&self, ctx: &mut ShapeInferenceContext) -> ort::Result<()> {
        let size = ctx.attr::<Vec<i64>>("size").unwrap_or_default();
        if let (Some(d), &[h, w]) = (known_dims(ctx, 0), &size[..]) {
            if d.len() == 4 {
                ctx.set_output(0, &f32_type(vec![d[0], d[1], h, w]))?;
            }
        }
        Ok(()) // (the optional sums output as in ReluGrad)
    }

    fn create_kernel<'a>(&self, k: &KernelContext<'a>) -> ort::Result<DepthwiseGradX> {
        let op = "DepthwiseGradX";
        let ints = |name: &str, len: usize| -> ort::Result<Vec<usize>> {
            let v = k.get::<Vec<i64>>(name).unwrap_or_default();
            let v: Vec<usize> = v.iter().filter_map(|&x| usize::try_from(x).ok()).collect();
            if v.len() != len {
                return Err(ort::Error::new(format!(
                    "{DOMAIN}.{op}: attribute {name} must be {len} non-negative integers"
                )));
            }
            Ok(v)
        };
        let (kk, st, pads, size) = (
            ints("kernel_shape", 2)?,
            ints("strides", 2)?,
            ints("pads", 4)?,
            ints("size", 2)?,
        );
        let block = positive_attr(k, op, "block")?;
        if !BLOCKS.contains(&(block as i64)) {
            return Err(ort::Error::new(format!(
                "{DOMAIN}.{op}: block {block} is not one of {BLOCKS:?}"
            )));
        }
        if kk.contains(&0) || st.contains(&0) {
            return Err(ort::Error::new(format!(
                "{DOMAIN}.{op}: kernel_shape and strides must be positive"
            )));
        }
        Ok(DepthwiseGradX {
            g: Depthwise {
                k: [kk[0], kk[1]],
                s: [st[0], st[1]],
                pads: [pads[0], pads[1], pads[2], pads[3]],
                block,
                channels: positive_attr(k, op, "channels")?,
                size: [size[0], size[1]],
            },
            max: k.get::<f32>("max"),
        })
    }
}

impl Kernel for DepthwiseGradX {
    fn compute(&mut self, ctx: &ComputeContext) -> ort::Result<()> {
        let g = self.g;
        let err = |m: String| ort::Error::new(format!("{DOMAIN}.DepthwiseGradX: {m}"));
        let (dy, w) = (
            input(ctx, 0, "DepthwiseGradX")?,
            input(ctx, 1, "DepthwiseGradX")?,
        );
        let (dshape, dy) = dy.try_extract_tensor::<f32>()?;
        let (wshape, w) = w.try_extract_tensor::<f32>()?;
        let Blocks {
            n,
            cp,
            h: ho,
            w: wo,
            plane: dplane,
        } = Blocks::of(dshape, g.block, g.channels, "DepthwiseGradX")?;
        if g.out_size() != Some([ho, wo]) {
            let gives = g
                .out_size()
                .map_or("no output".to_string(), |[a, b]| format!("{a}x{b}"));
            return Err(err(format!(
                "dy is {ho}x{wo} but the conv of a {}x{} input gives {gives}",
                g.size[0], g.size[1]
            )));
        }
        let want = [g.channels as i64, 1, g.k[0] as i64, g.k[1] as i64];
        if wshape[..] != want[..] {
            return Err(err(format!("w has shape {wshape:?}, expected {want:?}")));
        }
        let wt = lane_weights(w, g, cp);
        let [h, wd] = g.size;
        let mut out = ctx
            .output(0, vec![n as i64, cp as i64, h as i64, wd as i64])?
            .ok_or_else(|| err("no output".into()))?;
        let (_, dx) = out.try_extract_tensor_mut::<f32>()?;
        let (plane, cb) = (h * wd * g.block, cp / g.block);
        let y = ctx.input(2)?;
        let y = match &y {
            Some(v) => {
                let (yshape, y) = v.try_extract_tensor::<f32>()?;
                let want = [n as i64, cp as i64, h as i64, wd as i64];
                if yshape[..] != want[..] {
                    return Err(err(format!("y has shape {yshape:?}, expected {want:?}")));
                }
                Some(y)
            }
            None => None,
        };
        let with_sums = ctx.num_outputs()? > 1;
        let mut partial = vec![0f32; if with_sums { n * cp } else { 0 }];
        {
            // One task per (sample, channel block) plane.
            let mut sum_parts = partial.chunks_mut(g.block);
            let parts: Vec<Mutex<PlaneTask<'_>>> = dx
                .chunks_mut(plane.max(1))
                .map(|d| Mutex::new((d, sum_parts.next())))
                .collect();
            let max = self.max;
            ctx.par_for(parts.len(), 0, |t| {
                let ds = &dy[t * dplane..(t + 1) * dplane];
                let wl = &wt[(t % cb) * g.taps() * g.block..][..g.taps() * g.block];
                let mut guard = lock(&parts[t]);
                let (o, sums) = &mut *guard;
                let post = Post {
                    mask: y.map(|y| (&y[t * plane..(t + 1) * plane], max)),
                    sums: sums.as_deref_mut(),
                };
                match g.block {
                    16 => dx_plane::<16>(o, ds, wl, &g, [ho, wo], post),
                    _ => dx_plane::<8>(o, ds, wl, &g, [ho, wo], post),
                }
            })?;
        }
        if with_sums {
            write_sums(ctx, 1, &partial, cp, g.channels, "DepthwiseGradX")?;
        }
        Ok(())
    }
}

/// w (C, 1, kh, kw) as `[C/B blocks][taps][B lanes]`, lanes past C zero.
fn lane_weights(w: &[f32], g: Depthwise, cp: usize) -> Vec<f32> {
    let (taps, b) = (g.taps(), g.block);
    let mut out = vec![0f32; cp * taps];
    for (c, wc) in w.chunks_exact(taps).enumerate().take(g.channels) {
        let (cb, l) = (c / b, c % b);
        for (tap, v) in wc.iter().enumerate() {
            out[(cb * taps + tap) * b + l] = *v;
        }
    }
    out
}

/// One (sample, channel block) plane of a depthwise input gradient: each dy position adds
/// dy w to the input positions its taps read (dx = the transposed conv of dy), row by row of
/// dx so that a row stays in cache while its taps accumulate.
fn dx_plane<const B: usize>(
    out: &mut [f32],
    ds: &[f32],
    wl: &[f32],
    g: &Depthwise,
    [ho, wo]: [usize; 2],
    post: Post<'_>,
) {
    let [h, w] = g.size;
    out.fill(0.0);
    let (kh, kw) = (g.k[0], g.k[1]);
    let (o, _) = out.as_chunks_mut::<B>();
    let (d, _) = ds.as_chunks::<B>();
    let (wv, _) = wl.as_chunks::<B>();
    let sw = g.s[1];
    let mut sums = [0f32; B];
    let want_sums = post.sums.is_some();
    for iy in 0..h {
        let orow = &mut o[iy * w..(iy + 1) * w];
        for ky in 0..kh {
            let num = iy + g.pads[0];
            if num < ky || !(num - ky).is_multiple_of(g.s[0]) || (num - ky) / g.s[0] >= ho {
                continue;
            }
            let oy = (num - ky) / g.s[0];
            let drow = &d[oy * wo..(oy + 1) * wo];
            for kx in 0..kw {
                let wt = wv[ky * kw + kx];
                let (lo, hi, ix) = g.cols(kx, wo);
                if lo >= hi {
                    continue;
                }
                let n = hi - lo;
                let dd = &drow[lo..hi];
                let oo = &mut orow[ix..];
                if oo.len() < (n - 1) * sw + 1 {
                    continue; // cannot happen: cols keeps every input column below w
                }
                for t in 0..n {
                    let a = &dd[t];
                    let r = &mut oo[t * sw];
                    for l in 0..B {
                        r[l] += wt[l] * a[l];
                    }
                }
            }
        }
        // The row is complete: the following ReLU's mask and the bias sums, while in cache.
        let flat = orow.as_flattened_mut();
        if let Some((y, max)) = post.mask {
            let v = &y[iy * w * B..(iy + 1) * w * B];
            match max {
                Some(hi) => mask_in_place(flat, v, |v| v > 0.0 && v < hi),
                None => mask_in_place(flat, v, |v| v > 0.0),
            }
        }
        if want_sums {
            for r in orow.iter() {
                for l in 0..B {
                    sums[l] += r[l];
                }
            }
        }
    }
    if let Some(out) = post.sums {
        out.copy_from_slice(&sums);
    }
}

/// One task's dx plane and where its channel sums go.
type PlaneTask<'a> = (&'a mut [f32], Option<&'a mut [f32]>);

/// What [`dx_plane`] applies to each finished row.
struct Post<'a> {
    /// The plane of the following ReLU's output and its `max`.
    mask: Option<(&'a [f32], Option<f32>)>,
    /// Where the plane's per-lane sums go.
    sums: Option<&'a mut [f32]>,
}

#[inline(always)]
fn mask_in_place(d: &mut [f32], v: &[f32], pass: impl Fn(f32) -> bool) {
    for (o, &v) in d.iter_mut().zip(v) {
        *o *= f32::from(u8::from(pass(v)));
    }
}
