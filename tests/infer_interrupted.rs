//! `rmi infer` killed with SIGKILL at any moment never leaves a half-written output folder:
//! the folder is absent (or the previous run's, whole) until the new one is complete, and a
//! rerun succeeds.
mod cli_util;

use std::process::Command;
use std::time::Instant;

mod synthetic_util;
use rmi::infer::Inference;
use synthetic_util::SyntheticTask;

fn record(dir: &std::path::Path) {
    let task = SyntheticTask {
        noise: 6,
        ..SyntheticTask::place(2)
    };
    for (d, order) in task.orders().iter().enumerate() {
        let demo = task.render(order, d as u64);
        let front = dir.join(format!("demo_{d:03}/front"));
        std::fs::create_dir_all(&front).unwrap();
        for (t, f) in demo.frames.iter().enumerate() {
            let (h, w, _) = f.dim();
            image::RgbImage::from_raw(w as u32, h as u32, f.iter().copied().collect())
                .unwrap()
                .save(front.join(format!("{t:05}.png")))
                .unwrap();
        }
    }
}

#[test]
fn a_killed_infer_leaves_no_half_folder_and_the_rerun_succeeds() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    record(&demos);
    let out = dir.path().join("rm");
    let args = |out: &std::path::Path| {
        vec![
            "infer".to_string(),
            "--demos".into(),
            demos.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    // How long a whole run takes, then kills spread over its second half, where it writes.
    let t = Instant::now();
    let reference = dir.path().join("reference");
    let a = args(&reference);
    cli_util::rmi(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let whole = t.elapsed();
    let mut killed_before_the_end = 0;
    for k in 0..16u32 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rmi"))
            .args(args(&out))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole.mul_f64(0.5 + 0.55 * k as f64 / 16.0));
        let finished = child.try_wait().unwrap().is_some();
        // SIGKILL: nothing of rmi runs after it.
        let _ = child.kill();
        child.wait().unwrap();
        if !finished {
            killed_before_the_end += 1;
        }
        // `out` is absent or a whole folder that loads; never a partial one.
        if out.exists() {
            Inference::load(&out).unwrap_or_else(|e| panic!("kill {k}: {e}"));
            for f in ["rm.txt", "params.json", "report.txt"] {
                assert!(out.join(f).exists(), "kill {k}: {f} missing");
            }
        }
    }
    assert!(
        killed_before_the_end > 0,
        "no run was killed before it ended"
    );
    // The rerun succeeds and gives the reference's machine.
    let a = args(&out);
    cli_util::rmi(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(
        std::fs::read_to_string(out.join("rm.json")).unwrap(),
        std::fs::read_to_string(reference.join("rm.json")).unwrap()
    );
    assert!(!dir.path().join("rm.part").exists());
}
