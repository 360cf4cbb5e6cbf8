//! DBSCAN (Ester et al. 1996) on a kiddo KD-tree or by brute force, and k-distances.
//!
//! The cluster expansion follows scikit-learn's `DBSCAN`: a point is a core point when
//! at least `min_points` points, itself included, lie within `eps` (distance `<= eps`);
//! clusters are grown from the unlabelled core points in index order, so cluster ids
//! and the cluster a border point joins (the first cluster to reach it) are the same
//! as scikit-learn's on the same points.
//!
//! kiddo measures squared Euclidean distance, so the radius given to it is `eps^2`.
//! It needs the dimension at compile time: [`NeighbourSearch::KdTree`] is
//! monomorphised for 1 to [`MAX_KD_DIM`] (16) dimensions; beyond a few dozen
//! dimensions KD-trees degrade to a linear scan, and [`NeighbourSearch::Auto`] uses the exact projected index of
//! [`super::neighbours`] (leader balls and a KD-tree on the leading principal
//! directions, near-linear on videos). [`NeighbourSearch::BruteForce`] (blocked
//! Gram-matrix distances in f64) is the quadratic reference it is tested against.

use std::num::NonZero;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use ndarray::{s, Array1, ArrayView2, Axis};
use serde::{Deserialize, Serialize};

pub use super::clustering::{Clustering, DbscanParams};
use super::neighbours::NeighbourIndex;
use super::Error;

/// Highest dimension the KD-tree search is compiled for.
pub const MAX_KD_DIM: usize = 16;

/// How neighbours are found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum NeighbourSearch {
    /// KD-tree up to [`MAX_KD_DIM`] dimensions, the projected index above.
    #[default]
    Auto,
    /// kiddo's immutable KD-tree (handles many identical points).
    KdTree,
    /// [`super::neighbours::NeighbourIndex`]: exact, any dimension.
    Projected,
    /// All pairwise distances.
    BruteForce,
}

fn resolve(search: NeighbourSearch, dim: usize) -> crate::infer::Result<NeighbourSearch> {
    match search {
        NeighbourSearch::Auto if (1..=MAX_KD_DIM).contains(&dim) => Ok(NeighbourSearch::KdTree),
        NeighbourSearch::Auto => Ok(NeighbourSearch::Projected),
        NeighbourSearch::KdTree if !(1..=MAX_KD_DIM).contains(&dim) => {
            Err(Error::KdTreeDimension {
                dim,
                max: MAX_KD_DIM,
            })
        }
        s => Ok(s),
    }
}

macro_rules! with_dim {
    ($dim:expr, $f:ident, $($arg:expr),*) => {
        match $dim {
            1 => $f::<1, 32>($($arg),*),
            2 => $f::<2, 32>($($arg),*),
            3 => $f::<3, 32>($($arg),*),
            4 => $f::<4, 32>($($arg),*),
            5 => $f::<5, 32>($($arg),*),
            6 => $f::<6, 32>($($arg),*),
            7 => $f::<7, 32>($($arg),*),
            8 => $f::<8, 32>($($arg),*),
            9 => $f::<9, 128>($($arg),*),
            10 => $f::<10, 128>($($arg),*),
            11 => $f::<11, 128>($($arg),*),
            12 => $f::<12, 128>($($arg),*),
            13 => $f::<13, 128>($($arg),*),
            14 => $f::<14, 128>($($arg),*),
            15 => $f::<15, 128>($($arg),*),
            16 => $f::<16, 128>($($arg),*),
            d => unreachable!("dimension {d} was checked against MAX_KD_DIM"),
        }
    };
}

