//! The ONNX writer and graph builder: models pass onnx.checker (full check) and ONNX Runtime
//! computes what Rust computes; ONNX Runtime provisioning errors are clear.

mod nn_util;

use rmi::nn::graph::{bilinear_matrix, DType, Graph, Padding, ParamValue};
use rmi::nn::runtime::{read_f32, tensor_f32, tensor_i64, Model, SessionOptions};

fn pv(shape: &[usize], seed: u64) -> ParamValue {
    ParamValue {
        shape: shape.to_vec(),
        data: nn_util::rand_vec(seed, shape.iter().product()),
    }
}

/// Direct (naive) NCHW convolution, groups = 1, for reference values.
fn conv_ref(
    x: &[f32],
    xs: [usize; 4],
    w: &[f32],
    ws: [usize; 4],
    b: &[f32],
    stride: usize,
    pad: usize,
) -> (Vec<f32>, [usize; 4]) {
    let [n, c, h, wd] = xs;
    let [o, _, kh, kw] = ws;
    let ho = (h + 2 * pad - kh) / stride + 1;
    let wo = (wd + 2 * pad - kw) / stride + 1;
    let mut y = vec![0f32; n * o * ho * wo];
    for ni in 0..n {
        for oi in 0..o {
            for yi in 0..ho {
                for xi in 0..wo {
                    let mut s = b[oi];
                    for ci in 0..c {
                        for i in 0..kh {
                            for j in 0..kw {
                                let (yy, xx) = (
                                    (yi * stride + i) as isize - pad as isize,
                                    (xi * stride + j) as isize - pad as isize,
                                );
                                if yy < 0 || xx < 0 || yy >= h as isize || xx >= wd as isize {
                                    continue;
                                }
                                s += x[((ni * c + ci) * h + yy as usize) * wd + xx as usize]
                                    * w[((oi * c + ci) * kh + i) * kw + j];
                            }
                        }
                    }
                    y[((ni * o + oi) * ho + yi) * wo + xi] = s;
                }
            }
        }
    }
    (y, [n, o, ho, wo])
}

#[test]
fn conv_relu_pool_linear_model_passes_checker_and_matches_rust() {
    let mut g = Graph::new();
    let x = g
        .input("x", DType::F32, &[None, Some(2), Some(7), Some(7)])
        .unwrap();
    let w = g.param("conv.weight", pv(&[3, 2, 3, 3], 1)).unwrap();
    let b = g.param("conv.bias", pv(&[3], 2)).unwrap();
    let y = g.conv(x, w, Some(b), 2, Padding::Symmetric, 1).unwrap();
    let r = g.relu(y).unwrap();
    let p = g.global_avg_pool(r).unwrap();
    let lw = g.param("fc.weight", pv(&[4, 3], 3)).unwrap();
    let lb = g.param("fc.bias", pv(&[4], 4)).unwrap();
    let out = g.linear(p, lw, lb).unwrap();
    g.output("conv", y);
    g.output("logits", out);
    let bytes = g.to_onnx().unwrap().to_bytes();
    nn_util::onnx_check(&bytes);

    let xv = nn_util::rand_vec(5, 2 * 2 * 7 * 7);
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let t = tensor_f32(&[2, 2, 7, 7], xv.clone()).unwrap();
    let res = m.run(vec![("x".into(), &t)]).unwrap();
    let (cs, cv) = read_f32(&res["conv"]).unwrap();
    let (want, ws) = conv_ref(
        &xv,
        [2, 2, 7, 7],
        &g.value(w).unwrap().data,
        [3, 2, 3, 3],
        &g.value(b).unwrap().data,
        2,
        1,
    );
    assert_eq!(cs, ws.to_vec());
    for (a, e) in cv.iter().zip(&want) {
        assert!((a - e).abs() < 1e-4, "conv {a} vs {e}");
    }
    // Pool + linear in Rust.
    let (_, lv) = read_f32(&res["logits"]).unwrap();
    let hw = (ws[2] * ws[3]) as f32;
    for n in 0..2 {
        let pooled: Vec<f32> = (0..3)
            .map(|o| {
                want[(n * 3 + o) * ws[2] * ws[3]..(n * 3 + o + 1) * ws[2] * ws[3]]
                    .iter()
                    .map(|v| v.max(0.0))
                    .sum::<f32>()
                    / hw
            })
            .collect();
        for k in 0..4 {
            let e: f32 = g.value(lb).unwrap().data[k]
                + (0..3)
                    .map(|o| pooled[o] * g.value(lw).unwrap().data[k * 3 + o])
                    .sum::<f32>();
            assert!((lv[n * 4 + k] - e).abs() < 1e-4);
        }
    }
}

