//! Training windows: the Q-network's TD loss and every gradient computed on the crops a
//! `WindowedTrainer` feeds equal those computed on whole 256x256 frames, for actions at the
//! frame's corners, edges and inside, for the pick and the place networks.

mod nn_util;

use ndarray::Array3;
use ort::value::DynValue;
use rmi::nn::nchwc::gradient_model;
use rmi::nn::nchwc::Kernels;
use rmi::nn::qnet::{QNetConfig, QNetwork};
use rmi::nn::runtime::SessionOptions;

fn frames(n: usize, h: usize, w: usize, seed: usize) -> Vec<Array3<u8>> {
    (0..n)
        .map(|i| {
            Array3::from_shape_fn((h, w, 3), |(y, x, c)| {
                ((y * 7 + x * 13 + c * 50 + i * 31 + seed + (x * y) % 17) % 256) as u8
            })
        })
        .collect()
}

/// Loss and gradients by parameter name of `net`'s gradient model on named inputs.
fn grads(net: &QNetwork, batch: &[(String, DynValue)]) -> (f32, Vec<(String, Vec<f32>)>) {
    let proto = gradient_model(net.graph(), net.loss(), net.trainable(), Kernels::auto()).unwrap();
    nn_util::q_loss_and_grads(net, &proto, batch)
}

