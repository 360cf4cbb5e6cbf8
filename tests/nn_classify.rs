//! EfficientNet-Lite0 with its ImageNet weights classifies real photos (scikit-image's samples)
//! correctly: proves the legacy checkpoint reader, the architecture and the preprocessing.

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
