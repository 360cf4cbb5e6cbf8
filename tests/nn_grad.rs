//! Gradient checks: every op's backward pass and the whole Q-network against central finite
//! differences (relative error below 1e-3), with the backward graphs passing onnx.checker.

mod nn_util;

use std::collections::HashMap;

use ndarray::{Array3, ArrayD, IxDyn};
use ort::value::DynValue;
use rmi::nn::autodiff::{grad_name, gradient_model, LOSS};
use rmi::nn::backbone::BackboneKind;
use rmi::nn::graph::{DType, Graph, Padding, ParamValue, Tensor};
use rmi::nn::qnet;
use rmi::nn::qnet::{QNetConfig, QNetwork};
use rmi::nn::reference::evaluate;
use rmi::nn::runtime::{read_f32, tensor_f32, Model, SessionOptions};

fn pv(shape: &[usize], seed: u64, scale: f32, offset: f32) -> ParamValue {
    let data = nn_util::rand_vec(seed, shape.iter().product())
        .into_iter()
        .map(|v| v * scale + offset)
        .collect();
    ParamValue {
        shape: shape.to_vec(),
        data,
    }
}

/// Loss of the gradient model at parameter values `vals` (by wrt position).
fn run(
    m: &mut Model,
    g: &Graph,
    wrt: &[Tensor],
    vals: &[Vec<f32>],
    feeds: &[(String, DynValue)],
) -> (f64, Vec<Vec<f32>>) {
    let ts: Vec<DynValue> = wrt
        .iter()
        .zip(vals)
        .map(|(&p, v)| tensor_f32(&g.value(p).unwrap().shape, v.clone()).unwrap())
        .collect();
    let mut ins: Vec<(String, &DynValue)> = feeds.iter().map(|(n, v)| (n.clone(), v)).collect();
    for (p, t) in wrt.iter().zip(&ts) {
        ins.push((g.name(*p).to_string(), t));
    }
    let out = m.run(ins).unwrap();
    let loss = read_f32(&out[LOSS]).unwrap().1[0] as f64;
    let grads = wrt
        .iter()
        .map(|&p| read_f32(&out[&grad_name(g.name(p))]).unwrap().1)
        .collect();
    (loss, grads)
}

/// The gradient model of `loss` over `wrt`, checked by onnx.checker and loaded (one thread),
/// and the current values of `wrt`.
fn load_gradient_model(g: &Graph, loss: Tensor, wrt: &[Tensor]) -> (Model, Vec<Vec<f32>>) {
    let bytes = gradient_model(g, loss, wrt).unwrap().to_bytes();
    nn_util::onnx_check(&bytes);
    let m = Model::load(
        &bytes,
        &SessionOptions {
            threads: 1,
            optimize: true,
            kernels: None,
        },
    )
    .unwrap();
    let base = wrt
        .iter()
        .map(|&p| g.value(p).unwrap().data.clone())
        .collect();
    (m, base)
}

/// Unit-norm check directions: for each tensor in `which`, a random direction plus twice its
/// own gradient (so the directional derivative is well above float32 round-off; 2 g + r never
/// cancels, even for a one-element tensor), then all tensors along the whole gradient (`None`).
fn directions(
    grads: &[Vec<f32>],
    which: impl Iterator<Item = usize>,
) -> Vec<(Option<usize>, Vec<Vec<f64>>)> {
    let unit = |v: Vec<f64>| -> Vec<f64> {
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
        v.into_iter().map(|x| x / n).collect()
    };
    let zero: Vec<Vec<f64>> = grads.iter().map(|g| vec![0.0; g.len()]).collect();
    let mut dirs = Vec::new();
    for i in which {
        let mut d = zero.clone();
        let r = unit(
            nn_util::rand_vec(100 + i as u64, grads[i].len())
                .into_iter()
                .map(f64::from)
                .collect(),
        );
        let gi = unit(grads[i].iter().map(|&x| x as f64).collect());
        d[i] = unit(r.iter().zip(&gi).map(|(a, b)| a + 2.0 * b).collect());
        dirs.push((Some(i), d));
    }
    let all = unit(grads.iter().flatten().map(|&x| x as f64).collect());
    let mut off = 0;
    dirs.push((
        None,
        grads
            .iter()
            .map(|gv| {
                let s = all[off..off + gv.len()].to_vec();
                off += gv.len();
                s
            })
            .collect(),
    ));
    dirs
}

