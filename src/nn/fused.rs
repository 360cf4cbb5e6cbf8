//! rmi's fused CPU kernels for blocked training graphs (the ONNX Runtime custom-op domain `ai.rmi`).
//!
//! ONNX has no op for "the gradient where 0 < y < 6": in standard ops a ReLU6 backward mask is
//! Greater, Less, And, Cast and Mul, five passes over an activation-sized tensor (ONNX Runtime's
//! Cast is single-threaded), and a bias gradient over a blocked tensor is two ReduceSums and
//! three reshapes. These kernels, registered with every session rmi opens, do each in one multi-threaded pass (ONNX Runtime's own
//! intra-op thread pool, through `KernelContext_ParallelFor`). They are used only by the NCHWc
//! lowering ([`super::nchwc`]) of the graphs a [`super::train::Trainer`] runs; exported
//! training graphs stay standard ONNX.
//!
//! - `ai.rmi.ReluGrad(dy, y) -> dx [, s]`, attribute `max` (optional): dx = dy * [y > 0]
//!   (ReLU), or dy * [0 < y < max] (ReLU6 with `max` = 6): the mask multiplies, so a NaN in dy
//!   stays NaN as in the standard-op rule. With a second output and attributes `block` and
//!   `channels`, also dx's channel sums as `ChannelSum` gives them (a bias gradient).
//! - `ai.rmi.ChannelSum(x) -> s`, attributes `block` B and `channels` c: for x of shape
//!   (N, Cp, H, W) in the blocked memory order [N][Cp/B][H][W][B], s[k] = sum over n, h, w of
//!   channel k < c.
use std::sync::{Mutex, MutexGuard};

use ort::operator::{
    ComputeContext, Kernel, KernelContext, Operator, OperatorDomain, OperatorInput, OperatorOutput,
    ShapeInferenceContext,
};
use ort::value::{TensorElementType, ValueRef};

/// The operator domain of rmi's fused kernels.
pub const DOMAIN: &str = "ai.rmi";

/// Elements per parallel task of the elementwise kernels (128 KiB of f32).
const CHUNK: usize = 1 << 15;

/// The domain with all of rmi's fused kernels, for a session builder.
pub(crate) fn domain() -> ort::Result<OperatorDomain> {
    OperatorDomain::new(DOMAIN)?
        .add(ReluGradOp)?
        .add(ChannelSumOp)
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
        if let Some(t) = ctx.inputs().first() {
            ctx.set_output(0, t)?;
        }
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
                .chunks_mut(blk.plane)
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

    fn create_kernel<'a>(&self, k: &KernelContext<'a>) -> ort::Result<ChannelSum> {
        let attr = |name: &str| {
            k.get::<i64>(name)
                .ok_or_else(|| {
                    ort::Error::new(format!(
                        "{DOMAIN}.ChannelSum: attribute {name} must be a positive integer"
                    ))
                })
                .and_then(|v| positive(v, "ChannelSum", name))
        };
        Ok(ChannelSum {
            block: attr("block")?,
            channels: attr("channels")?,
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
