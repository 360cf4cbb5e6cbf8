//! `rmi bench infer`: how inference scales with the number of takes, from one run: wall time and peak memory for 1, 2, 4, 8 takes per order, the exact (brute-force) path beside it, and scikit-learn's DBSCAN on the same features.
use std::io::Write as _;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use ndarray::{Array2, Axis};

use rmi::infer::{
    dbscan, embed_demo, infer_from_features, DbscanParams, InferenceParams, InferenceResult,
    NeighbourSearch, ThumbnailEmbedder,
};
use rmi::recording::{OpenOptions, Recording};
use rmi::{Error, Result};

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi bench infer --human")]
pub struct Args {
    /// Task recorded.
    #[arg(long, default_value = "place3")]
    task: String,
    /// Takes per sub-goal order to infer from, ascending; the recording holds the largest.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    takes: Vec<usize>,
    /// Recording seed and the start radius its layout is drawn with (metres).
    #[arg(long, default_value_t = 5)]
    seed: u64,
    #[arg(long, default_value_t = 0.01)]
    start_radius: f64,
    /// Record with `rmi demos --human` (takes differ in layout, timing and noise).
    #[arg(long)]
    human: bool,
    /// Where the recording is kept between runs [default: ~/.cache/rmi/bench-infer/...].
    #[arg(long)]
    data: Option<PathBuf>,
    /// Also run the exact brute-force path, and check that it gives the same RM and
    /// clusters, for take counts up to this one (it is quadratic).
    #[arg(long, default_value_t = 8)]
    exact_up_to: usize,
    /// Measurements per row (embedding and inference again); medians are printed.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// The Python with scikit-learn for the DBSCAN reference [default: the set-up script's venv].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Internal: measure this one take count in this process (the bench runs one child
    /// process per row, so each row's peak memory is its own).
    #[arg(long, hide = true)]
    only: Option<usize>,
    /// Internal: the first row's total time, for the ratio.
    #[arg(long, hide = true)]
    first_total: Option<f64>,
}

/// The reference script (scripts/dbscan_sklearn.py), run as `python -c`.
const SKLEARN: &str = include_str!("../../scripts/dbscan_sklearn.py");

pub fn run(a: Args) -> Result<()> {
    if a.takes.is_empty() || a.takes.contains(&0) || !a.takes.windows(2).all(|w| w[0] < w[1]) {
        return Err(Error::Usage(
            "--takes must be positive and ascending, e.g. 1,2,4,8".into(),
        ));
    }
    let most = *a.takes.last().expect("checked non-empty");
    let data = match &a.data {
        Some(d) => d.clone(),
        None => cache_dir()?.join("bench-infer").join(format!(
            "{}-seed{}-radius{}{}-x{most}",
            a.task,
            a.seed,
            a.start_radius,
            if a.human { "-human" } else { "" }
        )),
    };
    match a.only {
        None => parent(&a, most, &data),
        Some(t) => child(&a, t, &data),
    }
}

/// The child process: measures inference on the first `t` takes of each order of `data`
/// and prints one table row, then the total for the parent.
fn child(a: &Args, t: usize, data: &std::path::Path) -> Result<()> {
    let rec = Recording::open(data, &OpenOptions::default())?;
    let meta = rec
        .meta()
        .ok_or_else(|| Error::Usage(format!("{} is not an rmi recording", data.display())))?;
    let per_order = rec.len() / rmi::task::Task::load(&a.task)?.orders().len();
    if per_order < t {
        return Err(Error::Usage(format!(
            "{} holds {per_order} takes per order, fewer than {t}: delete it or pass another --data",
            data.display()
        )));
    }
    let params = InferenceParams {
        crop: Some(rmi::infer::crop::table_box(&meta.cameras.front)),
        ..InferenceParams::default()
    };
    let python = rmi::experiment::ray::python(a.python.as_deref());
    let (mut embeds, mut clusters, mut last) = (Vec::new(), Vec::new(), None);
    for _ in 0..a.repeats.max(1) {
        let t0 = Instant::now();
        let subset = embed_takes(&rec, per_order, t, &params)?;
        embeds.push(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        let fast = infer_from_features(&subset, &params)?;
        clusters.push(t0.elapsed().as_secs_f64());
        last = Some((subset, fast));
    }
    let (subset, fast) = last.expect("at least one repeat");
    let (embed, cluster) = (super::median(embeds), super::median(clusters));
    let frames: usize = subset.iter().map(|f| f.nrows()).sum();
    let peak = peak_memory()? as f64 / 1e6;
    let total = embed + cluster;
    let ratio = total / a.first_total.unwrap_or(total);
    let (exact_s, same) = if t <= a.exact_up_to {
        brute_force_check(&subset, &params, &fast)?
    } else {
        ("-".into(), "-".into())
    };
    let (sk, sk_ratio) = match sklearn_reference(&python, &subset, &fast) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("no scikit-learn reference: {e}");
            ("-".into(), "-".into())
        }
    };
    println!(
        "{:>5} {:>7} {:>7} {:>9.2} {:>10.2} {:>9.2} {:>8.2}x {:>10.1} {:>8} {:>11} {:>11} {:>9}",
        t,
        frames,
        fast.rm.num_states(),
        embed,
        cluster,
        total,
        ratio,
        peak,
        exact_s,
        same,
        sk,
        sk_ratio
    );
    let _ = std::io::stdout().flush();
    // The parent reads the total from the last line.
    println!("total {total}");
    Ok(())
}