#[test]
fn same_padding_depthwise_bn_relu6_maxpool_upsample_pass_checker() {
    let mut g = Graph::new();
    let x = g
        .input("x", DType::F32, &[None, Some(4), Some(10), Some(10)])
        .unwrap();
    let w = g.param("dw", pv(&[4, 1, 5, 5], 1)).unwrap();
    let y = g.conv(x, w, None, 2, Padding::Same, 4).unwrap();
    assert_eq!(g.shape(y), &[None, Some(4), Some(5), Some(5)]);
    let s = g.param("bn.weight", pv(&[4], 2)).unwrap();
    let b = g.param("bn.bias", pv(&[4], 3)).unwrap();
    let mean = g.param("bn.running_mean", pv(&[4], 4)).unwrap();
    let var = g
        .param(
            "bn.running_var",
            ParamValue {
                shape: vec![4],
                data: vec![0.5, 1.0, 1.5, 2.0],
            },
        )
        .unwrap();
    let y = g.batch_norm(y, s, b, mean, var, 1e-3).unwrap();
    let y = g.relu6(y).unwrap();
    let y = g.max_pool(y, 3, 2, 1).unwrap();
    let up = g.upsample_bilinear(y, 12, 12).unwrap();
    let sl = g.slice(up, 1, 1, 3).unwrap();
    let cat = g.concat(&[sl, up], 1).unwrap();
    let t = g.transpose(cat, &[0, 2, 3, 1]).unwrap();
    let r = g.reshape(t, &[12 * 12 * 6]).unwrap();
    g.output("r", r);
    let bytes = g.to_onnx().unwrap().to_bytes();
    nn_util::onnx_check(&bytes);
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let t = tensor_f32(&[3, 4, 10, 10], nn_util::rand_vec(9, 1200)).unwrap();
    let res = m.run(vec![("x".into(), &t)]).unwrap();
    let (shape, v) = read_f32(&res["r"]).unwrap();
    assert_eq!(shape, vec![3, 864]);
    assert!(v.iter().all(|x| x.is_finite() && (0.0..=6.0).contains(x)));
}

#[test]
fn bilinear_upsample_matches_rust_interpolation() {
    let mut g = Graph::new();
    let x = g
        .input("x", DType::F32, &[None, Some(1), Some(4), Some(3)])
        .unwrap();
    let y = g.upsample_bilinear(x, 8, 6).unwrap();
    g.output("y", y);
    let bytes = g.to_onnx().unwrap().to_bytes();
    nn_util::onnx_check(&bytes);
    let xv = nn_util::rand_vec(3, 12);
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let t = tensor_f32(&[1, 1, 4, 3], xv.clone()).unwrap();
    let (_, v) = read_f32(&m.run(vec![("x".into(), &t)]).unwrap()["y"]).unwrap();
    // Reference: separable half-pixel interpolation written out directly.
    let (ah, aw) = (bilinear_matrix(4, 8), bilinear_matrix(3, 6));
    for i in 0..8 {
        for j in 0..6 {
            let mut s = 0.0;
            for a in 0..4 {
                for b in 0..3 {
                    s += ah[i * 4 + a] * xv[a * 3 + b] * aw[j * 3 + b];
                }
            }
            assert!((v[i * 6 + j] - s).abs() < 1e-5);
        }
    }
    // Rows of an interpolation matrix sum to one; x2 with half-pixel centres puts 0.75/0.25.
    let m2 = bilinear_matrix(4, 8);
    // Output row 1 samples source 0.25: weights 0.75 and 0.25.
    assert!((m2[4] - 0.75).abs() < 1e-6 && (m2[5] - 0.25).abs() < 1e-6);
    assert!(m2
        .chunks(4)
        .all(|r| (r.iter().sum::<f32>() - 1.0).abs() < 1e-6));
}

