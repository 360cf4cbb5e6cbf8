//! Every reader of outside data under mutated and arbitrary input (proptest): task TOML, RM
//! JSON and reward_machines text, a demonstration's meta.json and .npy files, torch
//! checkpoints (legacy and zip), PNG/JPEG frames. The rules: no panic, no hang, no
//! allocation driven by an unchecked size field. CI runs a short sample per reader;
//! `cargo test --release --test fuzz_readers -- --ignored` runs 100,000 inputs per reader
//! (`RMI_FUZZ_ONLY=torch` runs only the readers whose name contains it).
mod cli_util;
mod nn_util;

use std::path::Path;
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use rmi::demo::Demo;
use rmi::nn::backbone::BackboneKind;
use rmi::nn::torch::StateDict;
use rmi::rm::RewardMachine;
use rmi::task::Task;

const SHORT: u32 = 48;
const LONG: u32 = 100_000;

/// A mutation of `seed`: bit flips, overwritten bytes, a truncation, or arbitrary bytes.
fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let n = seed.len().max(1);
    let s1 = seed.clone();
    let s2 = seed.clone();
    prop_oneof![
        prop::collection::vec((0..n, 0u8..8), 1..8).prop_map(move |flips| {
            let mut b = s1.clone();
            for (i, bit) in flips {
                if i < b.len() {
                    b[i] ^= 1 << bit;
                }
            }
            b
        }),
        prop::collection::vec((0..n, any::<u8>()), 1..8).prop_map(move |sets| {
            let mut b = s2.clone();
            for (i, v) in sets {
                if i < b.len() {
                    b[i] = v;
                }
            }
            b
        }),
        (0..n).prop_map(move |cut| seed[..cut].to_vec()),
        prop::collection::vec(any::<u8>(), 0..512),
    ]
}

/// Runs `check` on `cases` mutations of `seed`: it must return (an error is fine) without
/// panicking; proptest reports the smallest input that panics.
fn fuzz(name: &str, seed: Vec<u8>, cases: u32, check: impl Fn(&[u8])) {
    // RMI_FUZZ_ONLY=torch (a substring of the readers' names) runs only those.
    if std::env::var("RMI_FUZZ_ONLY").is_ok_and(|only| !name.contains(only.as_str())) {
        return;
    }
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    // The short CI sample draws the same inputs on every run (a failure reproduces); the
    // long mode draws new ones each time.
    let mut runner = if cases == SHORT {
        TestRunner::new_with_rng(
            config,
            proptest::test_runner::TestRng::deterministic_rng(
                proptest::test_runner::RngAlgorithm::ChaCha,
            ),
        )
    } else {
        TestRunner::new(config)
    };
    let result = runner.run(&mutated(seed), |bytes| {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check(&bytes)));
        prop_assert!(r.is_ok(), "{name}: the reader panicked");
        Ok(())
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    eprintln!("{name}: {cases} inputs, 0 failures");
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn task_seed() -> Vec<u8> {
    std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tasks/place3.toml")).unwrap()
}

fn rm_seed() -> RewardMachine {
    Task::load("pyramid3").unwrap().reward_machine().clone()
}

/// One recorded Stack-2 demonstration (meta.json, poses.npy, robot.npy, time.npy, frames).
fn demo_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("demos");
        cli_util::rmi(&[
            "demos",
            "--task",
            "stack2",
            "--fps",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        d
    })
    .path()
}
/// A copy of the recorded demonstration (in a temporary folder) whose `file` holds `bytes`.
fn demo_copy_with(file: &str, bytes: &[u8]) -> (tempfile::TempDir, std::path::PathBuf) {
    let src = demo_dir().join("demos/demo_000");
    let t = tempfile::tempdir().unwrap();
    let dst = t.path().join("demo_000");
    std::fs::create_dir_all(&dst).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        if p.is_file() {
            std::fs::copy(&p, dst.join(p.file_name().unwrap())).unwrap();
        } else {
            // Frame folders: a link is enough (the readers here stop before the frames).
            std::os::unix::fs::symlink(&p, dst.join(p.file_name().unwrap())).unwrap();
        }
    }
    std::fs::write(dst.join(file), bytes).unwrap();
    (t, dst)
}

/// Opens a copy of the recorded demonstration whose `file` holds `bytes`.
fn open_with(file: &str, bytes: &[u8]) {
    let (_t, dir) = demo_copy_with(file, bytes);
    let _ = Demo::open(&dir);
}

fn image_seed(format: image::ImageFormat) -> Vec<u8> {
    let img = image::RgbImage::from_fn(24, 16, |x, y| image::Rgb([x as u8 * 9, y as u8 * 13, 99]));
    let mut c = std::io::Cursor::new(Vec::new());
    img.write_to(&mut c, format).unwrap();
    c.into_inner()
}

