//! Exact neighbour search on high-dimensional frame embeddings in near-linear time: leader balls, a KD-tree on a projection, triangle-inequality bounds.
//!
//! Brute force costs `O(n^2 d)`: 48 Place-3 takes (23,808 frames of 768 dimensions)
//! took a minute, and KD-trees degrade to a linear scan in hundreds of dimensions. Two
//! properties of demonstration videos make an *exact* search cheap instead:
//!
//! 1. **Dwells are nearly still.** Consecutive frames within `rho` of the frame that
//!    opened the current run form one *ball* (a centre, its members and their
//!    distances to it, a radius `<= rho`). A dwell of a hundred frames is one ball, and
//!    the triangle inequality decides most questions about a whole ball at once: every
//!    member of ball `b` lies within `[d(p, c_b) - r_b, d(p, c_b) + r_b]` of `p`.
//! 2. **Projections contract.** For any matrix `Q` with orthonormal columns,
//!    `||Q^T (x - y)|| <= ||x - y||`, so a KD-tree over the projected ball centres
//!    returns, for a radius `R`, every ball whose centre lies within `R` of a query (and
//!    some more). With `Q` the 8 leading principal directions of the frames (subspace
//!    iteration on a regular subsample), the extra balls are few, because the frames of a
//!    video vary along few directions.
//!
//! Every answer is then decided either by an exact distance (a direct sum of squared
//! differences) or by a triangle-inequality bound, never by the projection alone, so
//! the results are those of brute force: the same k-distances and the same DBSCAN
//! clustering (core points, cluster ids in scikit-learn's order, border points in the
//! first cluster that reaches them). The only possible difference is rounding, for a
//! pair at exactly `eps`, where brute force's `|x|^2 + |y|^2 - 2 x.y` and a direct sum
//! may round to different sides. Pruning radii carry a relative slack of `1e-9`, so
//! rounding never prunes a true neighbour.

use std::collections::BinaryHeap;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use ndarray::{Array2, ArrayView2, CowArray, Ix2};
use rand::{Rng, SeedableRng};

use super::clustering::{Clustering, DbscanParams};

/// Dimension of the projection the KD-tree indexes.
pub const PROJECTED_DIM: usize = 8;
/// Most rows the leading directions are fitted on (a regular subsample).
const BASIS_SAMPLE: usize = 2048;
/// Rounds of subspace iteration.
const BASIS_ROUNDS: usize = 10;
/// Relative slack on every pruning radius.
const SLACK: f64 = 1e-9;

/// `||a - b||`, a direct sum of squared differences in four lanes.
pub fn euclidean(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..4 {
            let d = x[i] - y[i];
            acc[i] += d * d;
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += (x - y) * (x - y);
    }
    s.sqrt()
}

