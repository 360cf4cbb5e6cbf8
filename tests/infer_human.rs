//! `rmi demos --human` (take jitter, rest lengths, speeds, hesitations, pixel noise) on every built-in task infers the exact reward machine with automatic parameters (one seed each; `scripts/human_robustness.sh` measures more), and the default exact index gives what brute force gives.

mod cli_util;
use cli_util::{isomorphic as compare, rmi};

/// `rmi infer --demos DEMOS --out OUT --embedder efficientnet-lite0`: its output.
fn infer_with_cnn(demos: &str, out: &str) -> String {
    rmi(&[
        "infer",
        "--demos",
        demos,
        "--out",
        out,
        "--embedder",
        "efficientnet-lite0",
    ])
}

#[test]
fn human_demonstrations_of_every_builtin_task_infer_the_exact_machine() {
    for task in ["stack2", "place2", "pyramid3", "stack3", "place3"] {
        let dir = tempfile::tempdir().unwrap();
        let (demos, out) = (dir.path().join("demos"), dir.path().join("rm"));
        let (demos, out) = (demos.to_str().unwrap(), out.to_str().unwrap());
        rmi(&[
            "demos", "--task", task, "--out", demos, "--seed", "0", "--human",
        ]);
        let report = rmi(&["infer", "--demos", demos, "--out", out]);
        let (isomorphic, verdict) = compare(out, demos);
        assert!(isomorphic, "{task} --human seed 0: {verdict}\n{report}");
        // The quadratic reference: the same machine, prototypes, kappa and cluster sizes.
        let brute = dir.path().join("brute");
        let brute = brute.to_str().unwrap();
        rmi(&[
            "infer",
            "--demos",
            demos,
            "--out",
            brute,
            "--neighbours",
            "brute-force",
        ]);
        for file in ["rm.json", "labeling.json"] {
            let (a, b) = (
                std::fs::read(format!("{out}/{file}")).unwrap(),
                std::fs::read(format!("{brute}/{file}")).unwrap(),
            );
            assert!(
                a == b,
                "{task}: {file} differs between the default index and brute force"
            );
        }
        let sizes = |dir: &str| -> Vec<String> {
            std::fs::read_to_string(format!("{dir}/report.txt"))
                .unwrap()
                .lines()
                .filter(|l| l.contains("frames in cluster") || l.starts_with("DBSCAN:"))
                .map(String::from)
                .collect()
        };
        assert_eq!(sizes(out), sizes(brute), "{task}: clusters differ");
    }
}

/// Control: the file comparison above does see a change (another kappa changes labeling.json).
#[test]
fn the_comparison_with_brute_force_can_fail() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos = demos.to_str().unwrap();
    rmi(&[
        "demos", "--task", "stack2", "--out", demos, "--seed", "0", "--human",
    ]);
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    rmi(&["infer", "--demos", demos, "--out", a.to_str().unwrap()]);
    rmi(&[
        "infer",
        "--demos",
        demos,
        "--out",
        b.to_str().unwrap(),
        "--neighbours",
        "brute-force",
        "--kappa",
        "0.5",
    ]);
    assert_ne!(
        std::fs::read(a.join("labeling.json")).unwrap(),
        std::fs::read(b.join("labeling.json")).unwrap()
    );
}

/// Step 4c: three Stack-2 takes laid out up to 1 cm apart, embedded with EfficientNet-Lite0.
/// Before 4c their start states stayed three states (4-5 inferred states for 3): the
/// starts lay farther apart than 4b's 3/4 of a sub-goal change. Every take starts in the
/// initial state, so they are one. Seed 2 gave 5 states before.
#[test]
fn takes_laid_out_apart_start_in_one_state_with_the_cnn_embedder() {
    let dir = tempfile::tempdir().unwrap();
    let (demos, out) = (dir.path().join("demos"), dir.path().join("rm"));
    let (demos, out) = (demos.to_str().unwrap(), out.to_str().unwrap());
    rmi(&[
        "demos",
        "--task",
        "stack2",
        "--out",
        demos,
        "--seed",
        "2",
        "--per-order",
        "3",
        "--take-jitter",
        "0.01",
    ]);
    let report = infer_with_cnn(demos, out);
    let (isomorphic, verdict) = compare(out, demos);
    assert!(isomorphic, "{verdict}\n{report}");
    let text = std::fs::read_to_string(format!("{out}/report.txt")).unwrap();
    assert!(
        text.contains("[0, 3, 4]"),
        "the three takes' start clusters are not the merged group:\n{text}"
    );
}

