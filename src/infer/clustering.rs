//! DBSCAN's checked parameters and its result, the types both neighbour searches share.
//!
//! The projected index ([`super::neighbours`]) clusters without listing neighbourhoods, and
//! [`super::dbscan`] runs DBSCAN on it, on a KD-tree or by brute force. Both take
//! [`DbscanParams`] and return a [`Clustering`] from here, so the index never names DBSCAN:
//! `clustering` <- `neighbours` <- `dbscan`.

use serde::{Deserialize, Serialize};

use super::Error;

/// Checked DBSCAN parameters: `eps > 0` finite and `min_points >= 1`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DbscanParams {
    eps: f64,
    min_points: usize,
}

impl DbscanParams {
    /// Validates the parameters.
    pub fn new(eps: f64, min_points: usize) -> crate::infer::Result<Self> {
        if !(eps.is_finite() && eps > 0.0) {
            return Err(Error::InvalidParameter {
                name: "eps",
                value: eps.to_string(),
                reason: "DBSCAN's radius must be a positive finite number".into(),
            });
        }
        if min_points == 0 {
            return Err(Error::InvalidParameter {
                name: "min_points",
                value: "0".into(),
                reason: "a dense region needs at least 1 point".into(),
            });
        }
        Ok(DbscanParams { eps, min_points })
    }

    pub fn eps(&self) -> f64 {
        self.eps
    }

    pub fn min_points(&self) -> usize {
        self.min_points
    }
}

/// The result of DBSCAN.
#[derive(Clone, Debug, PartialEq)]
pub struct Clustering {
    /// Cluster of each point; `None` is noise.
    pub labels: Vec<Option<usize>>,
    /// Whether each point is a core point.
    pub core: Vec<bool>,
    /// Number of clusters `k`.
    pub num_clusters: usize,
}

impl Clustering {
    /// The members of cluster `c`, ascending.
    pub fn members(&self, c: usize) -> Vec<usize> {
        (0..self.labels.len())
            .filter(|&i| self.labels[i] == Some(c))
            .collect()
    }

    /// Number of noise points.
    pub fn noise(&self) -> usize {
        self.labels.iter().filter(|l| l.is_none()).count()
    }
}
