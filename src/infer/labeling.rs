//! The labeling function L(s) = { p_i : ||phi(s) - phi(s_i*)|| < kappa } (eq. 5).
//!
//! A state merged from the clusters of several takes (step 4b of the parameter choice)
//! keeps the prototype of each of them: `p_i` is true within kappa of any of its
//! prototypes, the distance to `p_i` being the distance to the nearest one.

use std::borrow::Cow;

use ndarray::{Array1, Array2, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

use super::neighbours::euclidean;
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
    /// Further prototypes `(i, phi)` of proposition `p_i`: the take views, one per
    /// demonstration dwelling in state `u_i` when several do (none with one demonstration).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub take_prototypes: Vec<(usize, Vec<f64>)>,
}

impl LabelingFunction {
    /// Maps a raw embedding into the space the prototypes live in.
    pub fn project(&self, phi: ArrayView1<'_, f64>) -> Array1<f64> {
        match &self.pca {
            Some(p) => p.project(phi),
            None => phi.to_owned(),
        }
    }

    /// `||x - phi(s_i*)||` for every proposition (to its nearest prototype), `x` already projected.
    pub fn distances(&self, x: ArrayView1<'_, f64>) -> Vec<f64> {
        let x = contiguous(x);
        let mut out: Vec<f64> = self.prototypes.iter().map(|p| euclidean(p, &x)).collect();
        for (i, p) in &self.take_prototypes {
            if let Some(o) = out.get_mut(*i) {
                *o = o.min(euclidean(p, &x));
            }
        }
        out
    }

    /// [`Self::distances`] of every row of `points` (already projected), computed once:
    /// row `r`, column `i` is the distance of frame `r` to proposition `p_i`.
    pub fn distance_matrix(&self, points: ArrayView2<'_, f64>) -> Array2<f64> {
        let k = self.prototypes.len();
        let mut out = Array2::zeros((points.nrows(), k));
        for (row, mut o) in points.rows().into_iter().zip(out.rows_mut()) {
            for (v, d) in o.iter_mut().zip(self.distances(row)) {
                *v = d;
            }
        }
        out
    }

    /// Half the smallest distance between two prototypes of different propositions
    /// (infinite for one proposition): the largest kappa keeping the propositions
    /// exclusive on every possible frame.
    pub fn separation(&self) -> f64 {
        let all: Vec<(usize, &Vec<f64>)> = self
            .prototypes
            .iter()
            .enumerate()
            .chain(self.take_prototypes.iter().map(|(i, p)| (*i, p)))
            .collect();
        let mut best = f64::INFINITY;
        for (k, (i, a)) in all.iter().enumerate() {
            for (j, b) in &all[k + 1..] {
                if i != j {
                    best = best.min(euclidean(a, b));
                }
            }
        }
        0.5 * best
    }

    /// `L(s)` from the frame's [`Self::distances`]: the propositions strictly within kappa.
    pub fn label_from_distances(&self, distances: &[f64]) -> Vec<PropositionId> {
        distances
            .iter()
            .enumerate()
            .filter(|(_, d)| **d < self.kappa)
            .map(|(i, _)| PropositionId(i))
            .collect()
    }

    /// `L(s)` for a projected feature `x`: the propositions strictly within kappa.
    pub fn label_projected(&self, x: ArrayView1<'_, f64>) -> Vec<PropositionId> {
        self.label_from_distances(&self.distances(x))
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

/// `x` as a slice, copied only when its elements are not contiguous.
fn contiguous<'a>(x: ArrayView1<'a, f64>) -> Cow<'a, [f64]> {
    match x.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(x.to_vec()),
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
            take_prototypes: Vec::new(),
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

    #[test]
    fn take_prototypes_widen_their_proposition_and_its_separation() {
        let l = LabelingFunction {
            prototypes: vec![vec![0.0, 0.0], vec![10.0, 0.0]],
            kappa: 1.0,
            pca: None,
            take_prototypes: vec![(0, vec![4.0, 0.0])],
        };
        assert_eq!(l.distances(array![3.5, 0.0].view()), vec![0.5, 6.5]);
        assert_eq!(l.label(array![3.5, 0.0].view()), vec![PropositionId(0)]);
        assert_eq!(l.separation(), 3.0);
    }
}
