//! ResNet-50 (He et al.) in torchvision's layout (v1.5: stride in the 3x3 conv), parameter
//! names as in torchvision's state dict.

use super::{Cut, Init, Weights};
use crate::nn::graph::{Graph, Padding, Tensor};
use crate::nn::Result;

const BN_EPS: f32 = 1e-5;

/// Layers: (bottleneck width, blocks, first stride).
pub const LAYERS: [(usize, usize, i64); 4] = [(64, 3, 1), (128, 4, 2), (256, 6, 2), (512, 3, 2)];

/// Builds the network on a preprocessed (N, 3, H, W) input.
pub fn build(g: &mut Graph, x: Tensor, w: &mut Weights, cut: Cut) -> Result<Tensor> {
    let c1 = w.conv(g, "conv1", 64, 3, 7)?;
    let mut h = g.conv(x, c1, None, 2, Padding::Symmetric, 1)?;
    h = w.batch_norm(g, "bn1", h, BN_EPS)?;
    h = g.relu(h)?;
    h = g.max_pool(h, 3, 2, 1)?;
    let mut cin = 64;
    for (li, &(width, blocks, stride)) in LAYERS.iter().enumerate() {
        for b in 0..blocks {
            let p = format!("layer{}.{b}", li + 1);
            let s = if b == 0 { stride } else { 1 };
            let cout = width * 4;
            h = g.scoped(&p.clone(), |g| -> Result<Tensor> {
                let w1 = w.conv(g, &format!("{p}.conv1"), width, cin, 1)?;
                let mut y = g.conv(h, w1, None, 1, Padding::Symmetric, 1)?;
                y = w.batch_norm(g, &format!("{p}.bn1"), y, BN_EPS)?;
                y = g.relu(y)?;
                let w2 = w.conv(g, &format!("{p}.conv2"), width, width, 3)?;
                y = g.conv(y, w2, None, s, Padding::Symmetric, 1)?;
                y = w.batch_norm(g, &format!("{p}.bn2"), y, BN_EPS)?;
                y = g.relu(y)?;
                let w3 = w.conv(g, &format!("{p}.conv3"), cout, width, 1)?;
                y = g.conv(y, w3, None, 1, Padding::Symmetric, 1)?;
                y = w.batch_norm(g, &format!("{p}.bn3"), y, BN_EPS)?;
                let skip = if b == 0 {
                    let wd = w.conv(g, &format!("{p}.downsample.0"), cout, cin, 1)?;
                    let d = g.conv(h, wd, None, s, Padding::Symmetric, 1)?;
                    w.batch_norm(g, &format!("{p}.downsample.1"), d, BN_EPS)?
                } else {
                    h
                };
                let y = g.add(y, skip)?;
                g.relu(y)
            })?;
            cin = cout;
        }
        if li == 1 && cut == Cut::Stride8 {
            return Ok(h);
        }
    }
    let pooled = g.global_avg_pool(h)?;
    if cut == Cut::Pooled {
        return Ok(pooled);
    }
    let fw = w.param(g, "fc.weight", &[1000, 2048], Init::Uniform(2048))?;
    let fb = w.param(g, "fc.bias", &[1000], Init::Uniform(2048))?;
    g.linear(pooled, fw, fb)
}