fn read_frame(bytes: &[u8]) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("f.png");
    std::fs::write(&p, bytes).unwrap();
    let _ = rmi::frame_io::read_rgb(&p);
}

fn legacy_seed() -> Vec<u8> {
    // The pickled header of the legacy Lite0 file (magic, protocol, system info, the state
    // dict, the storage keys) and the start of its storages.
    let real = std::fs::read(BackboneKind::EfficientNetLite0.default_weights().unwrap()).unwrap();
    real[..real.len().min(64 << 10)].to_vec()
}

fn zip_seed(size: &str, stride: &str) -> Vec<u8> {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("ck.pth");
    nn_util::write_zip_checkpoint(&p, size, stride);
    std::fs::read(p).unwrap()
}

fn all(cases: u32) {
    fuzz("task TOML", task_seed(), cases, |b| {
        let _ = Task::from_toml("t", &text(b), "t.toml");
    });
    fuzz("RM JSON", rm_seed().to_json().into_bytes(), cases, |b| {
        let _ = RewardMachine::from_json(&text(b));
    });
    let rm_text = rm_seed().to_reward_machines_text().unwrap();
    fuzz("reward_machines text", rm_text.into_bytes(), cases, |b| {
        let _ = RewardMachine::from_reward_machines_text(&text(b));
    });
    let meta = std::fs::read(demo_dir().join("demos/demo_000/meta.json")).unwrap();
    fuzz("meta.json", meta, cases, |b| open_with("meta.json", b));
    let npy = std::fs::read(demo_dir().join("demos/demo_000/poses.npy")).unwrap();
    fuzz("poses.npy", npy, cases, |b| open_with("poses.npy", b));
    fuzz("torch legacy", legacy_seed(), cases, |b| {
        let _ = StateDict::from_bytes(b);
    });
    fuzz("torch zip", zip_seed("(3, 2)", "(1, 3)"), cases, |b| {
        let _ = StateDict::from_bytes(b);
    });
    fuzz(
        "PNG",
        image_seed(image::ImageFormat::Png),
        cases,
        read_frame,
    );
    fuzz(
        "JPEG",
        image_seed(image::ImageFormat::Jpeg),
        cases,
        read_frame,
    );
}

#[test]
fn readers_survive_mutated_and_arbitrary_input() {
    all(SHORT);
}

#[test]
#[ignore = "long mode: 100,000 inputs per reader (cargo test --release -- --ignored)"]
fn readers_survive_mutated_and_arbitrary_input_long() {
    all(LONG);
}

#[test]
fn size_fields_are_checked_before_allocating() {
    // A checkpoint tensor claiming 10^12 elements (a zero stride keeps it inside its
    // 7-element storage): refused, not allocated.
    let e = StateDict::from_bytes(&zip_seed("(1000000000000,)", "(0,)")).unwrap_err();
    assert!(e.contains("larger than its storage"), "{e}");
    // Sizes whose product overflows.
    let e = StateDict::from_bytes(&zip_seed("(2**40, 2**40)", "(0, 0)")).unwrap_err();
    assert!(e.contains("overflows"), "{e}");
    // A .npy header claiming 10^12 rows.
    let npy = std::fs::read(demo_dir().join("demos/demo_000/poses.npy")).unwrap();
    let header_end = npy.iter().position(|&c| c == b'\n').unwrap() + 1;
    let find = |hay: &[u8], needle: &[u8]| hay.windows(needle.len()).position(|w| w == needle);
    let start = find(&npy, b"'shape': (").unwrap() + b"'shape': (".len();
    let dim_end = start + npy[start..].iter().position(|&c| c == b',').unwrap();
    let mut bytes = npy[..start].to_vec();
    bytes.extend_from_slice(b"1000000000000");
    let grown = bytes.len() - dim_end;
    bytes.extend_from_slice(&npy[dim_end..header_end - 1]);
    // Keep the header's length (a multiple of 64, as the format requires): drop padding.
    let pad = bytes.iter().rposition(|&c| c != b' ').unwrap() + 1;
    assert!(bytes.len() - pad >= grown, "not enough header padding");
    bytes.truncate(bytes.len() - grown);
    bytes.push(b'\n');
    assert_eq!(bytes.len(), header_end);
    bytes.extend_from_slice(&npy[header_end..]);
    // Opened as a demonstration's poses: an error naming the file, not an abort.
    let (_t, dst) = demo_copy_with("poses.npy", &bytes);
    let e = Demo::open(&dst).unwrap_err().to_string();
    assert!(
        e.contains("poses.npy") && e.contains("header claims 14000000000000 elements"),
        "{e}"
    );
}
