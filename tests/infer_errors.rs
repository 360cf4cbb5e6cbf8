//! Inference errors on bad input: empty datasets, too few frames, still or never-resting videos, overlapping propositions.

use ndarray::Array2;
mod synthetic_util;
use rmi::infer::{infer_from_features, infer_reward_machine, InferenceParams, ThumbnailEmbedder};
use synthetic_util::SyntheticTask;

fn message(r: rmi::infer::Result<rmi::infer::InferenceResult>) -> String {
    match r {
        Ok(res) => panic!("expected an error, got\n{}", res.report()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn empty_dataset_and_short_demos() {
    let e = message(infer_from_features(&[], &InferenceParams::default()));
    assert!(e.contains("no demonstrations"), "{e}");
    let e = message(infer_from_features(
        &[Array2::zeros((2, 4))],
        &InferenceParams::default(),
    ));
    assert!(
        e.contains("demonstration 0 has 2 frames") && e.contains("at least 3"),
        "{e}"
    );
    let e = message(infer_from_features(
        &[Array2::zeros((5, 4)), Array2::zeros((5, 3))],
        &InferenceParams::default(),
    ));
    assert!(
        e.contains("demonstration 1") && e.contains("3 columns"),
        "{e}"
    );
    let mut nan = Array2::zeros((5, 2));
    nan[[3, 1]] = f32::NAN;
    let e = message(infer_from_features(&[nan], &InferenceParams::default()));
    assert!(e.contains("frame 3"), "{e}");
    let mut emb = ThumbnailEmbedder::default();
    let e = message(infer_reward_machine(
        &[],
        &mut emb,
        &InferenceParams::default(),
    ));
    assert!(e.contains("no demonstrations"), "{e}");
}

#[test]
fn a_still_video_has_no_motion() {
    let e = message(infer_from_features(
        &[Array2::ones((40, 4))],
        &InferenceParams::default(),
    ));
    assert!(e.contains("no motion"), "{e}");
}

#[test]
fn a_video_that_never_rests_finds_no_cluster() {
    // Constant-speed motion: every step the same, so there is no dwell to find.
    let x = Array2::from_shape_fn((200, 2), |(t, j)| {
        if j == 0 {
            t as f32
        } else {
            (t as f32 * 0.1).sin()
        }
    });
    let e = message(infer_from_features(
        std::slice::from_ref(&x),
        &InferenceParams::default(),
    ));
    assert!(e.contains("dwell") || e.contains("cluster"), "{e}");
    // With overrides DBSCAN runs and finds nothing dense.
    let p = InferenceParams {
        eps: Some(0.5),
        min_points: Some(10),
        ..Default::default()
    };
    let e = message(infer_from_features(&[x], &p));
    assert!(
        e.contains("found 0 cluster") && e.contains("raise --eps or lower --min-points"),
        "{e}"
    );
}

/// Synthetic Place-2, one demonstration per sub-goal order.
fn place2_demos() -> Vec<Vec<ndarray::Array3<u8>>> {
    let task = SyntheticTask::place(2);
    task.orders()
        .iter()
        .map(|o| task.render(o, 0).frames)
        .collect()
}

#[test]
fn a_merge_cap_that_is_not_a_positive_number_is_named() {
    let demos = place2_demos();
    let mut emb = ThumbnailEmbedder::default();
    for c in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let p = InferenceParams {
            merge_cap: Some(c),
            ..Default::default()
        };
        let e = message(infer_reward_machine(&demos, &mut emb, &p));
        assert!(
            e.contains("merge-cap") && e.contains("positive finite"),
            "{c}: {e}"
        );
    }
    // Control: a positive cap runs, and is reported as given.
    let p = InferenceParams {
        merge_cap: Some(1.414),
        ..Default::default()
    };
    let r = infer_reward_machine(&demos, &mut emb, &p).unwrap();
    assert_eq!(r.params.merge_cap, 1.414);
    assert_eq!(
        r.params.merge_cap_source,
        rmi::infer::params::Source::Override
    );
}

#[test]
fn a_too_large_kappa_reports_the_frames_with_two_propositions() {
    let demos = place2_demos();
    let mut emb = ThumbnailEmbedder::default();
    let p = InferenceParams {
        kappa: Some(100.0),
        ..Default::default()
    };
    let e = message(infer_reward_machine(&demos, &mut emb, &p));
    assert!(
        e.contains("two or more propositions true")
            && e.contains("demo 0 frame 0")
            && e.contains("lower --kappa"),
        "{e}"
    );
    // Allowed, they become diagnostics with the frames and distances.
    let p = InferenceParams {
        kappa: Some(100.0),
        allow_overlap: true,
        ..Default::default()
    };
    let r = infer_reward_machine(&demos, &mut emb, &p).unwrap();
    assert!(r.diagnostics.iter().any(|d| matches!(
        d,
        rmi::infer::Diagnostic::MultiplePropositions {
            demo: 0,
            frame: 0,
            ..
        }
    )));
}

#[test]
fn frames_of_different_sizes_are_named() {
    let task = SyntheticTask::place(2);
    let mut demo = task.render(&[0, 1], 0).frames;
    demo[7] = ndarray::Array3::zeros((32, 64, 3));
    let mut emb = ThumbnailEmbedder::default();
    let e = message(infer_reward_machine(
        &[demo],
        &mut emb,
        &InferenceParams::default(),
    ));
    assert!(e.contains("demonstration 0 frame 7"), "{e}");
}
