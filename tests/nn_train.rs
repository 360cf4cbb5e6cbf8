//! Training graphs run from Rust: the Q-network fits a fixed small batch (TD loss falls 100x),
//! a frozen trunk stays frozen, the training model passes onnx.checker, and wrong inputs give
//! clear errors.

mod nn_util;

use ndarray::Array3;
use rmi::nn::autodiff::{training_model, Adam};
use rmi::nn::qnet::{QNetConfig, QNetwork};
use rmi::nn::runtime::SessionOptions;
use rmi::nn::train::Trainer;

fn frames(n: usize, h: usize, w: usize, seed: u64) -> Vec<Array3<u8>> {
    (0..n)
        .map(|i| {
            let v = nn_util::rand_vec(seed + i as u64, h * w * 3);
            Array3::from_shape_vec(
                (h, w, 3),
                v.into_iter().map(|x| ((x + 1.0) * 127.5) as u8).collect(),
            )
            .unwrap()
        })
        .collect()
}

#[test]
fn q_network_fits_a_fixed_batch() {
    let cfg = QNetConfig {
        height: 64,
        width: 64,
        batch: 4,
        hidden: 32,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None).unwrap();
    let imgs = frames(4, 64, 64, 1);
    let views: Vec<_> = imgs.iter().map(|a| a.view()).collect();
    let actions = [(5, 9), (40, 60), (63, 0), (20, 33)];
    let targets = [1.5f32, -0.5, 0.25, 2.0];
    let batch = net.batch(&views, None, None, &actions, &targets).unwrap();
    let feeds: Vec<(&str, &ort::value::DynValue)> =
        batch.iter().map(|(n, v)| (n.as_str(), v)).collect();
    // The whole training model (every parameter trainable) is a valid ONNX file.
    let proto = training_model(net.graph(), net.loss(), net.trainable(), Adam::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("qnet_train.onnx");
    proto.save(&file).unwrap();
    nn_util::onnx_check(&std::fs::read(&file).unwrap());
    let mut tr = net.trainer(1e-3, &SessionOptions::default()).unwrap();
    let first = tr.step(&feeds).unwrap();
    let mut last = first;
    for _ in 0..300 {
        last = tr.step(&feeds).unwrap();
        if last < first / 100.0 {
            break;
        }
    }
    println!("TD loss {first:.4} -> {last:.6} in {} steps", tr.steps());
    assert!(
        last < first / 100.0,
        "loss fell only from {first} to {last} in {} steps",
        tr.steps()
    );
    // The trained head moved; the values come back out of ONNX Runtime.
    let w0 = net
        .graph()
        .value(net.graph().find("head.conv1.weight").unwrap())
        .unwrap();
    let w1 = tr.param("head.conv1.weight").unwrap();
    assert_eq!(w0.shape, w1.shape);
    assert!(w0.data.iter().zip(&w1.data).any(|(a, b)| a != b));
}

#[test]
fn frozen_trunk_trains_only_the_head_and_the_model_passes_checker() {
    let cfg = QNetConfig {
        height: 32,
        width: 32,
        batch: 2,
        hidden: 8,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None).unwrap();
    let g = net.graph();
    let head: Vec<_> = g
        .params()
        .iter()
        .copied()
        .filter(|&p| g.name(p).starts_with("head."))
        .collect();
    assert_eq!(head.len(), 4);
    let proto = training_model(g, net.loss(), &head, Adam::default()).unwrap();
    let bytes = proto.to_bytes();
    nn_util::onnx_check(&bytes);
    // Trunk parameters are initializers, not inputs, of the training model.
    let inputs: Vec<String> = proto
        .graph
        .as_ref()
        .unwrap()
        .input
        .iter()
        .map(|i| i.name.clone())
        .collect();
    assert!(
        inputs.iter().any(|n| n == "head.conv1.weight")
            && !inputs.iter().any(|n| n == "_conv_stem.weight")
    );
    let mut tr = Trainer::new(
        g,
        net.loss(),
        &head,
        Adam::default(),
        1e-2,
        &SessionOptions::default(),
    )
    .unwrap();
    let imgs = frames(2, 32, 32, 7);
    let views: Vec<_> = imgs.iter().map(|a| a.view()).collect();
    let batch = net
        .batch(&views, None, None, &[(1, 2), (3, 4)], &[1.0, -1.0])
        .unwrap();
    let feeds: Vec<(&str, &ort::value::DynValue)> =
        batch.iter().map(|(n, v)| (n.as_str(), v)).collect();
    let l0 = tr.step(&feeds).unwrap();
    for _ in 0..20 {
        tr.step(&feeds).unwrap();
    }
    let l1 = tr.step(&feeds).unwrap();
    assert!(l1 < l0, "{l0} -> {l1}");
    let e = tr.param("_conv_stem.weight").unwrap_err().to_string();
    assert!(
        e.contains("trainable parameter") && e.contains("head.conv1.weight"),
        "{e}"
    );
}

#[test]
fn wrong_input_sizes_and_checkpoints_give_clear_errors() {
    let cfg = QNetConfig {
        height: 32,
        width: 32,
        batch: 2,
        hidden: 8,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg.clone(), None).unwrap();
    let small = frames(2, 16, 32, 1);
    let views: Vec<_> = small.iter().map(|a| a.view()).collect();
    let e = net
        .batch(&views, None, None, &[(0, 0), (0, 0)], &[0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("image frame 0") && e.contains("(32, 32, 3)") && e.contains("(16, 32, 3)"),
        "{e}"
    );
    let ok = frames(2, 32, 32, 1);
    let views: Vec<_> = ok.iter().map(|a| a.view()).collect();
    let e = net
        .batch(&views, None, None, &[(0, 0), (40, 0)], &[0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("action") && e.contains("(40, 0)"), "{e}");
    let e = QNetwork::new(
        QNetConfig {
            height: 30,
            ..cfg.clone()
        },
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("multiples of 8"), "{e}");

    // A checkpoint of another architecture: the EfficientNet file loaded as ResNet-50 weights.
    let lite = rmi::nn::backbone::BackboneKind::EfficientNetLite0
        .default_weights()
        .unwrap();
    let e = QNetwork::new(
        QNetConfig {
            backbone: rmi::nn::backbone::BackboneKind::ResNet50,
            ..cfg
        },
        Some(&lite),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("does not match resnet50")
            && e.contains("missing")
            && e.contains("conv1.weight [64, 3, 7, 7]"),
        "{e}"
    );
}
