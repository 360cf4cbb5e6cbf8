//! Automatic choice of DBSCAN's eps and min points and of kappa, from the demonstrations alone.
//!
//! # How rmi chooses the parameters (no hand tuning)
//!
//! The paper tuned epsilon, min points and kappa per task (its Table 1). rmi derives
//! them from the demonstrations, relying on what the paper relies on: an expert rests
//! at each sub-goal, so sub-goals are the densest states of the video.
//!
//! 1. **Dwells.** For each demonstration, the step `||phi(s_{t+1}) - phi(s_t)||` between
//!    consecutive frames is near zero while the scene is still and large while the arm
//!    moves. The still/moving threshold is Otsu's threshold (the split maximising the
//!    between-class variance) of the logarithms of all steps; the split only counts if
//!    the median moving step is at least 3 times the median still step (otherwise the
//!    video never rests and inference stops with an error). A *still run* is a
//!    maximal run of consecutive frames whose steps are all below it. A demonstration
//!    starts and ends at rest, so the still runs holding its first or last frame are
//!    dwells; with `R` the shortest of those over all demonstrations, the dwells are
//!    the still runs of at least `R / 2` frames, and shorter ones are pauses during a
//!    motion (a grasp), not sub-goals. (If no demonstration starts or ends still, the
//!    run lengths are sorted and cut at the first drop by a factor of 2 or more.)
//!
//!    1a. **Camera noise.** A noisy camera makes a resting scene's embeddings jitter from
//!    frame to frame. Thumbnails average it away, but a CNN's features follow it: at
//!    sigma 2 (of 255) EfficientNet-Lite0's still steps are as large as its slow moving
//!    ones, so the split above fails. Sensor noise is independent from frame to frame and
//!    motion is not, so step 1 runs on the embeddings' centred moving average over `w`
//!    frames, with the smallest `w` of [`DWELL_SMOOTHING`] at which the split holds: the
//!    average divides a still step's noise by about `w` and leaves a motion's speed as it
//!    is. A noise-free video splits at `w = 1` (no smoothing), so its dwells are the same
//!    as before. Runs are in centre frames, so a dwell shrinks by about `w / 2` frames at
//!    each end (the frames whose window reaches into a motion). Only the dwell analysis
//!    sees the average: clustering, prototypes and the labeling function use single
//!    frames, as the agent's labeler does.
//! 2. **min points** = `floor(L / 2) + 1`, where `L` is the shortest dwell: every dwell
//!    (at least `L` frames) is dense, any pause of at most `L / 2` frames is not, and
//!    half a dwell of margin absorbs noise.
//! 3. **epsilon** from the k-distance distribution with `k = min points` (the distance
//!    from a frame to its k-th nearest frame, itself counted first): dwell frames must
//!    be core points (k-distance `<= eps`) and moving frames must not. eps is the
//!    midpoint between the largest k-distance of a dwell frame and the smallest
//!    k-distance of a moving frame; if the two ranges overlap, eps is the largest dwell
//!    k-distance (all dwells stay dense; times `1 + 1e-8`, so that the frame whose
//!    k-th neighbour sits exactly at eps stays core however distances round) and a
//!    diagnostic says so. Frames of pauses
//!    (still runs too short to be dwells) are in neither group.
//! 4. **Clusters need a dwell.** A pause that recurs in several demonstrations (the
//!    same grasp from the same configuration) can be dense too; a DBSCAN cluster is a
//!    sub-goal only if at least min points of its frames lie in dwells. Other clusters
//!    are dropped (their frames become noise) and reported.
//!
//!    4b. **One state per sub-goal across takes.** DBSCAN's eps is set by how still a
//!    dwell is (step 3), which with a noise-free camera is far finer than the scene's
//!    differences between two takes: blocks laid out a centimetre apart, a rest seen
//!    through different sensor noise. Each take's dwell at the same sub-goal then forms
//!    a cluster of its own (three Stack-2 takes 1 cm apart gave 7 states instead of 3).
//!    The demonstrations themselves say which clusters are different sub-goals: two
//!    clusters that both hold a dwell of the same demonstration are two of its successive
//!    sub-goals. The smallest distance `D` between the means of two such clusters is the
//!    scale of a sub-goal change; clusters whose dwells come from disjoint sets of
//!    demonstrations are merged, closest pair first (centroid linkage), while their means
//!    are closer than `D` itself: two clusters of different takes more alike than the
//!    smallest change any take shows between two of its sub-goals are one sub-goal (it was
//!    `3/4 D`, which split Stack-2 takes 2 cm apart: their clusters of one sub-goal lay
//!    0.76-0.99 `D` apart, while different sub-goals of different takes lay 1.49 `D` apart
//!    or more on the `--human` sets measured). Two different sub-goals shown by disjoint sets of
//!    demonstrations differ by at least two sub-goals whenever the set holds every valid
//!    order (the paper's set): two states one sub-goal apart are consecutive in some
//!    demonstration, which links them. So a wrong merge needs a two-sub-goal difference
//!    closer than the smallest one-sub-goal difference, while a take's layout
//!    change (measured: about D / 2 for 1 cm with thumbnails) stays below it. A group
//!    joins another only if their demonstrations are disjoint, so no demonstration ever
//!    has two of its dwells in one state, and closest-first order lets each take's dwell
//!    join its own sub-goal before a farther one. (A demonstration "has a dwell" in a cluster when min points of that
//!    demonstration's dwell frames are members.) With one layout for every take nothing is
//!    merged: the clusters of different takes share the demonstrations of their orders.
//!
//!    The merge is also bounded by the **start spread** `S`: the largest distance between
//!    two demonstrations' views of the start state (the mean of each one's dwell frames in
//!    its start cluster, step 4c's). The start is where two takes differ most: every block
//!    lies where the take's layout put it, and each sub-goal achieved puts one block at a
//!    fixed target, so two takes' views of one state lie no farther apart than their
//!    starts do (measured with thumbnails: up to 0.99 of their own starts' distance).
//!    Clusters merge while closer than `min(D, max(S, D / 2))`: where the layouts do not
//!    differ (`S` near 0) the takes still differ in what their motions left behind
//!    (placement error, the arm's pose after a fast or a slow motion: Place-2 with
//!    `--speed 0.25..2` has its goal views 0.02 `D` apart, in two DBSCAN clusters), so
//!    `S` never bounds the merge below half a sub-goal change. `--merge-cap C` replaces the
//!    cap `D` by `C D` ([`DEFAULT_MERGE_CAP`]: 1). `D` alone assumes that two sub-goals
//!    two changes apart lie farther than one change; EfficientNet-Lite0 features of a noisy
//!    camera break that (Place-2 `--human`: "first block placed" and "second block placed"
//!    3.0-3.6 apart, `D` 4.1-4.5), while their start spread stays below (1.2-3.1). With one
//!    demonstration there is no `S`, and nothing could merge anyway.
//!
//!    4c. **Every demonstration starts in the initial state.** The start is the one state
//!    where a take's layout jitter shows in every block, so it is the first to split
//!    (Pyramid-3 `--human`, seed 4: its two takes' start clusters stayed apart, farther
//!    than `3/4 D` with `D` = 1.26, and gave 6 states for 5). The demonstrations say it
//!    too: each begins at the task's start, the RM's initial state. So the clusters holding
//!    each demonstration's first dwell are joined before 4b's distance merge, whatever
//!    their distance, under 4b's one condition: groups that share a demonstration stay
//!    apart.
//! 5. **kappa** keeps the propositions mutually exclusive on every frame, including the
//!    frames an agent will see that no demonstration showed. Half the smallest distance
//!    `D` between two prototypes does that for any frame: `||phi(s) - phi(s_i*)|| < D/2`
//!    and `||phi(s) - phi(s_j*)|| < D/2` would put the prototypes closer than `D` (the
//!    triangle inequality). On the demonstration frames, exclusivity holds exactly when
//!    kappa does not exceed `min_s d_2(s)`, the distance from `phi(s)` to its
//!    second-nearest prototype; kappa = `min(D/2, min_s d_2(s))` (times `1 - 1e-9` to stay
//!    strictly below). The demonstration bound alone is usually close to `D` and so
//!    tolerant that states the demonstrations never showed match a sub-goal (in Stack-2,
//!    the red block put on the blue one at the blue block's start lies within it of the
//!    "red at its goal" prototype); an agent on the inferred RM finds such states. A
//!    diagnostic reports clusters whose own frames are not all within kappa of their
//!    prototype.
//!
//! Every value can be overridden (`--eps`, `--min-points`, `--kappa`, `--merge-cap`); the chosen
//! values, and where each came from, are reported in [`ChosenParameters`].

