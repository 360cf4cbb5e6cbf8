//! The training graph lowered to ONNX Runtime's NCHWc kernels computes what the portable
//! (standard-op) graph computes: the same loss and the same gradients for every parameter, on
//! the Q-networks (pick and place, EfficientNet-Lite0 and ResNet-50 trunks).

mod nn_util;

use ndarray::Array3;
use ort::value::DynValue;
use rmi::nn::autodiff::{grad_name, LOSS};
use rmi::nn::backbone::BackboneKind;
use rmi::nn::graph::{DType, Graph, Padding, ParamValue, Tensor};
use rmi::nn::nchwc::{gradient_model, Kernels, DOMAIN};
use rmi::nn::qnet::{QNetConfig, QNetwork};
use rmi::nn::runtime::{block_size, read_f32, tensor_f32, Model, SessionOptions};

/// The block size; `None` (after checking that training falls back to the portable graph)
/// on a machine whose ONNX Runtime has no NCHWc kernels.
fn block() -> Option<i64> {
    let b = block_size();
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // ONNX Runtime's MLAS has NCHWc kernels on every AVX2 machine: 8 lanes, 16 with AVX-512.
        let b = b.expect("ONNX Runtime should offer NCHWc kernels on an AVX2 machine");
        assert!(b == 8 || b == 16, "unexpected block size {b}");
        return Some(b);
    }
    if b.is_none() {
        assert_eq!(Kernels::auto(), Kernels::Portable);
        eprintln!("no NCHWc kernels here: training runs the portable graph, nothing to compare");
    }
    b
}

fn frames(n: usize, h: usize, w: usize, seed: usize) -> Vec<Array3<u8>> {
    (0..n)
        .map(|i| {
            Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                ((y * 7 + x * 13 + c * 50 + i * 31 + seed) % 256) as u8
            })
        })
        .collect()
}

/// Loss and gradients (by parameter name) of the gradient model on `kernels`.
fn grads(net: &QNetwork, kernels: Kernels) -> (f32, Vec<(String, Vec<f32>)>) {
    let g = net.graph();
    let proto = gradient_model(g, net.loss(), net.trainable(), kernels).unwrap();
    let uses_nchwc = proto
        .graph
        .as_ref()
        .unwrap()
        .node
        .iter()
        .filter(|n| n.domain == DOMAIN)
        .count();
    match kernels {
        Kernels::Portable => assert_eq!(uses_nchwc, 0),
        Kernels::Blocked(_) => assert!(uses_nchwc > 10, "only {uses_nchwc} NCHWc nodes"),
    }
    let cfg = net.config();
    let (h, w) = (cfg.height, cfg.width);
    let imgs = frames(cfg.batch, h, w, 0);
    let goals = frames(cfg.batch, h, w, 99);
    let iv: Vec<_> = imgs.iter().map(|f| f.view()).collect();
    let gv: Vec<_> = goals.iter().map(|f| f.view()).collect();
    let actions: Vec<(usize, usize)> = (0..cfg.batch)
        .map(|i| ((i * 37) % h, (i * 11 + 5) % w))
        .collect();
    let targets: Vec<f32> = (0..cfg.batch).map(|i| 0.3 - 0.2 * i as f32).collect();
    let batch = net
        .batch(&iv, cfg.place.then_some(&gv[..]), None, &actions, &targets)
        .unwrap();
    nn_util::q_loss_and_grads(net, &proto, &batch)
}

