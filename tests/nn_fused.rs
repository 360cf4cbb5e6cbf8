//! rmi's fused kernels (`ai.rmi` domain) against their definitions, with the edge values the
//! standard-op rules handle (masks at exactly 0 and 6, NaN gradients, padded channels), and
//! bad attributes refused by name.

use rmi::nn::fused::DOMAIN;
use rmi::nn::onnx::{
    data_type, AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    ValueInfoProto,
};
use rmi::nn::runtime::{read_f32, tensor_f32, Model, SessionOptions};

fn model(op: &str, inputs: &[(&str, &[i64])], attrs: Vec<AttributeProto>) -> Vec<u8> {
    let dims = |d: &[i64]| d.iter().map(|&v| Ok(v)).collect::<Vec<_>>();
    let mut m = ModelProto::new(GraphProto {
        node: vec![NodeProto {
            input: inputs.iter().map(|(n, _)| n.to_string()).collect(),
            output: vec!["out".into()],
            name: "k".into(),
            op_type: op.into(),
            domain: DOMAIN.into(),
            attribute: attrs,
            ..Default::default()
        }],
        name: "fused".into(),
        input: inputs
            .iter()
            .map(|(n, d)| ValueInfoProto::tensor(n, data_type::FLOAT, &dims(d)))
            .collect(),
        output: vec![ValueInfoProto::tensor(
            "out",
            data_type::FLOAT,
            &[Err("s".to_string())],
        )],
        ..Default::default()
    });
    m.opset_import.push(OperatorSetIdProto {
        domain: DOMAIN.into(),
        version: 1,
    });
    m.to_bytes()
}

fn relu_grad(max: Option<f32>, dy: Vec<f32>, y: Vec<f32>) -> Vec<f32> {
    let n = dy.len() as i64;
    let attrs = max
        .map(|m| vec![AttributeProto::float("max", m)])
        .unwrap_or_default();
    let mut m = Model::load(
        &model("ReluGrad", &[("dy", &[n]), ("y", &[n])], attrs),
        &SessionOptions::default(),
    )
    .unwrap();
    let (dy, y) = (
        tensor_f32(&[n as usize], dy).unwrap(),
        tensor_f32(&[n as usize], y).unwrap(),
    );
    let out = m.run(vec![("dy".into(), &dy), ("y".into(), &y)]).unwrap();
    read_f32(&out["out"]).unwrap().1
}

#[test]
fn relu_grad_masks_exactly_where_the_activation_is_flat() {
    let y = vec![-1.0, 0.0, 1e-30, 3.0, 6.0 - 4.8e-7, 6.0, 7.0, f32::NAN];
    let dy = vec![2.0; y.len()];
    assert_eq!(
        relu_grad(None, dy.clone(), y.clone()),
        [0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 0.0]
    );
    assert_eq!(
        relu_grad(Some(6.0), dy, y),
        [0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0]
    );
    // The mask multiplies, so a NaN gradient survives even where it is masked (as dy * 0).
    let out = relu_grad(Some(6.0), vec![f32::NAN, f32::NAN], vec![-1.0, 1.0]);
    assert!(out.iter().all(|v| v.is_nan()), "{out:?}");
}

#[test]
fn relu_grad_covers_tensors_of_many_parallel_chunks() {
    // Over 2^15 elements per chunk, with a ragged last chunk.
    let n = (1 << 17) + 123;
    let y: Vec<f32> = (0..n).map(|i| (i % 17) as f32 * 0.5 - 1.0).collect();
    let dy: Vec<f32> = (0..n).map(|i| i as f32).collect();
    let out = relu_grad(Some(6.0), dy.clone(), y.clone());
    let want: Vec<f32> = dy
        .iter()
        .zip(&y)
        .map(|(&g, &v)| if v > 0.0 && v < 6.0 { g } else { 0.0 })
        .collect();
    assert_eq!(out, want);
}