use ndarray::ArrayView2;
use serde::{Deserialize, Serialize};

use super::crop::PixelBox;
use super::dbscan::{k_distance_extremes, Clustering, NeighbourSearch};
use super::labeling::LabelingFunction;
use super::Error;

/// What the caller fixes; `None` means "choose automatically".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferenceParams {
    /// DBSCAN's epsilon_cluster.
    pub eps: Option<f64>,
    /// DBSCAN's min points.
    pub min_points: Option<usize>,
    /// The labeling threshold kappa of eq. 5.
    pub kappa: Option<f64>,
    /// Reduce the embeddings to this many principal components before clustering.
    pub pca_dim: Option<usize>,
    /// Neighbour search for DBSCAN and k-distances.
    pub search: NeighbourSearch,
    /// Turn on the shaping of eq. 6-7 with this gamma in the returned machine.
    pub gamma: Option<f64>,
    /// Report frames with two propositions true as diagnostics instead of failing.
    pub allow_overlap: bool,
    /// Crop applied to every frame before embedding.
    pub crop: Option<PixelBox>,
    /// Frames per embedder call.
    pub batch_size: usize,
    /// Step 4b's cap on the merge bound as a multiple `C` of the sub-goal separation `D`
    /// (the bound is `min(C D, max(S, D/2))`; `None`: `C` = [`DEFAULT_MERGE_CAP`]).
    #[serde(default)]
    pub merge_cap: Option<f64>,
    /// Step 0: learn the transient mask and fill its cells before embedding
    /// ([`super::transient`]); `false` embeds the frames as they are.
    #[serde(default = "yes")]
    pub transient_mask: bool,
    /// Step 0: map each take's colours onto the first take's ([`super::tone`]); `false`
    /// embeds every take's colours as they are.
    #[serde(default = "yes")]
    pub take_tone: bool,
    /// Step 0: read each take's frames at the whole-pixel shift that brings its first frame
    /// onto the first take's ([`super::align`]); `false` reads every take where it is.
    #[serde(default = "yes")]
    pub take_align: bool,
}

fn yes() -> bool {
    true
}

impl Default for InferenceParams {
    fn default() -> Self {
        InferenceParams {
            eps: None,
            min_points: None,
            kappa: None,
            pca_dim: None,
            search: NeighbourSearch::Auto,
            gamma: None,
            allow_overlap: false,
            crop: None,
            batch_size: 32,
            merge_cap: None,
            transient_mask: true,
            take_tone: true,
            take_align: true,
        }
    }
}

/// Whether a parameter was chosen automatically or given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Automatic,
    Override,
}

/// The parameters inference ran with, and the evidence they were chosen from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChosenParameters {
    pub eps: f64,
    pub eps_source: Source,
    pub min_points: usize,
    pub min_points_source: Source,
    pub kappa: f64,
    pub kappa_source: Source,
    /// Otsu threshold on frame-to-frame steps below which the scene counts as still.
    pub still_threshold: f64,
    /// Width of the moving average step 1 ran on (step 1a; 1: single frames).
    #[serde(default = "one")]
    pub dwell_smoothing: usize,
    /// Lengths in frames of the detected dwells, per demonstration, in time order.
    pub dwell_lengths: Vec<Vec<usize>>,
    /// Shortest dwell, in frames.
    pub shortest_dwell: usize,
    /// Largest k-distance of a dwell frame and smallest of a moving frame (k = min points).
    pub dwell_k_distance_max: f64,
    pub moving_k_distance_min: f64,
    /// `min_s d_2(s)`: the largest kappa keeping propositions exclusive on the demonstrations.
    pub kappa_exclusive_max: f64,
    /// Half the smallest distance between two prototypes: the largest kappa keeping
    /// propositions exclusive on every possible frame.
    #[serde(default)]
    pub kappa_separation: f64,
    /// Largest distance from a cluster member to its own prototype.
    pub cluster_radius_max: f64,
    pub pca_dim: Option<usize>,
    /// Step 4b: the smallest distance between the means of two clusters holding dwells of
    /// the same demonstration (infinite when no two do), and the DBSCAN clusters merged
    /// into each state's cluster (one list per merged group, DBSCAN ids after step 4).
    #[serde(default = "infinite")]
    pub subgoal_separation: f64,
    /// Step 4b: `S`, the largest distance between two demonstrations' views of the start
    /// state (`None` with one demonstration, or in files written before it existed).
    #[serde(default)]
    pub start_spread: Option<f64>,
    #[serde(default)]
    pub merged_clusters: Vec<Vec<usize>>,
    /// Step 4b: `C`, the cap on the merge bound as a multiple of `D` ([`merge_bound`]).
    #[serde(default = "default_merge_cap")]
    pub merge_cap: f64,
    #[serde(default = "automatic")]
    pub merge_cap_source: Source,
}

