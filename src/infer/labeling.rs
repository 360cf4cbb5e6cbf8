//! The labeling function L(s) = { p_i : ||phi(s) - phi(s_i*)|| < kappa } (eq. 5).

use ndarray::{Array1, ArrayView1};
use serde::{Deserialize, Serialize};

use super::pca::Pca;
use crate::rm::PropositionId;

/// `L(s)` of eq. 5 over the propositions `p_0 .. p_{k-1}` of the prototypes, with the
/// projection (PCA) the clustering used, so it applies to raw embeddings `phi(s)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LabelingFunction {
    /// `phi(s_i*)` of each proposition `p_i`, in the clustering space.
    pub prototypes: Vec<Vec<f64>>,
    /// The threshold kappa.
    pub kappa: f64,
    /// The PCA applied to `phi(s)` before comparing, if any.
    pub pca: Option<Pca>,
}

impl LabelingFunction {
    /// Maps a raw embedding into the space the prototypes live in.
    pub fn project(&self, phi: ArrayView1<'_, f64>) -> Array1<f64> {
        match &self.pca {
            Some(p) => p.project(phi),
            None => phi.to_owned(),
        }
    }

    /// `||x - phi(s_i*)||` for every proposition, `x` already projected.
    pub fn distances(&self, x: ArrayView1<'_, f64>) -> Vec<f64> {
        self.prototypes
            .iter()
            .map(|p| {
                p.iter()
                    .zip(x.iter())
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }

    /// `L(s)` for a projected feature `x`: the propositions strictly within kappa.
    pub fn label_projected(&self, x: ArrayView1<'_, f64>) -> Vec<PropositionId> {
        self.distances(x)
            .into_iter()
            .enumerate()
            .filter(|(_, d)| *d < self.kappa)
            .map(|(i, _)| PropositionId(i))
            .collect()
    }

    /// `L(s)` for an embedder's output row (f32), as [`Embedder::embed`](super::Embedder::embed) returns it.
    pub fn label_embedding(&self, phi: ArrayView1<'_, f32>) -> Vec<PropositionId> {
        self.label(phi.mapv(f64::from).view())
    }

    /// `L(s)` for a raw embedding `phi(s)`.
    pub fn label(&self, phi: ArrayView1<'_, f64>) -> Vec<PropositionId> {
        self.label_projected(self.project(phi).view())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn label_is_strictly_within_kappa() {
        let l = LabelingFunction {
            prototypes: vec![vec![0.0, 0.0], vec![2.0, 0.0]],
            kappa: 1.0,
            pca: None,
        };
        assert_eq!(l.label(array![0.5, 0.0].view()), vec![PropositionId(0)]);
        assert!(l.label(array![1.0, 0.0].view()).is_empty());
        assert_eq!(l.label(array![1.9, 0.1].view()), vec![PropositionId(1)]);
        let wide = LabelingFunction { kappa: 1.5, ..l };
        assert_eq!(
            wide.label(array![1.0, 0.0].view()),
            vec![PropositionId(0), PropositionId(1)]
        );
    }
}