fn norm(a: &[f32]) -> f64 {
    a.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

fn windowed_equals_whole(
    place: bool,
    backbone: rmi::nn::backbone::BackboneKind,
    head_stride: usize,
) {
    use rmi::nn::backbone::BackboneKind;
    let cfg = QNetConfig {
        batch: 8,
        place,
        backbone,
        pretrained: backbone == BackboneKind::EfficientNetLite0,
        head_stride,
        pick_conditioned: place,
        ..QNetConfig::default()
    };
    let (h, w) = (cfg.height, cfg.width);
    let net = QNetwork::new(cfg.clone(), None).unwrap();
    let window = net
        .window()
        .expect("the Lite0 Q-network has a training window");
    // Lite0's field (46 + 56 pixels) fits 112x112 crops; ResNet-50's (65 + 58) 136x136.
    let most = if backbone == BackboneKind::EfficientNetLite0 {
        h / 2
    } else {
        3 * h / 4
    };
    assert!(
        window.size[0] <= most && window.size[1] <= most,
        "window {:?} of {h}x{w}",
        window.size
    );
    let trainer = net
        .windowed_trainer(1e-3, &SessionOptions::default())
        .unwrap();
    assert_eq!(trainer.window(), Some(&window));
    let imgs = frames(cfg.batch, h, w, 0);
    let goals = frames(cfg.batch, h, w, 99);
    let iv: Vec<_> = imgs.iter().map(|f| f.view()).collect();
    let gv: Vec<_> = goals.iter().map(|f| f.view()).collect();
    // Corners, edges, the centre and two pixels near the crop-size boundaries.
    let actions = [
        (0, 0),
        (h - 1, w - 1),
        (0, w / 2),
        (h / 2, w - 1),
        (h / 2, w / 2),
        (window.size[0] - 1, 3),
        (h - window.size[0], w - window.size[1] + 1),
        (77, 190),
    ];
    let targets: Vec<f32> = (0..cfg.batch).map(|i| 0.4 - 0.15 * i as f32).collect();
    let goals = place.then_some(&gv[..]);
    // The picks lie across the frame from the places, outside their windows: what was picked
    // must still be read from the whole frame.
    let picks: Vec<(usize, usize)> = actions
        .iter()
        .map(|&(r, c)| (h - 1 - r, w - 1 - c))
        .collect();
    let picks = place.then_some(&picks[..]);
    let whole = net.batch(&iv, goals, picks, &actions, &targets).unwrap();
    let crops = trainer
        .batch(&net, &iv, goals, picks, &actions, &targets)
        .unwrap();
    let crop_net = QNetwork::new(
        QNetConfig {
            height: window.size[0],
            width: window.size[1],
            ..cfg
        },
        None,
    )
    .unwrap();
    let (lw, gw) = grads(&net, &whole);
    let (lc, gc) = grads(&crop_net, &crops);
    assert!(
        (lw - lc).abs() <= 1e-5 * lw.abs().max(1.0),
        "loss {lw} (whole frames) vs {lc} (windows)"
    );
    let mut worst = 0f64;
    for ((n, a), (m, b)) in gw.iter().zip(&gc) {
        assert_eq!(n, m);
        let d: Vec<f32> = a.iter().zip(b).map(|(x, y)| x - y).collect();
        let (na, nd) = (norm(a), norm(&d));
        assert!(na > 0.0, "gradient of {n} is zero");
        worst = worst.max(nd / na);
        assert!(
            nd <= 1e-4 * na,
            "gradient of {n}: |whole - window| = {nd:.3e}, |whole| = {na:.3e}"
        );
    }
    eprintln!(
        "window {:?} of {h}x{w}: loss {lw}, worst relative gradient difference {worst:.2e}",
        window.size
    );
    if place || backbone != BackboneKind::EfficientNetLite0 {
        return;
    }
    // Control: the same crops moved by 4 pixels (off the stride-8 grid, the receptive field no
    // longer inside) give a different loss or gradients, so the check above can fail.
    let [sh, sw] = window.size;
    let moved: Vec<(usize, usize)> = actions
        .iter()
        .map(|&a| {
            let (oy, ox) = window.offset(a);
            let shift = |o: usize, u: usize, s: usize, full: usize| {
                if o >= 4 && u >= o - 4 && u < o - 4 + s {
                    o - 4
                } else if o + 4 + s <= full && u >= o + 4 {
                    o + 4
                } else {
                    o
                }
            };
            (shift(oy, a.0, sh, h), shift(ox, a.1, sw, w))
        })
        .collect();
    assert!(moved
        .iter()
        .zip(&actions)
        .any(|(&m, &a)| m != window.offset(a)));
    let ci: Vec<Array3<u8>> = imgs
        .iter()
        .zip(&moved)
        .map(|(f, &(oy, ox))| {
            f.slice(ndarray::s![oy..oy + sh, ox..ox + sw, ..])
                .to_owned()
        })
        .collect();
    let cv: Vec<_> = ci.iter().map(|f| f.view()).collect();
    let local: Vec<(usize, usize)> = actions
        .iter()
        .zip(&moved)
        .map(|(&(r, c), &(oy, ox))| (r - oy, c - ox))
        .collect();
    let bad = crop_net.batch(&cv, None, None, &local, &targets).unwrap();
    let (lb, gb) = grads(&crop_net, &bad);
    let off = gw
        .iter()
        .zip(&gb)
        .map(|((_, a), (_, b))| {
            let d: Vec<f32> = a.iter().zip(b).map(|(x, y)| x - y).collect();
            norm(&d) / norm(a)
        })
        .fold(0f64, f64::max);
    assert!(
        off > 1e-3 || (lw - lb).abs() > 1e-3,
        "moved crops should not match: loss {lb} vs {lw}, worst gradient difference {off:.2e}"
    );
}

#[test]
fn pick_network_windows_give_the_whole_frame_loss_and_gradients() {
    windowed_equals_whole(false, rmi::nn::backbone::BackboneKind::EfficientNetLite0, 8);
}

#[test]
fn resnet50_pick_network_windows_give_the_whole_frame_loss_and_gradients() {
    windowed_equals_whole(false, rmi::nn::backbone::BackboneKind::ResNet50, 8);
}

#[test]
fn place_network_windows_give_the_whole_frame_loss_and_gradients() {
    windowed_equals_whole(true, rmi::nn::backbone::BackboneKind::EfficientNetLite0, 8);
}

#[test]
fn the_agents_fine_head_stride_2_windows_give_the_whole_frame_loss_and_gradients() {
    windowed_equals_whole(true, rmi::nn::backbone::BackboneKind::EfficientNetLite0, 2);
}

#[test]
fn windowed_trainer_validates_the_whole_frames() {
    let net = QNetwork::new(
        QNetConfig {
            batch: 2,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    let tr = net
        .windowed_trainer(1e-3, &SessionOptions::default())
        .unwrap();
    let small = frames(2, 64, 64, 0);
    let v: Vec<_> = small.iter().map(|f| f.view()).collect();
    let e = tr
        .batch(&net, &v, None, None, &[(0, 0), (1, 1)], &[0.0, 0.0])
        .unwrap_err();
    assert!(e.to_string().contains("(256, 256, 3)"), "{e}");
    let ok = frames(2, 256, 256, 0);
    let v: Vec<_> = ok.iter().map(|f| f.view()).collect();
    let e = tr
        .batch(&net, &v, None, None, &[(0, 0), (256, 1)], &[0.0, 0.0])
        .unwrap_err();
    assert!(e.to_string().contains("(256, 1)"), "{e}");
}

#[test]
fn resnet50_and_small_frames_plan_their_windows() {
    use rmi::nn::backbone::BackboneKind;
    let resnet = QNetwork::new(
        QNetConfig {
            backbone: BackboneKind::ResNet50,
            batch: 1,
            pretrained: false,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    let w = resnet
        .window()
        .expect("ResNet-50 to stride 8 has a window at 256x256");
    eprintln!("ResNet-50 window {:?}, field {:?}", w.size, w.field);
    assert!(w.size[0] < 256 && w.size[0].is_multiple_of(8), "{w:?}");
    // The Lite0 field is wider than a 64x64 frame allows a crop of: whole frames.
    let small = QNetwork::new(
        QNetConfig {
            height: 64,
            width: 64,
            batch: 1,
            ..QNetConfig::default()
        },
        None,
    )
    .unwrap();
    assert_eq!(small.window(), None);
    let tr = small
        .windowed_trainer(1e-3, &SessionOptions::default())
        .unwrap();
    assert!(tr.window().is_none());
}

#[test]
fn windowed_training_fits_a_batch_and_the_whole_frame_network_sees_it() {
    let cfg = QNetConfig {
        batch: 4,
        hidden: 32,
        ..QNetConfig::default()
    };
    let (h, w) = (cfg.height, cfg.width);
    let mut net = QNetwork::new(cfg, None).unwrap();
    let imgs = frames(4, h, w, 5);
    let views: Vec<_> = imgs.iter().map(|a| a.view()).collect();
    let actions = [(5, 9), (140, 250), (255, 0), (90, 133)];
    let targets = [1.5f32, -0.5, 0.25, 2.0];
    let mut tr = net
        .windowed_trainer(1e-3, &SessionOptions::default())
        .unwrap();
    assert!(tr.window().is_some());
    let first = tr
        .step(&net, &views, None, None, &actions, &targets)
        .unwrap();
    let mut last = first;
    for _ in 0..300 {
        last = tr
            .step(&net, &views, None, None, &actions, &targets)
            .unwrap();
        if last < first / 100.0 {
            break;
        }
    }
    let steps = tr.trainer().steps();
    eprintln!("windowed TD loss {first:.4} -> {last:.6} in {steps} steps");
    assert!(
        last < first / 100.0,
        "loss fell only from {first} to {last} in {steps} steps"
    );
    // The trained parameters, written back into the whole-frame network, give its Q map the
    // trained values at the actions' pixels.
    tr.trainer().write_back(net.graph_mut()).unwrap();
    let mut fwd = net.forward_model(&SessionOptions::default()).unwrap();
    let batch = net.batch(&views, None, None, &actions, &targets).unwrap();
    let image = &batch
        .iter()
        .find(|(k, _)| k == rmi::nn::qnet::IMAGE)
        .unwrap()
        .1;
    let out = fwd
        .run(vec![(rmi::nn::qnet::IMAGE.to_string(), image)])
        .unwrap();
    let (shape, q) = rmi::nn::qnet::q_map(&out).unwrap();
    assert_eq!(shape, [4, h, w]);
    let mut mse = 0.0;
    for (i, (&(r, c), &t)) in actions.iter().zip(&targets).enumerate() {
        let v = q[(i * h + r) * w + c];
        mse += ((v - t) as f64).powi(2) / 4.0;
    }
    // Huber below 1 is half the squared error: the whole-frame loss at the written-back
    // parameters is the loss the next windowed step reports (before it updates them).
    let whole = 0.5 * mse;
    let windowed = tr
        .step(&net, &views, None, None, &actions, &targets)
        .unwrap() as f64;
    eprintln!("at the trained parameters: whole-frame TD loss {whole:.6}, windowed {windowed:.6}");
    assert!(
        whole < first as f64 / 50.0,
        "whole-frame loss {whole:.6} (first {first:.4})"
    );
    assert!(
        (whole - windowed).abs() <= 1e-4 * windowed + 1e-7,
        "whole-frame loss {whole:.7} vs windowed {windowed:.7}"
    );
}
