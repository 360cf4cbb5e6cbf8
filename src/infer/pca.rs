//! Principal component analysis of the embeddings (nalgebra SVD), to a few dimensions.

use nalgebra::DMatrix;
use ndarray::{Array1, Array2, ArrayView1, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

use super::Error;

/// A fitted PCA: `y = W (x - mean)` with the `dim` leading principal directions as rows of `W`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Pca {
    mean: Vec<f64>,
    /// `dim x input_dim`, row-major.
    components: Vec<Vec<f64>>,
    /// Variance explained by each component.
    pub explained_variance: Vec<f64>,
}

impl Pca {
    /// Fits the `dim` leading components of the rows of `x` (SVD of the centred data).
    ///
    /// Each component's sign is fixed so that its largest-magnitude entry is positive,
    /// which makes the projection reproducible.
    pub fn fit(x: ArrayView2<'_, f64>, dim: usize) -> crate::infer::Result<Self> {
        let (n, d) = x.dim();
        let max = n.min(d);
        if dim == 0 || dim > max {
            return Err(Error::InvalidParameter {
                name: "pca",
                value: dim.to_string(),
                reason: format!("PCA needs 1 to min(frames, feature dim) = {max} components"),
            });
        }
        let mean: Array1<f64> = x.mean_axis(Axis(0)).ok_or(Error::Pca {
            reason: "no rows".into(),
        })?;
        let centred = &x - &mean;
        let m = DMatrix::from_fn(n, d, |i, j| centred[[i, j]]);
        let svd = m.svd(false, true);
        let v_t = svd.v_t.ok_or(Error::Pca {
            reason: "SVD did not return V".into(),
        })?;
        let mut components = Vec::with_capacity(dim);
        let mut explained = Vec::with_capacity(dim);
        for k in 0..dim {
            let mut row: Vec<f64> = v_t.row(k).iter().copied().collect();
            let big = row
                .iter()
                .copied()
                .fold(0.0f64, |a, v| if v.abs() > a.abs() { v } else { a });
            if big < 0.0 {
                row.iter_mut().for_each(|v| *v = -*v);
            }
            components.push(row);
            let s = svd.singular_values[k];
            explained.push(s * s / (n.max(2) - 1) as f64);
        }
        Ok(Pca {
            mean: mean.to_vec(),
            components,
            explained_variance: explained,
        })
    }

    /// Output dimension.
    pub fn dim(&self) -> usize {
        self.components.len()
    }

    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.mean.len()
    }

    /// Projects one vector.
    pub fn project(&self, x: ArrayView1<'_, f64>) -> Array1<f64> {
        Array1::from_iter(self.components.iter().map(|c| {
            c.iter()
                .zip(x.iter())
                .zip(&self.mean)
                .map(|((w, v), m)| w * (v - m))
                .sum()
        }))
    }

    /// Projects every row of `x`.
    pub fn transform(&self, x: ArrayView2<'_, f64>) -> Array2<f64> {
        let mut out = Array2::zeros((x.nrows(), self.dim()));
        for (i, row) in x.rows().into_iter().enumerate() {
            out.row_mut(i).assign(&self.project(row));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn pca_recovers_the_dominant_direction_and_keeps_distances_in_its_span() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // Points along (1, 2, 2)/3 with tiny noise.
        let x = Array2::from_shape_fn((200, 3), |(i, j)| {
            let t = i as f64 / 10.0;
            t * [1.0, 2.0, 2.0][j] / 3.0 + rng.random_range(-1e-3..1e-3)
        });
        let pca = Pca::fit(x.view(), 1).unwrap();
        let c = &pca.components[0];
        assert!(
            (c[0] - 1.0 / 3.0).abs() < 1e-3 && (c[1] - 2.0 / 3.0).abs() < 1e-3,
            "{c:?}"
        );
        let y = pca.transform(x.view());
        assert!(((y[[199, 0]] - y[[0, 0]]) - 19.9).abs() < 1e-2);
        assert!(Pca::fit(x.view(), 4).is_err());
    }
}
