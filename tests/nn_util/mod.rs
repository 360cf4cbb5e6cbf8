//! Helpers shared by the nn integration tests: the ONNX checker through $RMI_PYTHON, seeded data.
#![allow(dead_code)]

use std::io::Write;
use std::process::Command;

use rand::{Rng, SeedableRng};

/// The venv Python with onnx and scikit-image; the tests need it (run scripts/setup.sh).
pub fn python() -> String {
    match std::env::var("RMI_PYTHON") {
        Ok(p) if !p.is_empty() => p,
        _ => panic!("RMI_PYTHON is not set: run scripts/setup.sh and `source ~/.cache/rmi/env.sh`"),
    }
}

/// Runs `onnx.checker.check_model(model, full_check=True)` on encoded model bytes; panics with
/// the checker's message on failure.
pub fn onnx_check(bytes: &[u8]) {
    let mut f = tempfile::NamedTempFile::new().expect("temp file");
    f.write_all(bytes).expect("write model");
    let out = Command::new(python())
        .arg("-c")
        .arg("import onnx, sys; m = onnx.load(sys.argv[1]); onnx.checker.check_model(m, full_check=True); print('ok')")
        .arg(f.path())
        .output()
        .expect("running the ONNX checker through $RMI_PYTHON");
    assert!(
        out.status.success(),
        "onnx.checker rejected the model:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Seeded uniform values in [-1, 1).
pub fn rand_vec(seed: u64, n: usize) -> Vec<f32> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| r.random_range(-1.0f32..1.0)).collect()
}
