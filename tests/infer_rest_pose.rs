//! The arm resting above the block it placed (`rmi demos --rest-pose above`), in view of the front camera: step 0's transient mask keeps one state per sub-goal (Place-2 exact), where the frames as they are split the goal the two orders share; the saved artefact keeps its mask, and its labeler labels the demonstrations as inference did.
use ndarray::ArrayView3;
use rmi::demo::Dataset;
use rmi::infer::{infer_dataset_dir, InferConfig, Inference, InferredLabeler};

mod cli_util;
use cli_util::{isomorphic, rmi};

fn record(task: &str, demos: &str) {
    rmi(&[
        "demos",
        "--task",
        task,
        "--out",
        demos,
        "--seed",
        "0",
        "--per-order",
        "1",
        "--rest-pose",
        "above",
    ]);
}

#[test]
fn the_arm_resting_in_view_keeps_one_state_per_sub_goal_with_the_mask_and_splits_without() {
    {
        let task = "place2";
        let dir = tempfile::tempdir().unwrap();
        let demos = dir.path().join("demos");
        let demos = demos.to_str().unwrap();
        record(task, demos);
        let out = dir.path().join("rm");
        let out = out.to_str().unwrap();
        rmi(&["infer", "--demos", demos, "--out", out]);
        let report = std::fs::read_to_string(format!("{out}/report.txt")).unwrap();
        let (exact, verdict) = isomorphic(out, demos);
        assert!(exact, "{task} --rest-pose above: {verdict}\n{report}");
        assert!(
            report.contains("of 16x16 cells masked"),
            "{task}: no mask in\n{report}"
        );
        // Control: the same frames unmasked split a state the two orders share.
        let plain = dir.path().join("plain");
        let plain = plain.to_str().unwrap();
        rmi(&[
            "infer",
            "--demos",
            demos,
            "--out",
            plain,
            "--no-transient-mask",
        ]);
        let (exact, verdict) = isomorphic(plain, demos);
        assert!(!exact, "{task} unmasked was exact: {verdict}");
        assert!(verdict.contains("shared_state"), "{task}: {verdict}");
    }
}

#[test]
fn the_saved_mask_labels_the_demonstrations_as_inference_did() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    record("place2", demos.to_str().unwrap());
    let (result, inference) = infer_dataset_dir(&demos, &InferConfig::default()).unwrap();
    let mask = inference
        .transient_mask
        .as_ref()
        .expect("the arm at rest is masked");
    assert!(!mask.mask.cells.is_empty());
    let out = dir.path().join("rm");
    inference.save(&out).unwrap();
    let loaded = Inference::load(&out).unwrap();
    assert_eq!(loaded.transient_mask, inference.transient_mask);

    let data = Dataset::open(&demos).unwrap();
    let mut labeler = loaded.labeler().unwrap();
    // Control: the same labeling function on frames as they are (no fill).
    let mut unmasked = InferredLabeler::new(
        loaded.embedder.build().unwrap(),
        loaded.crop,
        loaded.labeling.clone(),
        None,
    )
    .unwrap();
    let mut differs = false;
    for (d, demo) in data.demos.iter().enumerate() {
        let frames = demo.frames("front").unwrap();
        let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|x| x.view()).collect();
        assert_eq!(
            labeler.label_frames(&views).unwrap(),
            result.abstract_demos[d],
            "demo {d}"
        );
        differs |= unmasked.label_frames(&views).unwrap() != result.abstract_demos[d];
    }
    assert!(differs, "the mask made no difference to any label");

    // A broken mask is an error naming inference.json.
    let index = out.join("inference.json");
    let text = std::fs::read_to_string(&index).unwrap();
    let broken = text.replacen("\"cells\": [", "\"cells\": [99999,", 1);
    assert_ne!(broken, text);
    std::fs::write(&index, broken).unwrap();
    let e = Inference::load(&out).unwrap_err().to_string();
    assert!(
        e.contains("inference.json") && e.contains("transient_mask") && e.contains("99999"),
        "{e}"
    );
}