/// The KD-tree over the rows, with leaves of `B` points: kiddo's default 32 up to 8
/// dimensions, 128 above, where a range query of DBSCAN's radius visits many leaves and
/// longer leaf scans cost less than the descent (about 1.7x faster on the 16-d blobs of
/// `cargo bench --bench dbscan`).
fn tree<const K: usize, const B: usize>(
    points: ArrayView2<'_, f64>,
) -> (Vec<[f64; K]>, ImmutableKdTree<f64, u64, K, B>) {
    let pts: Vec<[f64; K]> = points
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|j| r[j]))
        .collect();
    let tree = ImmutableKdTree::new_from_slice(&pts);
    (pts, tree)
}

fn kd_within<const K: usize, const B: usize>(
    points: ArrayView2<'_, f64>,
    eps: f64,
) -> Vec<Vec<usize>> {
    let (pts, tree) = tree::<K, B>(points);
    pts.iter()
        .map(|q| {
            // Squared metric: square the radius.
            let mut v: Vec<usize> = tree
                .within_unsorted::<SquaredEuclidean>(q, eps * eps)
                .into_iter()
                .map(|n| n.item as usize)
                .collect();
            v.sort_unstable();
            v
        })
        .collect()
}

fn kd_kth<const K: usize, const B: usize>(
    points: ArrayView2<'_, f64>,
    k: NonZero<usize>,
) -> Vec<f64> {
    let (pts, tree) = tree::<K, B>(points);
    pts.iter()
        .map(|q| {
            tree.nearest_n::<SquaredEuclidean>(q, k)
                .last()
                .map_or(f64::INFINITY, |n| n.distance.max(0.0).sqrt())
        })
        .collect()
}

/// Squared distances from rows `lo..hi` to every row, by `|x|^2 + |y|^2 - 2 x.y`, clamped at 0.
fn brute_block(
    points: ArrayView2<'_, f64>,
    norms: &Array1<f64>,
    lo: usize,
    hi: usize,
) -> ndarray::Array2<f64> {
    let block = points.slice(s![lo..hi, ..]);
    let mut d2 = block.dot(&points.t());
    for (i, mut row) in d2.axis_iter_mut(Axis(0)).enumerate() {
        let ni = norms[lo + i];
        for (j, v) in row.iter_mut().enumerate() {
            *v = (ni + norms[j] - 2.0 * *v).max(0.0);
        }
        row[lo + i] = 0.0;
    }
    d2
}

const BLOCK: usize = 256;

fn norms(points: ArrayView2<'_, f64>) -> Array1<f64> {
    points.rows().into_iter().map(|r| r.dot(&r)).collect()
}

/// The indices within `eps` (inclusive) of each point, itself included, ascending.
pub fn radius_neighbours(
    points: ArrayView2<'_, f64>,
    eps: f64,
    search: NeighbourSearch,
) -> crate::infer::Result<Vec<Vec<usize>>> {
    let dim = points.ncols();
    // Listing every neighbourhood is quadratic in a dense cluster's size whatever the
    // index, so the projected search lists them by brute force.
    Ok(match resolve(search, dim)? {
        NeighbourSearch::KdTree => with_dim!(dim, kd_within, points, eps),
        _ => {
            let n = points.nrows();
            let nn = norms(points);
            let eps2 = eps * eps;
            let mut out = Vec::with_capacity(n);
            for lo in (0..n).step_by(BLOCK) {
                let d2 = brute_block(points, &nn, lo, (lo + BLOCK).min(n));
                for row in d2.rows() {
                    out.push(
                        row.iter()
                            .enumerate()
                            .filter(|(_, &d)| d <= eps2)
                            .map(|(j, _)| j)
                            .collect(),
                    );
                }
            }
            out
        }
    })
}

/// `k` of a k-distance, checked: the point itself is the first neighbour, so at least 1.
fn positive_k(k: usize) -> crate::infer::Result<NonZero<usize>> {
    NonZero::new(k).ok_or_else(|| Error::InvalidParameter {
        name: "k",
        value: "0".into(),
        reason: "k must be at least 1".into(),
    })
}