/// `d x m` with orthonormal (or zero) columns spanning approximately the `m` leading
/// principal directions of the rows of `x`: subspace iteration from a seeded random
/// start, on at most [`BASIS_SAMPLE`] evenly spaced rows, centred. A column that comes
/// out zero (data of lower rank) stays zero; the contraction property only needs the
/// non-zero columns to be orthonormal.
fn leading_directions(x: ArrayView2<'_, f64>, m: usize) -> Array2<f64> {
    let (n, d) = x.dim();
    let step = n.div_ceil(BASIS_SAMPLE).max(1);
    let rows: Vec<usize> = (0..n).step_by(step).collect();
    let mut s = Array2::<f64>::zeros((rows.len(), d));
    for (i, &r) in rows.iter().enumerate() {
        s.row_mut(i).assign(&x.row(r));
    }
    if let Some(mean) = s.mean_axis(ndarray::Axis(0)) {
        s -= &mean;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut q = Array2::from_shape_fn((d, m), |_| rng.random_range(-1.0..1.0));
    orthonormalise(&mut q);
    for _ in 0..BASIS_ROUNDS {
        let y = s.dot(&q);
        q = s.t().dot(&y);
        orthonormalise(&mut q);
    }
    q
}

/// Modified Gram-Schmidt, twice; columns that vanish become zero.
fn orthonormalise(q: &mut Array2<f64>) {
    let m = q.ncols();
    let scale = q
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    for _ in 0..2 {
        for j in 0..m {
            for i in 0..j {
                let dot = q.column(i).dot(&q.column(j));
                let ci = q.column(i).to_owned();
                q.column_mut(j).scaled_add(-dot, &ci);
            }
            let norm = q.column(j).dot(&q.column(j)).sqrt();
            if norm > 1e-10 * scale {
                q.column_mut(j).mapv_inplace(|v| v / norm);
            } else {
                q.column_mut(j).fill(0.0);
            }
        }
    }
}

/// A run of consecutive distinct rows within `rho` of its first one (the centre).
#[derive(Clone, Debug)]
struct Ball {
    /// Distinct-row ids (see [`NeighbourIndex`]).
    centre: usize,
    members: Vec<usize>,
    /// Distance of each member to the centre.
    to_centre: Vec<f64>,
    radius: f64,
    /// Rows the members stand for (duplicates included).
    weight: usize,
}

/// An exact neighbour index over the rows of a matrix (see the module documentation).
///
/// Bit-identical rows (a still, noise-free camera repeats frames exactly, and identical
/// takes repeat whole videos) are indexed once, with their multiplicity as weight; they
/// have the same neighbours, k-distance and DBSCAN label, so nothing changes but cost.
pub struct NeighbourIndex<'a> {
    x: CowArray<'a, f64, Ix2>,
    /// Row of each distinct row (its first occurrence), ascending.
    distinct: Vec<usize>,
    /// Multiplicity of each distinct row.
    weight: Vec<usize>,
    /// Distinct id of every row.
    id_of: Vec<usize>,
    /// Projection of every distinct row.
    z: Vec<[f64; PROJECTED_DIM]>,
    balls: Vec<Ball>,
    /// KD-tree over the projected ball centres (items are ball ids).
    tree: ImmutableKdTree<f64, PROJECTED_DIM>,
    r_max: f64,
    /// Median non-zero step between consecutive rows: where a k-distance search starts.
    step: f64,
    /// Absolute slack of the projected radii (rounding of the projection).
    slack: f64,
}

