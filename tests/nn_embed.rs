//! The CNN embedder phi(s) behind `infer::Embedder`: shapes, determinism, batching invariance,
//! similar frames closer than different ones, and clear errors for bad frames and weights.

mod nn_util;

use ndarray::Array3;
use rmi::infer::Embedder;
use rmi::nn::backbone::BackboneKind;
use rmi::nn::CnnEmbedder;

fn scene(shift: usize, red: bool) -> Array3<u8> {
    Array3::from_shape_fn((64, 80, 3), |(y, x, c)| {
        let inside = (20 + shift..40 + shift).contains(&x) && (20..44).contains(&y);
        match (inside, c) {
            (true, 0) if red => 220,
            (true, 2) if !red => 220,
            (true, _) => 30,
            (false, _) => (90 + (x + y) % 20) as u8,
        }
    })
}

fn dist(a: ndarray::ArrayView1<f32>, b: ndarray::ArrayView1<f32>) -> f32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f32>()
        .sqrt()
}

#[test]
fn embeddings_are_deterministic_batch_invariant_and_meaningful() {
    let mut e = CnnEmbedder::new(BackboneKind::EfficientNetLite0, None).unwrap();
    assert_eq!(e.dim(), 1280);
    let frames = [scene(0, true), scene(2, true), scene(0, false)];
    let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
    let a = e.embed(&views).unwrap();
    assert_eq!(a.dim(), (3, 1280));
    assert!(
        a.iter().all(|v| v.is_finite() && *v >= 0.0),
        "pooled ReLU6 features are non-negative"
    );
    e.batch = 1;
    let b = e.embed(&views).unwrap();
    let max_diff = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(max_diff < 1e-4, "batching changed embeddings by {max_diff}");
    let (d_shift, d_colour) = (dist(a.row(0), a.row(1)), dist(a.row(0), a.row(2)));
    println!("distance for a 2-pixel shift {d_shift:.3}, for a colour change {d_colour:.3}");
    assert!(
        d_shift < d_colour,
        "a red block moved 2 px should stay closer ({d_shift}) than a blue block ({d_colour})"
    );
    assert_eq!(e.embed(&[]).unwrap().dim(), (0, 1280));
}

#[test]
fn bad_frames_and_weights_give_clear_errors() {
    let mut e = CnnEmbedder::new(BackboneKind::EfficientNetLite0, None).unwrap();
    let (a, b) = (scene(0, true), Array3::<u8>::zeros((64, 64, 3)));
    let err = e.embed(&[a.view(), b.view()]).unwrap_err().to_string();
    assert!(
        err.contains("frame 1") && err.contains("(64, 80, 3)") && err.contains("(64, 64, 3)"),
        "{err}"
    );
    let tiny = Array3::<u8>::zeros((16, 16, 3));
    let err = e.embed(&[tiny.view()]).unwrap_err().to_string();
    assert!(err.contains(">= 32"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("w.pth");
    std::fs::write(&junk, b"junk").unwrap();
    let err = CnnEmbedder::new(BackboneKind::EfficientNetLite0, Some(&junk))
        .unwrap_err()
        .to_string();
    assert!(err.contains("w.pth"), "{err}");
    let err = CnnEmbedder::new(
        BackboneKind::EfficientNetLite0,
        Some(&dir.path().join("missing.pth")),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("missing.pth"), "{err}");
}

#[test]
fn the_low_pass_keeps_a_shifted_view_closer_than_a_changed_one_and_bad_values_are_refused() {
    // The ratio of a 1-pixel move of the whole view to a change of the scene (the block's
    // colour), without a low-pass and with one of 2 pixels.
    let ratio = |sigma: f32| {
        let mut e = CnnEmbedder::new(BackboneKind::EfficientNetLite0, None)
            .unwrap()
            .with_blur(sigma)
            .unwrap();
        let frames = [scene(0, true), scene(1, true), scene(0, false)];
        let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
        let a = e.embed(&views).unwrap();
        dist(a.row(0), a.row(1)) / dist(a.row(0), a.row(2))
    };
    let (sharp, blurred) = (ratio(0.0), ratio(2.0));
    println!("shift / change: {sharp:.3} as it is, {blurred:.3} low-passed");
    assert!(
        blurred < sharp,
        "the low-pass did not bring the shifted view closer ({blurred} >= {sharp})"
    );
    for bad in [-1.0, f32::NAN, 9.0] {
        let err = CnnEmbedder::new(BackboneKind::EfficientNetLite0, None)
            .unwrap()
            .with_blur(bad)
            .unwrap_err()
            .to_string();
        assert!(err.contains("cnn-blur"), "{bad}: {err}");
    }
    // The thumbnail has no low-pass; a spec written before it existed reads as none.
    use rmi::infer::EmbedderSpec;
    let thumb = EmbedderSpec::resolve("thumbnail", None, false, 16).unwrap();
    let err = thumb.with_blur(1.0).unwrap_err().to_string();
    assert!(err.contains("cnn-blur") && err.contains("CNN"), "{err}");
    let old: EmbedderSpec =
        serde_json::from_str(r#"{"kind":"random-cnn","backbone":"resnet50"}"#).unwrap();
    assert_eq!(
        old,
        EmbedderSpec::RandomCnn {
            backbone: "resnet50".into(),
            blur: 0.0
        }
    );
    assert_eq!(
        serde_json::to_string(&old).unwrap(),
        r#"{"kind":"random-cnn","backbone":"resnet50"}"#
    );
}