/// Directional checks: for each wrt tensor alone along a random direction, and for all of them
/// along the gradient. Returns the largest relative error.
fn check(
    g: &Graph,
    loss: Tensor,
    wrt: &[Tensor],
    feeds: &[(String, DynValue)],
    steps: &[f64],
    label: &str,
) -> f64 {
    let (mut m, base) = load_gradient_model(g, loss, wrt);
    let (_, grads) = run(&mut m, g, wrt, &base, feeds);
    let mut worst: f64 = 0.0;
    for (which, d) in directions(&grads, 0..wrt.len()) {
        let shifted = |s: f64| -> Vec<Vec<f32>> {
            base.iter()
                .zip(&d)
                .map(|(b, dv)| {
                    b.iter()
                        .zip(dv)
                        .map(|(&x, &v)| (x as f64 + s * v) as f32)
                        .collect()
                })
                .collect()
        };
        let an: f64 = grads
            .iter()
            .flatten()
            .zip(d.iter().flatten())
            .map(|(&a, &b)| a as f64 * b)
            .sum();
        // Central differences at each given step size (the op tests use one); the best counts.
        let (mut fd, mut rel) = (0.0, f64::INFINITY);
        for &h in steps {
            let (lp, _) = run(&mut m, g, wrt, &shifted(h), feeds);
            let (lm, _) = run(&mut m, g, wrt, &shifted(-h), feeds);
            let f = (lp - lm) / (2.0 * h);
            let r = (f - an).abs() / f.abs().max(an.abs()).max(1e-8);
            if r < rel {
                (fd, rel) = (f, r);
            }
        }
        let what = match which {
            Some(k) => g.name(wrt[k]).to_string(),
            None => "all, along the gradient".into(),
        };
        if which.is_some_and(|k| grads[k].iter().all(|&x| x == 0.0)) {
            // A tensor the loss does not reach: the finite difference must vanish too.
            assert!(
                fd.abs() < 1e-4,
                "{label}: {what}: zero gradient but finite difference {fd:.3e}"
            );
            continue;
        }
        assert!(
            an.abs() > 1e-6 || fd.abs() > 1e-6,
            "{label}: {what}: zero directional derivative, nothing is checked"
        );
        assert!(rel < 1e-3, "{label}: {what}: analytic {an:.7e} vs finite difference {fd:.7e} (relative error {rel:.2e})");
        worst = worst.max(rel);
    }
    println!("{label}: worst relative error {worst:.2e}");
    worst
}

/// A graph with `x` as a parameter (so its gradient is checked too) and a linear probe loss.
fn probe(g: &mut Graph, y: Tensor, seed: u64) -> Tensor {
    let shape: Vec<usize> = g.shape(y).iter().map(|d| d.unwrap() as usize).collect();
    let r = g
        .constant_f32(
            "probe",
            &shape,
            &nn_util::rand_vec(seed, shape.iter().product()),
        )
        .unwrap();
    g.dot(y, r).unwrap()
}

#[test]
fn conv_backward_dense_strided_same_padding() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 3, 9, 8], 1, 1.0, 0.0)).unwrap();
    let w = g.param("w", pv(&[4, 3, 3, 3], 2, 0.5, 0.0)).unwrap();
    let b = g.param("b", pv(&[4], 3, 0.5, 0.0)).unwrap();
    let y = g.conv(x, w, Some(b), 2, Padding::Same, 1).unwrap();
    let l = probe(&mut g, y, 4);
    check(&g, l, &[x, w, b], &[], &[1e-2], "conv 3x3 s2 same");
}

#[test]
fn conv_backward_symmetric_padding_5x5_and_1x1() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 2, 8, 8], 1, 1.0, 0.0)).unwrap();
    let w = g.param("w", pv(&[3, 2, 5, 5], 2, 0.3, 0.0)).unwrap();
    let y = g.conv(x, w, None, 1, Padding::Symmetric, 1).unwrap();
    let w2 = g.param("w2", pv(&[2, 3, 1, 1], 5, 0.5, 0.0)).unwrap();
    let y = g.conv(y, w2, None, 2, Padding::Symmetric, 1).unwrap();
    let l = probe(&mut g, y, 4);
    check(&g, l, &[x, w, w2], &[], &[1e-2], "conv 5x5 s1 + 1x1 s2");
}

#[test]
fn conv_backward_depthwise_strided_same_padding() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 4, 10, 10], 1, 1.0, 0.0)).unwrap();
    let w = g.param("w", pv(&[4, 1, 5, 5], 2, 0.5, 0.0)).unwrap();
    let y = g.conv(x, w, None, 2, Padding::Same, 4).unwrap();
    let l = probe(&mut g, y, 4);
    check(&g, l, &[x, w], &[], &[1e-2], "depthwise 5x5 s2 same");
}

