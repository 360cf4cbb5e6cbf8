//! The folder `rmi infer` writes is a loadable artefact: an expert's Stack-2 demonstration, inferred, saved and loaded back, labels its own frames exactly as inference did, and live environment frames as the machine expects; a broken folder is an error naming the broken file.
mod cli_util;
use std::path::{Path, PathBuf};

use ndarray::ArrayView3;
use rmi::demo::{action_for, record_demo, Dataset, RecordConfig};
use rmi::env::{Env, EnvConfig, Labeler, PickPlaceEnv, RewardMachineEnv, Workcell};
use rmi::infer::{
    infer_dataset_dir, EmbedderSpec, InferConfig, Inference, InferenceParams, InferenceResult,
};
use rmi::rm::{PropositionId, StateId};
use rmi::task::Task;

/// Records the Stack-2 demonstration set (one order) with the expert, at 5 frames/s with
/// short rests so the test stays quick.
fn record_stack2(demos: &Path) {
    let task = Task::load("stack2").unwrap();
    // From the task's exact layout, as `rmi demos` records.
    let exact = EnvConfig {
        start_radius: Some(0.0),
        ..EnvConfig::default()
    };
    let mut cell = Workcell::new(task.clone(), exact).unwrap();
    let cfg = RecordConfig {
        frame_rate: 5.0,
        rest_frames: 6,
    };
    for (k, order) in task.orders().iter().enumerate() {
        let meta = record_demo(
            &mut cell,
            order,
            0,
            &cfg,
            &demos.join(format!("demo_{k:03}")),
        )
        .unwrap();
        assert!(meta.success, "{meta:?}");
    }
}

fn config() -> InferConfig {
    InferConfig {
        params: InferenceParams {
            gamma: Some(0.9),
            ..Default::default()
        },
        ..Default::default()
    }
}

/// A recorded dataset with `rmi infer`'s folder and the same inference run in memory.
struct Fixture {
    dir: tempfile::TempDir,
    demos: PathBuf,
    out: PathBuf,
    result: InferenceResult,
    inference: Inference,
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    record_stack2(&demos);
    let out = dir.path().join("rm");
    // `rmi infer --demos DIR --out OUT --gamma 0.9`, every other option at its default.
    cli_util::rmi(&[
        "infer",
        "--demos",
        demos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--gamma",
        "0.9",
    ]);
    let (result, inference) = infer_dataset_dir(&demos, &config()).unwrap();
    Fixture {
        dir,
        demos,
        out,
        result,
        inference,
    }
}

/// The labeling functions are equal bit for bit (prototypes, kappa and PCA).
fn assert_same_labeling(a: &Inference, b: &Inference) {
    let (pa, pb) = (&a.labeling.prototypes, &b.labeling.prototypes);
    assert_eq!(pa.len(), pb.len());
    let differ = pa
        .iter()
        .flatten()
        .zip(pb.iter().flatten())
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count();
    assert_eq!(differ, 0, "{differ} prototype values differ");
    assert_eq!(a.labeling.kappa.to_bits(), b.labeling.kappa.to_bits());
    let pca = |i: &Inference| serde_json::to_string(&i.labeling.pca).unwrap();
    assert!(pca(a) == pca(b), "the PCAs differ");
}