/// The k-distance of each point: the distance to its k-th nearest point, counting the
/// point itself as the first (scikit-learn's `min_samples` convention, so with
/// `k = min_points` a point is core exactly when its k-distance is `<= eps`).
pub fn k_distances(
    points: ArrayView2<'_, f64>,
    k: usize,
    search: NeighbourSearch,
) -> crate::infer::Result<Vec<f64>> {
    let n = points.nrows();
    let kk = positive_k(k)?;
    if k > n {
        return Ok(vec![f64::INFINITY; n]);
    }
    let dim = points.ncols();
    Ok(match resolve(search, dim)? {
        NeighbourSearch::KdTree => with_dim!(dim, kd_kth, points, kk),
        NeighbourSearch::Projected => NeighbourIndex::for_k_distances(points).k_distances(k),
        NeighbourSearch::BruteForce | NeighbourSearch::Auto => {
            let nn = norms(points);
            let mut out = Vec::with_capacity(n);
            for lo in (0..n).step_by(BLOCK) {
                let d2 = brute_block(points, &nn, lo, (lo + BLOCK).min(n));
                for row in d2.rows() {
                    let mut v = row.to_vec();
                    let (_, kth, _) = v.select_nth_unstable_by(k - 1, f64::total_cmp);
                    out.push(kth.sqrt());
                }
            }
            out
        }
    })
}

/// The largest k-distance over the rows with `dwell[r]` (0 if none) and the smallest over
/// those with `moving[r]` (infinite if none): step 3's two figures. The projected index
/// finds them without computing every row's k-distance; the result is the same.
pub fn k_distance_extremes(
    points: ArrayView2<'_, f64>,
    k: usize,
    search: NeighbourSearch,
    dwell: &[bool],
    moving: &[bool],
) -> crate::infer::Result<(f64, f64)> {
    positive_k(k)?;
    if resolve(search, points.ncols())? == NeighbourSearch::Projected {
        return Ok(NeighbourIndex::for_k_distances(points).k_distance_extremes(k, dwell, moving));
    }
    let kd = k_distances(points, k, search)?;
    let pick = |mask: &[bool], init: f64, f: fn(f64, f64) -> f64| {
        kd.iter()
            .zip(mask)
            .filter(|(_, &w)| w)
            .fold(init, |a, (k, _)| f(a, *k))
    };
    Ok((
        pick(dwell, 0.0, f64::max),
        pick(moving, f64::INFINITY, f64::min),
    ))
}

/// DBSCAN on the rows of `points`, its neighbour queries on every core of the machine.
pub fn dbscan(
    points: ArrayView2<'_, f64>,
    params: DbscanParams,
    search: NeighbourSearch,
) -> crate::infer::Result<Clustering> {
    dbscan_with_threads(points, params, search, default_threads())
}

/// The cores [`dbscan`] queries on: `std::thread::available_parallelism`, 1 if unknown.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, NonZero::get)
}

/// [`dbscan`] with the KD-tree's neighbour queries split over `threads` threads (at least
/// 1). The result does not depend on `threads`: each point's neighbourhood is the same set
/// and the expansion is sequential.
pub fn dbscan_with_threads(
    points: ArrayView2<'_, f64>,
    params: DbscanParams,
    search: NeighbourSearch,
    threads: usize,
) -> crate::infer::Result<Clustering> {
    let dim = points.ncols();
    Ok(match resolve(search, dim)? {
        // Balls of radius eps / 2 are cliques: their members are decided together.
        NeighbourSearch::Projected => {
            NeighbourIndex::new(points, params.eps() / 2.0).dbscan(params)
        }
        // The flat lists index with u32; beyond that, the sorted lists below.
        NeighbourSearch::KdTree if points.nrows() <= u32::MAX as usize => {
            let nb = with_dim!(dim, kd_neighbourhoods, points, params.eps(), threads.max(1));
            expand(points.nrows(), params.min_points(), |i| nb.of(i))
        }
        _ => {
            let neighbours = radius_neighbours(points, params.eps(), search)?;
            dbscan_from_neighbours(&neighbours, params.min_points())
        }
    })
}