/// A group of merged clusters: its clusters, feature sum, frame count, demonstrations with a dwell.
type Group = (
    Vec<usize>,
    Vec<f64>,
    usize,
    std::collections::BTreeSet<usize>,
);

/// Step 4b merges clusters whose means are closer than this fraction of [`merge_bound`]
/// (see the module documentation for why 1).
pub const MERGE_FRACTION: f64 = 1.0;

fn infinite() -> f64 {
    f64::INFINITY
}

fn default_merge_cap() -> f64 {
    DEFAULT_MERGE_CAP
}

fn automatic() -> Source {
    Source::Automatic
}

fn one() -> usize {
    1
}

/// Step 4b: merges the clusters of the same sub-goal seen in different takes (see the
/// module documentation), below [`merge_bound`] with the cap `cap` (a multiple of `D`);
/// relabels `clustering` in place (groups numbered by their first cluster) and returns
/// `(D, the group of each cluster)`.
pub fn merge_across_takes(
    points: ArrayView2<'_, f64>,
    clustering: &mut Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    min_points: usize,
    cap: f64,
) -> TakeMerge {
    let k = clustering.num_clusters;
    let mut groups = cluster_groups(points, clustering, in_dwell, frame_of, min_points);
    let sep = subgoal_separation(&groups);
    let demos: Vec<std::collections::BTreeSet<usize>> =
        groups.iter().map(|g| g.3.clone()).collect();
    let start_of = start_clusters(clustering, in_dwell, frame_of, &demos);
    let (spread, start_pairs) = start_spread(points, clustering, in_dwell, frame_of, &start_of);
    let mut starts: Vec<usize> = start_of.values().copied().collect();
    starts.sort_unstable();
    starts.dedup();
    join_starts(&mut groups, &starts);
    let threshold = MERGE_FRACTION * merge_bound(sep, spread, cap);
    if threshold.is_finite() {
        merge_below(&mut groups, threshold, sep);
    }
    groups.sort_by_key(|g| g.0[0]);
    let mut group_of = vec![0; k];
    for (g, grp) in groups.iter().enumerate() {
        for &c in &grp.0 {
            group_of[c] = g;
        }
    }
    for l in clustering.labels.iter_mut() {
        *l = l.map(|c| group_of[c]);
    }
    clustering.num_clusters = groups.len();
    TakeMerge {
        separation: sep,
        start_spread: spread,
        start_pairs,
        group_of,
    }
}

/// Step 4b's bound on the distance of two merged clusters: `min(C D, max(S, D / 2))`,
/// with the cap `C` = `cap` ([`DEFAULT_MERGE_CAP`] unless overridden). The start spread
/// `S` bounds it where the takes' layouts differ; where they do not (`S` near 0), the
/// takes still differ in what their motions left behind (placement error and arm pose
/// after a fast or slow motion), so `S` never bounds it below half a sub-goal change
/// ([`SPREAD_FLOOR`]). Without `S` (one demonstration) it is `C D`.
pub fn merge_bound(separation: f64, start_spread: Option<f64>, cap: f64) -> f64 {
    match start_spread {
        Some(s) => (cap * separation).min(s.max(SPREAD_FLOOR * separation)),
        None => cap * separation,
    }
}

/// Step 4b's cap `C` on the merge bound, as a multiple of `D`: 1, so that two clusters
/// merge only while closer than the smallest change any take shows between two of its
/// sub-goals (module documentation). `--merge-cap` overrides it: `sqrt(2)` keeps takes
/// 2 cm apart in one state where `D` splits them, and merged two different sub-goals of
/// Place-3 at 2 cm (docs/robustness.md, "The merge cap").
pub const DEFAULT_MERGE_CAP: f64 = 1.0;

/// The fraction of `D` below which the start spread never bounds step 4b's merge.
pub const SPREAD_FLOOR: f64 = 0.5;

/// What steps 4b-4c found: `D`, the start spread `S` (`None` with fewer than two
/// demonstrations) and the group of each cluster.
#[derive(Clone, Debug, PartialEq)]
pub struct TakeMerge {
    pub separation: f64,
    pub start_spread: Option<f64>,
    /// Every pair of demonstrations' views of the start state, farthest first.
    pub start_pairs: Vec<StartPair>,
    pub group_of: Vec<usize>,
}

/// Two demonstrations' views of the start state: each the mean of the demonstration's dwell
/// frames in its start cluster (frames `first..=last` of it), and their distance.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StartPair {
    pub demos: (usize, usize),
    pub frames: ((usize, usize), (usize, usize)),
    pub distance: f64,
}

/// Step 4b's `S`: the largest distance between two demonstrations' views of the start
/// state, each the mean of the demonstration's dwell frames in its start cluster. The
/// start is where two takes differ most (every block lies at its take's layout, and each
/// sub-goal achieved puts one at a fixed target), so two takes' views of any one state
/// lie no farther apart than this. `None` with fewer than two demonstrations. Returns it
/// with every pair of views, farthest first.
fn start_spread(
    points: ArrayView2<'_, f64>,
    clustering: &Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    start_of: &std::collections::BTreeMap<usize, usize>,
) -> (Option<f64>, Vec<StartPair>) {
    // Per demonstration: the feature sum, the frame count and the first and last frame.
    type View = (Vec<f64>, usize, (usize, usize));
    let mut views: std::collections::BTreeMap<usize, View> = Default::default();
    for (r, l) in clustering.labels.iter().enumerate() {
        let (d, f) = frame_of[r];
        if !in_dwell[r] || l.is_none() || *l != start_of.get(&d).copied() {
            continue;
        }
        let (sum, n, span) = views
            .entry(d)
            .or_insert_with(|| (vec![0.0; points.ncols()], 0, (f, f)));
        for (s, v) in sum.iter_mut().zip(points.row(r)) {
            *s += v;
        }
        *n += 1;
        *span = (span.0.min(f), span.1.max(f));
    }
    let means: Vec<(usize, Vec<f64>, (usize, usize))> = views
        .into_iter()
        .map(|(d, (sum, n, span))| (d, sum.into_iter().map(|s| s / n as f64).collect(), span))
        .collect();
    let mut pairs = Vec::new();
    for a in 0..means.len() {
        for b in a + 1..means.len() {
            pairs.push(StartPair {
                demos: (means[a].0, means[b].0),
                frames: (means[a].2, means[b].2),
                distance: super::neighbours::euclidean(&means[a].1, &means[b].1),
            });
        }
    }
    pairs.sort_by(|x, y| y.distance.total_cmp(&x.distance));
    (pairs.first().map(|p| p.distance), pairs)
}