fn load_err(dir: &Path) -> String {
    match Inference::load(dir) {
        Ok(_) => panic!("{} loaded", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_saved_inference_loads_back_and_labels_the_demonstrations_exactly_as_inference_did() {
    let f = fixture();
    // What `rmi infer` wrote loads, and equals what the library returns in memory.
    let loaded = Inference::load(&f.out).unwrap();
    assert_eq!(loaded.rm.to_json(), f.result.rm.to_json());
    assert_eq!(loaded.rm.num_states(), 3, "{}", f.result.report());
    assert_eq!(loaded.rm.shaping_gamma(), Some(0.9));
    // Bit for bit: serde_json's own float parsing is one ulp off in some values (9 of the
    // 2305 here when this test was written).
    assert_same_labeling(&loaded, &f.inference);
    assert_eq!(loaded.embedder, EmbedderSpec::Thumbnail { grid: 16 });
    assert_eq!(loaded.crop, f.inference.crop);
    assert!(
        loaded.crop.is_some(),
        "a recorded dataset gets the table crop"
    );
    assert_eq!(loaded.task.as_deref(), Some("stack2"));
    assert_eq!(loaded.task_spec.as_ref().unwrap().name, "Stack-2");
    assert_eq!(loaded.prototypes, f.inference.prototypes);
    assert!(loaded.top_prototype(StateId(2)).is_some());
    assert!(loaded.top_prototype(StateId(3)).is_none());
    // Saving the in-memory artefact elsewhere gives the same folder back, with no temporary files left.
    let again = f.dir.path().join("again");
    f.inference.save(&again).unwrap();
    let reloaded = Inference::load(&again).unwrap();
    assert_eq!(reloaded.rm.to_json(), loaded.rm.to_json());
    assert_same_labeling(&reloaded, &loaded);
    for d in [again.clone(), again.join("prototypes"), f.out.clone()] {
        for e in std::fs::read_dir(&d).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.ends_with(".tmp"), "{name} left in {}", d.display());
        }
    }
    for file in [
        "inference.json",
        "rm.txt",
        "rm.dot",
        "params.json",
        "labeling.json",
        "report.txt",
    ] {
        assert!(f.out.join(file).is_file(), "{file} missing");
    }

    // Every front frame of every demonstration, labelled by the loaded labeler, gets
    // exactly the labels of inference's abstract demonstrations.
    let mut labeler = loaded.labeler().unwrap();
    let data = Dataset::open(&f.demos).unwrap();
    assert_eq!(data.demos.len(), f.result.abstract_demos.len());
    let mut labelled = 0;
    let mut frames_total = 0;
    let mut all_frames = Vec::new();
    for (d, demo) in data.demos.iter().enumerate() {
        let frames = demo.frames("front").unwrap();
        let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|x| x.view()).collect();
        let labels = labeler.label_frames(&views).unwrap();
        assert_eq!(labels, f.result.abstract_demos[d], "demo {d}");
        labelled += labels.iter().filter(|l| !l.is_empty()).count();
        frames_total += labels.len();
        // One frame at a time gives the same (the batch boundary at 32 is crossed).
        for t in [0, 31, 32, frames.len() / 2, frames.len() - 1] {
            assert_eq!(
                labeler.label_frame(frames[t].view()).unwrap(),
                labels[t],
                "demo {d} frame {t}"
            );
        }
        all_frames.extend(frames);
    }
    // Not vacuous: every state is visited, and moving frames have no proposition.
    let visited: std::collections::BTreeSet<PropositionId> = f
        .result
        .abstract_demos
        .iter()
        .flatten()
        .flatten()
        .copied()
        .collect();
    assert_eq!(visited.len(), 3);
    assert!(
        labelled > 20 && labelled < frames_total,
        "{labelled} of {frames_total} labelled"
    );
    // Each prototype image is its own state's proposition, at distance 0.
    for u in 0..3 {
        let img = loaded.prototypes[u].front.view();
        assert_eq!(labeler.label_frame(img).unwrap(), vec![PropositionId(u)]);
        assert_eq!(labeler.distances(img).unwrap()[u], 0.0);
    }

    // The control: with kappa 1000 times smaller the same comparison fails. Frames of a
    // rest are renders of one still scene (within the largest cluster radius, about 1/2000
    // of kappa, of their prototype), so they keep their label; the frames arriving at and
    // leaving a rest lose theirs.
    let mut narrow = loaded.clone();
    narrow.labeling.kappa /= 1000.0;
    let mut narrow = narrow.labeler().unwrap();
    let views: Vec<ArrayView3<'_, u8>> = all_frames.iter().map(|x| x.view()).collect();
    let labels = narrow.label_frames(&views).unwrap();
    let few = labels.iter().filter(|l| !l.is_empty()).count();
    assert_ne!(labels, f.result.abstract_demos.concat());
    assert!(
        few + 10 < labelled,
        "{few} frames labelled with kappa / 1000, {labelled} with kappa"
    );

    // The same with PCA: the labeler projects phi(s) as the clustering did.
    let cfg = InferConfig {
        params: InferenceParams {
            pca_dim: Some(8),
            ..config().params
        },
        ..config()
    };
    let (pca_result, pca_inference) = infer_dataset_dir(&f.demos, &cfg).unwrap();
    let pca_dir = f.dir.path().join("pca");
    pca_inference.save(&pca_dir).unwrap();
    let pca_loaded = Inference::load(&pca_dir).unwrap();
    assert_eq!(pca_loaded.labeling.pca.as_ref().map(|p| p.dim()), Some(8));
    assert_same_labeling(&pca_loaded, &pca_inference);
    let labels = pca_loaded.labeler().unwrap().label_frames(&views).unwrap();
    assert_eq!(labels, pca_result.abstract_demos.concat());

    // A frame of another size is refused rather than labelled.
    let small = ndarray::Array3::<u8>::zeros((128, 128, 3));
    let err = labeler.label_frame(small.view()).unwrap_err().to_string();
    assert!(
        err.contains("[128, 128, 3]") && err.contains("[256, 256, 3]"),
        "{err}"
    );
}

