//! Runs scikit-learn's DBSCAN (scripts/dbscan_sklearn.py through $RMI_PYTHON) on points from Rust.

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

use ndarray::ArrayView2;

/// scikit-learn's answer on the same points.
pub struct Reference {
    /// -1 for noise.
    pub labels: Vec<i64>,
    #[allow(dead_code)]
    pub core: Vec<bool>,
    pub seconds: Vec<f64>,
}

/// The Python interpreter with scikit-learn, if the environment names one.
pub fn python() -> Option<String> {
    std::env::var("RMI_PYTHON").ok().filter(|p| !p.is_empty())
}

/// Runs DBSCAN(eps, min_samples, n_jobs) `repeats` times in scikit-learn on `points`
/// (`n_jobs` 1: one thread, -1: every core).
pub fn sklearn_dbscan(
    python: &str,
    points: ArrayView2<'_, f64>,
    eps: f64,
    min_samples: usize,
    repeats: usize,
    n_jobs: i32,
) -> Result<Reference, String> {
    let mut file = tempfile::NamedTempFile::new().map_err(|e| format!("temp file: {e}"))?;
    let mut bytes = Vec::with_capacity(points.len() * 8);
    for v in points.iter() {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    file.write_all(&bytes)
        .map_err(|e| format!("writing points: {e}"))?;
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/dbscan_sklearn.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(file.path())
        .args([
            points.nrows().to_string(),
            points.ncols().to_string(),
            format!("{eps:e}"),
            min_samples.to_string(),
            repeats.to_string(),
            n_jobs.to_string(),
        ])
        .output()
        .map_err(|e| format!("running {python}: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("bad JSON from the script: {e}"))?;
    let labels = v["labels"]
        .as_array()
        .ok_or("no labels")?
        .iter()
        .map(|x| x.as_i64().unwrap_or(-2))
        .collect();
    let core = v["core"]
        .as_array()
        .ok_or("no core")?
        .iter()
        .map(|x| x.as_bool().unwrap_or(false))
        .collect();
    let seconds = v["seconds"]
        .as_array()
        .ok_or("no seconds")?
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect();
    Ok(Reference {
        labels,
        core,
        seconds,
    })
}