/// A distance in the heap of the k smallest, with the rows it stands for.
#[derive(Clone, Copy, PartialEq)]
struct Dist(f64, usize);
impl Eq for Dist {}
impl PartialOrd for Dist {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Dist {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

/// The k smallest distances with multiplicity: `top()` is the k-th smallest once `full()`.
struct KSmallest {
    heap: BinaryHeap<Dist>,
    total: usize,
    k: usize,
}

impl KSmallest {
    fn new(k: usize) -> Self {
        KSmallest {
            heap: BinaryHeap::new(),
            total: 0,
            k,
        }
    }
    fn full(&self) -> bool {
        self.total >= self.k
    }
    fn top(&self) -> f64 {
        if self.full() {
            self.heap.peek().map_or(f64::INFINITY, |d| d.0)
        } else {
            f64::INFINITY
        }
    }
    fn push(&mut self, d: f64, w: usize) {
        if d >= self.top() {
            return;
        }
        self.heap.push(Dist(d, w));
        self.total += w;
        // Drop the largest while the rest still hold k rows.
        while let Some(t) = self.heap.peek() {
            if self.total - t.1 >= self.k {
                self.total -= t.1;
                self.heap.pop();
            } else {
                break;
            }
        }
    }
}

/// FNV-1a over a row's bits: buckets for finding bit-identical rows.
fn row_hash(r: &[f64]) -> u64 {
    r.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl<'a> NeighbourIndex<'a> {
    /// Indexes the rows of `x` (finite values), grouping consecutive distinct rows into
    /// balls of radius `rho`.
    pub fn new(x: ArrayView2<'a, f64>, rho: f64) -> Self {
        let x: CowArray<'a, f64, Ix2> = if x.is_standard_layout() {
            x.into()
        } else {
            x.to_owned().into()
        };
        let n = x.nrows();
        let row = |i: usize| x.row(i).to_slice().expect("standard layout");
        // Distinct rows, in order of first occurrence.
        let mut buckets: std::collections::HashMap<u64, Vec<usize>> = Default::default();
        let (mut distinct, mut weight, mut id_of) = (Vec::new(), Vec::new(), Vec::with_capacity(n));
        for r in 0..n {
            let bucket = buckets.entry(row_hash(row(r))).or_default();
            match bucket.iter().find(|&&u| row(distinct[u]) == row(r)) {
                Some(&u) => {
                    weight[u] += 1;
                    id_of.push(u);
                }
                None => {
                    bucket.push(distinct.len());
                    id_of.push(distinct.len());
                    distinct.push(r);
                    weight.push(1);
                }
            }
        }
        drop(buckets);
        let mut xd = Array2::<f64>::zeros((distinct.len(), x.ncols()));
        for (u, &r) in distinct.iter().enumerate() {
            xd.row_mut(u).assign(&x.row(r));
        }
        let q = leading_directions(xd.view(), PROJECTED_DIM);
        let zm = xd.dot(&q);
        drop(xd);
        let z: Vec<[f64; PROJECTED_DIM]> = zm
            .rows()
            .into_iter()
            .map(|r| std::array::from_fn(|j| r[j]))
            .collect();
        let mut balls: Vec<Ball> = Vec::new();
        for (u, &r) in distinct.iter().enumerate() {
            if let Some(b) = balls.last_mut() {
                let d = euclidean(row(r), row(distinct[b.centre]));
                if d <= rho {
                    b.members.push(u);
                    b.to_centre.push(d);
                    b.radius = b.radius.max(d);
                    b.weight += weight[u];
                    continue;
                }
            }
            balls.push(Ball {
                centre: u,
                members: vec![u],
                to_centre: vec![0.0],
                radius: 0.0,
                weight: weight[u],
            });
        }
        let centres: Vec<[f64; PROJECTED_DIM]> = balls.iter().map(|b| z[b.centre]).collect();
        let tree = ImmutableKdTree::new_from_slice(&centres);
        let r_max = balls.iter().map(|b| b.radius).fold(0.0, f64::max);
        let mut steps: Vec<f64> = (1..distinct.len())
            .map(|u| euclidean(row(distinct[u]), row(distinct[u - 1])))
            .collect();
        let step = if steps.is_empty() {
            1.0
        } else {
            let mid = steps.len() / 2;
            *steps.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        let zscale = z.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        NeighbourIndex {
            x,
            distinct,
            weight,
            id_of,
            z,
            balls,
            tree,
            r_max,
            step,
            slack: SLACK * (zscale + 1.0),
        }
    }

    /// An index for k-distances, before eps is known: balls of four times the lower
    /// quartile of the non-zero steps between consecutive rows (a still scene's flicker).
    pub fn for_k_distances(x: ArrayView2<'a, f64>) -> Self {
        let xs = x.as_standard_layout();
        let row = |i: usize| xs.row(i).to_slice().expect("standard layout");
        let mut steps: Vec<f64> = (1..x.nrows())
            .map(|r| euclidean(row(r), row(r - 1)))
            .filter(|&s| s > 0.0)
            .collect();
        let rho = if steps.is_empty() {
            0.0
        } else {
            let q = steps.len() / 4;
            4.0 * *steps.select_nth_unstable_by(q, f64::total_cmp).1
        };
        drop(xs);
        Self::new(x, rho)
    }

    /// Number of distinct rows and of balls (how well the frames collapsed).
    pub fn size(&self) -> (usize, usize) {
        (self.distinct.len(), self.balls.len())
    }

    /// Distinct row `u`.
    fn row(&self, u: usize) -> &[f64] {
        self.x
            .row(self.distinct[u])
            .to_slice()
            .expect("standard layout")
    }

    /// Every ball whose centre may lie within `radius` of distinct row `u` (a superset).
    fn balls_near(&self, u: usize, radius: f64) -> Vec<usize> {
        let r = radius * (1.0 + SLACK) + self.slack;
        if self.balls.is_empty() {
            return Vec::new();
        }
        self.tree
            .within_unsorted::<SquaredEuclidean>(&self.z[u], r * r)
            .into_iter()
            .map(|nb| nb.item as usize)
            .collect()
    }

    /// The k-distance of every row, as [`super::dbscan::k_distances`] defines it (the
    /// row itself counts first; infinite when `k` exceeds the rows).
    pub fn k_distances(&self, k: usize) -> Vec<f64> {
        let n = self.x.nrows();
        if k == 0 || k > n {
            return vec![f64::INFINITY; n];
        }
        let mut stamp = vec![usize::MAX; self.balls.len()];
        let per_distinct: Vec<f64> = (0..self.distinct.len())
            .map(|u| self.k_distance(u, k, &mut stamp))
            .collect();
        self.id_of.iter().map(|&u| per_distinct[u]).collect()
    }

    fn k_distance(&self, u: usize, k: usize, stamp: &mut [usize]) -> f64 {
        let xu = self.row(u);
        let mut best = KSmallest::new(k);
        let mut r = (4.0 * self.r_max).max(self.step);
        loop {
            let mut cands: Vec<(f64, f64, usize)> = self
                .balls_near(u, r + self.r_max)
                .into_iter()
                .filter(|&b| stamp[b] != u)
                .map(|b| {
                    let d = euclidean(xu, self.row(self.balls[b].centre));
                    (d - self.balls[b].radius, d, b)
                })
                .collect();
            cands.sort_by(|a, b| a.0.total_cmp(&b.0));
            for (lb, d, b) in cands {
                stamp[b] = u;
                // Only a distance below the current k-th one can change it.
                if lb >= best.top() {
                    continue;
                }
                let ball = &self.balls[b];
                for (&v, &t) in ball.members.iter().zip(&ball.to_centre) {
                    if (d - t).abs() < best.top() {
                        best.push(euclidean(xu, self.row(v)), self.weight[v]);
                    }
                }
            }
            // Every unvisited ball's centre lies farther than r + r_max, so its members
            // lie farther than r: done once the k-th distance is within r.
            if best.full() {
                if best.top() <= r {
                    return best.top();
                }
                r = best.top();
            } else {
                r *= 4.0;
            }
        }
    }

    /// The two figures step 3 needs, equal to folding [`Self::k_distances`]: the largest
    /// k-distance over the rows with `dwell[r]` (0 if none) and the smallest over the
    /// rows with `moving[r]` (infinite if none). A row's k-distance is computed only when
    /// a count of the rows within the current extreme cannot settle it: `kdist(u) <= R`
    /// exactly when at least k rows lie within `R` of `u`, and counting is decided ball
    /// by ball.
    pub fn k_distance_extremes(&self, k: usize, dwell: &[bool], moving: &[bool]) -> (f64, f64) {
        let m = self.distinct.len();
        let (mut is_dwell, mut is_moving) = (vec![false; m], vec![false; m]);
        for (r, &u) in self.id_of.iter().enumerate() {
            is_dwell[u] |= dwell[r];
            is_moving[u] |= moving[r];
        }
        if k == 0 || k > self.x.nrows() {
            let any = is_dwell.iter().any(|&d| d);
            return (if any { f64::INFINITY } else { 0.0 }, f64::INFINITY);
        }
        let mut stamp = vec![usize::MAX; self.balls.len()];
        let mut dwell_max: f64 = 0.0;
        for u in (0..m).filter(|&u| is_dwell[u]) {
            if !self.at_least_within(u, k, dwell_max) {
                dwell_max = dwell_max.max(self.k_distance(u, k, &mut stamp));
            }
        }
        let mut moving_min = f64::INFINITY;
        for u in (0..m).filter(|&u| is_moving[u]) {
            if moving_min.is_infinite() || self.at_least_within(u, k, moving_min) {
                moving_min = moving_min.min(self.k_distance(u, k, &mut stamp));
            }
        }
        (dwell_max, moving_min)
    }

    /// Whether at least `k` rows (duplicates counted) lie within `radius` of distinct row `u`.
    fn at_least_within(&self, u: usize, k: usize, radius: f64) -> bool {
        let xu = self.row(u);
        let mut count = 0;
        for b in self.balls_near(u, radius + self.r_max) {
            let ball = &self.balls[b];
            let d = euclidean(xu, self.row(ball.centre));
            if d - ball.radius > radius {
                continue;
            }
            if d + ball.radius <= radius {
                count += ball.weight;
            } else {
                for (&v, &t) in ball.members.iter().zip(&ball.to_centre) {
                    if (d - t).abs() > radius {
                        continue;
                    }
                    if d + t <= radius || euclidean(xu, self.row(v)) <= radius {
                        count += self.weight[v];
                    }
                }
            }
            if count >= k {
                return true;
            }
        }
        false
    }

    /// DBSCAN with the semantics of [`super::dbscan::dbscan_from_neighbours`] (and
    /// scikit-learn's), without listing neighbourhoods: pairs of balls are decided
    /// whole where the triangle inequality allows, row by row elsewhere.
    pub fn dbscan(&self, params: DbscanParams) -> Clustering {
        let (eps, min_points) = (params.eps(), params.min_points());
        let pairs = self.neighbour_pairs(eps);
        let core = self.core_points(&pairs, min_points);
        let (mut labels, next, cores_of) = self.core_clusters(&pairs, &core);
        self.attach_borders(&pairs, &core, &cores_of, &mut labels);
        Clustering {
            labels: self.id_of.iter().map(|&u| labels[u]).collect(),
            core: self.id_of.iter().map(|&u| core[u]).collect(),
            num_clusters: next,
        }
    }

    /// The neighbour pairs within `eps`: pairs of balls all of whose members are
    /// neighbours, and pairs of distinct rows decided one by one.
    fn neighbour_pairs(&self, eps: f64) -> NeighbourPairs {
        let mut full: Vec<(usize, usize)> = Vec::new();
        let mut edges: Vec<(usize, usize)> = Vec::new();
        for a in 0..self.balls.len() {
            let ba = &self.balls[a];
            let ca = self.row(ba.centre);
            for b in self.balls_near(ba.centre, eps + ba.radius + self.r_max) {
                if b < a {
                    continue;
                }
                let bb = &self.balls[b];
                let d = euclidean(ca, self.row(bb.centre));
                if d - ba.radius - bb.radius > eps {
                    continue;
                }
                if d + ba.radius + bb.radius <= eps {
                    full.push((a, b));
                    continue;
                }
                for (i, (&p, &tp)) in ba.members.iter().zip(&ba.to_centre).enumerate() {
                    // d(p, c_b) lies within [|d - tp|, d + tp].
                    if (d - tp).abs() - bb.radius > eps {
                        continue;
                    }
                    let xp = self.row(p);
                    let dp = euclidean(xp, self.row(bb.centre));
                    if dp - bb.radius > eps {
                        continue;
                    }
                    let start = if a == b { i } else { 0 };
                    for (&q, &tq) in bb.members[start..].iter().zip(&bb.to_centre[start..]) {
                        if (dp - tq).abs() > eps {
                            continue;
                        }
                        if dp + tq <= eps || euclidean(xp, self.row(q)) <= eps {
                            edges.push((p, q));
                        }
                    }
                }
            }
        }
        NeighbourPairs { full, edges }
    }

    /// Core points: rows with at least `min_points` neighbours (each row counts itself
    /// and its duplicates).
    fn core_points(&self, pairs: &NeighbourPairs, min_points: usize) -> Vec<bool> {
        let (full, edges) = (&pairs.full, &pairs.edges);
        let m = self.distinct.len();
        let w = &self.weight;
        let mut count = vec![0usize; m];
        for &(a, b) in full {
            let (wa, wb) = (self.balls[a].weight, self.balls[b].weight);
            for &p in &self.balls[a].members {
                count[p] += wb;
            }
            if a != b {
                for &q in &self.balls[b].members {
                    count[q] += wa;
                }
            }
        }
        for &(p, q) in edges {
            count[p] += w[q];
            if p != q {
                count[q] += w[p];
            }
        }
        count.iter().map(|&c| c >= min_points).collect()
    }

    /// Clusters: the connected components of core points, numbered in order of each
    /// component's first core row (distinct rows are in order of first occurrence, so this
    /// is the order of the smallest core row). Returns the core rows' labels, the number of
    /// clusters and each ball's core members.
    fn core_clusters(
        &self,
        pairs: &NeighbourPairs,
        core: &[bool],
    ) -> (Vec<Option<usize>>, usize, Vec<Vec<usize>>) {
        let (full, edges) = (&pairs.full, &pairs.edges);
        let m = self.distinct.len();
        let mut uf = UnionFind::new(m);
        let cores_of: Vec<Vec<usize>> = self
            .balls
            .iter()
            .map(|b| b.members.iter().copied().filter(|&v| core[v]).collect())
            .collect();
        for &(a, b) in full {
            if let Some(&first) = cores_of[b].first() {
                for &c in cores_of[a].iter().chain(&cores_of[b]) {
                    uf.union(first, c);
                }
            }
        }
        for &(p, q) in edges {
            if core[p] && core[q] {
                uf.union(p, q);
            }
        }
        let mut id_of_root = vec![usize::MAX; m];
        let mut labels: Vec<Option<usize>> = vec![None; m];
        let mut next = 0;
        for p in 0..m {
            if core[p] {
                let r = uf.find(p);
                if id_of_root[r] == usize::MAX {
                    id_of_root[r] = next;
                    next += 1;
                }
                labels[p] = Some(id_of_root[r]);
            }
        }
        (labels, next, cores_of)
    }

    /// A border row (not core, a core row's neighbour) joins the first cluster grown, the
    /// smallest id, among its core neighbours; other rows stay noise.
    fn attach_borders(
        &self,
        pairs: &NeighbourPairs,
        core: &[bool],
        cores_of: &[Vec<usize>],
        labels: &mut [Option<usize>],
    ) {
        let (full, edges) = (&pairs.full, &pairs.edges);
        let m = self.distinct.len();
        let min_id: Vec<Option<usize>> = cores_of
            .iter()
            .map(|c| c.iter().filter_map(|&v| labels[v]).min())
            .collect();
        let mut border: Vec<Option<usize>> = vec![None; m];
        let mut offer = |p: usize, id: Option<usize>| {
            if let Some(i) = id {
                if !core[p] {
                    border[p] = Some(border[p].map_or(i, |j: usize| j.min(i)));
                }
            }
        };
        for &(a, b) in full {
            for &p in &self.balls[a].members {
                offer(p, min_id[b]);
            }
            for &q in &self.balls[b].members {
                offer(q, min_id[a]);
            }
        }
        for &(p, q) in edges {
            offer(p, labels[q].filter(|_| core[q]));
            offer(q, labels[p].filter(|_| core[p]));
        }
        for p in 0..m {
            if !core[p] {
                labels[p] = border[p];
            }
        }
    }
}

/// Neighbour pairs within eps (see [`NeighbourIndex::dbscan`]'s steps).
struct NeighbourPairs {
    /// Pairs of balls whose members are all neighbours of each other.
    full: Vec<(usize, usize)>,
    /// Pairs of distinct rows found neighbours one by one.
    edges: Vec<(usize, usize)>,
}

/// Disjoint sets with path halving and union by size.
struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
}

impl UnionFind {
    fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a;
        self.size[a] += self.size[b];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_is_a_contraction() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let x = Array2::from_shape_fn((300, 30), |(i, j)| {
            (i % 4) as f64 * (j % 3) as f64 + rng.random_range(-0.5..0.5)
        });
        let q = leading_directions(x.view(), PROJECTED_DIM);
        let g = q.t().dot(&q);
        for i in 0..PROJECTED_DIM {
            for j in 0..PROJECTED_DIM {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((g[[i, j]] - want).abs() < 1e-12, "{g}");
            }
        }
        // Rank 1 data: the other columns vanish and the bound still holds.
        let line = Array2::from_shape_fn((50, 20), |(i, j)| (i * (j + 1)) as f64);
        let q = leading_directions(line.view(), PROJECTED_DIM);
        let z = line.dot(&q);
        for i in 0..50 {
            let a = euclidean(z.row(i).as_slice().unwrap(), z.row(0).as_slice().unwrap());
            let b = euclidean(
                line.row(i).as_slice().unwrap(),
                line.row(0).as_slice().unwrap(),
            );
            assert!(a <= b * (1.0 + 1e-12) + 1e-9, "{a} > {b}");
        }
    }
}
