//! The labeling function L(s) = { p_i : ||phi(s) - phi(s_i*)|| < kappa } (eq. 5), and the transition test the agent's loop labels with.
//!
//! A state merged from the clusters of several takes (step 4b of the parameter choice)
//! keeps the prototype of each of them: `p_i` is true within kappa of any of its
//! prototypes, the distance to `p_i` being the distance to the nearest one.
//!
//! Eq. 5 compares a whole frame with each prototype. A frame whose blocks not yet moved
//! lie elsewhere than in the demonstrations is far from every prototype, beyond kappa, and
//! the machine misses the sub-goal. The transition test ([`LabelingFunction::transition`])
//! instead asks, in RM state `u`, whether the frame has moved from `u`'s prototype towards
//! the prototype of a state `u` has a transition to. Whatever differs from both prototypes
//! alike (blocks at other starts, the same in both) adds the same amount to both squared
//! distances and cancels; only what tells the two states apart decides.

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

/// How the labeling function in an agent's loop decides, after a step from RM state `u`,
/// which proposition holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LabelingMode {
    /// The paper's eq. 5: every proposition within kappa of the frame, `u` not consulted.
    Eq5,
    /// The transition test ([`LabelingFunction::transition`]) between `u` and the states it
    /// has transitions to.
    #[default]
    Transition,
}

impl LabelingMode {
    /// `eq5` or `transition`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "eq5" => Some(LabelingMode::Eq5),
            "transition" => Some(LabelingMode::Transition),
            _ => None,
        }
    }

    /// The name [`LabelingMode::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            LabelingMode::Eq5 => "eq5",
            LabelingMode::Transition => "transition",
        }
    }
}

/// The share of the way from the current state's prototype to a successor's that a frame
/// must have gone, projected on the line between them, for the transition test to fire.
/// 1/2 is the bisector (nearer the successor than the current state). A block that left its
/// start without reaching its goal (put down elsewhere) shows only the part of what tells
/// the two states apart that its start holds; in the front camera's perspective a start
/// nearer the camera holds most of it, and such frames measured 0.68-0.82 on Place-2, where
/// blocks placed at their goals measured 0.99-1.00 (`rmi compare --layouts 10 --decoys`);
/// hence 0.9.
pub const TRANSITION_SHARE: f64 = 0.9;