#[test]
fn conv_backward_pointwise_and_depthwise_fast_paths() {
    // 1x1 (MatMul path), depthwise stride 1 (flipped-kernel Conv), depthwise with a symbolic
    // batch (3-D Conv weight gradient, no fixed batch needed).
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 3, 6, 5], 1, 1.0, 0.0)).unwrap();
    let w1 = g.param("w1", pv(&[4, 3, 1, 1], 2, 0.5, 0.0)).unwrap();
    let y = g.conv(x, w1, None, 1, Padding::Same, 1).unwrap();
    let wd = g.param("wd", pv(&[4, 1, 3, 3], 3, 0.5, 0.0)).unwrap();
    let y = g.conv(y, wd, None, 1, Padding::Same, 4).unwrap();
    let l = probe(&mut g, y, 4);
    check(&g, l, &[x, w1, wd], &[], &[1e-2], "1x1 + depthwise 3x3 s1");

    let mut g = Graph::new();
    let xi = g
        .input("xi", DType::F32, &[None, Some(3), Some(7), Some(7)])
        .unwrap();
    let wd = g.param("wd", pv(&[3, 1, 5, 5], 3, 0.5, 0.0)).unwrap();
    let y = g.conv(xi, wd, None, 2, Padding::Same, 3).unwrap();
    let r = g.global_avg_pool(y).unwrap();
    let tw = g.param("fc.w", pv(&[1, 3], 5, 1.0, 0.0)).unwrap();
    let tb = g.param("fc.b", pv(&[1], 6, 1.0, 0.0)).unwrap();
    let q = g.linear(r, tw, tb).unwrap();
    let idx = g.input("idx", DType::I64, &[None, Some(1)]).unwrap();
    let t = g.input("t", DType::F32, &[None]).unwrap();
    let qa = g.gather_nd(q, idx).unwrap();
    let l = g.huber_loss(qa, t, 10.0).unwrap();
    let feeds = vec![
        (
            "xi".to_string(),
            tensor_f32(&[2, 3, 7, 7], nn_util::rand_vec(9, 294)).unwrap(),
        ),
        (
            "idx".to_string(),
            rmi::nn::runtime::tensor_i64(&[2, 1], vec![0, 0]).unwrap(),
        ),
        ("t".to_string(), tensor_f32(&[2], vec![0.3, -0.2]).unwrap()),
    ];
    check(
        &g,
        l,
        &[wd, tw, tb],
        &feeds,
        &[1e-2],
        "depthwise 5x5 s2, symbolic batch",
    );
}

#[test]
fn batch_norm_relu_relu6_add_backward() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 3, 4, 4], 1, 4.0, 2.0)).unwrap();
    let s = g.param("bn.weight", pv(&[3], 2, 0.5, 1.0)).unwrap();
    let b = g.param("bn.bias", pv(&[3], 3, 0.5, 0.0)).unwrap();
    let m = g.param("bn.running_mean", pv(&[3], 4, 0.5, 0.0)).unwrap();
    let v = g.param("bn.running_var", pv(&[3], 5, 0.3, 1.0)).unwrap();
    let y = g.batch_norm(x, s, b, m, v, 1e-3).unwrap();
    let a = g.relu6(y).unwrap();
    let r = g.relu(y).unwrap();
    let z = g.add(a, r).unwrap();
    let l = probe(&mut g, z, 6);
    check(
        &g,
        l,
        &[x, s, b],
        &[],
        &[1e-3],
        "batchnorm + relu6 + relu + add",
    );
}

#[test]
fn max_pool_and_global_avg_pool_backward() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 2, 7, 7], 1, 1.0, 0.0)).unwrap();
    let p = g.max_pool(x, 3, 2, 1).unwrap();
    let a = g.global_avg_pool(p).unwrap();
    let w = g.param("fc.w", pv(&[3, 2], 2, 1.0, 0.0)).unwrap();
    let b = g.param("fc.b", pv(&[3], 3, 1.0, 0.0)).unwrap();
    let y = g.linear(a, w, b).unwrap();
    let l = probe(&mut g, y, 4);
    check(
        &g,
        l,
        &[x, w, b],
        &[],
        &[1e-3],
        "maxpool + global avg pool + linear",
    );
}

