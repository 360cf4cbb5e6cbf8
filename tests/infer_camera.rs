//! Takes from a camera set up again between them (`rmi demos --camera-jitter`): step 0's alignment reads each take at the shift that brings its first frame onto the first take's, so Stack-2 stays exact where the takes as they are split its states; the saved artefact keeps the reference frame, and its labeler, started on each take or episode, reads it as inference did.
use ndarray::ArrayView3;
use rmi::demo::Dataset;
use rmi::infer::{infer_dataset_dir, InferConfig, Inference, InferredLabeler};

mod cli_util;
use cli_util::{isomorphic, rmi};

/// Stack-2, two takes, the front camera moved by up to 2 cm on each axis per take (seed 0
/// moves take 1's view 3 pixels right and 4 down of take 0's, and splits without the
/// alignment).
fn record(demos: &str) {
    rmi(&[
        "demos",
        "--task",
        "stack2",
        "--out",
        demos,
        "--seed",
        "0",
        "--per-order",
        "2",
        "--camera-jitter",
        "0.02",
    ]);
}

#[test]
fn takes_from_a_moved_camera_give_the_exact_machine_aligned_and_split_without_and_the_labeler_reads_them_as_inference_did(
) {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos = demos.to_str().unwrap();
    record(demos);
    let out = dir.path().join("rm");
    let out = out.to_str().unwrap();
    rmi(&["infer", "--demos", demos, "--out", out]);
    let report = std::fs::read_to_string(format!("{out}/report.txt")).unwrap();
    let (exact, verdict) = isomorphic(out, demos);
    assert!(exact, "stack2 --camera-jitter 0.02: {verdict}\n{report}");
    assert!(
        report.contains("takes' alignment (step 0): 1 of 2 takes read shifted onto demo 0's view: demo 1 (+3 px right, +4 px down)"),
        "no alignment in\n{report}"
    );
    // Control: the same takes read where they are.
    let plain = dir.path().join("plain");
    let plain = plain.to_str().unwrap();
    rmi(&["infer", "--demos", demos, "--out", plain, "--no-take-align"]);
    let (exact, verdict) = isomorphic(plain, demos);
    assert!(
        !exact,
        "stack2 --camera-jitter 0.02 without the alignment was exact: {verdict}"
    );
    let report = std::fs::read_to_string(format!("{plain}/report.txt")).unwrap();
    assert!(!report.contains("takes' alignment"), "{report}");
    the_saved_reference_reads_each_take_and_episode_as_inference_did(&dir.path().join("demos"));
}

/// On the same recording (recorded once: it is the slow part).
fn the_saved_reference_reads_each_take_and_episode_as_inference_did(demos: &std::path::Path) {
    let dir = tempfile::tempdir().unwrap();
    let demos = demos.to_path_buf();
    let (result, inference) = infer_dataset_dir(&demos, &InferConfig::default()).unwrap();
    assert!(result.shifts[0].is_zero(), "demo 0 is the reference");
    assert!(!result.shifts[1].is_zero(), "demo 1's camera moved");
    let out = dir.path().join("rm");
    inference.save(&out).unwrap();
    assert!(out.join("align_reference.png").is_file());
    let loaded = Inference::load(&out).unwrap();
    assert_eq!(loaded.align_reference, inference.align_reference);
    assert_eq!(loaded.crop, inference.crop);
    let base = loaded.crop.expect("an aligned recording is read in a crop");

    let data = Dataset::open(&demos).unwrap();
    let mut labeler = loaded.labeler().unwrap();
    // Control: the same labeling function reading every take where it is.
    let mut plain = InferredLabeler::new(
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
        labeler.begin_take(views[0]).unwrap();
        let (h, w, _) = views[0].dim();
        assert_eq!(
            labeler.take_region(),
            result.shifts[d].apply(base, w, h),
            "demo {d}'s region"
        );
        assert_eq!(
            labeler.label_frames(&views).unwrap(),
            result.abstract_demos[d],
            "demo {d}"
        );
        plain.begin_take(views[0]).unwrap();
        assert_eq!(plain.take_region(), Some(base), "no reference, no shift");
        differs |= plain.label_frames(&views).unwrap() != result.abstract_demos[d];
    }
    assert!(differs, "the alignment made no difference to any label");

    // Episodes of the environment, whose camera is the task's own, are all read at one
    // shift whatever their start layout (the blocks do not pull it).
    use rmi::env::{Env, EnvConfig, PickPlaceEnv};
    let mut env = PickPlaceEnv::new(
        rmi::task::Task::load("stack2").unwrap(),
        EnvConfig::default(),
    )
    .unwrap();
    let regions: Vec<_> = (0..4)
        .map(|seed| {
            let (obs, _) = env.reset(Some(seed)).unwrap();
            labeler.begin_take(obs.front_rgb.view()).unwrap();
            labeler.take_region()
        })
        .collect();
    assert!(
        regions.iter().all(|r| *r == regions[0]),
        "episodes read at different shifts: {regions:?}"
    );

    // A reference of another size is an error naming its file.
    let small = image::RgbImage::new(64, 64);
    small.save(out.join("align_reference.png")).unwrap();
    let e = Inference::load(&out).unwrap_err().to_string();
    assert!(e.contains("align_reference.png"), "{e}");
}