impl LabelingFunction {
    /// Proposition `i`'s prototype (its own or a take view) nearest to `x`.
    fn nearest_prototype<'a>(&'a self, i: usize, x: &[f64]) -> Option<&'a [f64]> {
        std::iter::once(self.prototypes.get(i)?.as_slice())
            .chain(
                self.take_prototypes
                    .iter()
                    .filter(|(j, _)| *j == i)
                    .map(|(_, p)| p.as_slice()),
            )
            .min_by(|a, b| euclidean(a, x).total_cmp(&euclidean(b, x)))
    }

    /// The share `t` of the way from `from`'s prototype `a` to `to`'s prototype `b` that the
    /// projected feature `x` has gone: `t = <x - a, b - a> / ||b - a||^2` (0 at `a`, 1 at
    /// `b`), with `a` and `b` each the proposition's prototype nearest to `x`. Equivalently
    /// `||x - a||^2 - ||x - b||^2 = (2t - 1) ||b - a||^2`: components of `x` off the line
    /// from `a` to `b` do not change it. `None` for an unknown proposition or equal prototypes.
    pub fn transition_share(
        &self,
        x: ArrayView1<'_, f64>,
        from: PropositionId,
        to: PropositionId,
    ) -> Option<f64> {
        let x = contiguous(x);
        let a = self.nearest_prototype(from.0, &x)?;
        let b = self.nearest_prototype(to.0, &x)?;
        let (mut num, mut den) = (0.0, 0.0);
        for ((xi, ai), bi) in x.iter().zip(a).zip(b) {
            num += (xi - ai) * (bi - ai);
            den += (bi - ai) * (bi - ai);
        }
        (den > 0.0).then(|| num / den)
    }

    /// The state the frame shows, judged from `from`'s prototype: among the propositions
    /// `to` whose [`Self::transition_share`] is at least [`TRANSITION_SHARE`], the one with
    /// the least residual off the line from `a` to `b`, `||x - a - t (b - a)||`. The share
    /// alone cannot tell two targets apart that both explain the change the frame shows
    /// (a block placed while another went back to its start matches the goal's share and
    /// the other branch's state's alike); what the frame shows beyond it can. `x` is
    /// projected.
    pub fn scene_match(
        &self,
        x: ArrayView1<'_, f64>,
        from: PropositionId,
        to: &[PropositionId],
    ) -> Option<PropositionId> {
        let xs = contiguous(x);
        let a = self.nearest_prototype(from.0, &xs)?;
        to.iter()
            .filter(|&&p| p != from)
            .filter_map(|&p| {
                let t = self.transition_share(x, from, p)?;
                let b = self.nearest_prototype(p.0, &xs)?;
                let residual: f64 = xs
                    .iter()
                    .zip(a)
                    .zip(b)
                    .map(|((xi, ai), bi)| {
                        let r = xi - ai - t * (bi - ai);
                        r * r
                    })
                    .sum();
                tracing::debug!(from = from.0, to = p.0, share = t, residual, "scene match");
                (t >= TRANSITION_SHARE).then_some((p, residual))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
    }

    /// The transition test in the RM state whose proposition is `from`, among the
    /// propositions `to` of the states it has transitions to: the one whose
    /// [`Self::transition_share`] is largest, if it is at least [`TRANSITION_SHARE`]; `None`
    /// (no transition) otherwise. `x` is projected.
    pub fn transition(
        &self,
        x: ArrayView1<'_, f64>,
        from: PropositionId,
        to: &[PropositionId],
    ) -> Option<PropositionId> {
        to.iter()
            .filter(|&&p| p != from)
            .filter_map(|&p| self.transition_share(x, from, p).map(|t| (p, t)))
            .inspect(|(p, t)| {
                tracing::debug!(from = from.0, to = p.0, share = t, "transition test")
            })
            .filter(|(_, t)| *t >= TRANSITION_SHARE)
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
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
    fn the_scene_match_takes_the_target_that_explains_the_whole_frame() {
        // Axis 0: block B placed; axis 1: block A back at its start. From the state with A
        // placed (origin), the goal shows B placed; the other branch's state shows B placed
        // and A back.
        let l = LabelingFunction {
            prototypes: vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![1.0, 1.0]],
            kappa: 0.1,
            pca: None,
            take_prototypes: Vec::new(),
        };
        let (from, goal, other) = (PropositionId(0), PropositionId(1), PropositionId(2));
        // B placed, A back: both shares reach 1, the other branch explains the frame.
        let x = array![1.0, 1.0];
        assert_eq!(l.transition(x.view(), from, &[goal]), Some(goal));
        assert_eq!(l.scene_match(x.view(), from, &[goal, other]), Some(other));
        // B placed, A where it was: the goal (the other's share is 0.5).
        let x = array![1.0, 0.05];
        assert_eq!(l.scene_match(x.view(), from, &[goal, other]), Some(goal));
        // Nothing changed: no target.
        assert_eq!(
            l.scene_match(array![0.02, 0.0].view(), from, &[goal, other]),
            None
        );
    }

    #[test]
    fn the_transition_test_ignores_what_both_states_share() {
        // u0's prototype at the origin, u1's one unit along x, u2's along y.
        let l = LabelingFunction {
            prototypes: vec![
                vec![0.0, 0.0, 0.0],
                vec![1.0, 0.0, 0.0],
                vec![0.0, 1.0, 0.0],
            ],
            kappa: 0.4,
            pca: None,
            take_prototypes: Vec::new(),
        };
        let (p0, p1, p2) = (PropositionId(0), PropositionId(1), PropositionId(2));
        // At u1's prototype but far along a third axis (blocks elsewhere than in the
        // demonstrations): eq. 5 sees nothing, the transition test sees u1.
        let x = array![1.0, 0.0, 5.0];
        assert!(l.label(x.view()).is_empty());
        assert_eq!(l.transition_share(x.view(), p0, p1), Some(1.0));
        assert_eq!(l.transition(x.view(), p0, &[p1, p2]), Some(p1));
        // Half way (a block off its start but not at its goal): no transition.
        let half = array![0.5, 0.0, 5.0];
        assert_eq!(l.transition(half.view(), p0, &[p1, p2]), None);
        // Still at u0 with the same offset: none either; and the largest share wins.
        assert_eq!(
            l.transition(array![0.0, 0.1, 5.0].view(), p0, &[p1, p2]),
            None
        );
        assert_eq!(
            l.transition(array![0.8, 0.9, 0.0].view(), p0, &[p1, p2]),
            Some(p2)
        );
        // The test is relative to the current state: from u1, u1's own prototype is no move.
        assert_eq!(l.transition(x.view(), p1, &[p1]), None);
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
