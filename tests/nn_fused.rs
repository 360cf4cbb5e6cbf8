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