#[test]
fn channel_sum_adds_each_logical_channel_of_a_blocked_tensor() {
    // (N, Cp, H, W) = (3, 16, 5, 7) in blocks of 8, 13 logical channels (3 padded ones hold
    // values here, which must not leak into the sums).
    let (n, b, cp, h, w, c) = (3usize, 8usize, 16usize, 5usize, 7usize, 13usize);
    let x: Vec<f32> = (0..n * cp * h * w)
        .map(|i| ((i * 37) % 101) as f32 * 0.25 - 10.0)
        .collect();
    let mut want = vec![0f64; c];
    for ni in 0..n {
        for cb in 0..cp / b {
            for p in 0..h * w {
                for l in 0..b {
                    let ch = cb * b + l;
                    if ch < c {
                        want[ch] += x[((ni * (cp / b) + cb) * h * w + p) * b + l] as f64;
                    }
                }
            }
        }
    }
    let dims = [n as i64, cp as i64, h as i64, w as i64];
    let attrs = vec![
        AttributeProto::int("block", b as i64),
        AttributeProto::int("channels", c as i64),
    ];
    let mut m = Model::load(
        &model("ChannelSum", &[("x", &dims)], attrs),
        &SessionOptions::default(),
    )
    .unwrap();
    let xt = tensor_f32(&[n, cp, h, w], x).unwrap();
    let out = m.run(vec![("x".into(), &xt)]).unwrap();
    let (shape, got) = read_f32(&out["out"]).unwrap();
    assert_eq!(shape, [c]);
    for (g, w) in got.iter().zip(&want) {
        assert!((*g as f64 - w).abs() < 1e-3, "{got:?} vs {want:?}");
    }
}

#[test]
fn bad_attributes_and_shapes_are_refused_by_name() {
    let dims = [1i64, 16, 2, 2];
    let no_block = model(
        "ChannelSum",
        &[("x", &dims)],
        vec![AttributeProto::int("channels", 4)],
    );
    let e = Model::load(&no_block, &SessionOptions::default()).unwrap_err();
    assert!(e.to_string().contains("attribute block"), "{e}");
    // 16 channels are not whole blocks of 3.
    let bad = model(
        "ChannelSum",
        &[("x", &dims)],
        vec![
            AttributeProto::int("block", 3),
            AttributeProto::int("channels", 4),
        ],
    );
    let mut m = Model::load(&bad, &SessionOptions::default()).unwrap();
    let x = tensor_f32(&[1, 16, 2, 2], vec![0.0; 64]).unwrap();
    let e = m.run(vec![("x".into(), &x)]).unwrap_err();
    assert!(e.to_string().contains("ChannelSum"), "{e}");
    // dy and y of different shapes.
    let mut m = Model::load(
        &model("ReluGrad", &[("dy", &[4]), ("y", &[5])], vec![]),
        &SessionOptions::default(),
    )
    .unwrap();
    let (dy, y) = (
        tensor_f32(&[4], vec![1.0; 4]).unwrap(),
        tensor_f32(&[5], vec![1.0; 5]).unwrap(),
    );
    let e = m
        .run(vec![("dy".into(), &dy), ("y".into(), &y)])
        .unwrap_err();
    assert!(e.to_string().contains("ReluGrad"), "{e}");
}

#[test]
fn depthwise_input_gradient_refuses_inconsistent_sizes_by_name() {
    // A 3x3 stride-2 conv of a 10x10 input gives 5x5, not the 4x4 dy fed here.
    let attrs = |size: i64| {
        vec![
            AttributeProto::ints("kernel_shape", &[3, 3]),
            AttributeProto::ints("strides", &[2, 2]),
            AttributeProto::ints("pads", &[0, 0, 1, 1]),
            AttributeProto::int("block", 8),
            AttributeProto::int("channels", 5),
            AttributeProto::ints("size", &[size, size]),
        ]
    };
    let bytes = model(
        "DepthwiseGradX",
        &[("dy", &[1, 8, 4, 4]), ("w", &[5, 1, 3, 3])],
        attrs(10),
    );
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let dy = tensor_f32(&[1, 8, 4, 4], vec![1.0; 128]).unwrap();
    let w = tensor_f32(&[5, 1, 3, 3], vec![1.0; 45]).unwrap();
    let e = m
        .run(vec![("dy".into(), &dy), ("w".into(), &w)])
        .unwrap_err();
    assert!(e.to_string().contains("DepthwiseGradX: dy is 4x4"), "{e}");
    // With the size that gives 4x4 it runs; a weight of the wrong shape is named.
    let bytes = model(
        "DepthwiseGradX",
        &[("dy", &[1, 8, 4, 4]), ("w", &[4, 1, 3, 3])],
        attrs(8),
    );
    let mut m = Model::load(&bytes, &SessionOptions::default()).unwrap();
    let w4 = tensor_f32(&[4, 1, 3, 3], vec![1.0; 36]).unwrap();
    let e = m
        .run(vec![("dy".into(), &dy), ("w".into(), &w4)])
        .unwrap_err();
    assert!(e.to_string().contains("w has shape"), "{e}");
    // A block size the kernel is not compiled for is refused when the session is made.
    let mut bad = attrs(8);
    bad[3] = AttributeProto::int("block", 4);
    let bytes = model(
        "DepthwiseGradX",
        &[("dy", &[1, 8, 4, 4]), ("w", &[5, 1, 3, 3])],
        bad,
    );
    let e = Model::load(&bytes, &SessionOptions::default()).unwrap_err();
    assert!(e.to_string().contains("block 4"), "{e}");
}