/// One group per DBSCAN cluster: the cluster, its feature sum and frame count, and the
/// demonstrations with a dwell in it (at least min points of their dwell frames).
fn cluster_groups(
    points: ArrayView2<'_, f64>,
    clustering: &Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    min_points: usize,
) -> Vec<Group> {
    let k = clustering.num_clusters;
    let dim = points.ncols();
    let mut sums = vec![vec![0.0; dim]; k];
    let mut counts = vec![0usize; k];
    for (r, l) in clustering.labels.iter().enumerate() {
        if let Some(c) = *l {
            counts[c] += 1;
            for (s, v) in sums[c].iter_mut().zip(points.row(r)) {
                *s += v;
            }
        }
    }
    dwelling_demos(clustering, in_dwell, frame_of, min_points)
        .into_iter()
        .enumerate()
        .map(|(c, demos)| (vec![c], sums[c].clone(), counts[c], demos))
        .collect()
}

/// The demonstrations that dwell in each cluster: those with at least min points of
/// their dwell frames in it.
pub(crate) fn dwelling_demos(
    clustering: &Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    min_points: usize,
) -> Vec<std::collections::BTreeSet<usize>> {
    let mut dwell_of: Vec<std::collections::BTreeMap<usize, usize>> =
        vec![Default::default(); clustering.num_clusters];
    for (r, l) in clustering.labels.iter().enumerate() {
        if let (Some(c), true) = (*l, in_dwell[r]) {
            *dwell_of[c].entry(frame_of[r].0).or_default() += 1;
        }
    }
    dwell_of
        .into_iter()
        .map(|m| {
            m.into_iter()
                .filter(|&(_, n)| n >= min_points)
                .map(|(d, _)| d)
                .collect()
        })
        .collect()
}

/// The distance between two groups' means.
fn group_distance(a: &Group, b: &Group) -> f64 {
    a.1.iter()
        .zip(&b.1)
        .map(|(x, y)| {
            let d = x / a.2 as f64 - y / b.2 as f64;
            d * d
        })
        .sum::<f64>()
        .sqrt()
}

/// `D`: the smallest distance between the means of two clusters that hold dwells of the
/// same demonstration (two of its successive sub-goals); infinite when no two do.
fn subgoal_separation(groups: &[Group]) -> f64 {
    let mut sep = f64::INFINITY;
    for a in 0..groups.len() {
        for b in a + 1..groups.len() {
            if !groups[a].3.is_disjoint(&groups[b].3) {
                sep = sep.min(group_distance(&groups[a], &groups[b]));
            }
        }
    }
    sep
}

/// Step 4c: every demonstration starts in the initial state, so the clusters of the
/// demonstrations' first dwells are one state, however far apart their layouts put them
/// (groups with a demonstration in common stay apart, as in 4b). Each start joins the
/// first start group it shares no demonstration with.
fn join_starts(groups: &mut Vec<Group>, starts: &[usize]) {
    for (i, &c) in starts.iter().enumerate() {
        let group_of = |groups: &[Group], c: usize| groups.iter().position(|g| g.0.contains(&c));
        let Some(b) = group_of(groups, c) else {
            continue;
        };
        let target = starts[..i]
            .iter()
            .filter_map(|&s| group_of(groups, s))
            .find(|&a| a != b && groups[a].3.is_disjoint(&groups[b].3));
        if let Some(a) = target {
            let (a, b) = (a.min(b), a.max(b));
            let gb = groups.remove(b);
            join(&mut groups[a], gb);
        }
    }
}