#[test]
fn the_labeler_follows_the_expert_in_the_environment() {
    let f = fixture();
    let inference = Inference::load(&f.out).unwrap();
    let task = Task::load(inference.task.as_deref().unwrap()).unwrap();
    // On the demonstrations' own layout, where eq. 5 itself holds.
    let exact = EnvConfig {
        start_radius: Some(0.0),
        ..EnvConfig::default()
    };
    let mut env = RewardMachineEnv::new(
        PickPlaceEnv::new(task.clone(), exact).unwrap(),
        inference.rm.clone(),
        inference.labeler().unwrap(),
    );
    let (obs, info) = env.reset(Some(0)).unwrap();
    assert_eq!(info.labels, vec![PropositionId(0)]);
    assert_eq!(obs.rm_state, 0);
    // The labeler reads the front frame only, never the poses in info.
    let mut labeler = inference.labeler().unwrap();
    let mut blind = info.clone();
    blind.object_poses.clear();
    blind.true_propositions.clear();
    assert_eq!(
        labeler.labels(&obs, &blind).unwrap(),
        vec![PropositionId(0)]
    );
    for (k, &block) in task.orders()[0].iter().enumerate() {
        let action = action_for(env.inner.workcell(), block).unwrap();
        let s = env.step(&action).unwrap();
        assert_eq!(
            s.info.labels,
            vec![PropositionId(k + 1)],
            "after sub-goal {k}"
        );
        assert_eq!(s.obs.rm_state, k + 1);
    }
    assert!(inference.rm.goals().contains(&StateId(env.rm_state().0)));

    // On layouts drawn from the default start distribution (3 cm), the blocks not yet moved
    // lie elsewhere than in every prototype: the transition test still follows the expert
    // to the goal, where eq. 5 alone (the control) loses it on some layout.
    let followed = |mode: rmi::infer::LabelingMode, seed: u64| -> bool {
        let mut env = RewardMachineEnv::new(
            PickPlaceEnv::new(task.clone(), EnvConfig::default()).unwrap(),
            inference.rm.clone(),
            inference.labeler().unwrap().with_mode(mode),
        );
        env.reset(Some(seed)).unwrap();
        let mut states = Vec::new();
        for &block in &task.orders()[0] {
            let action = action_for(env.inner.workcell(), block).unwrap();
            states.push(env.step(&action).unwrap().obs.rm_state);
        }
        states == (1..=task.orders()[0].len()).collect::<Vec<_>>()
    };
    let seeds = 0..8u64;
    assert!(
        seeds
            .clone()
            .all(|s| followed(rmi::infer::LabelingMode::Transition, s)),
        "the transition test lost a sub-goal"
    );
    assert!(
        !seeds
            .clone()
            .all(|s| followed(rmi::infer::LabelingMode::Eq5, s)),
        "eq. 5 alone followed every layout: the control shows nothing"
    );
}