/// The Euclidean distance of two vectors (`|a|` when `b` is empty).
fn dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .enumerate()
        .map(|(i, &x)| ((x - b.get(i).copied().unwrap_or(0.0)) as f64).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn compare(net: &QNetwork, label: &str) {
    let Some(b) = block() else { return };
    let (lp, gp) = grads(net, Kernels::Portable);
    let (lb, gb) = grads(net, Kernels::Blocked(b));
    assert!(
        (lp - lb).abs() <= 1e-5 * lp.abs().max(1.0),
        "{label}: loss {lp} (portable) vs {lb} (NCHWc)"
    );
    let mut worst = 0f64;
    let mut nonzero = 0;
    for ((n, p), (_, q)) in gp.iter().zip(&gb) {
        assert_eq!(p.len(), q.len(), "{label}: {n}");
        let (norm, diff) = (dist(p, &[]), dist(p, q));
        if norm > 0.0 {
            nonzero += 1;
        }
        let rel = diff / norm.max(1e-12);
        assert!(
            diff <= 1e-4 * norm + 1e-9,
            "{label}: gradient of {n} differs: |portable - NCHWc| = {diff:.3e}, |portable| = {norm:.3e}"
        );
        if norm > 0.0 {
            worst = worst.max(rel);
        }
    }
    assert!(
        nonzero * 10 >= gp.len() * 9,
        "{label}: most gradients are zero: nothing is compared"
    );
    println!(
        "{label}: block {b}, loss {lp:.6} / {lb:.6}, {} gradients, worst relative difference {worst:.2e}",
        gp.len()
    );
}

#[test]
fn pick_q_network_gradients_match_the_portable_graph() {
    let net = QNetwork::new(
        QNetConfig {
            height: 64,
            width: 64,
            batch: 2,
            hidden: 16,
            huber_delta: 10.0,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    compare(&net, "pick Q-network (Lite0, 64x64)");
}

#[test]
fn place_q_network_gradients_match_the_portable_graph() {
    let net = QNetwork::new(
        QNetConfig {
            height: 32,
            width: 48,
            batch: 3,
            hidden: 8,
            huber_delta: 10.0,
            place: true,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    compare(&net, "place Q-network (Lite0, 32x48, shared trunk)");
}

#[test]
fn resnet50_q_network_gradients_match_the_portable_graph() {
    let net = QNetwork::new(
        QNetConfig {
            backbone: BackboneKind::ResNet50,
            height: 32,
            width: 32,
            batch: 2,
            hidden: 8,
            huber_delta: 10.0,
            pretrained: false,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    compare(&net, "ResNet-50 trunk Q-network (random, 32x32)");
}

#[test]
fn lowered_and_portable_trainers_take_the_same_steps() {
    let net = QNetwork::new(
        QNetConfig {
            height: 32,
            width: 32,
            batch: 2,
            hidden: 8,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    let imgs = frames(2, 32, 32, 5);
    let iv: Vec<_> = imgs.iter().map(|f| f.view()).collect();
    let batch = net
        .batch(&iv, None, None, &[(3, 4), (30, 9)], &[0.8, -0.3])
        .unwrap();
    let feeds: Vec<(&str, &DynValue)> = batch.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let run = |kernels: Kernels| {
        let opts = SessionOptions {
            kernels: Some(kernels),
            ..SessionOptions::default()
        };
        let mut tr = net.trainer(1e-3, &opts).unwrap();
        assert_eq!(tr.kernels(), kernels);
        let losses: Vec<f32> = (0..4).map(|_| tr.step(&feeds).unwrap()).collect();
        (losses, tr.param("head.conv1.weight").unwrap().data)
    };
    let (lp, wp) = run(Kernels::Portable);
    let Some(b) = block() else { return };
    let (lb, wb) = run(Kernels::Blocked(b));
    for (a, b) in lp.iter().zip(&lb) {
        assert!(
            (a - b).abs() <= 1e-4 * a.abs().max(1.0),
            "losses {lp:?} vs {lb:?}"
        );
    }
    assert!(lp[3] < lp[0], "the steps did not lower the loss: {lp:?}");
    let w0 = &net
        .graph()
        .value(net.graph().find("head.conv1.weight").unwrap())
        .unwrap()
        .data;
    let (moved, diff) = (dist(&wp, w0), dist(&wp, &wb));
    assert!(
        moved > 0.0 && diff <= 1e-2 * moved,
        "weights moved {moved:.3e}, differ by {diff:.3e}"
    );
}

#[test]
fn an_unknown_kernel_choice_is_refused_by_name() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(["bench", "nn", "--size", "32", "--batch", "1"])
        .env("RMI_KERNELS", "fastest")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("RMI_KERNELS") && err.contains("portable"),
        "{err}"
    );
}

fn pv(g: &mut Graph, name: &str, shape: &[usize], seed: u64, scale: f32) -> Tensor {
    let data = nn_util::rand_vec(seed, shape.iter().product())
        .into_iter()
        .map(|v| v * scale)
        .collect();
    g.param(
        name,
        ParamValue {
            shape: shape.to_vec(),
            data,
        },
    )
    .unwrap()
}

/// Loss and gradients of a small graph on `kernels`, for the input `x` and every parameter.
fn graph_grads(
    g: &Graph,
    loss: Tensor,
    x: Tensor,
    xs: &[usize],
    kernels: Kernels,
) -> Vec<Vec<f32>> {
    let mut wrt = vec![x];
    wrt.extend_from_slice(g.params());
    let proto = gradient_model(g, loss, &wrt, kernels).unwrap();
    let blocked_convs = proto
        .graph
        .as_ref()
        .unwrap()
        .node
        .iter()
        .filter(|n| {
            n.domain == DOMAIN && n.op_type == "Conv"
                || n.domain == rmi::nn::fused::DOMAIN && n.op_type == "DepthwiseGradX"
        })
        .count();
    if let Kernels::Blocked(_) = kernels {
        // 6 forward convs, their blocked input and weight gradients (the strided depthwise
        // conv's input gradient on rmi's kernel).
        assert!(blocked_convs >= 10, "only {blocked_convs} blocked convs");
    }
    let mut m = Model::load(&proto.to_bytes(), &SessionOptions::default()).unwrap();
    let xv = tensor_f32(xs, nn_util::rand_vec(7, xs.iter().product())).unwrap();
    let params: Vec<(String, DynValue)> = g
        .params()
        .iter()
        .map(|&p| {
            let v = g.value(p).unwrap();
            (
                g.name(p).to_string(),
                tensor_f32(&v.shape, v.data.clone()).unwrap(),
            )
        })
        .collect();
    let mut ins: Vec<(String, &DynValue)> = vec![(g.name(x).to_string(), &xv)];
    ins.extend(params.iter().map(|(k, v)| (k.clone(), v)));
    let out = m.run(ins).unwrap();
    let mut r = vec![read_f32(&out[LOSS]).unwrap().1];
    for &t in &wrt {
        r.push(read_f32(&out[&grad_name(g.name(t))]).unwrap().1);
    }
    r
}

#[test]
fn odd_channels_strides_and_fallbacks_match_the_portable_graph() {
    // A plain NCHW input with few channels (the stem form, its input gradient through the
    // standard-op fallback), 20 and 12 channels (not block multiples), a 5x5 stride-2
    // depthwise conv with TF padding, a 3x3 stride-2 dense conv on a blocked input (its input
    // gradient through the fallback), ReLU, ReLU6, a residual Add and a MaxPool (a standard
    // op between blocked tensors: layouts converted both ways).
    let mut g = Graph::new();
    let xs = [2usize, 6, 18, 22];
    let x = g
        .input("x", DType::F32, &[Some(2), Some(6), Some(18), Some(22)])
        .unwrap();
    let w0 = pv(&mut g, "w0", &[20, 6, 3, 3], 1, 0.3);
    let b0 = pv(&mut g, "b0", &[20], 2, 0.1);
    let y = g.conv(x, w0, Some(b0), 1, Padding::Symmetric, 1).unwrap();
    let y = g.relu6(y).unwrap();
    let wd = pv(&mut g, "wd", &[20, 1, 5, 5], 3, 0.3);
    let y = g.conv(y, wd, None, 2, Padding::Same, 20).unwrap();
    let y = g.relu(y).unwrap();
    let wp = pv(&mut g, "wp", &[12, 20, 1, 1], 4, 0.3);
    let bp = pv(&mut g, "bp", &[12], 5, 0.1);
    let p = g.conv(y, wp, Some(bp), 1, Padding::Symmetric, 1).unwrap();
    let wq = pv(&mut g, "wq", &[12, 12, 1, 1], 6, 0.3);
    let q = g.conv(p, wq, None, 1, Padding::Symmetric, 1).unwrap();
    let r = g.add(p, q).unwrap();
    let r = g.max_pool(r, 3, 1, 1).unwrap();
    let ws = pv(&mut g, "ws", &[8, 12, 3, 3], 8, 0.3);
    let z = g.conv(r, ws, None, 2, Padding::Same, 1).unwrap();
    let shape: Vec<usize> = g.shape(z).iter().map(|d| d.unwrap() as usize).collect();
    let probe = g
        .constant_f32(
            "probe",
            &shape,
            &nn_util::rand_vec(9, shape.iter().product()),
        )
        .unwrap();
    let loss = g.dot(z, probe).unwrap();
    let gp = graph_grads(&g, loss, x, &xs, Kernels::Portable);
    let Some(b) = block() else { return };
    let gb = graph_grads(&g, loss, x, &xs, Kernels::Blocked(b));
    let names = ["loss", "x", "w0", "b0", "wd", "wp", "bp", "wq", "ws"];
    assert_eq!(gp.len(), names.len());
    for ((p, q), n) in gp.iter().zip(&gb).zip(names) {
        let (norm, diff) = (dist(p, &[]), dist(p, q));
        assert!(norm > 0.0, "{n}: zero gradient, nothing is compared");
        assert!(
            diff <= 1e-4 * norm,
            "{n}: |portable - NCHWc| = {diff:.3e}, |portable| = {norm:.3e}"
        );
    }
}
