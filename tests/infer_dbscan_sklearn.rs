//! DBSCAN against scikit-learn on the same points: same core points, same clusters up to renaming.

#[path = "../benches/dbscan_common/sklearn.rs"]
#[allow(dead_code)]
mod sklearn;

use std::collections::HashMap;

use ndarray::Array2;
use rand::{Rng, SeedableRng};
mod synthetic_util;
use rmi::infer::{
    dbscan, radius_neighbours, DbscanParams, Embedder, NeighbourSearch, Pca, ThumbnailEmbedder,
};
use synthetic_util::SyntheticTask;

fn blobs(seed: u64, n: usize, dim: usize) -> Array2<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vec<f64>> = (0..5)
        .map(|_| (0..dim).map(|_| rng.random_range(-10.0..10.0)).collect())
        .collect();
    Array2::from_shape_fn((n, dim), |(i, j)| {
        if i % 10 == 9 {
            rng.random_range(-12.0..12.0)
        } else {
            centres[i % 5][j] + rng.random_range(-1.0..1.0) * rng.random_range(0.0..1.5)
        }
    })
}

fn video_points() -> Array2<f64> {
    let task = SyntheticTask {
        noise: 10,
        ..SyntheticTask::place(3)
    };
    let mut e = ThumbnailEmbedder::default();
    let mut rows = Vec::new();
    for (i, o) in task.orders().iter().enumerate() {
        let d = task.render(o, i as u64);
        let views: Vec<_> = d.frames.iter().map(|f| f.view()).collect();
        rows.push(e.embed(&views).unwrap().mapv(f64::from));
    }
    let views: Vec<_> = rows.iter().map(|r| r.view()).collect();
    let x = ndarray::concatenate(ndarray::Axis(0), &views).unwrap();
    Pca::fit(x.view(), 6).unwrap().transform(x.view())
}

/// Core flags equal; cluster labels equal up to a one-to-one renaming; a border point may
/// differ only when it is within eps of core points of two or more clusters.
fn assert_same_as_sklearn(x: &Array2<f64>, eps: f64, min_points: usize, what: &str) {
    let Some(py) = sklearn::python() else {
        eprintln!("RMI_PYTHON is not set (source ~/.cache/rmi/env.sh): skipping the scikit-learn comparison");
        return;
    };
    let r = sklearn::sklearn_dbscan(&py, x.view(), eps, min_points, 1, 1).unwrap();
    let nb = radius_neighbours(x.view(), eps, NeighbourSearch::BruteForce).unwrap();
    let searches: &[NeighbourSearch] = if x.ncols() <= rmi::infer::dbscan::MAX_KD_DIM {
        &[
            NeighbourSearch::KdTree,
            NeighbourSearch::Projected,
            NeighbourSearch::BruteForce,
        ]
    } else {
        &[NeighbourSearch::Projected, NeighbourSearch::BruteForce]
    };
    for &search in searches {
        let ours = dbscan(
            x.view(),
            DbscanParams::new(eps, min_points).unwrap(),
            search,
        )
        .unwrap();
        assert_eq!(ours.core, r.core, "{what} {search:?}: core points differ");
        let mut fwd: HashMap<usize, i64> = HashMap::new();
        let mut back: HashMap<i64, usize> = HashMap::new();
        let mut ambiguous_differences = 0;
        for i in 0..x.nrows() {
            match (ours.labels[i], r.labels[i]) {
                (None, -1) => {}
                (Some(a), b) if b >= 0 && ours.core[i] => {
                    assert_eq!(
                        *fwd.entry(a).or_insert(b),
                        b,
                        "{what}: cluster {a} maps to two sklearn clusters"
                    );
                    assert_eq!(
                        *back.entry(b).or_insert(a),
                        a,
                        "{what}: sklearn cluster {b} maps to two of ours"
                    );
                }
                (a, b) => {
                    // A border (or noise) point: check after the renaming is known.
                    let _ = (a, b);
                }
            }
        }
        #[allow(clippy::needless_range_loop)]
        for i in 0..x.nrows() {
            if ours.core[i] {
                continue;
            }
            let agree = match (ours.labels[i], r.labels[i]) {
                (None, -1) => true,
                (Some(a), b) => fwd.get(&a) == Some(&b),
                (None, _) => false,
            };
            if !agree {
                let clusters: std::collections::BTreeSet<usize> = nb[i]
                    .iter()
                    .filter(|&&j| ours.core[j])
                    .filter_map(|&j| ours.labels[j])
                    .collect();
                assert!(
                    clusters.len() >= 2,
                    "{what} {search:?}: border point {i} differs but only one cluster reaches it"
                );
                ambiguous_differences += 1;
            }
        }
        assert_eq!(ours.num_clusters, fwd.len(), "{what}: cluster counts");
        assert!(
            ours.num_clusters >= 2,
            "{what}: the test needs clusters to compare"
        );
        eprintln!("{what} {search:?}: {} clusters, {} noise, {ambiguous_differences} order-dependent border differences", ours.num_clusters, ours.noise());
    }
}

#[test]
fn blobs_in_2_3_and_5_dimensions_match_sklearn() {
    for (seed, dim) in [(1u64, 2usize), (2, 3), (3, 5)] {
        let x = blobs(seed, 2000, dim);
        assert_same_as_sklearn(&x, 0.35 * (dim as f64).sqrt(), 8, &format!("blobs {dim}-d"));
    }
}

#[test]
fn blobs_in_16_dimensions_match_sklearn() {
    // Above the KD-tree's dimensions: the projected index and brute force.
    let x = blobs(4, 3000, 16);
    assert_same_as_sklearn(&x, 2.2, 8, "blobs 16-d");
}

#[test]
fn synthetic_video_embeddings_match_sklearn() {
    let x = video_points();
    assert_same_as_sklearn(&x, 0.3, 16, "place-3 video, PCA 6");
}
