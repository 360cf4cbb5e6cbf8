//! The generated workcell scenes load in MuJoCo 2.2.2, checked with Debian's mujoco-* tools.
//!
//! These tools (package libmujoco-samples) are the reference the safe `sim`
//! layer is compared against; each test writes the generated XML to a file
//! and runs one tool on it, asserting its exit status and what it prints.

use rmi::scene::{workcell_xml, SceneSpec};
use std::path::PathBuf;
use std::process::Command;

fn write_scene(n: usize) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("scenes");
    std::fs::create_dir_all(&dir).expect("create the scene folder");
    let path = dir.join(format!("workcell_{n}.xml"));
    let xml = workcell_xml(&SceneSpec::with_blocks(n)).expect("default scene is valid");
    std::fs::write(&path, xml).expect("write the scene");
    path
}

fn run(tool: &str, args: &[&str]) -> String {
    let out = Command::new(tool)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{tool} not runnable ({e}): run `bash scripts/setup.sh`"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "{tool} {args:?} failed ({}):\n{text}",
        out.status
    );
    text
}

/// The number printed after `label` on one of the tool's lines.
fn figure(text: &str, label: &str) -> f64 {
    text.lines()
        .find_map(|l| l.trim_start().strip_prefix(label))
        .and_then(|rest| {
            rest.trim_start_matches([' ', ':'])
                .split_whitespace()
                .next()
        })
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no `{label}` figure in:\n{text}"))
}

#[test]
fn every_block_count_compiles_to_a_binary_model() {
    for n in 1..=6 {
        let xml = write_scene(n);
        let mjb = xml.with_extension("mjb");
        let _ = std::fs::remove_file(&mjb);
        let text = run(
            "mujoco-compile",
            &[xml.to_str().unwrap(), mjb.to_str().unwrap()],
        );
        assert!(text.contains("Done"), "{n} blocks:\n{text}");
        let size = std::fs::metadata(&mjb).map(|m| m.len()).unwrap_or(0);
        assert!(size > 10_000, "{n} blocks: binary model of {size} bytes");
    }
}

#[test]
fn saved_and_reloaded_scene_matches_the_original() {
    // testxml loads the XML, saves it, reloads the saved copy and compares
    // every model field; it prints errors instead of failing its exit code.
    for n in [2, 6] {
        let text = run("mujoco-testxml", &[write_scene(n).to_str().unwrap()]);
        assert!(!text.contains("Error"), "{n} blocks:\n{text}");
        let diff = figure(&text, "Max difference");
        assert!(
            diff < 1e-5,
            "{n} blocks: saved model differs by {diff}:\n{text}"
        );
    }
}

#[test]
fn physics_of_the_six_block_scene_runs_with_the_expected_sizes() {
    let text = run(
        "mujoco-testspeed",
        &[write_scene(6).to_str().unwrap(), "2000", "1", "0.01", "0"],
    );
    // 7 arm hinges + 2 finger slides + 6 free joints of 6 dofs each.
    assert_eq!(figure(&text, "Degrees of freedom"), 9.0 + 36.0, "{text}");
    // The six blocks rest on the table: each box-on-plane contact has 4 points.
    let contacts = figure(&text, "Contacts per step");
    assert!(
        (20.0..=40.0).contains(&contacts),
        "contacts per step {contacts}:\n{text}"
    );
    assert!(figure(&text, "Simulation time") > 0.0);
}
