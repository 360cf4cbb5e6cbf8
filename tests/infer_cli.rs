//! `rmi infer` and `rmi compare` on a directory of PNG demonstrations rendered from a synthetic Place-2 task.

use rmi::infer::synthetic::SyntheticTask;
use rmi::rm::{RewardMachine, StateId};

fn save(frame: &ndarray::Array3<u8>, path: &std::path::Path) {
    let (h, w, _) = frame.dim();
    image::RgbImage::from_raw(w as u32, h as u32, frame.iter().copied().collect())
        .unwrap()
        .save(path)
        .unwrap();
}

/// `rmi infer DEMOS --out OUT` with every other option at its default.
fn infer_args(demos: std::path::PathBuf, out: std::path::PathBuf) -> rmi::cli::infer::Args {
    rmi::cli::infer::Args {
        demos,
        out,
        eps: None,
        min_points: None,
        kappa: None,
        pca: None,
        grid: 16,
        embedder: "thumbnail".into(),
        weights: None,
        random_weights: false,
        crop: None,
        full_frame: false,
        image_key: None,
        gamma: None,
        allow_overlap: false,
        neighbours: rmi::infer::NeighbourSearch::Auto,
    }
}

#[test]
fn infer_writes_the_machine_prototypes_and_report_and_compare_says_isomorphic() {
    let dir = tempfile::tempdir().unwrap();
    let demos_dir = dir.path().join("demos");
    let task = SyntheticTask {
        noise: 6,
        ..SyntheticTask::place(2)
    };
    let demos: Vec<_> = task
        .orders()
        .iter()
        .enumerate()
        .map(|(i, o)| task.render(o, i as u64))
        .collect();
    for (d, demo) in demos.iter().enumerate() {
        let front = demos_dir.join(format!("demo_{d:03}/front"));
        std::fs::create_dir_all(&front).unwrap();
        for (t, f) in demo.frames.iter().enumerate() {
            save(f, &front.join(format!("{t:05}.png")));
        }
    }
    let out = dir.path().join("out");
    let args = rmi::cli::infer::Args {
        gamma: Some(0.9),
        ..infer_args(demos_dir.clone(), out.clone())
    };
    rmi::cli::infer::run(args).unwrap();
    for f in [
        "rm.json",
        "rm.txt",
        "rm.dot",
        "params.json",
        "labeling.json",
        "report.txt",
        "prototypes/u0_front.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let has_dot = std::process::Command::new("dot")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    assert_eq!(
        out.join("rm.png").is_file(),
        has_dot,
        "rm.png is drawn exactly when Graphviz is installed"
    );
    let rm =
        RewardMachine::from_json(&std::fs::read_to_string(out.join("rm.json")).unwrap()).unwrap();
    assert_eq!(rm.num_states(), 4);
    assert_eq!(rm.shaping_gamma(), Some(0.9));
    let text = RewardMachine::from_reward_machines_text(
        &std::fs::read_to_string(out.join("rm.txt")).unwrap(),
    )
    .unwrap();
    assert_eq!(text.num_states(), 4);
    let params: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("params.json")).unwrap()).unwrap();
    assert_eq!(params["chosen"]["eps_source"], "automatic");

    // Map each inferred state to the ground truth through its prototype frame.
    let mapping: Vec<Option<usize>> = rm
        .states()
        .map(|(_, s)| {
            let p = s.prototype.unwrap();
            task.state_of(demos[p.demo].achieved[p.frame])
        })
        .collect();
    let gt = RewardMachine::from_subgoal_order(&["r", "g"], &[]).unwrap();
    std::fs::write(dir.path().join("gt.json"), gt.to_json()).unwrap();
    std::fs::write(
        dir.path().join("mapping.json"),
        serde_json::to_string(&mapping).unwrap(),
    )
    .unwrap();
    let mapped: Vec<_> = mapping.iter().map(|m| m.map(StateId)).collect();
    assert!(
        rmi::eval::compare(&rm, &gt, &mapped, true)
            .unwrap()
            .isomorphic
    );
    rmi::cli::compare::run(rmi::cli::compare::Args {
        rm: out.join("rm.json"),
        demos: None,
        ground_truth: Some(dir.path().join("gt.json")),
        mapping: Some(dir.path().join("mapping.json")),
        ignore_self_loops: false,
    })
    .unwrap();
}

#[test]
fn infer_on_an_empty_or_unreadable_dataset_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let args = |demos| infer_args(demos, dir.path().join("out"));
    let err = rmi::cli::infer::run(args(dir.path().to_path_buf()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no demonstrations") && err.contains("rmi demos"),
        "{err}"
    );
    let bad = dir.path().join("d0/front");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("00000.png"), b"not a png").unwrap();
    let err = rmi::cli::infer::run(args(dir.path().to_path_buf()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("00000.png") && err.contains("not a readable image"),
        "{err}"
    );
    let err = rmi::cli::infer::run(args(dir.path().join("missing")))
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing"), "{err}");
    // A demonstration recorded by `rmi demos` (it has a meta.json) is validated first: a broken
    // meta.json is an error naming it, not a silent switch from the table crop to the full frame.
    let rec = tempfile::tempdir().unwrap();
    let front = rec.path().join("demo_000/front");
    std::fs::create_dir_all(&front).unwrap();
    save(
        &ndarray::Array3::<u8>::zeros((8, 8, 3)),
        &front.join("00000.png"),
    );
    std::fs::write(rec.path().join("demo_000/meta.json"), b"{\"format\": ").unwrap();
    let err = rmi::cli::infer::run(args(rec.path().to_path_buf()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("meta.json") && err.contains("JSON"), "{err}");
}