#[test]
fn gather_nd_and_huber_loss_match_rust() {
    let mut g = Graph::new();
    let q = g.input("q", DType::F32, &[None, Some(3), Some(4)]).unwrap();
    let a = g.input("a", DType::I64, &[None, Some(2)]).unwrap();
    let tg = g.input("target", DType::F32, &[None]).unwrap();
    let qa = g.gather_nd(q, a).unwrap();
    let l = g.huber_loss(qa, tg, 1.0).unwrap();
    g.output("qa", qa);
    g.output("loss", l);
    let bytes = g.to_onnx().unwrap().to_bytes();
    nn_util::onnx_check(&bytes);
    let qv: Vec<f32> = (0..24).map(|i| i as f32 * 0.25).collect();
    let av = vec![0i64, 1, 2, 3];
    let tv = vec![0.5f32, 0.0];
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let (qt, at, tt) = (
        tensor_f32(&[2, 3, 4], qv.clone()).unwrap(),
        tensor_i64(&[2, 2], av).unwrap(),
        tensor_f32(&[2], tv).unwrap(),
    );
    let res = m
        .run(vec![
            ("q".into(), &qt),
            ("a".into(), &at),
            ("target".into(), &tt),
        ])
        .unwrap();
    let (_, qa) = read_f32(&res["qa"]).unwrap();
    assert_eq!(qa, vec![qv[1], qv[12 + 2 * 4 + 3]]);
    let huber = |d: f32| {
        if d.abs() <= 1.0 {
            0.5 * d * d
        } else {
            d.abs() - 0.5
        }
    };
    let want = (huber(qa[0] - 0.5) + huber(qa[1])) / 2.0;
    let (_, l) = read_f32(&res["loss"]).unwrap();
    assert!((l[0] - want).abs() < 1e-6, "{} vs {want}", l[0]);
}

#[test]
fn builder_rejects_shape_errors_with_names() {
    let mut g = Graph::new();
    let x = g
        .input("x", DType::F32, &[None, Some(3), Some(8), Some(8)])
        .unwrap();
    let w = g.param("w", pv(&[4, 2, 3, 3], 1)).unwrap();
    let e = g
        .conv(x, w, None, 1, Padding::Symmetric, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Conv") && e.contains("w"), "{e}");
    let y = g
        .input("y", DType::F32, &[None, Some(2), Some(8), Some(8)])
        .unwrap();
    let e = g.add(x, y).unwrap_err().to_string();
    assert!(e.contains("differ"), "{e}");
    assert!(g
        .input("x", DType::F32, &[None])
        .unwrap_err()
        .to_string()
        .contains("twice"));
}

#[test]
fn runtime_reports_a_wrong_library_path_clearly() {
    // Run in a child process: ONNX Runtime loads once per process.
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new(exe)
        .args(["--exact", "child_wrong_library", "--nocapture", "--ignored"])
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{s}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(s.contains("CHILD-OK"), "{s}");
}

#[test]
#[ignore = "run by runtime_reports_a_wrong_library_path_clearly in a child process"]
fn child_wrong_library() {
    let e = Model::load(&[], &SessionOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/libonnxruntime.so")
            && e.contains("scripts/setup.sh")
            && e.contains("ORT_DYLIB_PATH"),
        "{e}"
    );
    // A file that is not a shared library.
    let e2 = rmi::nn::runtime::load_library(std::path::Path::new("/etc/hostname"))
        .unwrap_err()
        .to_string();
    assert!(
        e2.contains("cannot be used") && e2.contains("scripts/setup.sh"),
        "{e2}"
    );
    println!("CHILD-OK");
}