/// The first `t` takes of each order (recordings are order-major), decoded and embedded
/// with the thumbnail embedder.
fn embed_takes(
    rec: &Recording,
    per_order: usize,
    t: usize,
    params: &InferenceParams,
) -> Result<Vec<Array2<f32>>> {
    let mut embedder = ThumbnailEmbedder::default();
    let mut subset: Vec<Array2<f32>> = Vec::new();
    for d in (0..rec.len()).filter(|d| d % per_order < t) {
        let frames = rec.read_demo(d)?;
        let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
        subset.push(embed_demo(
            d,
            &views,
            &mut embedder,
            params.crop,
            params.batch_size,
        )?);
    }
    Ok(subset)
}

/// Inference again with brute-force neighbour search: its time (s) and whether it gives
/// the same result as `fast`.
fn brute_force_check(
    subset: &[Array2<f32>],
    params: &InferenceParams,
    fast: &rmi::infer::InferenceResult,
) -> Result<(String, String)> {
    let t0 = Instant::now();
    let exact = infer_from_features(
        subset,
        &InferenceParams {
            search: NeighbourSearch::BruteForce,
            ..params.clone()
        },
    )?;
    let same = if same_result(fast, &exact) {
        "yes"
    } else {
        "NO"
    };
    Ok((
        format!("{:.2}", t0.elapsed().as_secs_f64()),
        same.to_string(),
    ))
}

/// Records the data if needed, then measures each take count in a child process.
fn parent(a: &Args, most: usize, data: &std::path::Path) -> Result<()> {
    record(a, most, data)?;
    println!(
        "rmi bench infer: {} ({}), thumbnail embedder, automatic parameters, the first 1..{most} takes per order of {}",
        a.task,
        if a.human { "--human" } else { "identical takes" },
        data.display()
    );
    println!(
        "{:>5} {:>7} {:>7} {:>9} {:>10} {:>9} {:>9} {:>10} {:>8} {:>11} {:>11} {:>9}",
        "takes",
        "frames",
        "states",
        "embed s",
        "cluster s",
        "total s",
        "vs 1",
        "peak MB",
        "exact s",
        "same RM+cl",
        "sklearn s",
        "sk/rmi"
    );
    let exe = std::env::current_exe().map_err(|e| Error::io("finding the rmi executable", e))?;
    let mut first_total: Option<f64> = None;
    for &t in &a.takes {
        let mut cmd = Command::new(&exe);
        cmd.args(["bench", "infer", "--task", &a.task, "--data"])
            .arg(data)
            .args(["--only", &t.to_string()])
            .args(["--exact-up-to", &a.exact_up_to.to_string()])
            .args(["--repeats", &a.repeats.to_string()]);
        if let Some(py) = &a.python {
            cmd.arg("--python").arg(py);
        }
        if let Some(f) = first_total {
            cmd.args(["--first-total", &f.to_string()]);
        }
        let out = cmd
            .stderr(std::process::Stdio::inherit())
            .output()
            .map_err(|e| Error::io("running the bench's child process", e))?;
        let text = String::from_utf8_lossy(&out.stdout);
        if !out.status.success() {
            return Err(Error::Usage(format!(
                "measuring {t} takes failed ({}): {text}",
                out.status
            )));
        }
        for line in text.lines() {
            match line.strip_prefix("total ") {
                Some(v) => {
                    first_total.get_or_insert(v.parse().unwrap_or(f64::NAN));
                }
                None => println!("{line}"),
            }
        }
        let _ = std::io::stdout().flush();
    }
    println!(
        "(each row is its own process; times are medians of --repeats measurements. embed: decoding and embedding the takes' frames; cluster: the rest of inference (parameters, DBSCAN, labels, Algorithm 1) on the default exact index; vs 1: total over the first row's; peak: the process's peak resident memory after inference; exact: the brute-force path; sklearn: DBSCAN(eps, min_samples).fit on the same features and parameters, one thread, beside rmi's DBSCAN alone; ratio > 1 means rmi is faster)"
    );
    Ok(())
}

