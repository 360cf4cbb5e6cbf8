//! DBSCAN benchmark: rmi (kiddo KD-tree, the exact projected index, brute force) against scikit-learn on the same points, with ratios and a check that the labels are identical.
//!
//! Run: `source ~/.cache/rmi/env.sh && cargo bench --bench dbscan`. Each figure is the
//! median of REPEATS runs of the clustering alone (neighbour search + expansion; for
//! scikit-learn `DBSCAN(...).fit` timed inside Python, without interpreter start-up),
//! measured in the same run on the same points: first one thread each (rmi
//! `dbscan_with_threads(.., 1)`, scikit-learn `n_jobs=1`), then for the KD-tree cases
//! every core each (rmi's default `dbscan`, scikit-learn `n_jobs=-1`).

mod dbscan_common;

use std::time::Instant;

use ndarray::Array2;
use rand::{Rng, SeedableRng};
#[path = "../tests/synthetic_util/mod.rs"]
mod synthetic_util;
use rmi::infer::{
    dbscan_with_threads, DbscanParams, Embedder, NeighbourSearch, Pca, ThumbnailEmbedder,
};
use synthetic_util::SyntheticTask;

use dbscan_common::sklearn;

const REPEATS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn blobs(seed: u64, n: usize, dim: usize) -> Array2<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vec<f64>> = (0..8)
        .map(|_| (0..dim).map(|_| rng.random_range(-10.0..10.0)).collect())
        .collect();
    Array2::from_shape_fn((n, dim), |(i, j)| {
        if i % 10 == 9 {
            rng.random_range(-12.0..12.0)
        } else {
            centres[i % 8][j] + rng.random_range(-1.0..1.0)
        }
    })
}

fn video(dim: Option<usize>) -> Array2<f64> {
    let task = SyntheticTask {
        noise: 10,
        ..SyntheticTask::place(3)
    };
    let mut e = ThumbnailEmbedder::default();
    let mut rows = Vec::new();
    for (i, o) in task.orders().iter().enumerate() {
        let d = task.render(o, i as u64);
        let views: Vec<_> = d.frames.iter().map(|f| f.view()).collect();
        rows.push(e.embed(&views).expect("thumbnail").mapv(f64::from));
    }
    let views: Vec<_> = rows.iter().map(|r| r.view()).collect();
    let x = ndarray::concatenate(ndarray::Axis(0), &views).expect("same width");
    match dim {
        Some(k) => Pca::fit(x.view(), k).expect("pca").transform(x.view()),
        None => x,
    }
}

fn time_ours(
    x: &Array2<f64>,
    p: DbscanParams,
    search: NeighbourSearch,
) -> (f64, usize, Vec<Option<usize>>) {
    time_threads(x, p, search, 1)
}

fn time_threads(
    x: &Array2<f64>,
    p: DbscanParams,
    search: NeighbourSearch,
    threads: usize,
) -> (f64, usize, Vec<Option<usize>>) {
    let mut t = Vec::new();
    let mut last = None;
    for _ in 0..REPEATS {
        let t0 = Instant::now();
        let c = dbscan_with_threads(x.view(), p, search, threads).expect("dbscan");
        t.push(t0.elapsed().as_secs_f64());
        last = Some(c);
    }
    let c = last.expect("REPEATS > 0");
    (median(t), c.num_clusters, c.labels)
}

