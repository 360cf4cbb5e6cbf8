//! The transient mask: the image cells whose content at a rest differs from both neighbouring rests of its take, kept out of every later step.
//!
//! A sub-goal leaves something behind: a block that arrives at its goal stays there and
//! the spot it left stays empty, so a cell changed by a sub-goal keeps its new content at
//! the next rest. What moves between rests without staying behind changes a cell at one
//! rest and again at the next; in a recording that is the demonstrator's arm, resting
//! above the block it just placed, a pose that depends on the order of the sub-goals. Left
//! in, it splits one sub-goal into as many states as there are arm poses over it (Place-2
//! with the arm resting above its last block: 5 states for 4). Inference knows nothing of
//! robots, so the mask is learned from the recording alone (step 0):
//!
//! - **Rests.** Step 1's dwells on the thumbnail of every frame (the cells of the mask),
//!   and each dwell's mean thumbnail.
//! - **Changes.** The colour change of each cell between consecutive rests of a take;
//!   Otsu's threshold on their logarithm (with step 1's floor of 1/1000 of the largest)
//!   splits unchanged cells from changed ones.
//! - **Transient cells.** A cell is transient at rest `k` of a take when it changed from
//!   rest `k - 1` and again to rest `k + 1`, and rest `k + 1` shows there what rest
//!   `k - 1` showed: what came at `k` went (the arm moved on). New content at `k + 1` is
//!   a sub-goal's (a block put where the arm rested, or a stack growing) and keeps the
//!   cell, even where it changes at every rest: cell by cell, a stack growing and an arm
//!   covering the cell in a new pose at every rest look alike, and hiding a sub-goal is
//!   worse than keeping the arm. The mask is every cell transient at some rest of some
//!   take. A take's last rest has no successor, so the arm over the block placed last is
//!   masked by the takes that placed that block earlier (every valid order demonstrated,
//!   as the paper's set has).
//! - **Safety.** A mask that would hide every changed cell of some pair of consecutive
//!   rests (a sub-goal the masked frames could not see) is not used, and the report says
//!   so.
//!
//! Masked cells are filled from one reference frame (the recording's first), before any
//! embedding, in the demonstrations and in every frame an agent's labeling function sees:
//! they then carry no difference between any two frames, whatever the embedder.

use ndarray::{Array2, Array3, ArrayView1, ArrayView3, ArrayViewMut3};
use serde::{Deserialize, Serialize};

use super::params::{find_dwells, otsu_threshold, STILL_FLOOR};

/// The cells of a `grid x grid` partition of the (cropped) frame that inference ignores,
/// row-major (`gy * grid + gx`), with the same cell bounds as [`super::ThumbnailEmbedder`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransientMask {
    pub grid: usize,
    pub cells: Vec<usize>,
}

/// What learning the mask found, for the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MaskReport {
    /// Cells per side of the mask.
    pub grid: usize,
    /// The transient cells found (before the safety check).
    pub transient_cells: usize,
    /// The threshold on a cell's colour change between two rests (mean RGB in [0, 1]).
    pub change_threshold: f64,
    /// Whether the mask is used (false: it would hide a sub-goal, or no cell is transient).
    pub used: bool,
    /// When not used though cells were transient: the take and the rests `(k, k + 1)`
    /// whose every changed cell the mask would hide.
    pub hidden_change: Option<(usize, usize, usize)>,
}