/// Every point's eps-neighbourhood, itself included, in no particular order: one flat
/// list of `u32` indices (compressed rows), with no per-point allocation.
struct Neighbourhoods {
    /// `items[offsets[i]..offsets[i + 1]]` are the neighbours of point `i`.
    offsets: Vec<usize>,
    items: Vec<u32>,
}

impl Neighbourhoods {
    fn of(&self, i: usize) -> &[u32] {
        &self.items[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// The KD-tree's range queries for DBSCAN, the points split into `threads` contiguous
/// chunks queried side by side and concatenated in order. DBSCAN does not need a sorted
/// neighbourhood: clusters are grown one at a time to completion, so the cluster a point
/// joins does not depend on the order within a neighbourhood.
fn kd_neighbourhoods<const K: usize, const B: usize>(
    points: ArrayView2<'_, f64>,
    eps: f64,
    threads: usize,
) -> Neighbourhoods {
    let (pts, tree) = tree::<K, B>(points);
    let n = pts.len();
    let chunk = n.div_ceil(threads).max(1);
    let query = |range: std::ops::Range<usize>| {
        let mut counts = Vec::with_capacity(range.len());
        let mut items = Vec::new();
        for q in &pts[range] {
            // Squared metric: square the radius.
            let found = tree.within_unsorted::<SquaredEuclidean>(q, eps * eps);
            counts.push(found.len());
            items.extend(found.into_iter().map(|nb| nb.item as u32));
        }
        (counts, items)
    };
    let parts: Vec<(Vec<usize>, Vec<u32>)> = if threads <= 1 || n < 2 * chunk {
        vec![query(0..n)]
    } else {
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..n)
                .step_by(chunk)
                .map(|lo| {
                    let query = &query;
                    s.spawn(move || query(lo..(lo + chunk).min(n)))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        })
    };
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0);
    let mut items = Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum());
    for (counts, part) in parts {
        for c in counts {
            offsets.push(offsets.last().copied().unwrap_or(0) + c);
        }
        items.extend(part);
    }
    Neighbourhoods { offsets, items }
}

/// DBSCAN's cluster expansion given every point's eps-neighbourhood (itself included).
pub fn dbscan_from_neighbours(neighbours: &[Vec<usize>], min_points: usize) -> Clustering {
    expand(neighbours.len(), min_points, |i| neighbours[i].as_slice())
}