/// Step 4b's start spread and the take views: `--human` on the tasks with several sub-goal
/// orders, embedded with EfficientNet-Lite0. The camera noise spreads that embedder's
/// views so far that two different states no take shows together ("first block placed",
/// "second block placed") lie closer than the smallest sub-goal change `D`; merging below
/// `D` alone joined them (0/10 seeds on Place-2 and Pyramid-3). Below `min(D, max(S, D/2))` they stay
/// apart, and each take's view of a shared state labels that take's frames.
#[test]
fn several_orders_with_a_noisy_camera_infer_the_exact_machine_with_the_cnn_embedder() {
    for task in ["place2", "pyramid3"] {
        let dir = tempfile::tempdir().unwrap();
        let (demos, out) = (dir.path().join("demos"), dir.path().join("rm"));
        let (demos, out) = (demos.to_str().unwrap(), out.to_str().unwrap());
        rmi(&[
            "demos", "--task", task, "--out", demos, "--seed", "0", "--human",
        ]);
        let report = infer_with_cnn(demos, out);
        let (isomorphic, verdict) = compare(out, demos);
        assert!(isomorphic, "{task} --human seed 0: {verdict}\n{report}");
        // Control of the note the 3 cm test sees: here S < D, and no note.
        assert!(!report.contains("start views lie"), "{task}: {report}");
        let params: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(format!("{out}/params.json")).unwrap())
                .unwrap();
        let (d, s) = (
            params["chosen"]["subgoal_separation"].as_f64().unwrap(),
            params["chosen"]["start_spread"].as_f64().unwrap(),
        );
        // The merge bound min(D, max(S, D/2)) lies below D exactly when S < D: the start
        // spread bounded it.
        assert!(
            s < d,
            "{task}: the start spread {s} did not bound the merge (D = {d})"
        );
        let labeling: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(format!("{out}/labeling.json")).unwrap())
                .unwrap();
        assert!(
            !labeling["take_prototypes"].as_array().unwrap().is_empty(),
            "{task}: no take views"
        );
    }
}

/// `--merge-cap`: two Stack-3 takes laid out up to 3 cm apart. With the default bound
/// (`min(D, max(S, D/2))` = `D`) a sub-goal's views in the two takes, up to 1.2-1.3 `D`
/// apart, stay two states; capped at `sqrt(2) D` the bound is `sqrt(2) D` (their start
/// spread is 1.58 `D`) and they merge into the exact machine (docs/robustness.md, "The
/// merge cap").
#[test]
fn takes_3_cm_apart_split_with_the_default_merge_bound_and_join_below_a_larger_cap() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos = demos.to_str().unwrap();
    rmi(&[
        "demos",
        "--task",
        "stack3",
        "--out",
        demos,
        "--seed",
        "4",
        "--per-order",
        "2",
        "--take-jitter",
        "0.03",
    ]);
    let default = dir.path().join("default");
    let default = default.to_str().unwrap();
    let report = rmi(&["infer", "--demos", demos, "--out", default]);
    let (isomorphic, verdict) = compare(default, demos);
    assert!(
        !isomorphic,
        "the default bound merged the takes: {verdict}\n{report}"
    );
    assert!(
        report.contains("note: the takes' start views lie up to")
            && report.contains("--merge-cap 1.414"),
        "the report does not say that the takes lie beyond the merge bound:\n{report}"
    );
    // It names the two takes and the frames of their start views.
    assert!(
        report.contains("(1 pair): demo 0 frames 0-") && report.contains(" and demo 1 frames 0-"),
        "the report does not name the takes and frames that lie apart:\n{report}"
    );
    let capped = dir.path().join("capped");
    let capped = capped.to_str().unwrap();
    let report = rmi(&[
        "infer",
        "--demos",
        demos,
        "--out",
        capped,
        "--merge-cap",
        "1.414",
    ]);
    let (isomorphic, verdict) = compare(capped, demos);
    assert!(isomorphic, "{verdict}\n{report}");
    assert!(
        report.contains("min(1.414 D, given, max(S, D/2))"),
        "the report does not show the cap:\n{report}"
    );
    let params: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{capped}/params.json")).unwrap())
            .unwrap();
    assert_eq!(params["chosen"]["merge_cap"], 1.414);
    assert_eq!(params["chosen"]["merge_cap_source"], "override");
    assert_eq!(params["requested"]["merge_cap"], 1.414);
}
