//! EfficientNet-Lite0 with its ImageNet weights classifies real photos (scikit-image's samples)
//! correctly: proves the legacy checkpoint reader, the architecture and the preprocessing.

mod cli_util;
mod nn_util;

use std::process::Command;

use rmi::nn::backbone::BackboneKind;
use rmi::nn::imagenet::{labels, load_image, Classifier};

/// Exports scikit-image sample photos to PNG files in `dir` through $RMI_PYTHON.
fn export_samples(dir: &std::path::Path, names: &[&str]) {
    let script = "import sys, skimage.data as d, skimage.io as io\n\
                  for n in sys.argv[2:]: io.imsave(f'{sys.argv[1]}/{n}.png', getattr(d, n)(), check_contrast=False)";
    let out = Command::new(nn_util::python())
        .arg("-c")
        .arg(script)
        .arg(dir)
        .args(names)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "exporting scikit-image samples failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn lite0_classifies_cat_and_coffee_photos() {
    let dir = tempfile::tempdir().unwrap();
    export_samples(dir.path(), &["chelsea", "coffee"]);
    let cat = load_image(&dir.path().join("chelsea.png")).unwrap();
    let coffee = load_image(&dir.path().join("coffee.png")).unwrap();
    let mut c = Classifier::new(BackboneKind::EfficientNetLite0, None).unwrap();
    let top = c.top_k(&[cat.view(), coffee.view()], 5).unwrap();
    let names = labels();
    let show = |t: &[(usize, f32)]| {
        t.iter()
            .map(|(i, p)| format!("{} {p:.3}", names[*i]))
            .collect::<Vec<_>>()
            .join("; ")
    };
    println!("chelsea: {}\ncoffee: {}", show(&top[0]), show(&top[1]));
    // ImageNet cat classes: 281 tabby .. 285 Egyptian cat.
    assert!(
        top[0].iter().any(|(i, _)| (281..=285).contains(i)),
        "no cat class in top 5: {}",
        show(&top[0])
    );
    // Cup 968, espresso 967, coffee mug 504.
    assert!(
        top[1].iter().any(|(i, _)| [504, 967, 968].contains(i)),
        "no cup class in top 5: {}",
        show(&top[1])
    );
    assert!(
        top[0][0].1 > 0.2,
        "the top cat class should be confident: {}",
        show(&top[0])
    );
}

/// A backbone without bundled weights is never silently random: without --weights it is an
/// error that says where to get weights, and random weights come only on request.
#[test]
fn resnet50_without_weights_is_an_error_unless_random_weights_are_asked_for() {
    use rmi::infer::EmbedderSpec;
    use rmi::nn::embedder::CnnEmbedder;
    use rmi::nn::qnet::{QNetConfig, QNetwork};
    let says_what_to_do = |e: String| {
        assert!(
            e.contains("resnet50") && e.contains("--weights") && e.contains("--random-weights"),
            "{e}"
        );
    };
    let kind = BackboneKind::ResNet50;
    says_what_to_do(Classifier::new(kind, None).unwrap_err().to_string());
    says_what_to_do(CnnEmbedder::new(kind, None).unwrap_err().to_string());
    says_what_to_do(
        EmbedderSpec::resolve("resnet50", None, false, 16)
            .unwrap_err()
            .to_string(),
    );
    let qcfg = QNetConfig {
        backbone: kind,
        height: 32,
        width: 32,
        batch: 1,
        ..QNetConfig::default()
    };
    says_what_to_do(QNetwork::new(qcfg.clone(), None).unwrap_err().to_string());
    // On purpose: all of them build.
    assert_eq!(
        EmbedderSpec::resolve("resnet50", None, true, 16).unwrap(),
        EmbedderSpec::RandomCnn {
            backbone: "resnet50".into(),
            blur: 0.0
        }
    );
    CnnEmbedder::random(kind).unwrap();
    QNetwork::new(
        QNetConfig {
            pretrained: false,
            ..qcfg
        },
        None,
    )
    .unwrap();
    // A weights file and a random initialisation exclude each other; the thumbnail has none.
    let f = std::path::Path::new("w.pth");
    assert!(EmbedderSpec::resolve("resnet50", Some(f), true, 16).is_err());
    assert!(EmbedderSpec::resolve("thumbnail", None, true, 16).is_err());
}

#[test]
fn rmi_classify_resnet50_needs_weights_or_random_weights() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("grey.png");
    image::RgbImage::from_pixel(64, 64, image::Rgb([120, 120, 120]))
        .save(&img)
        .unwrap();
    let rmi = env!("CARGO_BIN_EXE_rmi");
    let out = Command::new(rmi)
        .args(["classify", "--backbone", "resnet50"])
        .arg(&img)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--random-weights"),
        "{err}"
    );
    let stdout = cli_util::rmi(&[
        "classify",
        "--backbone",
        "resnet50",
        "--random-weights",
        "--top",
        "2",
        img.to_str().unwrap(),
    ]);
    assert_eq!(stdout.lines().count(), 3);
}