#[test]
fn upsample_concat_slice_reshape_transpose_backward() {
    let mut g = Graph::new();
    let x = g.param("x", pv(&[2, 2, 4, 3], 1, 1.0, 0.0)).unwrap();
    let u = g.upsample_bilinear(x, 8, 6).unwrap();
    let x2 = g.param("x2", pv(&[2, 1, 8, 6], 2, 1.0, 0.0)).unwrap();
    let c = g.concat(&[u, x2], 1).unwrap();
    let s = g.slice(c, 1, 1, 3).unwrap();
    let t = g.transpose(s, &[0, 2, 3, 1]).unwrap();
    let r = g.reshape(t, &[8, 12]).unwrap();
    let l = probe(&mut g, r, 3);
    check(
        &g,
        l,
        &[x, x2],
        &[],
        &[1e-2],
        "upsample + concat + slice + transpose + reshape",
    );
}

#[test]
fn gather_nd_and_huber_backward_with_duplicate_indices() {
    for delta in [0.3f32, 10.0] {
        let mut g = Graph::new();
        let q = g.param("q", pv(&[3, 4, 5], 1, 1.0, 0.0)).unwrap();
        let a = g.input("a", DType::I64, &[Some(3), Some(2)]).unwrap();
        let t = g.input("t", DType::F32, &[Some(3)]).unwrap();
        let qa = g.gather_nd(q, a).unwrap();
        let l = g.huber_loss(qa, t, delta).unwrap();
        let feeds = vec![
            (
                "a".to_string(),
                rmi::nn::runtime::tensor_i64(&[3, 2], vec![1, 2, 1, 2, 3, 4]).unwrap(),
            ),
            (
                "t".to_string(),
                tensor_f32(&[3], vec![0.5, -1.5, 2.0]).unwrap(),
            ),
        ];
        check(
            &g,
            l,
            &[q],
            &feeds,
            &[1e-2],
            &format!("gathernd + huber delta {delta}"),
        );
    }
}

/// Whole-network check: analytic gradients from ONNX Runtime (float32) against central
/// differences of the float64 reference interpreter, along unit directions per tensor (half
/// random, half along its gradient) and along the whole gradient.
fn check_against_reference(
    g: &Graph,
    loss: Tensor,
    wrt: &[Tensor],
    feeds: &[(String, DynValue)],
    ref_feeds: &HashMap<String, ArrayD<f64>>,
    every: usize,
    label: &str,
) -> f64 {
    let (mut m, base) = load_gradient_model(g, loss, wrt);
    let (l32, grads) = run(&mut m, g, wrt, &base, feeds);
    let ref_loss = |d: &[Vec<f64>], s: f64| -> f64 {
        let ov: HashMap<Tensor, Vec<f64>> = wrt
            .iter()
            .zip(&base)
            .zip(d)
            .map(|((&p, b), dv)| {
                (
                    p,
                    b.iter().zip(dv).map(|(&x, &v)| x as f64 + s * v).collect(),
                )
            })
            .collect();
        evaluate(g, ref_feeds, &ov).unwrap()[&loss]
            .iter()
            .next()
            .copied()
            .unwrap()
    };
    let zero: Vec<Vec<f64>> = base.iter().map(|b| vec![0.0; b.len()]).collect();
    let l64 = ref_loss(&zero, 0.0);
    assert!(
        (l64 - l32).abs() <= 1e-4 * l64.abs().max(1.0),
        "{label}: ONNX Runtime loss {l32} vs reference {l64}"
    );
    // Every `every`-th tensor (the reference interpreter is slow), then the whole gradient.
    let dirs: Vec<(String, Vec<Vec<f64>>)> = directions(&grads, (0..wrt.len()).step_by(every))
        .into_iter()
        .map(|(which, d)| {
            let what = match which {
                Some(i) => g.name(wrt[i]).to_string(),
                None => "all, along the gradient".into(),
            };
            (what, d)
        })
        .collect();
    let h = 1e-5;
    let mut worst: f64 = 0.0;
    for (what, d) in &dirs {
        let fd = (ref_loss(d, h) - ref_loss(d, -h)) / (2.0 * h);
        let an: f64 = grads
            .iter()
            .flatten()
            .zip(d.iter().flatten())
            .map(|(&a, &b)| a as f64 * b)
            .sum();
        let rel = (fd - an).abs() / fd.abs().max(an.abs()).max(1e-12);
        assert!(an.abs() > 1e-9 || fd.abs() > 1e-9, "{label}: {what}: zero directional derivative ({an:e}, {fd:e}, loss {l64}), nothing is checked");
        assert!(rel < 1e-3, "{label}: {what}: analytic {an:.7e} vs finite difference {fd:.7e} (relative error {rel:.2e})");
        worst = worst.max(rel);
    }
    println!(
        "{label}: {} directions, worst relative error {worst:.2e}",
        dirs.len()
    );
    worst
}