/// Step 4b: merges the closest pair of groups with dwells of disjoint sets of
/// demonstrations while their means are closer than `threshold` (centroid linkage). `sep`
/// is `D`, for the debug event on what stayed apart.
fn merge_below(groups: &mut Vec<Group>, threshold: f64, sep: f64) {
    // Centroid distances between groups, kept up to date: a merge recomputes only the
    // merged group's row (O(k^2 d) in all instead of O(k^3 d)).
    let mut between: Vec<Vec<f64>> = groups
        .iter()
        .map(|a| groups.iter().map(|b| group_distance(a, b)).collect())
        .collect();
    let mergeable =
        |ga: &Group, gb: &Group| !ga.3.is_empty() && !gb.3.is_empty() && ga.3.is_disjoint(&gb.3);
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..groups.len() {
            for b in a + 1..groups.len() {
                if !mergeable(&groups[a], &groups[b]) {
                    continue;
                }
                let d = between[a][b];
                if d < threshold && best.is_none_or(|(bd, _, _)| d < bd) {
                    best = Some((d, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else {
            if tracing::enabled!(tracing::Level::DEBUG) {
                // What stayed apart: the closest pair of groups that could have merged
                // (no demonstration in both), as a fraction of D.
                let mut closest = f64::INFINITY;
                for a in 0..groups.len() {
                    for b in a + 1..groups.len() {
                        if mergeable(&groups[a], &groups[b]) {
                            closest = closest.min(between[a][b] / sep);
                        }
                    }
                }
                tracing::debug!(
                    separation = sep,
                    threshold,
                    closest_unmerged_fraction = closest,
                    merge_fraction = MERGE_FRACTION,
                    "step 4b: no more groups to merge"
                );
            }
            return;
        };
        let gb = groups.remove(b);
        between.remove(b);
        for row in &mut between {
            row.remove(b);
        }
        join(&mut groups[a], gb);
        for c in 0..groups.len() {
            let d = group_distance(&groups[a], &groups[c]);
            between[a][c] = d;
            between[c][a] = d;
        }
    }
}

/// Adds group `b` to group `a`: clusters, feature sums, frame counts, demonstrations.
fn join(a: &mut Group, b: Group) {
    a.0.extend(b.0);
    a.0.sort_unstable();
    for (s, v) in a.1.iter_mut().zip(&b.1) {
        *s += v;
    }
    a.2 += b.2;
    a.3.extend(b.3);
}

/// Step 4c: the cluster of each demonstration's first dwell (the cluster of its earliest
/// dwell frame among the clusters where it has a dwell), for each demonstration that has
/// one.
fn start_clusters(
    clustering: &Clustering,
    in_dwell: &[bool],
    frame_of: &[(usize, usize)],
    demos: &[std::collections::BTreeSet<usize>],
) -> std::collections::BTreeMap<usize, usize> {
    let mut first: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
    for (r, l) in clustering.labels.iter().enumerate() {
        let Some(c) = *l else { continue };
        let (d, t) = frame_of[r];
        if !in_dwell[r] || !demos[c].contains(&d) {
            continue;
        }
        let e = first.entry(d).or_insert((t, c));
        if t < e.0 {
            *e = (t, c);
        }
    }
    first.into_iter().map(|(d, (_, c))| (d, c)).collect()
}

/// Otsu's threshold on `values`: the cut maximising the between-class variance.
/// Returns the midpoint between the two classes' nearest values; `None` if all are equal.
pub fn otsu_threshold(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n < 2 || v[0] == v[n - 1] {
        return None;
    }
    let total: f64 = v.iter().sum();
    let mut sum0 = 0.0;
    let mut best = (f64::NEG_INFINITY, 0);
    for i in 1..n {
        sum0 += v[i - 1];
        if v[i] == v[i - 1] {
            continue;
        }
        let (w0, w1) = (i as f64, (n - i) as f64);
        let (m0, m1) = (sum0 / w0, (total - sum0) / w1);
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best.0 {
            best = (between, i);
        }
    }
    let i = best.1;
    Some(0.5 * (v[i - 1] + v[i]))
}

/// Relative margin above the largest dwell k-distance when eps is set to it (step 3).
pub const TIE_MARGIN: f64 = 1e-8;

/// Relative noise floor of frame-to-frame steps (fraction of the largest step).
pub const STILL_FLOOR: f64 = 1e-3;

/// The median moving step must be at least this many times the median still step for
/// the split of step 1 to count as dwells versus motion.
pub const MIN_SPEED_RATIO: f64 = 3.0;

/// The dwell analysis of step 1: still threshold, the dwell runs `(demo, first frame, length)`.
#[derive(Clone, Debug)]
pub struct Dwells {
    pub still_threshold: f64,
    pub runs: Vec<(usize, usize, usize)>,
    /// Still runs too short to be dwells (pauses during a motion), same layout.
    pub pauses: Vec<(usize, usize, usize)>,
    /// Largest frame-to-frame step over all demonstrations.
    pub max_step: f64,
    /// Width of the moving average the analysis ran on (step 1a; 1: none).
    pub smoothing: usize,
}

/// Step 1a's moving-average widths (frames), tried in order until dwells stand out.
pub const DWELL_SMOOTHING: [usize; 5] = [1, 3, 5, 9, 17];

/// Step 1: finds the dwells of every demonstration; `ranges[d]` is the rows of demo `d` in
/// `points`. Tries the widths of [`DWELL_SMOOTHING`] in order (step 1a) and keeps the
/// first at which the still/moving split holds.
pub fn find_dwells(
    points: ArrayView2<'_, f64>,
    ranges: &[std::ops::Range<usize>],
) -> crate::infer::Result<Dwells> {
    for w in DWELL_SMOOTHING {
        match find_dwells_smoothed(points, ranges, w) {
            Err(Error::NoDwell) => {
                tracing::debug!(smoothing = w, "step 1: no dwell at this smoothing");
            }
            found => return found,
        }
    }
    Err(Error::NoDwell)
}

/// The frame-to-frame steps of each demonstration's embeddings, after a centred moving
/// average over `w` frames (truncated at the demonstration's ends) when `w > 1`.
fn smoothed_steps(
    points: ArrayView2<'_, f64>,
    ranges: &[std::ops::Range<usize>],
    w: usize,
) -> Vec<Vec<f64>> {
    ranges
        .iter()
        .map(|r| {
            let demo = points.slice(ndarray::s![r.clone(), ..]);
            if w <= 1 {
                steps_between_rows(demo)
            } else {
                steps_between_rows(moving_average(demo, w).view())
            }
        })
        .collect()
}

/// `||row_{t+1} - row_t||` for every pair of consecutive rows.
fn steps_between_rows(rows: ArrayView2<'_, f64>) -> Vec<f64> {
    (0..rows.nrows().saturating_sub(1))
        .map(|t| {
            rows.row(t)
                .iter()
                .zip(rows.row(t + 1).iter())
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}

/// Each row replaced by the mean of the `w` rows centred on it (fewer at the ends).
fn moving_average(rows: ArrayView2<'_, f64>, w: usize) -> ndarray::Array2<f64> {
    let (n, half) = (rows.nrows(), w / 2);
    let mut out = ndarray::Array2::<f64>::zeros(rows.raw_dim());
    for (t, mut m) in out.rows_mut().into_iter().enumerate() {
        let (lo, hi) = (t.saturating_sub(half), (t + half + 1).min(n));
        for i in lo..hi {
            m += &rows.row(i);
        }
        m /= (hi - lo) as f64;
    }
    out
}

/// Step 1 at one smoothing width `w`.
fn find_dwells_smoothed(
    points: ArrayView2<'_, f64>,
    ranges: &[std::ops::Range<usize>],
    w: usize,
) -> crate::infer::Result<Dwells> {
    let steps = smoothed_steps(points, ranges, w);
    let max_step = steps.iter().flatten().copied().fold(0.0, f64::max);
    if max_step <= 0.0 {
        return Err(Error::NoMotion);
    }
    // Steps below a thousandth of the largest one (a pixel's edge flickering under
    // sub-micrometre settling, say) are indistinguishable from standing still: the floor
    // keeps Otsu's split from separating exact zeros from such flicker.
    let floor = max_step * STILL_FLOOR;
    let logs: Vec<f64> = steps.iter().flatten().map(|s| (s + floor).ln()).collect();
    let still_threshold = otsu_threshold(&logs)
        .map(|t| t.exp() - floor)
        .ok_or(Error::NoDwell)?;
    // Otsu always splits; a real dwell is much stiller than motion.
    let median = |mut v: Vec<f64>| -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let all = steps.iter().flatten().copied();
    let still = median(all.clone().filter(|&s| s <= still_threshold).collect());
    let moving = median(all.filter(|&s| s > still_threshold).collect());
    if moving < MIN_SPEED_RATIO * still {
        tracing::debug!(
            smoothing = w,
            still_median = still,
            moving_median = moving,
            "step 1: moving steps too close to still ones"
        );
        return Err(Error::NoDwell);
    }
    let mut runs = Vec::new();
    for (d, s) in steps.iter().enumerate() {
        let mut t = 0;
        while t < s.len() {
            if s[t] <= still_threshold {
                let start = t;
                while t < s.len() && s[t] <= still_threshold {
                    t += 1;
                }
                runs.push((d, start, t - start + 1));
            } else {
                t += 1;
            }
        }
    }
    if runs.is_empty() {
        return Err(Error::NoDwell);
    }
    // Demonstrations start and end at rest: the still runs holding a demonstration's
    // first or last frame are dwells, and the shortest of them sets the scale.
    let opening_closing = runs
        .iter()
        .filter(|&&(d, start, len)| start == 0 || start + len == ranges[d].len())
        .map(|r| r.2)
        .min();
    let cut = match opening_closing {
        Some(reference) => reference.div_ceil(2),
        None => {
            // No demonstration starts or ends still: cut at the first drop by a factor 2
            // or more, going from the longest run down.
            let mut lengths: Vec<usize> = runs.iter().map(|r| r.2).collect();
            lengths.sort_unstable_by(|a, b| b.cmp(a));
            lengths
                .windows(2)
                .find(|w| w[0] >= 2 * w[1])
                .map_or(0, |w| w[0])
        }
    };
    let (runs, pauses) = runs.into_iter().partition(|r| r.2 >= cut);
    Ok(Dwells {
        still_threshold,
        runs,
        pauses,
        max_step,
        smoothing: w,
    })
}

impl Dwells {
    /// Per stacked row: `(in a dwell, in any still run)`.
    pub fn masks(&self, ranges: &[std::ops::Range<usize>], rows: usize) -> (Vec<bool>, Vec<bool>) {
        let mut dwell = vec![false; rows];
        let mut still = vec![false; rows];
        for (list, is_dwell) in [(&self.runs, true), (&self.pauses, false)] {
            for &(demo, start, len) in list {
                let r0 = ranges[demo].start + start;
                for r in r0..r0 + len {
                    still[r] = true;
                    dwell[r] |= is_dwell;
                }
            }
        }
        (dwell, still)
    }
}

/// Steps 1-3: eps and min points (each from `params` when given there). kappa (step 5)
/// needs the prototypes, so the pipeline sets it afterwards with [`exclusive_kappa`].
pub fn choose_parameters(
    points: ArrayView2<'_, f64>,
    ranges: &[std::ops::Range<usize>],
    params: &InferenceParams,
) -> crate::infer::Result<(ChosenParameters, Option<Dwells>)> {
    let dwells = find_dwells(points, ranges);
    // Overrides for both parameters make the dwell analysis optional.
    let dwells = match (dwells, params.eps, params.min_points) {
        (Ok(d), _, _) => Some(d),
        (Err(_), Some(_), Some(_)) => None,
        (Err(e), _, _) => return Err(e),
    };
    let shortest = dwells
        .as_ref()
        .map_or(0, |d| d.runs.iter().map(|r| r.2).min().unwrap_or(0));
    let (min_points, min_points_source) = match params.min_points {
        Some(m) => (m, Source::Override),
        None => (shortest / 2 + 1, Source::Automatic),
    };
    let mut dwell_max = f64::NAN;
    let mut moving_min = f64::NAN;
    let (eps, eps_source) = match (params.eps, &dwells) {
        (Some(e), _) => (e, Source::Override),
        (None, Some(d)) => {
            let (in_dwell, still) = d.masks(ranges, points.nrows());
            // Moving frames: in no still run (pauses are neither dwell nor moving).
            let moving: Vec<bool> = still.iter().map(|s| !s).collect();
            (dwell_max, moving_min) =
                k_distance_extremes(points, min_points, params.search, &in_dwell, &moving)?;
            let eps = if moving_min.is_infinite() {
                (2.0 * dwell_max).max(d.max_step * 1e-3)
            } else if dwell_max < moving_min {
                0.5 * (dwell_max + moving_min)
            } else {
                // A frame's min-points-th neighbour lies at exactly this distance, so a
                // hair more keeps it inside whichever way another implementation rounds.
                dwell_max * (1.0 + TIE_MARGIN)
            };
            (eps.max(d.max_step * 1e-9), Source::Automatic)
        }
        (None, None) => unreachable!("dwells are only skipped when eps is given"),
    };
    let given_cap = positive_override(
        "merge-cap",
        params.merge_cap,
        "must be a positive finite multiple of the sub-goal separation D (default 1; e.g. 1.414)",
    )?;
    let (merge_cap, merge_cap_source) = match given_cap {
        Some(c) => (c, Source::Override),
        None => (DEFAULT_MERGE_CAP, Source::Automatic),
    };
    let mut dwell_lengths = vec![Vec::new(); ranges.len()];
    if let Some(d) = &dwells {
        for &(demo, _, len) in &d.runs {
            dwell_lengths[demo].push(len);
        }
    }
    let chosen = ChosenParameters {
        eps,
        eps_source,
        min_points,
        min_points_source,
        kappa: f64::NAN,
        kappa_source: Source::Automatic,
        still_threshold: dwells.as_ref().map_or(f64::NAN, |d| d.still_threshold),
        dwell_smoothing: dwells.as_ref().map_or(1, |d| d.smoothing),
        dwell_lengths,
        shortest_dwell: shortest,
        dwell_k_distance_max: dwell_max,
        moving_k_distance_min: moving_min,
        kappa_exclusive_max: f64::NAN,
        kappa_separation: f64::NAN,
        cluster_radius_max: f64::NAN,
        pca_dim: params.pca_dim,
        subgoal_separation: f64::INFINITY,
        start_spread: None,
        merged_clusters: Vec::new(),
        merge_cap,
        merge_cap_source,
    };
    Ok((chosen, dwells))
}

/// An override of parameter `name`: `given` when it is a positive finite number, `None`
/// when not given; anything else is [`Error::InvalidParameter`] with `reason`.
pub(crate) fn positive_override(
    name: &'static str,
    given: Option<f64>,
    reason: &str,
) -> crate::infer::Result<Option<f64>> {
    match given {
        Some(v) if !(v.is_finite() && v > 0.0) => Err(Error::InvalidParameter {
            name,
            value: v.to_string(),
            reason: reason.into(),
        }),
        v => Ok(v),
    }
}

/// Step 5: `min_s d_2(s)`, the largest kappa keeping the propositions exclusive on
/// every row of `points`: the smallest distance of a row to its second-nearest
/// proposition (the distance to a proposition is to its nearest prototype).
pub fn exclusive_kappa(points: ArrayView2<'_, f64>, labeling: &LabelingFunction) -> f64 {
    exclusive_kappa_of(labeling.distance_matrix(points).view())
}

/// [`exclusive_kappa`] from the frames' distances to the propositions
/// ([`LabelingFunction::distance_matrix`]).
pub fn exclusive_kappa_of(distances: ArrayView2<'_, f64>) -> f64 {
    let mut best = f64::INFINITY;
    for row in distances.rows() {
        let (mut d1, mut d2) = (f64::INFINITY, f64::INFINITY);
        for &d in row {
            if d < d1 {
                d2 = d1;
                d1 = d;
            } else if d < d2 {
                d2 = d;
            }
        }
        best = best.min(d2);
    }
    best
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn otsu_splits_two_groups() {
        let v = [0.0, 0.1, 0.05, 5.0, 5.2, 4.9, 5.1];
        let t = otsu_threshold(&v).unwrap();
        assert!(t > 0.1 && t < 4.9, "{t}");
        assert_eq!(otsu_threshold(&[1.0, 1.0]), None);
    }

    /// A 1-D "video": dwell 20 at 0, move to 10 in 10 frames, pause 3, move on, dwell 20 at 20.
    fn video() -> Array2<f64> {
        let mut v = vec![0.0; 20];
        v.extend((1..=10).map(|i| i as f64));
        v.extend([10.0, 10.0]);
        v.extend((11..=20).map(|i| i as f64));
        v.extend(vec![20.0; 19]);
        Array2::from_shape_vec((v.len(), 1), v).unwrap()
    }

    #[test]
    fn dwells_exclude_short_pauses_and_give_min_points_and_eps() {
        let x = video();
        let d = find_dwells(x.view(), &[0..x.nrows()]).unwrap();
        let lengths: Vec<usize> = d.runs.iter().map(|r| r.2).collect();
        assert_eq!(lengths, vec![20, 20]);
        let (c, _) =
            choose_parameters(x.view(), &[0..x.nrows()], &InferenceParams::default()).unwrap();
        assert_eq!(c.min_points, 11);
        assert_eq!(c.dwell_k_distance_max, 0.0);
        assert!(c.eps > 0.0 && c.eps < c.moving_k_distance_min, "{c:?}");
    }

    /// Step 1a: a 64-d "video" of two 40-frame dwells joined by a 20-frame move (5 a frame
    /// along one axis), with uniform noise of +-0.5 on every coordinate of every frame, as
    /// a noisy camera gives a CNN's features: a still step (about 3.3) is then more than
    /// a third of a moving one (about 6), so single frames cannot tell rest from motion;
    /// a moving average can.
    #[test]
    fn noisy_dwells_are_found_on_a_moving_average() {
        const DIM: usize = 64;
        let mut x: u64 = 7;
        let mut noise = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut path: Vec<f64> = vec![0.0; 40];
        path.extend((1..=20).map(|i| 5.0 * i as f64));
        path.extend(vec![100.0; 40]);
        let n = path.len();
        let mut v = Vec::with_capacity(n * DIM);
        for p in &path {
            v.push(p + noise());
            v.extend((1..DIM).map(|_| noise()));
        }
        let x = Array2::from_shape_vec((n, DIM), v).unwrap();
        let ranges = [0..n];
        // Control: on single frames the split does not hold.
        assert!(matches!(
            find_dwells_smoothed(x.view(), &ranges, 1),
            Err(Error::NoDwell)
        ));
        let d = find_dwells(x.view(), &ranges).unwrap();
        assert!(d.smoothing > 1, "{d:?}");
        let lengths: Vec<usize> = d.runs.iter().map(|r| r.2).collect();
        assert_eq!(lengths.len(), 2, "{d:?}");
        assert!(
            lengths.iter().all(|&l| (30..=41).contains(&l)),
            "{lengths:?}"
        );
        // The dwells are the two rests: the first starts at frame 0, the second ends last.
        assert_eq!(d.runs[0].1, 0);
        assert_eq!(d.runs[1].1 + d.runs[1].2, n);
    }

    #[test]
    fn a_still_video_is_an_error_and_overrides_skip_the_analysis() {
        let x = Array2::<f64>::zeros((30, 2));
        assert!(find_dwells(x.view(), &[0..30]).is_err());
        let p = InferenceParams {
            eps: Some(0.5),
            min_points: Some(4),
            ..Default::default()
        };
        let (c, _) = choose_parameters(x.view(), &[0..30], &p).unwrap();
        assert_eq!(
            (c.eps, c.min_points, c.eps_source),
            (0.5, 4, Source::Override)
        );
    }

    /// Clusters of 2 frames each; `spec[c] = (demo, x, y)`.
    fn clusters(spec: &[(usize, f64, f64)]) -> (Array2<f64>, Clustering, Vec<(usize, usize)>) {
        let mut v = Vec::new();
        let mut labels = Vec::new();
        let mut frames = Vec::new();
        for (c, &(d, x, y)) in spec.iter().enumerate() {
            for k in 0..2 {
                v.extend([x, y + 0.01 * k as f64]);
                labels.push(Some(c));
                frames.push((d, 2 * c + k));
            }
        }
        let n = labels.len();
        let c = Clustering {
            labels,
            core: vec![true; n],
            num_clusters: spec.len(),
        };
        (Array2::from_shape_vec((n, 2), v).unwrap(), c, frames)
    }

    #[test]
    fn each_sub_goal_merges_across_takes_and_nothing_else() {
        // Three takes of a two-dwell task, layouts up to ~1.4 apart, sub-goal change ~10.
        let (x, mut c, f) = clusters(&[
            (0, 0.0, 0.0),
            (0, 10.0, 0.0),
            (1, 1.0, 0.0),
            (1, 10.0, 1.0),
            (2, 0.0, 1.0),
            (2, 11.0, 0.0),
        ]);
        let m = merge_across_takes(x.view(), &mut c, &[true; 12], &f, 1, DEFAULT_MERGE_CAP);
        // Every pair of start views, farthest first, with the frames each was taken from.
        let pairs: Vec<((usize, usize), f64)> = m
            .start_pairs
            .iter()
            .map(|p| (p.demos, p.distance))
            .collect();
        assert_eq!(pairs.len(), 3);
        assert_eq!(pairs[0].0, (1, 2));
        assert!((pairs[0].1 - 2f64.sqrt()).abs() < 1e-9, "{pairs:?}");
        assert!(
            pairs.iter().skip(1).all(|p| (p.1 - 1.0).abs() < 1e-9),
            "{pairs:?}"
        );
        assert_eq!(m.start_spread, Some(pairs[0].1));
        for p in &m.start_pairs {
            let ((a0, a1), (b0, b1)) = p.frames;
            assert!(a0 <= a1 && b0 <= b1, "{p:?}");
        }
        let (sep, group_of) = (m.separation, m.group_of);
        assert!((sep - 82f64.sqrt()).abs() < 1e-9, "{sep}");
        assert_eq!(group_of, vec![0, 1, 0, 1, 0, 1]);
        assert_eq!(c.num_clusters, 2);
        // One layout, two orders: start and goal shared, the two middle states apart by
        // two sub-goal changes, never merged.
        let mut shared = clusters(&[
            (0, 0.0, 0.0),
            (0, 10.0, 0.0),
            (1, 0.0, 10.0),
            (0, 10.0, 10.0),
        ]);
        for (r, l) in shared.1.labels.iter().enumerate() {
            if matches!(l, Some(0) | Some(3)) && r % 2 == 1 {
                shared.2[r].0 = 1;
            }
        }
        let (x, mut c, f) = shared;
        let group_of =
            merge_across_takes(x.view(), &mut c, &[true; 8], &f, 1, DEFAULT_MERGE_CAP).group_of;
        assert_eq!(group_of, vec![0, 1, 2, 3]);
    }

    #[test]
    fn sub_goals_of_different_orders_stay_apart_beyond_the_start_spread() {
        // Two orders of a two-block task: start, one block placed (a different block in
        // each take), both placed. The starts lie 1 apart and the goals 0.5; the two middle
        // states are 6 apart, below the smallest sub-goal change D = 10 but far beyond
        // what the takes' layouts move a view of one state.
        let (x, mut c, f) = clusters(&[
            (0, 0.0, 0.0),
            (0, 10.0, 0.0),
            (0, 10.0, 12.0),
            (1, 0.0, 1.0),
            (1, 16.0, 0.0),
            (1, 10.5, 12.0),
        ]);
        let m = merge_across_takes(x.view(), &mut c, &[true; 12], &f, 1, DEFAULT_MERGE_CAP);
        assert!((m.separation - 10.0).abs() < 1e-9, "{}", m.separation);
        let spread = m.start_spread.expect("two demonstrations");
        assert!((spread - 1.0).abs() < 1e-9, "{spread}");
        // Control: the middle states are closer than D, so D alone would merge them.
        assert!(6.0 < MERGE_FRACTION * m.separation);
        assert_eq!(
            m.group_of,
            vec![0, 1, 2, 0, 3, 2],
            "only starts and goals merge"
        );
        assert_eq!(c.num_clusters, 4);
        // One layout for both takes (S = 0), goals 1 apart from what the motions left
        // behind: they merge, below half a sub-goal change.
        let (x, mut c, f) =
            clusters(&[(0, 0.0, 0.0), (0, 10.0, 0.0), (1, 0.0, 0.0), (1, 10.0, 1.0)]);
        let m = merge_across_takes(x.view(), &mut c, &[true; 8], &f, 1, DEFAULT_MERGE_CAP);
        assert!(m.start_spread.expect("two demonstrations") < 1e-9);
        assert_eq!(m.group_of, vec![0, 1, 0, 1]);
        assert_eq!(merge_bound(10.0, Some(0.0), 1.0), 5.0);
        assert_eq!(merge_bound(10.0, Some(7.0), 1.0), 7.0);
        assert_eq!(merge_bound(10.0, Some(12.0), 1.0), 10.0);
        // The cap: 1.5 D lets S = 1.2 D bound it, and caps S = 2 D at 1.5 D.
        assert_eq!(merge_bound(10.0, Some(12.0), 1.5), 12.0);
        assert_eq!(merge_bound(10.0, Some(20.0), 1.5), 15.0);
        assert_eq!(merge_bound(10.0, Some(0.0), 1.5), 5.0);
        assert_eq!(merge_bound(10.0, None, 1.0), 10.0);
        // One demonstration: no spread, D alone bounds the merge.
        let (x, mut c, f) = clusters(&[(0, 0.0, 0.0), (0, 10.0, 0.0)]);
        assert_eq!(
            merge_across_takes(x.view(), &mut c, &[true; 4], &f, 1, DEFAULT_MERGE_CAP).start_spread,
            None
        );
    }

    #[test]
    fn every_take_starts_in_one_state_however_far_its_layout() {
        // Two takes of a one-sub-goal task: the goals coincide, the starts lie 12 apart,
        // beyond 4b's reach (the sub-goal change, about 10).
        let (x, mut c, f) = clusters(&[
            (0, 0.0, 0.0),
            (0, 10.0, 10.0),
            (1, 12.0, 0.0),
            (1, 10.5, 10.0),
        ]);
        let m = merge_across_takes(x.view(), &mut c, &[true; 8], &f, 1, DEFAULT_MERGE_CAP);
        let (sep, group_of) = (m.separation, m.group_of);
        assert!(
            12.0 > MERGE_FRACTION * sep,
            "the starts must be beyond 4b: {sep}"
        );
        assert_eq!(group_of, vec![0, 1, 0, 1], "step 4c joins the starts");
        // A take whose first dwell lies in a cluster another take also dwells in later is
        // not joined with the other starts (they share a demonstration).
        let (x, mut c, mut f) = clusters(&[
            (0, 0.0, 0.0),
            (0, 10.0, 10.0),
            (1, 20.0, 0.0),
            (1, 30.0, 10.0),
        ]);
        f[3].0 = 1; // one frame of cluster 1 (demo 0's goal) is a dwell frame of demo 1 ...
        f[3].1 = 0; // ... its first.
        let group_of =
            merge_across_takes(x.view(), &mut c, &[true; 8], &f, 1, DEFAULT_MERGE_CAP).group_of;
        assert_eq!(group_of, vec![0, 1, 2, 3]);
    }

    #[test]
    fn separation_kappa_is_half_the_closest_prototype_pair() {
        let l = LabelingFunction {
            prototypes: vec![vec![0.0, 0.0], vec![3.0, 4.0], vec![0.0, 8.0]],
            kappa: 1.0,
            pca: None,
            take_prototypes: Vec::new(),
        };
        assert_eq!(l.separation(), 2.5);
        let one = LabelingFunction {
            prototypes: vec![vec![0.0, 0.0]],
            ..l
        };
        assert_eq!(one.separation(), f64::INFINITY);
    }

    #[test]
    fn exclusive_kappa_is_the_smallest_second_distance() {
        let x = Array2::from_shape_vec((3, 1), vec![0.0, 1.0, 4.0]).unwrap();
        let l = LabelingFunction {
            prototypes: vec![vec![0.0], vec![4.0]],
            kappa: 1.0,
            pca: None,
            take_prototypes: Vec::new(),
        };
        assert_eq!(exclusive_kappa(x.view(), &l), 3.0);
    }
}
