//! Cluster means mu_i (eq. 3) and prototypical states s_i* (eq. 4).

use ndarray::{Array1, ArrayView2};
use serde::{Deserialize, Serialize};

use super::dbscan::Clustering;

/// The prototypical state `s_i* = argmin_{s in C_i} ||phi(s) - mu_i||` of cluster `C_i`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prototype {
    /// DBSCAN's id of the cluster.
    pub cluster: usize,
    /// Row of the prototype in the stacked features of all demonstrations.
    pub index: usize,
    /// Demonstration and frame of the prototype.
    pub demo: usize,
    pub frame: usize,
    /// `|C_i|`.
    pub size: usize,
    /// `||phi(s_i*) - mu_i||`.
    pub distance_to_mean: f64,
    /// `phi(s_i*)`, in the space the clustering ran in.
    pub feature: Vec<f64>,
}

/// The prototype of every cluster, in cluster order. `frame_of[r]` is the
/// `(demo, frame)` of row `r` of `points`. Ties in eq. 4 go to the earliest frame.
pub fn prototypes(
    points: ArrayView2<'_, f64>,
    clustering: &Clustering,
    frame_of: &[(usize, usize)],
) -> Vec<Prototype> {
    (0..clustering.num_clusters)
        .map(|c| {
            let members = clustering.members(c);
            // eq. 3: mu_i = (1 / |C_i|) sum phi(s).
            let mut mu = Array1::<f64>::zeros(points.ncols());
            for &m in &members {
                mu += &points.row(m);
            }
            mu /= members.len() as f64;
            // eq. 4: the member closest to the mean.
            let (best, d2) = members
                .iter()
                .map(|&m| {
                    (
                        m,
                        points
                            .row(m)
                            .iter()
                            .zip(mu.iter())
                            .map(|(a, b)| (a - b) * (a - b))
                            .sum::<f64>(),
                    )
                })
                .fold((usize::MAX, f64::INFINITY), |acc, (m, d)| {
                    if d < acc.1 {
                        (m, d)
                    } else {
                        acc
                    }
                });
            Prototype {
                cluster: c,
                index: best,
                demo: frame_of[best].0,
                frame: frame_of[best].1,
                size: members.len(),
                distance_to_mean: d2.sqrt(),
                feature: points.row(best).to_vec(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn prototype_is_the_member_nearest_the_mean() {
        let x = array![
            [0.0, 0.0],
            [1.0, 0.0],
            [0.4, 0.1],
            [9.0, 9.0],
            [10.0, 10.0],
            [11.0, 11.0]
        ];
        let c = Clustering {
            labels: vec![Some(0), Some(0), Some(0), Some(1), Some(1), Some(1)],
            core: vec![true; 6],
            num_clusters: 2,
        };
        let frames: Vec<_> = (0..6).map(|i| (i / 3, i % 3)).collect();
        let p = prototypes(x.view(), &c, &frames);
        assert_eq!((p[0].index, p[0].size), (2, 3));
        assert_eq!((p[1].index, p[1].demo, p[1].frame), (4, 1, 1));
        assert!(p[1].distance_to_mean < 1e-12);
    }
}