fn main() {
    // `cargo bench` passes --bench; nothing to parse.
    let py = sklearn::python();
    if py.is_none() {
        eprintln!("RMI_PYTHON is not set (source ~/.cache/rmi/env.sh): scikit-learn columns will be empty");
    }
    let cases: Vec<(String, Array2<f64>, f64, usize)> = vec![
        ("blobs 3-d".into(), blobs(1, 2_000, 3), 0.5, 10),
        ("blobs 3-d".into(), blobs(2, 10_000, 3), 0.5, 10),
        ("blobs 3-d".into(), blobs(3, 50_000, 3), 0.5, 10),
        ("blobs 8-d".into(), blobs(4, 10_000, 8), 1.2, 10),
        ("blobs 16-d".into(), blobs(5, 5_000, 16), 2.5, 10),
        ("blobs 16-d".into(), blobs(6, 20_000, 16), 2.5, 10),
        ("blobs 16-d".into(), blobs(7, 50_000, 16), 2.5, 10),
        ("place-3 video, PCA 8".into(), video(Some(8)), 0.5, 16),
        ("place-3 video, 768-d".into(), video(None), 0.5, 16),
    ];
    println!(
        "{:<24} {:>7} {:>4} {:>9} {:>12} {:>12} {:>12} {:>12} {:>14}",
        "points",
        "n",
        "dim",
        "clusters",
        "rmi kd ms",
        "rmi proj ms",
        "rmi brute ms",
        "sklearn ms",
        "sklearn/rmi"
    );
    for (name, x, eps, min_points) in cases.iter().cloned() {
        let p = DbscanParams::new(eps, min_points).expect("valid");
        let kd = (x.ncols() <= rmi::infer::dbscan::MAX_KD_DIM)
            .then(|| time_ours(&x, p, NeighbourSearch::KdTree));
        let proj = (x.ncols() > rmi::infer::dbscan::MAX_KD_DIM)
            .then(|| time_ours(&x, p, NeighbourSearch::Projected));
        let brute = (x.nrows() <= 20_000).then(|| time_ours(&x, p, NeighbourSearch::BruteForce));
        for (name2, other) in [("projected", &proj), ("kd-tree", &kd)] {
            if let (Some(o), Some(b)) = (other, &brute) {
                assert_eq!(
                    o.2, b.2,
                    "{name}: {name2} and brute force label differently"
                );
            }
        }
        let best = [&kd, &proj, &brute]
            .into_iter()
            .flatten()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .cloned()
            .expect("one method runs");
        let sk = py.as_ref().map(|py| {
            let r = sklearn::sklearn_dbscan(py, x.view(), eps, min_points, REPEATS, 1)
                .expect("scikit-learn");
            let k = r
                .labels
                .iter()
                .filter(|&&l| l >= 0)
                .collect::<std::collections::BTreeSet<_>>()
                .len();
            assert_eq!(
                k, best.1,
                "{name}: scikit-learn found {k} clusters, rmi {}",
                best.1
            );
            let theirs: Vec<Option<usize>> = r
                .labels
                .iter()
                .map(|&l| (l >= 0).then_some(l as usize))
                .collect();
            assert_eq!(
                theirs, best.2,
                "{name}: scikit-learn's labels differ from rmi's"
            );
            median(r.seconds)
        });
        let ms = |v: Option<f64>| v.map_or("-".to_string(), |s| format!("{:.2}", s * 1e3));
        let ratio = sk.map_or("-".to_string(), |s| format!("{:.2}x", s / best.0));
        println!(
            "{:<24} {:>7} {:>4} {:>9} {:>12} {:>12} {:>12} {:>12} {:>14}",
            name,
            x.nrows(),
            x.ncols(),
            best.1,
            ms(kd.as_ref().map(|k| k.0)),
            ms(proj.as_ref().map(|k| k.0)),
            ms(brute.as_ref().map(|b| b.0)),
            ms(sk),
            ratio
        );
    }
    println!("(medians of {REPEATS} runs, one thread each; ratio = scikit-learn time / fastest rmi time, > 1 means rmi is faster)");

    // Every core each: rmi's default `dbscan` (parallel KD-tree queries) against
    // scikit-learn's n_jobs=-1 (parallel radius_neighbors), on the KD-tree cases.
    let threads = rmi::infer::dbscan::default_threads();
    println!(
        "\nevery core ({threads} threads rmi, n_jobs=-1 scikit-learn), KD-tree cases:\n{:<24} {:>7} {:>4} {:>14} {:>12} {:>14}",
        "points", "n", "dim", "rmi kd ms", "sklearn ms", "sklearn/rmi"
    );
    for (name, x, eps, min_points) in cases
        .iter()
        .filter(|c| c.1.ncols() <= rmi::infer::dbscan::MAX_KD_DIM)
    {
        let p = DbscanParams::new(*eps, *min_points).expect("valid");
        let ours = time_threads(x, p, NeighbourSearch::KdTree, threads);
        let single = time_threads(x, p, NeighbourSearch::KdTree, 1);
        assert_eq!(
            ours.2, single.2,
            "{name}: {threads} threads and 1 thread label differently"
        );
        let sk = py.as_ref().map(|py| {
            let r = sklearn::sklearn_dbscan(py, x.view(), *eps, *min_points, REPEATS, -1)
                .expect("scikit-learn");
            median(r.seconds)
        });
        println!(
            "{:<24} {:>7} {:>4} {:>14.2} {:>12} {:>14}",
            name,
            x.nrows(),
            x.ncols(),
            ours.0 * 1e3,
            sk.map_or("-".to_string(), |s| format!("{:.2}", s * 1e3)),
            sk.map_or("-".to_string(), |s| format!("{:.2}x", s / ours.0)),
        );
    }

    // The whole inference on the synthetic Place-3 demo set (6 demos), for scale.
    let task = SyntheticTask {
        noise: 10,
        pause: 8,
        ..SyntheticTask::place(3)
    };
    let frames: Vec<_> = task
        .orders()
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, i as u64).frames)
        .collect();
    let n: usize = frames.iter().map(|f| f.len()).sum();
    let mut t = Vec::new();
    let mut states = 0;
    for _ in 0..REPEATS {
        let t0 = Instant::now();
        let r = rmi::infer::infer_reward_machine(
            &frames,
            &mut ThumbnailEmbedder::default(),
            &rmi::infer::InferenceParams::default(),
        )
        .expect("inference");
        t.push(t0.elapsed().as_secs_f64());
        states = r.rm.num_states();
    }
    println!(
        "full inference, synthetic Place-3 ({n} frames 64x64, thumbnail 768-d, automatic parameters): {:.1} ms median, {states} states",
        median(t) * 1e3
    );
}