#[test]
fn broken_folders_are_errors_naming_the_file() {
    let f = fixture();
    let copy = |name: &str| -> PathBuf {
        let d = f.dir.path().join(name);
        f.inference.save(&d).unwrap();
        Inference::load(&d).unwrap();
        d
    };

    let d = copy("missing_png");
    std::fs::remove_file(d.join("prototypes/u1_front.png")).unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("u1_front.png") && e.contains("re-run rmi infer"),
        "{e}"
    );

    let d = copy("corrupt_index");
    std::fs::write(d.join("inference.json"), b"{\"format\": ").unwrap();
    let e = load_err(&d);
    assert!(e.contains("inference.json") && e.contains("JSON"), "{e}");

    let d = copy("no_index");
    std::fs::remove_file(d.join("inference.json")).unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("inference.json") && e.contains("older rmi infer"),
        "{e}"
    );

    let d = copy("future_version");
    let text = std::fs::read_to_string(d.join("inference.json")).unwrap();
    std::fs::write(
        d.join("inference.json"),
        text.replace("\"version\": 1", "\"version\": 7"),
    )
    .unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("inference.json") && e.contains("version 7"),
        "{e}"
    );

    let d = copy("labeling_short");
    let mut lab = f.inference.labeling.clone();
    lab.prototypes.pop();
    std::fs::write(
        d.join("labeling.json"),
        serde_json::to_string(&lab).unwrap(),
    )
    .unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("labeling.json") && e.contains("2 prototypes") && e.contains("3 states"),
        "{e}"
    );

    let d = copy("rm_garbage");
    std::fs::write(d.join("rm.json"), b"[]").unwrap();
    let e = load_err(&d);
    assert!(e.contains("rm.json"), "{e}");

    // A CNN spec recorded with its weights' checksum: while the file is unchanged the
    // checksum passes (the next check, the labeling's dimension, fails: the fake spec's
    // 1280-dimensional phi does not match the thumbnail's labeling); once the file
    // changes, the error names it and both checksums.
    let d = copy("weights");
    let weights = f.dir.path().join("fake-weights.pth");
    std::fs::write(&weights, b"not really a checkpoint").unwrap();
    let spec = EmbedderSpec::resolve("efficientnet-lite0", Some(&weights), false, 16).unwrap();
    let EmbedderSpec::Cnn {
        sha256: recorded, ..
    } = &spec
    else {
        panic!("{spec:?}")
    };
    let recorded = recorded.clone();
    assert_eq!(recorded.len(), 64);
    let index = d.join("inference.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&index).unwrap()).unwrap();
    v["embedder"] = serde_json::to_value(&spec).unwrap();
    std::fs::write(&index, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("labeling.json") && e.contains("1280") && !e.contains("SHA-256"),
        "{e}"
    );
    std::fs::write(&weights, b"not really a checkpoint, changed").unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("fake-weights.pth")
            && e.contains(&recorded)
            && e.contains("SHA-256")
            && e.contains("re-run rmi infer")
            && e.contains("restore"),
        "{e}"
    );
    let found = e
        .split_whitespace()
        .map(|w| w.trim_matches(|c: char| !c.is_ascii_hexdigit()))
        .find(|w| w.len() == 64 && *w != recorded);
    assert!(found.is_some(), "the new checksum is in the message: {e}");
    std::fs::remove_file(&weights).unwrap();
    let e = load_err(&d);
    assert!(
        e.contains("fake-weights.pth") && e.contains("cannot be read"),
        "{e}"
    );
}

#[test]
fn a_cnn_inference_loads_with_its_weights_and_labels_as_inference_did() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    record_stack2(&demos);
    let cfg = InferConfig {
        embedder: "efficientnet-lite0".into(),
        ..config()
    };
    let (result, inference) = infer_dataset_dir(&demos, &cfg).unwrap();
    let EmbedderSpec::Cnn {
        backbone, weights, ..
    } = &inference.embedder
    else {
        panic!("{:?}", inference.embedder)
    };
    assert_eq!(backbone, "efficientnet-lite0");
    assert!(weights.is_absolute() && weights.is_file());
    let out = dir.path().join("rm");
    inference.save(&out).unwrap();
    let loaded = Inference::load(&out).unwrap();
    assert_eq!(loaded.embedder, inference.embedder);
    assert_same_labeling(&loaded, &inference);
    let mut labeler = loaded.labeler().unwrap();
    // One call per demonstration batches the frames as inference did.
    for (d, demo) in Dataset::open(&demos).unwrap().demos.iter().enumerate() {
        let frames = demo.frames("front").unwrap();
        let views: Vec<ArrayView3<'_, u8>> = frames.iter().map(|x| x.view()).collect();
        assert_eq!(
            labeler.label_frames(&views).unwrap(),
            result.abstract_demos[d],
            "demo {d}"
        );
    }
    for u in 0..loaded.rm.num_states() {
        let img = loaded.prototypes[u].front.view();
        assert_eq!(labeler.label_frame(img).unwrap(), vec![PropositionId(u)]);
    }
}