/// The expansion over `n` points whose neighbourhoods `neighbours(i)` lists (itself
/// included, any order): a point is core with at least `min_points` neighbours, and
/// clusters grow from the unlabelled core points in index order, each to completion.
fn expand<'a, I>(n: usize, min_points: usize, neighbours: impl Fn(usize) -> &'a [I]) -> Clustering
where
    I: Copy + TryInto<usize> + 'a,
{
    let index = |v: I| v.try_into().unwrap_or(usize::MAX);
    let core: Vec<bool> = (0..n).map(|i| neighbours(i).len() >= min_points).collect();
    let mut labels: Vec<Option<usize>> = vec![None; n];
    let mut next = 0;
    let mut stack = Vec::new();
    for start in 0..n {
        if labels[start].is_some() || !core[start] {
            continue;
        }
        stack.push(start);
        while let Some(i) = stack.pop() {
            if labels[i].is_some() {
                continue;
            }
            labels[i] = Some(next);
            if core[i] {
                stack.extend(
                    neighbours(i)
                        .iter()
                        .map(|&v| index(v))
                        .filter(|&v| labels[v].is_none()),
                );
            }
        }
        next += 1;
    }
    Clustering {
        labels,
        core,
        num_clusters: next,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use rand::{Rng, SeedableRng};

    fn blobs(seed: u64, dim: usize) -> Array2<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let centres = [[0.0; 16], [3.0; 16], [-3.0; 16]];
        Array2::from_shape_fn((300, dim), |(i, j)| {
            if i >= 270 {
                rng.random_range(-6.0..6.0)
            } else {
                centres[i % 3][j] + rng.random_range(-0.6..0.6)
            }
        })
    }

    #[test]
    fn kd_tree_and_brute_force_agree_in_every_dimension() {
        for dim in 1..=MAX_KD_DIM {
            let x = blobs(dim as u64, dim);
            // Within a blob a distance is about 0.49 sqrt(dim); 0.3 sqrt(dim) left every
            // point noise at 16 dimensions, so each method "agreed" on no cluster at all.
            let eps = 0.45 * (dim as f64).sqrt();
            let a = radius_neighbours(x.view(), eps, NeighbourSearch::KdTree).unwrap();
            let b = radius_neighbours(x.view(), eps, NeighbourSearch::BruteForce).unwrap();
            assert_eq!(a, b, "dim {dim}");
            let ka = k_distances(x.view(), 5, NeighbourSearch::KdTree).unwrap();
            let kb = k_distances(x.view(), 5, NeighbourSearch::BruteForce).unwrap();
            for (p, q) in ka.iter().zip(&kb) {
                assert!((p - q).abs() < 1e-9, "dim {dim}: {p} vs {q}");
            }
            let p = DbscanParams::new(eps, 6).unwrap();
            let cb = dbscan(x.view(), p, NeighbourSearch::BruteForce).unwrap();
            // The flat, unsorted, multi-threaded neighbourhoods give the same clustering.
            for threads in [1, 2, 3, 7] {
                let ca = dbscan_with_threads(x.view(), p, NeighbourSearch::KdTree, threads);
                assert_eq!(ca.unwrap(), cb, "dim {dim}, {threads} threads");
            }
            // Not a vacuous agreement: the three blobs are found, most points clustered.
            assert!(
                cb.num_clusters >= 3,
                "dim {dim}: {} clusters",
                cb.num_clusters
            );
            assert!(cb.noise() < 60, "dim {dim}: {} noise points", cb.noise());
        }
    }

    #[test]
    fn finds_the_three_blobs_and_marks_scattered_points_noise() {
        let x = blobs(11, 2);
        let c = dbscan(
            x.view(),
            DbscanParams::new(0.5, 5).unwrap(),
            NeighbourSearch::Auto,
        )
        .unwrap();
        assert_eq!(c.num_clusters, 3);
        for i in 0..270 {
            assert_eq!(c.labels[i], c.labels[i % 3], "blob point {i}");
        }
        assert!(c.noise() > 0);
    }

    #[test]
    fn many_identical_points_work_on_the_kd_tree() {
        let mut x = Array2::<f64>::zeros((500, 3));
        x.slice_mut(s![250.., ..]).fill(1.0);
        let c = dbscan(
            x.view(),
            DbscanParams::new(0.1, 10).unwrap(),
            NeighbourSearch::KdTree,
        )
        .unwrap();
        assert_eq!(c.num_clusters, 2);
        assert_eq!(
            k_distances(x.view(), 250, NeighbourSearch::KdTree).unwrap()[0],
            0.0
        );
        assert_eq!(
            k_distances(x.view(), 251, NeighbourSearch::KdTree).unwrap()[0],
            3f64.sqrt()
        );
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(DbscanParams::new(0.0, 3).is_err());
        assert!(DbscanParams::new(f64::NAN, 3).is_err());
        assert!(DbscanParams::new(1.0, 0).is_err());
        let x = Array2::<f64>::zeros((4, MAX_KD_DIM + 1));
        assert!(radius_neighbours(x.view(), 1.0, NeighbourSearch::KdTree).is_err());
        assert!(radius_neighbours(x.view(), 1.0, NeighbourSearch::Auto).is_ok());
    }

    // The projected index against brute force.

    /// Blobs in `dim` dimensions with runs of near-identical rows (dwells) and scattered rows.
    fn video_like(seed: u64, dim: usize) -> Array2<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let centres: Vec<Vec<f64>> = (0..4)
            .map(|_| (0..dim).map(|_| rng.random_range(-3.0..3.0)).collect())
            .collect();
        let mut rows = Vec::new();
        for take in 0..6 {
            for c in &centres {
                let shift = 0.05 * take as f64;
                for _ in 0..25 {
                    rows.push(
                        c.iter()
                            .map(|v| v + shift + rng.random_range(-0.02..0.02))
                            .collect::<Vec<f64>>(),
                    );
                }
                for _ in 0..10 {
                    rows.push((0..dim).map(|_| rng.random_range(-4.0..4.0)).collect());
                }
            }
        }
        let n = rows.len();
        Array2::from_shape_vec((n, dim), rows.concat()).unwrap()
    }

    #[test]
    fn equals_brute_force_on_dwell_like_data() {
        for (seed, dim, copies) in [(1, 12, 1), (2, 48, 1), (3, 200, 1), (5, 40, 3)] {
            // `copies` identical takes: bit-identical rows collapse into weighted ones.
            let one = video_like(seed, dim);
            let views = vec![one.view(); copies];
            let x = ndarray::concatenate(ndarray::Axis(0), &views).unwrap();
            for rho in [0.0, 0.05, 0.3] {
                let index = NeighbourIndex::new(x.view(), rho);
                for k in [1, 5, 13, 40] {
                    let fast = index.k_distances(k);
                    let exact = k_distances(x.view(), k, NeighbourSearch::BruteForce).unwrap();
                    for (i, (f, e)) in fast.iter().zip(&exact).enumerate() {
                        assert!(
                            (f - e).abs() < 1e-6,
                            "dim {dim} rho {rho} k {k} row {i}: {f} vs {e}"
                        );
                    }
                }
                for k in [1, 6, 24] {
                    let exact = k_distances(x.view(), k, NeighbourSearch::BruteForce).unwrap();
                    let dwell: Vec<bool> = (0..x.nrows()).map(|r| r % 35 < 25).collect();
                    let moving: Vec<bool> = dwell.iter().map(|d| !d).collect();
                    let want_max = exact
                        .iter()
                        .zip(&dwell)
                        .filter(|(_, &w)| w)
                        .fold(0.0f64, |a, (k, _)| a.max(*k));
                    let want_min = exact
                        .iter()
                        .zip(&moving)
                        .filter(|(_, &w)| w)
                        .fold(f64::INFINITY, |a, (k, _)| a.min(*k));
                    let (got_max, got_min) = index.k_distance_extremes(k, &dwell, &moving);
                    assert!(
                        (got_max - want_max).abs() < 1e-9,
                        "k {k}: {got_max} vs {want_max}"
                    );
                    assert!(
                        (got_min - want_min).abs() < 1e-9,
                        "k {k}: {got_min} vs {want_min}"
                    );
                }
                for (eps, m) in [(0.1, 5), (0.5, 13), (2.0, 30), (6.0, 3)] {
                    let p = DbscanParams::new(eps, m).unwrap();
                    let exact = dbscan(x.view(), p, NeighbourSearch::BruteForce).unwrap();
                    assert_eq!(
                        index.dbscan(p),
                        exact,
                        "dim {dim} rho {rho} eps {eps} m {m}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_comparison_can_fail() {
        // Control: a different eps gives a different clustering, so equality above means something.
        let x = video_like(1, 12);
        let index = NeighbourIndex::new(x.view(), 0.05);
        let a = index.dbscan(DbscanParams::new(0.5, 13).unwrap());
        let b = dbscan(
            x.view(),
            DbscanParams::new(0.05, 13).unwrap(),
            NeighbourSearch::BruteForce,
        )
        .unwrap();
        assert_ne!(a, b);
    }
}
