//! Step 0, the takes' tone: each take's colours mapped onto the reference take's by a
//! per-channel affine map fitted on the two takes' first views.
//!
//! Why: takes recorded on other days see other light. The thumbnail compares raw colours,
//! so a take under 20 % more light lies farther from another take's view of the same state
//! than anything inference joins across takes. A light's intensity changes every colour of
//! a view by nearly one gain and offset per channel; the blocks' positions, which tell the
//! states apart, change only a few cells. So an orthogonal fit of `reference ~ a x + b`
//! over the cells of the two first views (the same state: every take starts from the
//! task's layout), trimmed of the cells that disagree (a block a little elsewhere, a
//! shadow), undoes the light and keeps the layout. The fit sees only the recording's own
//! frames.
//!
//! A map that moves no grey level of `0..=255` by half a level or more is no map, nor is
//! one that explains the kept cells no better than no map does, by the Bayesian information
//! criterion: takes under one light, with a block or two elsewhere, are embedded byte for
//! byte as without this step.

use ndarray::{Array3, ArrayView1, ArrayView3};

/// Cells per side of the thumbnails the fit compares.
pub const TONE_GRID: usize = 16;

/// Share of the cells the fit keeps: the closest to its line.
const KEEP: f64 = 0.75;

/// Concentration steps at most (they stop earlier, once the kept cells repeat).
const MAX_STEPS: usize = 20;

/// Below this spread of the kept cells' colours (two grey levels, as a standard
/// deviation), a slope is rounding noise: a gain alone is fitted.
const FLAT: f64 = 2.0 / 255.0;

/// The per-channel affine map `p -> gain p + offset` (pixel values in 0..=255) that
/// brings one take's colours onto the reference take's.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tone {
    /// R, G, B gains.
    pub gain: [f32; 3],
    /// R, G, B offsets, in grey levels.
    pub offset: [f32; 3],
}

impl Tone {
    /// The map that brings the view whose thumbnail is `take` onto the view whose
    /// thumbnail is `reference` (both [`super::ThumbnailEmbedder`] rows of one grid,
    /// values in [0, 1]), or `None` where it would change no pixel (under half a grey
    /// level everywhere), where it explains the two views no better than no map does
    /// (the same light, some cells elsewhere), or where the thumbnails cannot be compared.
    pub fn fit(take: ArrayView1<'_, f32>, reference: ArrayView1<'_, f32>) -> Option<Tone> {
        if take.len() != reference.len() || take.len() < 3 * 4 {
            return None;
        }
        let cells = take.len() / 3;
        let mut gain = [1.0f32; 3];
        let mut offset = [0.0f32; 3];
        let (mut rss_map, mut rss_none) = (0.0, 0.0);
        for k in 0..3 {
            let x: Vec<f64> = (0..cells).map(|c| f64::from(take[3 * c + k])).collect();
            let y: Vec<f64> = (0..cells)
                .map(|c| f64::from(reference[3 * c + k]))
                .collect();
            let (a, b) = fit_channel(&x, &y)?;
            rss_map += trimmed_rss(&x, &y, (a, b));
            rss_none += trimmed_rss(&x, &y, (1.0, 0.0));
            gain[k] = a as f32;
            offset[k] = (255.0 * b) as f32;
        }
        let tone = Tone { gain, offset };
        // The map must explain the kept cells better than no map by more than its six
        // parameters cost (the Bayesian information criterion over the kept cells, each
        // residual floored at half a grey level): a take under the reference's light, with
        // a block or two elsewhere, is then left as it is.
        let n = (3 * keep_of(cells)) as f64;
        let floor = n * (0.5f64 / 255.0).powi(2);
        let gain_of_map = n * ((rss_none + floor) / (rss_map + floor)).ln();
        (gain_of_map > 6.0 * n.ln() && tone.largest_change() >= 0.5).then_some(tone)
    }

    /// The largest change it makes to a grey level of `0..=255`, over the three channels.
    pub fn largest_change(&self) -> f32 {
        (0..3)
            .map(|k| {
                let at = |p: f32| (self.gain[k] * p + self.offset[k] - p).abs();
                at(0.0).max(at(255.0))
            })
            .fold(0.0, f32::max)
    }

