//! `rmi infer` and `rmi compare` on a directory of PNG demonstrations rendered from a synthetic Place-2 task.

mod synthetic_util;
use rmi::rm::{RewardMachine, StateId};
use synthetic_util::SyntheticTask;

fn save(frame: &ndarray::Array3<u8>, path: &std::path::Path) {
    let (h, w, _) = frame.dim();
    image::RgbImage::from_raw(w as u32, h as u32, frame.iter().copied().collect())
        .unwrap()
        .save(path)
        .unwrap();
}

mod cli_util;
use cli_util::{rmi, rmi_err};

/// `rmi infer --demos DEMOS --out OUT` with every other option at its default, plus `extra`.
fn infer_words<'a>(demos: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut w = vec!["infer", "--demos", demos, "--out", out];
    w.extend_from_slice(extra);
    w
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
    rmi(&infer_words(
        demos_dir.to_str().unwrap(),
        out.to_str().unwrap(),
        &["--gamma", "0.9"],
    ));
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
    // rm.dot labels each state once and names no pictures, so it draws anywhere; rm.png has
    // each state's front prototype inside its node (1.55 in boxes, taller than the circles
    // rm.dot alone gives).
    let dot = std::fs::read_to_string(out.join("rm.dot")).unwrap();
    assert!(dot.contains("u0 [label=\"u0\", shape=circle];"), "{dot}");
    assert!(!dot.contains("image="), "{dot}");
    if has_dot {
        let height = |png: &std::path::Path| {
            let b = std::fs::read(png).unwrap();
            u32::from_be_bytes([b[20], b[21], b[22], b[23]])
        };
        let plain = dir.path().join("plain.png");
        let drawn = std::process::Command::new("dot")
            .arg("-Tpng")
            .arg(out.join("rm.dot"))
            .arg("-o")
            .arg(&plain)
            .status()
            .unwrap();
        assert!(drawn.success());
        assert!(
            height(&out.join("rm.png")) > height(&plain),
            "rm.png ({} px high) is not the pictured graph (rm.dot alone: {} px)",
            height(&out.join("rm.png")),
            height(&plain)
        );
    }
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
    let (rm_json, gt_json, mapping_json) = (
        out.join("rm.json"),
        dir.path().join("gt.json"),
        dir.path().join("mapping.json"),
    );
    rmi(&[
        "compare",
        "--rm",
        rm_json.to_str().unwrap(),
        "--ground-truth",
        gt_json.to_str().unwrap(),
        "--mapping",
        mapping_json.to_str().unwrap(),
    ]);
}

#[test]
fn infer_on_an_empty_or_unreadable_dataset_says_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let out = out.to_str().unwrap();
    let err = rmi_err(&infer_words(dir.path().to_str().unwrap(), out, &[]));
    assert!(
        err.contains("no demonstrations") && err.contains("rmi demos"),
        "{err}"
    );
    let bad = dir.path().join("d0/front");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("00000.png"), b"not a png").unwrap();
    let err = rmi_err(&infer_words(dir.path().to_str().unwrap(), out, &[]));
    assert!(
        err.contains("00000.png") && err.contains("not a readable image"),
        "{err}"
    );
    let missing = dir.path().join("missing");
    let err = rmi_err(&infer_words(missing.to_str().unwrap(), out, &[]));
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
    let err = rmi_err(&infer_words(rec.path().to_str().unwrap(), out, &[]));
    assert!(err.contains("meta.json") && err.contains("JSON"), "{err}");
}

/// A machine with more propositions than the `reward_machines` text format can name (52):
/// one take, a white square resting at 61 places in turn, is a chain of 61 states. The
/// folder is written whole without rm.txt, and a warning says why; the run does not fail.
#[test]
fn a_machine_beyond_the_text_formats_52_propositions_is_written_without_rm_txt() {
    let dir = tempfile::tempdir().unwrap();
    let take = dir.path().join("frames/take_1");
    std::fs::create_dir_all(&take).unwrap();
    let frame_at = |x: f64, y: f64| {
        ndarray::Array3::from_shape_fn((64, 64, 3), |(r, c, _)| {
            let (r, c) = (r as f64, c as f64);
            if r >= y && r < y + 8.0 && c >= x && c < x + 8.0 {
                250
            } else {
                60
            }
        })
    };
    let place = |k: usize| (8.0 * (k % 8) as f64, 8.0 * (k / 8) as f64);
    let mut t = 0;
    let mut push = |f: &ndarray::Array3<u8>| {
        save(f, &take.join(format!("{t:06}.png")));
        t += 1;
    };
    let places = 61;
    for k in 0..places {
        let (x, y) = place(k);
        for _ in 0..8 {
            push(&frame_at(x, y));
        }
        if k + 1 < places {
            let (x1, y1) = place(k + 1);
            for s in 1..=3 {
                let a = s as f64 / 4.0;
                push(&frame_at(x + a * (x1 - x), y + a * (y1 - y)));
            }
        }
    }
    let out = dir.path().join("rm");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(["infer", "--demos"])
        .arg(dir.path().join("frames"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let rm =
        RewardMachine::from_json(&std::fs::read_to_string(out.join("rm.json")).unwrap()).unwrap();
    assert_eq!(rm.num_states(), places, "{stderr}");
    assert!(!out.join("rm.txt").exists());
    assert!(
        stderr.contains("rm.txt was not written") && stderr.contains("at most 52"),
        "{stderr}"
    );
    for file in ["rm.dot", "labeling.json", "inference.json", "report.txt"] {
        assert!(out.join(file).exists(), "{file} missing");
    }
}
