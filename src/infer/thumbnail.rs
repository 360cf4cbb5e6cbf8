//! A deterministic image embedder needing no network: an area-averaged colour thumbnail.
//!
//! Why a thumbnail and not a colour histogram: the tasks' sub-goals differ in *where*
//! the blocks are (Place-2 and Place-3 move the same colours to different spots), and
//! a histogram forgets position. Averaging each cell of a `grid x grid` partition of
//! the frame (a box filter, then sampling) keeps the layout, is exactly reproducible,
//! removes pixel noise below the cell size, and makes the distance between two frames
//! grow with the area that changed, which is what DBSCAN's epsilon and the labeling
//! threshold kappa are compared with.

use ndarray::{Array2, ArrayView3};

use super::{Embedder, Error};

/// phi(s): mean R, G, B in [0, 1] of each cell of a `grid x grid` partition, cell-major.
#[derive(Clone, Debug)]
pub struct ThumbnailEmbedder {
    grid: usize,
}

impl ThumbnailEmbedder {
    /// A thumbnail of `grid x grid` cells (`dim = 3 grid^2`); 16 is a good default.
    pub fn new(grid: usize) -> crate::infer::Result<Self> {
        if grid == 0 || grid > 256 {
            return Err(Error::InvalidParameter {
                name: "grid",
                value: grid.to_string(),
                reason: "the thumbnail needs 1 to 256 cells per side".into(),
            });
        }
        Ok(ThumbnailEmbedder { grid })
    }

    /// Cells per side.
    pub fn grid(&self) -> usize {
        self.grid
    }
}

impl Default for ThumbnailEmbedder {
    fn default() -> Self {
        ThumbnailEmbedder { grid: 16 }
    }
}

impl Embedder for ThumbnailEmbedder {
    fn dim(&self) -> usize {
        3 * self.grid * self.grid
    }

    fn embed(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
    ) -> std::result::Result<Array2<f32>, crate::embed::Error> {
        self.embed_frames(frames).map_err(crate::embed::Error::new)
    }
}

impl ThumbnailEmbedder {
    /// [`Embedder::embed`] with this module's error type.
    pub fn embed_frames(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
    ) -> crate::infer::Result<Array2<f32>> {
        let g = self.grid;
        let mut out = Array2::<f32>::zeros((frames.len(), self.dim()));
        for (i, frame) in frames.iter().enumerate() {
            let (h, w, c) = frame.dim();
            if c != 3 || h < g || w < g {
                return Err(Error::FrameTooSmall {
                    frame: i,
                    shape: vec![h, w, c],
                    grid: g,
                });
            }
            let mut row = out.row_mut(i);
            for gy in 0..g {
                let (r0, r1) = (gy * h / g, (gy + 1) * h / g);
                for gx in 0..g {
                    let (c0, c1) = (gx * w / g, (gx + 1) * w / g);
                    let mut sum = [0u64; 3];
                    for r in r0..r1 {
                        for col in c0..c1 {
                            for (k, s) in sum.iter_mut().enumerate() {
                                *s += u64::from(frame[[r, col, k]]);
                            }
                        }
                    }
                    let n = ((r1 - r0) * (c1 - c0)) as f64 * 255.0;
                    for (k, s) in sum.iter().enumerate() {
                        row[(gy * g + gx) * 3 + k] = (*s as f64 / n) as f32;
                    }
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    #[test]
    fn thumbnail_averages_cells_and_keeps_position() {
        let mut e = ThumbnailEmbedder::new(2).unwrap();
        let mut a = Array3::<u8>::zeros((4, 4, 3));
        // A white 2x2 square in the top-left cell.
        for r in 0..2 {
            for c in 0..2 {
                for k in 0..3 {
                    a[[r, c, k]] = 255;
                }
            }
        }
        let mut b = Array3::<u8>::zeros((4, 4, 3));
        b.slice_mut(ndarray::s![2..4, 2..4, ..]).fill(255);
        let f = e.embed(&[a.view(), b.view()]).unwrap();
        assert_eq!(f.dim(), (2, 12));
        assert_eq!(&f.row(0).to_vec()[..3], &[1.0, 1.0, 1.0]);
        assert_eq!(f.row(0)[9], 0.0);
        assert_eq!(f.row(1)[9], 1.0);
        // Same colours, different place: far apart (a histogram would say 0).
        let d: f32 = f
            .row(0)
            .iter()
            .zip(f.row(1))
            .map(|(x, y)| (x - y).powi(2))
            .sum();
        assert!((d - 6.0).abs() < 1e-6);
        assert!(e.embed(&[Array3::<u8>::zeros((1, 4, 3)).view()]).is_err());
    }
}
