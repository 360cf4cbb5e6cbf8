//! Takes under other light (`rmi demos --light-jitter`): step 0's tone maps each take's colours onto the first take's, so Stack-2 stays exact where the colours as they are split its states; the saved artefact keeps the tone reference, and its labeler, started on each take, labels the demonstrations as inference did.
use ndarray::ArrayView3;
use rmi::demo::Dataset;
use rmi::infer::{infer_dataset_dir, InferConfig, Inference, InferredLabeler};

mod cli_util;
use cli_util::{isomorphic, rmi};

/// Stack-2, two takes, each under its own light: intensities scaled by up to 30 % and the
/// sun turned by up to 13.5 degrees (seed 0 splits without the tone).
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
        "--light-jitter",
        "0.3",
    ]);
}

#[test]
fn takes_under_other_light_give_the_exact_machine_with_the_tone_and_split_without() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos = demos.to_str().unwrap();
    record(demos);
    let out = dir.path().join("rm");
    let out = out.to_str().unwrap();
    rmi(&["infer", "--demos", demos, "--out", out]);
    let report = std::fs::read_to_string(format!("{out}/report.txt")).unwrap();
    let (exact, verdict) = isomorphic(out, demos);
    assert!(exact, "stack2 --light-jitter 0.3: {verdict}\n{report}");
    assert!(
        report.contains("takes' tone (step 0): 1 of 2 takes mapped onto demo 0's colours: demo 1"),
        "no tone in\n{report}"
    );
    // Control: the same takes with their colours as they are.
    let plain = dir.path().join("plain");
    let plain = plain.to_str().unwrap();
    rmi(&["infer", "--demos", demos, "--out", plain, "--no-take-tone"]);
    let (exact, verdict) = isomorphic(plain, demos);
    assert!(
        !exact,
        "stack2 --light-jitter 0.3 without the tone was exact: {verdict}"
    );
    let report = std::fs::read_to_string(format!("{plain}/report.txt")).unwrap();
    assert!(!report.contains("takes' tone"), "{report}");
}

#[test]
fn the_saved_tone_reference_labels_each_take_as_inference_did() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    record(demos.to_str().unwrap());
    let (result, inference) = infer_dataset_dir(&demos, &InferConfig::default()).unwrap();
    assert!(result.tones[0].is_none(), "demo 0 is the reference");
    assert!(result.tones[1].is_some(), "demo 1 is under other light");
    // One camera took both: nothing to align, nothing kept for it.
    assert!(
        result.shifts.iter().all(|s| s.is_zero()),
        "{:?}",
        result.shifts
    );
    assert!(inference.align_reference.is_none());
    let out = dir.path().join("rm");
    inference.save(&out).unwrap();
    let loaded = Inference::load(&out).unwrap();
    assert_eq!(loaded.tone_reference, inference.tone_reference);
    assert!(loaded.tone_reference.is_some());

    let data = Dataset::open(&demos).unwrap();
    let mut labeler = loaded.labeler().unwrap();
    // Control: the same labeling function without the tone reference.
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
        assert_eq!(labeler.tone(), result.tones[d], "demo {d}'s tone");
        assert_eq!(
            labeler.label_frames(&views).unwrap(),
            result.abstract_demos[d],
            "demo {d}"
        );
        plain.begin_take(views[0]).unwrap();
        assert_eq!(plain.tone(), None, "no reference, no tone");
        differs |= plain.label_frames(&views).unwrap() != result.abstract_demos[d];
    }
    assert!(differs, "the tone made no difference to any label");

    // A broken reference is an error naming inference.json and the field.
    let index = out.join("inference.json");
    let text = std::fs::read_to_string(&index).unwrap();
    let broken = text.replacen("\"tone_reference\": [", "\"tone_reference\": [7.5,", 1);
    assert_ne!(broken, text);
    std::fs::write(&index, broken).unwrap();
    let e = Inference::load(&out).unwrap_err().to_string();
    assert!(
        e.contains("inference.json") && e.contains("tone_reference") && e.contains("769"),
        "{e}"
    );
}

/// The labeler of `demos`' inference, started on the first frames of `n` episodes of the
/// environment (random start layouts within the default 3 cm): how many it maps.
fn episodes_mapped(task: &str, demos: &std::path::Path, n: u64) -> usize {
    use rmi::env::{Env, EnvConfig, PickPlaceEnv};
    let (_, inference) = infer_dataset_dir(demos, &InferConfig::default()).unwrap();
    let mut labeler = inference.labeler().unwrap();
    let mut env =
        PickPlaceEnv::new(rmi::task::Task::load(task).unwrap(), EnvConfig::default()).unwrap();
    (0..n)
        .filter(|&seed| {
            let (obs, _) = env.reset(Some(seed)).unwrap();
            labeler.begin_take(obs.front_rgb.view()).unwrap();
            labeler.tone().is_some()
        })
        .count()
}

#[test]
fn episodes_under_the_recordings_light_are_labelled_as_they_are_and_others_are_mapped() {
    let dir = tempfile::tempdir().unwrap();
    // Under the environment's own light: no episode's colours change, whatever its layout,
    // so an agent's labels are the frames' own.
    let plain = dir.path().join("plain");
    rmi(&[
        "demos",
        "--task",
        "place2",
        "--out",
        plain.to_str().unwrap(),
        "--seed",
        "0",
        "--per-order",
        "1",
    ]);
    assert_eq!(episodes_mapped("place2", &plain, 12), 0);
    // Control: a recording whose first take saw another light maps every episode onto it.
    let lit = dir.path().join("lit");
    record(lit.to_str().unwrap());
    assert_eq!(episodes_mapped("stack2", &lit, 4), 4);
}