#[test]
fn depthwise_input_gradient_matches_its_definition() {
    // dx[c, iy, ix] = sum over taps with iy = 2 oy + ky - pt, ix = 2 ox + kx - pl of
    // dy[c, oy, ox] w[c, ky, kx]; 5 logical channels in one block of 8, 5x5 kernel, pads
    // (1, 1, 2, 2) on a 8x8 input (TF-same), then masked by a ReLU6 output y.
    let (b, c, k, s, h) = (8usize, 5usize, 5usize, 2usize, 8usize);
    let (pt, pl) = (1usize, 1usize);
    let ho = 4;
    let dyv: Vec<f32> = (0..b * ho * ho)
        .map(|i| ((i * 7) % 11) as f32 - 5.0)
        .collect();
    let wv: Vec<f32> = (0..c * k * k)
        .map(|i| ((i * 5) % 9) as f32 * 0.25 - 1.0)
        .collect();
    let yv: Vec<f32> = (0..b * h * h).map(|i| ((i * 3) % 8) as f32).collect();
    let mut want = vec![0f32; b * h * h];
    for ch in 0..c {
        for oy in 0..ho {
            for ox in 0..ho {
                for ky in 0..k {
                    for kx in 0..k {
                        let (iy, ix) = (
                            (s * oy + ky) as i64 - pt as i64,
                            (s * ox + kx) as i64 - pl as i64,
                        );
                        if iy < 0 || ix < 0 || iy >= h as i64 || ix >= h as i64 {
                            continue;
                        }
                        let (iy, ix) = (iy as usize, ix as usize);
                        want[(iy * h + ix) * b + ch] +=
                            dyv[(oy * ho + ox) * b + ch] * wv[(ch * k + ky) * k + kx];
                    }
                }
            }
        }
    }
    for (o, y) in want.iter_mut().zip(&yv) {
        *o *= if *y > 0.0 && *y < 6.0 { 1.0 } else { 0.0 };
    }
    let mut sums = vec![0f32; c];
    for (i, v) in want.iter().enumerate() {
        if i % b < c {
            sums[i % b] += v;
        }
    }
    let attrs = vec![
        AttributeProto::ints("kernel_shape", &[k as i64, k as i64]),
        AttributeProto::ints("strides", &[s as i64, s as i64]),
        AttributeProto::ints("pads", &[1, 1, 2, 2]),
        AttributeProto::int("block", b as i64),
        AttributeProto::int("channels", c as i64),
        AttributeProto::ints("size", &[h as i64, h as i64]),
        AttributeProto::float("max", 6.0),
    ];
    let mut proto = ModelProto::from_bytes(&model(
        "DepthwiseGradX",
        &[
            ("dy", &[1, 8, 4, 4]),
            ("w", &[5, 1, 5, 5]),
            ("y", &[1, 8, 8, 8]),
        ],
        attrs,
    ))
    .unwrap();
    let g = proto.graph.as_mut().unwrap();
    g.output[0] = ValueInfoProto::tensor("out", data_type::FLOAT, &[Ok(1), Ok(8), Ok(8), Ok(8)]);
    g.node[0].output.push("sums".into());
    g.output.push(ValueInfoProto::tensor(
        "sums",
        data_type::FLOAT,
        &[Ok(c as i64)],
    ));
    let mut m = Model::load(&proto.to_bytes(), &SessionOptions::default()).unwrap();
    let (dy, w, y) = (
        tensor_f32(&[1, 8, 4, 4], dyv).unwrap(),
        tensor_f32(&[5, 1, 5, 5], wv).unwrap(),
        tensor_f32(&[1, 8, 8, 8], yv).unwrap(),
    );
    let out = m
        .run(vec![("dy".into(), &dy), ("w".into(), &w), ("y".into(), &y)])
        .unwrap();
    let (shape, got) = read_f32(&out["out"]).unwrap();
    assert_eq!(shape, [1, 8, 8, 8]);
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!((g - w).abs() < 1e-4, "dx[{i}] = {g}, want {w}");
    }
    let (_, s) = read_f32(&out["sums"]).unwrap();
    for (g, w) in s.iter().zip(&sums) {
        assert!((g - w).abs() < 1e-3, "sums {s:?} vs {sums:?}");
    }
}