/// Records the bench's demonstrations with `rmi demos` (which resumes a partial recording).
fn record(a: &Args, per_order: usize, out: &std::path::Path) -> Result<()> {
    if out.join("recording.json").is_file() {
        if let Ok(rec) = Recording::open(out, &OpenOptions::default()) {
            let orders = rmi::task::Task::load(&a.task)?.orders().len();
            if rec.len() >= orders * per_order {
                return Ok(());
            }
        }
    }
    let exe = std::env::current_exe().map_err(|e| Error::io("finding the rmi executable", e))?;
    let mut cmd = Command::new(exe);
    cmd.args(["demos", "--task", &a.task, "--per-order"])
        .arg(per_order.to_string())
        .args([
            "--seed",
            &a.seed.to_string(),
            "--start-radius",
            &a.start_radius.to_string(),
        ])
        .arg("--out")
        .arg(out);
    if a.human {
        cmd.arg("--human");
    }
    println!("recording the bench's demonstrations once: {cmd:?}");
    let status = cmd
        .status()
        .map_err(|e| Error::io("running rmi demos", e))?;
    if !status.success() {
        return Err(Error::Usage(format!(
            "rmi demos failed ({status}) recording {}",
            out.display()
        )));
    }
    Ok(())
}

/// Same machine and the same DBSCAN cluster of every frame.
fn same_result(a: &InferenceResult, b: &InferenceResult) -> bool {
    format!("{:?}", a.rm) == format!("{:?}", b.rm)
        && a.clustering == b.clustering
        && a.labeling.prototypes == b.labeling.prototypes
}

/// `$RMI_CACHE`, else `~/.cache/rmi` (the set-up script's cache).
fn cache_dir() -> Result<PathBuf> {
    if let Some(c) = std::env::var_os("RMI_CACHE").filter(|c| !c.is_empty()) {
        return Ok(PathBuf::from(c));
    }
    std::env::var_os("HOME")
        .filter(|h| !h.is_empty())
        .map(|h| PathBuf::from(h).join(".cache/rmi"))
        .ok_or_else(|| Error::Usage("RMI_CACHE and HOME are unset: pass --data DIR".into()))
}

/// This process's peak resident memory so far (bytes), from `/proc/self/status`.
fn peak_memory() -> Result<u64> {
    let s = std::fs::read_to_string("/proc/self/status")
        .map_err(|e| Error::io("reading /proc/self/status", e))?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        .map(|kb| kb * 1024)
        .ok_or_else(|| Error::Usage("/proc/self/status has no VmHWM line".into()))
}

/// scikit-learn's DBSCAN on the features rmi clustered (after its PCA, if any), with
/// rmi's eps and min points, beside rmi's DBSCAN alone; checks the labels agree.
fn sklearn_reference(
    python: &std::path::Path,
    subset: &[Array2<f32>],
    fast: &InferenceResult,
) -> Result<(String, String)> {
    let views: Vec<_> = subset.iter().map(|f| f.view()).collect();
    let x = ndarray::concatenate(Axis(0), &views)
        .expect("equal widths")
        .mapv(f64::from);
    let p = DbscanParams::new(fast.params.eps, fast.params.min_points)?;
    let t0 = Instant::now();
    let ours = dbscan(x.view(), p, NeighbourSearch::Auto)?;
    let ours_s = t0.elapsed().as_secs_f64();
    let path = std::env::temp_dir().join(format!("rmi-bench-infer-{}.f64", std::process::id()));
    let bytes: Vec<u8> = x.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&path, &bytes)
        .map_err(|e| Error::io(format!("writing {}", path.display()), e))?;
    let out = Command::new(python)
        .arg("-c")
        .arg(SKLEARN)
        .arg(&path)
        .args([
            x.nrows().to_string(),
            x.ncols().to_string(),
            format!("{:e}", p.eps()),
            p.min_points().to_string(),
            "1".into(),
        ])
        .output();
    let _ = std::fs::remove_file(&path);
    let out = out.map_err(|e| Error::io(format!("running {}", python.display()), e))?;
    if !out.status.success() {
        return Err(Error::Usage(format!(
            "scikit-learn's DBSCAN did not run under {}: {} (install it with scripts/setup.sh or pass --python)",
            python.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| Error::Usage(format!("scikit-learn's script printed no JSON: {e}")))?;
    let labels: Vec<Option<usize>> = v["labels"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|l| l.as_i64().filter(|&l| l >= 0).map(|l| l as usize))
                .collect()
        })
        .unwrap_or_default();
    if labels != ours.labels {
        let differ: Vec<usize> = (0..labels.len().max(ours.labels.len()))
            .filter(|&i| labels.get(i) != ours.labels.get(i))
            .collect();
        return Err(Error::Usage(format!(
            "scikit-learn's DBSCAN labels differ from rmi's on the same features at {} of {} points (first: point {}, scikit-learn {:?}, rmi {:?})",
            differ.len(),
            labels.len(),
            differ[0],
            labels.get(differ[0]),
            ours.labels.get(differ[0])
        )));
    }
    let sk = v["seconds"][0].as_f64().unwrap_or(f64::NAN);
    Ok((format!("{sk:.2}"), format!("{:.2}x", sk / ours_s)))
}