    /// `frame` with the map applied to every pixel, rounded and clamped to 0..=255.
    pub fn apply(&self, frame: ArrayView3<'_, u8>) -> Array3<u8> {
        let mut lut = [[0u8; 256]; 3];
        for (k, table) in lut.iter_mut().enumerate() {
            for (p, v) in table.iter_mut().enumerate() {
                *v = (self.gain[k] * p as f32 + self.offset[k])
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
        let mut out = frame.to_owned();
        for mut px in out.lanes_mut(ndarray::Axis(2)) {
            for k in 0..px.len().min(3) {
                px[k] = lut[k][px[k] as usize];
            }
        }
        out
    }
}

/// One channel's map `y ~ a x + b`: the orthogonal line over every cell, then
/// concentration steps of least trimmed squares (Rousseeuw and Van Driessen): keep the
/// [`KEEP`] share of the cells closest to the line, fit again, until the kept cells repeat.
/// Where the kept cells show one colour (a flat table filling most of the view), the line
/// through the origin, a gain alone, is fitted to them instead. `None` when nothing spreads.
fn fit_channel(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let all: Vec<usize> = (0..x.len()).collect();
    let keep = keep_of(x.len());
    let mut line = orthogonal_line(x, y, &all).or_else(|| gain_line(x, y, &all))?;
    let mut kept: Vec<usize> = Vec::new();
    for _ in 0..MAX_STEPS {
        let (a, b) = line;
        let mut closest = all.clone();
        closest.sort_by(|&i, &j| {
            let ri = (a * x[i] + b - y[i]).abs();
            let rj = (a * x[j] + b - y[j]).abs();
            ri.total_cmp(&rj)
        });
        closest.truncate(keep);
        closest.sort_unstable();
        if closest == kept {
            break;
        }
        kept = closest;
        line = orthogonal_line(x, y, &kept).or_else(|| gain_line(x, y, &kept))?;
    }
    Some(line)
}

/// The cells a trimmed fit keeps of `cells`.
fn keep_of(cells: usize) -> usize {
    ((cells as f64 * KEEP).ceil() as usize).clamp(2, cells)
}

/// The sum of the [`KEEP`] share of smallest squared residuals `y - (a x + b)`: how well
/// the line explains the cells it fits best.
fn trimmed_rss(x: &[f64], y: &[f64], (a, b): (f64, f64)) -> f64 {
    let mut r: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(&x, &y)| (a * x + b - y).powi(2))
        .collect();
    r.sort_by(f64::total_cmp);
    r[..keep_of(x.len())].iter().sum()
}

/// The line `y ~ a x + b` through the points `idx` that is closest to them orthogonally
/// (total least squares): both views are noisy alike, so a fit of `y` on `x` alone would
/// flatten the slope (a view shifted by a pixel would read as a darker light). `None` when
/// the points' `x` spread less than [`FLAT`].
fn orthogonal_line(x: &[f64], y: &[f64], idx: &[usize]) -> Option<(f64, f64)> {
    let n = idx.len() as f64;
    let mx = idx.iter().map(|&i| x[i]).sum::<f64>() / n;
    let my = idx.iter().map(|&i| y[i]).sum::<f64>() / n;
    let sxx: f64 = idx.iter().map(|&i| (x[i] - mx).powi(2)).sum();
    let syy: f64 = idx.iter().map(|&i| (y[i] - my).powi(2)).sum();
    let sxy: f64 = idx.iter().map(|&i| (x[i] - mx) * (y[i] - my)).sum();
    if sxx / n < FLAT * FLAT || sxy.abs() <= 1e-12 {
        return None;
    }
    let d = syy - sxx;
    let a = (d + (d * d + 4.0 * sxy * sxy).sqrt()) / (2.0 * sxy);
    Some((a, my - a * mx))
}

/// The orthogonal line through the origin, `y ~ a x` (a gain alone), over the points `idx`.
fn gain_line(x: &[f64], y: &[f64], idx: &[usize]) -> Option<(f64, f64)> {
    let sxx: f64 = idx.iter().map(|&i| x[i] * x[i]).sum();
    let syy: f64 = idx.iter().map(|&i| y[i] * y[i]).sum();
    let sxy: f64 = idx.iter().map(|&i| x[i] * y[i]).sum();
    if sxy <= 1e-12 {
        return None;
    }
    let d = syy - sxx;
    Some(((d + (d * d + 4.0 * sxy * sxy).sqrt()) / (2.0 * sxy), 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array1;

    fn thumb(seed: u64) -> Array1<f32> {
        // A deterministic spread of colours in [0.1, 0.9].
        let mut s = seed;
        Array1::from_iter((0..3 * TONE_GRID * TONE_GRID).map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            0.1 + 0.8 * ((s >> 33) as f32 / (1u64 << 31) as f32)
        }))
    }

    #[test]
    fn a_brighter_take_is_mapped_back_and_one_light_is_no_map() {
        let reference = thumb(1);
        assert_eq!(Tone::fit(reference.view(), reference.view()), None);
        // 20 % brighter, 5 grey levels of offset, and a tenth of the cells elsewhere.
        let mut take = reference.mapv(|v| (1.2 * v + 5.0 / 255.0).min(1.0));
        let moved = thumb(2);
        for c in (0..take.len()).step_by(30) {
            take[c] = moved[c];
        }
        let tone = Tone::fit(take.view(), reference.view()).expect("a light change");
        for k in 0..3 {
            assert!((tone.gain[k] - 1.0 / 1.2).abs() < 0.02, "{tone:?}");
            assert!((tone.offset[k] + 5.0 / 1.2).abs() < 1.5, "{tone:?}");
        }
        // The control: without the trimming pass the moved cells pull the fit away.
        let x: Vec<f64> = take.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let y: Vec<f64> = reference.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let all: Vec<usize> = (0..x.len()).collect();
        let (a, _) = orthogonal_line(&x, &y, &all).unwrap();
        assert!((a as f32 - 1.0 / 1.2).abs() > (tone.gain[0] - 1.0 / 1.2).abs());
    }

    #[test]
    fn views_that_differ_by_noise_alone_keep_a_slope_of_one() {
        // Both views scattered about one light: the orthogonal fit keeps gain 1, where
        // a fit of one on the other would flatten it (the control).
        let truth = thumb(3);
        let (n1, n2) = (thumb(4), thumb(5));
        let take = Array1::from_iter((0..truth.len()).map(|i| truth[i] + 0.4 * (n1[i] - 0.5)));
        let reference = Array1::from_iter((0..truth.len()).map(|i| truth[i] + 0.4 * (n2[i] - 0.5)));
        let x: Vec<f64> = take.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let y: Vec<f64> = reference.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let all: Vec<usize> = (0..x.len()).collect();
        let (a, _) = orthogonal_line(&x, &y, &all).unwrap();
        assert!((a - 1.0).abs() < 0.06, "orthogonal slope {a}");
        let (mx, my) = (
            x.iter().sum::<f64>() / x.len() as f64,
            y.iter().sum::<f64>() / y.len() as f64,
        );
        let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
        let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
        assert!(sxy / sxx < 0.9, "ordinary slope {}", sxy / sxx);
    }

    #[test]
    fn a_view_mostly_of_one_colour_is_fitted_by_a_gain() {
        // Four cells in five show the table's one colour; the rest spread. 20 % brighter.
        let spread = thumb(6);
        let reference = Array1::from_iter((0..spread.len()).map(|i| {
            if (i / 3) % 5 == 0 {
                spread[i]
            } else {
                0.5
            }
        }));
        let take = reference.mapv(|v| 1.2 * v);
        let tone = Tone::fit(take.view(), reference.view()).expect("a light change");
        for k in 0..3 {
            assert!((tone.gain[k] - 1.0 / 1.2).abs() < 0.01, "{tone:?}");
            assert!(tone.offset[k].abs() < 1.0, "{tone:?}");
        }
        // The control: the kept cells, all of the table, give no orthogonal line.
        let x: Vec<f64> = take.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let y: Vec<f64> = reference.iter().step_by(3).map(|&v| f64::from(v)).collect();
        let table: Vec<usize> = (0..x.len()).filter(|c| c % 5 != 0).collect();
        assert_eq!(orthogonal_line(&x, &y, &table), None);
    }

    #[test]
    fn one_light_with_blocks_elsewhere_is_no_map() {
        // The same light; a fifth of the cells show other content, brighter on the whole
        // (blocks moved), which pulls a fit off the identity.
        let reference = thumb(7);
        let noise = thumb(8);
        // Both views noisy (a camera's), by up to 4 grey levels.
        let mut take =
            Array1::from_iter((0..reference.len()).map(|i| reference[i] + 0.03 * (noise[i] - 0.5)));
        for c in (0..take.len() / 3).filter(|c| c % 5 == 0) {
            for k in 0..3 {
                take[3 * c + k] = (reference[3 * c + k] + 0.3).min(1.0);
            }
        }
        assert_eq!(Tone::fit(take.view(), reference.view()), None);
        // The control: the lines fitted alone move a grey level by half a level or more.
        let moved = (0..3)
            .map(|k| {
                let x: Vec<f64> = take
                    .iter()
                    .skip(k)
                    .step_by(3)
                    .map(|&v| f64::from(v))
                    .collect();
                let y: Vec<f64> = reference
                    .iter()
                    .skip(k)
                    .step_by(3)
                    .map(|&v| f64::from(v))
                    .collect();
                let (a, b) = fit_channel(&x, &y).unwrap();
                255.0 * (b.abs()).max((a + b - 1.0).abs())
            })
            .fold(0.0, f64::max);
        assert!(
            moved >= 0.5,
            "the fit alone stays at the identity ({moved})"
        );
    }

    #[test]
    fn apply_maps_every_pixel_rounded_and_clamped() {
        let tone = Tone {
            gain: [2.0, 1.0, 0.5],
            offset: [0.0, -10.0, 0.4],
        };
        let f = Array3::from_shape_vec((1, 2, 3), vec![100, 5, 9, 200, 255, 0]).unwrap();
        let g = tone.apply(f.view());
        assert_eq!(g.into_raw_vec_and_offset().0, vec![200, 0, 5, 255, 245, 0]);
        assert!((tone.largest_change() - 255.0).abs() < 1e-3);
    }
}