/// Learns the mask from each take's thumbnails (`thumbs[d]`: frames x `3 grid^2`, mean RGB
/// per cell in [0, 1], as [`super::ThumbnailEmbedder`] gives them). `None` when the takes
/// show no rests to compare (step 1 finds no dwells; inference then says why itself).
pub fn learn(thumbs: &[Array2<f32>], grid: usize) -> Option<(TransientMask, MaskReport)> {
    let cells = grid * grid;
    if thumbs.is_empty() || thumbs.iter().any(|t| t.ncols() != 3 * cells) {
        return None;
    }
    let rows: usize = thumbs.iter().map(|t| t.nrows()).sum();
    let mut stacked = Array2::<f64>::zeros((rows, 3 * cells));
    let mut ranges = Vec::with_capacity(thumbs.len());
    let mut at = 0;
    for t in thumbs {
        stacked
            .slice_mut(ndarray::s![at..at + t.nrows(), ..])
            .assign(&t.mapv(f64::from));
        ranges.push(at..at + t.nrows());
        at += t.nrows();
    }
    let dwells = find_dwells(stacked.view(), &ranges).ok()?;
    // Each take's rests in order, as mean thumbnails.
    let mut rests: Vec<Vec<Vec<f64>>> = vec![Vec::new(); thumbs.len()];
    let mut runs = dwells.runs.clone();
    runs.sort_unstable();
    for (d, start, len) in runs {
        let r0 = ranges[d].start + start;
        let mean = stacked
            .slice(ndarray::s![r0..r0 + len, ..])
            .mean_axis(ndarray::Axis(0))
            .expect("a dwell has frames");
        rests[d].push(mean.to_vec());
    }
    // The colour change of every cell between consecutive rests.
    let change = |a: &[f64], b: &[f64], c: usize| -> f64 {
        (0..3)
            .map(|k| (a[3 * c + k] - b[3 * c + k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let changes: Vec<Vec<Vec<f64>>> = rests
        .iter()
        .map(|r| {
            r.windows(2)
                .map(|w| (0..cells).map(|c| change(&w[0], &w[1], c)).collect())
                .collect()
        })
        .collect();
    let all: Vec<f64> = changes.iter().flatten().flatten().copied().collect();
    let largest = all.iter().copied().fold(0.0, f64::max);
    if largest <= 0.0 {
        return None;
    }
    let floor = largest * STILL_FLOOR;
    let logs: Vec<f64> = all.iter().map(|x| (x + floor).ln()).collect();
    let threshold = otsu_threshold(&logs)?.exp() - floor;
    let changed = |d: usize, k: usize, c: usize| changes[d][k][c] > threshold;
    let mut transient = vec![false; cells];
    for (d, r) in rests.iter().enumerate() {
        for k in 1..r.len().saturating_sub(1) {
            for (c, t) in transient.iter_mut().enumerate() {
                if !(changed(d, k - 1, c) && changed(d, k, c)) {
                    continue;
                }
                // Rest k + 1 shows there what rest k - 1 showed: what came, went.
                *t |= change(&r[k - 1], &r[k + 1], c) <= threshold;
            }
        }
    }
    let masked: Vec<usize> = (0..cells).filter(|&c| transient[c]).collect();
    let hidden_change = changes.iter().enumerate().find_map(|(d, pairs)| {
        pairs.iter().enumerate().find_map(|(k, _)| {
            let any = (0..cells).any(|c| changed(d, k, c));
            let seen = (0..cells).any(|c| changed(d, k, c) && !transient[c]);
            (any && !seen).then_some((d, k, k + 1))
        })
    });
    let used = !masked.is_empty() && hidden_change.is_none();
    let report = MaskReport {
        grid,
        transient_cells: masked.len(),
        change_threshold: threshold,
        used,
        hidden_change: if masked.is_empty() {
            None
        } else {
            hidden_change
        },
    };
    let mask = TransientMask {
        grid,
        cells: if used { masked } else { Vec::new() },
    };
    Some((mask, report))
}

impl TransientMask {
    /// No cell masked: frames pass unchanged.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The pixel rectangle `(rows, cols)` of cell `c` in a frame of `h x w` pixels.
    fn bounds(
        &self,
        c: usize,
        h: usize,
        w: usize,
    ) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let g = self.grid;
        let (gy, gx) = (c / g, c % g);
        (gy * h / g..(gy + 1) * h / g, gx * w / g..(gx + 1) * w / g)
    }

    /// Fills the masked cells of `frame` (cropped) with the same pixels of `reference`
    /// (cropped the same way). The two must have one shape, at least `grid` pixels a side.
    pub fn fill(
        &self,
        mut frame: ArrayViewMut3<'_, u8>,
        reference: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<()> {
        let (h, w, c) = frame.dim();
        if reference.dim() != (h, w, c) || h < self.grid || w < self.grid {
            return Err(super::Error::MaskReference {
                frame: vec![h, w, c],
                reference: reference.shape().to_vec(),
                grid: self.grid,
            });
        }
        for &cell in &self.cells {
            let (rows, cols) = self.bounds(cell, h, w);
            let r = ndarray::s![rows, cols, ..];
            frame.slice_mut(r).assign(&reference.slice(r));
        }
        Ok(())
    }

    /// [`Self::fill`] on a copy.
    pub fn filled(
        &self,
        frame: ArrayView3<'_, u8>,
        reference: ArrayView3<'_, u8>,
    ) -> crate::infer::Result<Array3<u8>> {
        let mut out = frame.to_owned();
        self.fill(out.view_mut(), reference)?;
        Ok(out)
    }

    /// [`Self::fill`] for thumbnails of this mask's grid: the masked cells of every row of
    /// `thumbs` take the reference thumbnail's values (what a thumbnail of the filled
    /// frames would give, bit for bit).
    pub fn fill_thumbnails(&self, thumbs: &mut Array2<f32>, reference: ArrayView1<'_, f32>) {
        for mut row in thumbs.rows_mut() {
            for &c in &self.cells {
                for k in 0..3 {
                    row[3 * c + k] = reference[3 * c + k];
                }
            }
        }
    }

    /// Checks the mask against a thumbnail dimension, for a loaded artefact.
    pub fn check(&self) -> Result<(), String> {
        if self.grid == 0 || self.grid > 256 {
            return Err(format!("grid {} is not 1 to 256", self.grid));
        }
        if let Some(c) = self.cells.iter().find(|&&c| c >= self.grid * self.grid) {
            return Err(format!("cell {c} lies outside a {0}x{0} grid", self.grid));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer::ThumbnailEmbedder;
    use ndarray::Array3;

    /// A take's thumbnails on a 2x2 grid (one grey level per cell, `N` = 4) or a 3x3 grid
    /// (`N` = 9): each rest held for 10 frames, joined by 6 frames of linear motion.
    fn take<const N: usize>(rests: &[[f32; N]]) -> Array2<f32> {
        let mut rows: Vec<[f32; N]> = Vec::new();
        for (k, r) in rests.iter().enumerate() {
            if k > 0 {
                let prev = rests[k - 1];
                for t in 1..=6 {
                    let a = t as f32 / 7.0;
                    rows.push(std::array::from_fn(|c| prev[c] + a * (r[c] - prev[c])));
                }
            }
            rows.extend(std::iter::repeat_n(*r, 10));
        }
        Array2::from_shape_fn((rows.len(), 3 * N), |(i, j)| rows[i][j / 3])
    }

    const BG: f32 = 0.5;

    #[test]
    fn a_cell_the_arm_covers_at_a_rest_and_leaves_or_covers_otherwise_is_masked() {
        // Cell 0: the arm over it at rest 1 only (back at rest 2). Cell 1: a block arrives
        // at rest 1 and stays. Cell 2: the arm at rest 1, then a block that stays (a stack's
        // next block where the arm rested): kept. Cell 3: new content at every rest (a
        // stack growing, or an arm in a new pose each time): kept. Cell 6: the arm at rest
        // 2 only. Cells 4 and 5: blocks arriving at rests 2 and 3.
        let t = take(&[
            [BG, BG, BG, BG, BG, BG, BG, BG, BG],
            [0.1, 0.9, 0.1, 0.2, BG, BG, BG, BG, BG],
            [BG, 0.9, 0.8, 0.4, 0.3, BG, 0.1, BG, BG],
            [BG, 0.9, 0.8, 0.7, 0.3, 0.6, BG, BG, BG],
        ]);
        let (mask, report) = learn(&[t], 3).unwrap();
        assert_eq!(mask.cells, vec![0, 6]);
        assert!(report.used && report.transient_cells == 2, "{report:?}");
        // Control: the same take without the arm masks nothing.
        let plain = take(&[
            [BG, BG, BG, BG, BG, BG, BG, BG, BG],
            [BG, 0.9, BG, BG, BG, BG, BG, BG, BG],
            [BG, 0.9, 0.8, BG, 0.3, BG, BG, BG, BG],
            [BG, 0.9, 0.8, BG, 0.3, 0.6, BG, BG, BG],
        ]);
        let (mask, report) = learn(&[plain], 3).unwrap();
        assert!(mask.is_empty() && !report.used, "{report:?}");
    }

    #[test]
    fn a_mask_that_would_hide_a_sub_goal_is_not_used() {
        // Between rests 1 and 2 only the arm's cell changes back: masked, that change
        // would be invisible, so nothing is masked and the report names the rests.
        let t = take(&[[BG, BG, BG, BG], [0.1, 0.9, BG, BG], [BG, 0.9, BG, BG]]);
        let (mask, report) = learn(&[t], 2).unwrap();
        assert!(mask.is_empty(), "{mask:?}");
        assert_eq!(report.transient_cells, 1);
        assert_eq!(report.hidden_change, Some((0, 1, 2)));
        assert!(!report.used);
    }

    #[test]
    fn filling_thumbnails_is_the_thumbnail_of_the_filled_frames() {
        let frame = Array3::from_shape_fn((13, 11, 3), |(r, c, k)| (r * 17 + c * 5 + k * 29) as u8);
        let reference = Array3::from_shape_fn((13, 11, 3), |(r, c, k)| (r * 3 + c * 41 + k) as u8);
        let mask = TransientMask {
            grid: 4,
            cells: vec![0, 5, 15],
        };
        let filled = mask.filled(frame.view(), reference.view()).unwrap();
        let mut e = ThumbnailEmbedder::new(4).unwrap();
        let of_filled = e.embed_frames(&[filled.view()]).unwrap();
        let mut thumbs = e.embed_frames(&[frame.view()]).unwrap();
        let reference_thumb = e.embed_frames(&[reference.view()]).unwrap();
        mask.fill_thumbnails(&mut thumbs, reference_thumb.row(0));
        assert_eq!(thumbs, of_filled);
        // Unmasked cells keep the frame's pixels, masked ones take the reference's.
        assert_eq!(filled[[12, 10, 0]], reference[[12, 10, 0]]);
        assert_eq!(filled[[0, 10, 2]], frame[[0, 10, 2]]);
        // A reference of another size is an error naming both shapes.
        let small = Array3::<u8>::zeros((5, 5, 3));
        let e = mask
            .filled(frame.view(), small.view())
            .unwrap_err()
            .to_string();
        assert!(e.contains("[13, 11, 3]") && e.contains("[5, 5, 3]"), "{e}");
    }
}