/// ONNX Runtime feeds and the same inputs in float64 for the reference interpreter.
type Feeds = (Vec<(String, DynValue)>, HashMap<String, ArrayD<f64>>);

fn q_feeds(net: &QNetwork, place: bool) -> Feeds {
    let mut img = Array3::<u8>::zeros((32, 32, 3));
    for ((y, x, c), v) in img.indexed_iter_mut() {
        *v = ((y * 7 + x * 13 + c * 50) % 256) as u8;
    }
    let img2 = img.mapv(|v| 255 - v);
    let imgs = [img.view(), img2.view()];
    let goals = [img2.view(), img.view()];
    let actions = [(3usize, 5usize), (30, 17)];
    let targets = [0.7f32, -0.4];
    // A pick-conditioned place network also sees what was picked (its descriptor, f32).
    let picks = [(9usize, 20usize), (25, 2)];
    let pick = net.takes_picks().then_some(&picks[..]);
    let feeds = net
        .batch(
            &imgs,
            if place { Some(&goals) } else { None },
            pick,
            &actions,
            &targets,
        )
        .unwrap();
    let stack = |fr: &[ndarray::ArrayView3<u8>]| {
        ArrayD::from_shape_vec(
            IxDyn(&[2, 32, 32, 3]),
            fr.iter()
                .flat_map(|f| f.iter().map(|&v| v as f64))
                .collect(),
        )
        .unwrap()
    };
    let mut r = HashMap::new();
    r.insert(qnet::IMAGE.to_string(), stack(&imgs));
    if place {
        r.insert(qnet::GOAL.to_string(), stack(&goals));
    }
    if let Some(ps) = pick {
        let d: Vec<f64> = imgs
            .iter()
            .zip(ps)
            .flat_map(|(f, &p)| qnet::pick_input(f.view(), p))
            .map(|v| v as f64)
            .collect();
        r.insert(
            qnet::PICK.to_string(),
            ArrayD::from_shape_vec(IxDyn(&[2, qnet::PICK_FEATURES]), d).unwrap(),
        );
    }
    r.insert(
        qnet::ACTION.to_string(),
        ArrayD::from_shape_vec(IxDyn(&[2, 2]), vec![3.0, 5.0, 30.0, 17.0]).unwrap(),
    );
    r.insert(
        qnet::TARGET.to_string(),
        ArrayD::from_shape_vec(IxDyn(&[2]), vec![0.7, -0.4]).unwrap(),
    );
    (feeds, r)
}

#[test]
fn whole_q_network_gradient_matches_finite_differences() {
    let cfg = QNetConfig {
        height: 32,
        width: 32,
        batch: 2,
        hidden: 8,
        huber_delta: 10.0,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None).unwrap();
    let (feeds, rf) = q_feeds(&net, false);
    check_against_reference(
        net.graph(),
        net.loss(),
        net.trainable(),
        &feeds,
        &rf,
        1,
        "Q-network (pretrained Lite0 trunk, 32x32)",
    );
}

#[test]
fn place_q_network_gradient_matches_finite_differences() {
    let cfg = QNetConfig {
        height: 32,
        width: 32,
        batch: 2,
        hidden: 8,
        huber_delta: 10.0,
        place: true,
        pick_conditioned: true,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None).unwrap();
    assert!(
        net.trainable()
            .iter()
            .any(|&p| net.graph().name(p) == "head.pick.weight"),
        "the pick-conditioned head has its pick weights among the trained parameters"
    );
    let (feeds, rf) = q_feeds(&net, true);
    check_against_reference(
        net.graph(),
        net.loss(),
        net.trainable(),
        &feeds,
        &rf,
        3,
        "pick-conditioned place Q-network (shared trunk, 32x32)",
    );
}

#[test]
fn resnet50_trunk_q_network_gradient_matches_finite_differences() {
    let cfg = QNetConfig {
        height: 32,
        width: 32,
        batch: 2,
        hidden: 8,
        huber_delta: 10.0,
        backbone: BackboneKind::ResNet50,
        pretrained: false,
        ..QNetConfig::default()
    };
    let net = QNetwork::new(cfg, None).unwrap();
    let (feeds, rf) = q_feeds(&net, false);
    check_against_reference(
        net.graph(),
        net.loss(),
        net.trainable(),
        &feeds,
        &rf,
        8,
        "Q-network (random ResNet-50 trunk, 32x32)",
    );
}
