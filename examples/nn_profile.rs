//! Profiles one Q-network training step with ONNX Runtime's profiler and prints the time per
//! op type, per part of the step and per node (medians over 5 runs): `cargo run --release
//! --example nn_profile -- SIZE BATCH [forward]` (`forward`: the training-form forward pass
//! alone). The step is lowered as a Trainer lowers it (`RMI_KERNELS=portable` for the portable
//! graph); `RMI_PROFILE_SAVE=FILE` also writes the profiled model.
use std::collections::HashMap;

use rmi::nn::autodiff::Adam;
use rmi::nn::qnet::{QNetConfig, QNetwork};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .take(2)
        .map(|s| s.parse().expect("SIZE BATCH"))
        .collect();
    let (s, n) = (
        a.first().copied().unwrap_or(128),
        a.get(1).copied().unwrap_or(8),
    );
    let net = QNetwork::new(
        QNetConfig {
            height: s,
            width: s,
            batch: n,
            ..QNetConfig::default()
        },
        None,
    )?;
    let forward_only = std::env::args().nth(3).as_deref() == Some("forward");
    let kernels = rmi::nn::nchwc::Kernels::from_env()?;
    let proto = if forward_only {
        rmi::nn::nchwc::forward_model_with_param_inputs(net.graph(), net.trainable(), kernels)?
    } else {
        rmi::nn::nchwc::training_model(
            net.graph(),
            net.loss(),
            net.trainable(),
            Adam::default(),
            kernels,
        )?
    };
    let count = |op: &str| {
        proto
            .graph
            .as_ref()
            .map_or(0, |g| g.node.iter().filter(|n| n.op_type == op).count())
    };
    println!(
        "training model: {} Conv, {} BatchNormalization, {} ConvTranspose nodes",
        count("Conv"),
        count("BatchNormalization"),
        count("ConvTranspose")
    );
    if let Some(path) = std::env::var_os("RMI_PROFILE_SAVE") {
        std::fs::write(&path, proto.to_bytes())
            .map_err(|e| rmi::Error::io("saving the model", e))?;
    }
    let dir = tempfile::tempdir().map_err(|e| rmi::Error::io("tempdir", e))?;
    let prof = dir.path().join("prof");
    let sess = rmi::nn::runtime::session_builder(&Default::default())?
        .with_profiling(&prof)
        .unwrap();
    let mut sess = rmi::nn::runtime::commit(sess, &proto.to_bytes())?;
    // Feed zeros for params? Use real values: build inputs by name.
    let frames: Vec<ndarray::Array3<u8>> = (0..n)
        .map(|i| {
            ndarray::Array3::from_shape_fn((s, s, 3), |(y, x, c)| {
                ((y + x * 3 + c * 50 + i) % 256) as u8
            })
        })
        .collect();
    let views: Vec<_> = frames.iter().map(|f| f.view()).collect();
    let acts: Vec<(usize, usize)> = (0..n).map(|i| (i % s, (i * 7) % s)).collect();
    let batch = net.batch(&views, None, None, &acts, &vec![0.5; n])?;
    let mut vals: Vec<(String, ort::value::DynValue)> = batch;
    let g = net.graph();
    for &p in net.trainable() {
        let v = g.value(p).unwrap();
        let name = g.name(p).to_string();
        vals.push((
            name.clone(),
            rmi::nn::runtime::tensor_f32(&v.shape, v.data.clone())?,
        ));
        if forward_only {
            continue;
        }
        vals.push((
            format!("adam_m.{name}"),
            rmi::nn::runtime::tensor_f32(&v.shape, vec![0.0; v.data.len()])?,
        ));
        vals.push((
            format!("adam_v.{name}"),
            rmi::nn::runtime::tensor_f32(&v.shape, vec![0.0; v.data.len()])?,
        ));
    }
    if !forward_only {
        vals.push((
            "adam.step".into(),
            rmi::nn::runtime::tensor_f32(&[], vec![1.0])?,
        ));
        vals.push((
            "adam.lr".into(),
            rmi::nn::runtime::tensor_f32(&[], vec![1e-3])?,
        ));
    }
    for _ in 0..5 {
        let ins: Vec<(std::borrow::Cow<str>, ort::session::SessionInputValue)> = vals
            .iter()
            .map(|(k, v)| (std::borrow::Cow::from(k.as_str()), v.into()))
            .collect();
        sess.run(ins).unwrap();
    }
    let file = sess.end_profiling().unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    // Per node, the median over the runs (the first run of a session is much slower).
    let mut runs: HashMap<String, (String, Vec<f64>)> = HashMap::new();
    let mut shapes: HashMap<String, String> = HashMap::new();
    for e in v.as_array().unwrap() {
        if e["cat"] == "Node" && e["name"].as_str().unwrap_or("").ends_with("_kernel_time") {
            let op = e["args"]["op_name"].as_str().unwrap_or("?").to_string();
            let d = e["dur"].as_f64().unwrap_or(0.0) / 1000.0;
            shapes.insert(
                e["name"].as_str().unwrap().to_string(),
                format!(
                    "{} -> {}",
                    e["args"]["input_type_shape"], e["args"]["output_type_shape"]
                ),
            );
            runs.entry(e["name"].as_str().unwrap().to_string())
                .or_insert_with(|| (op, Vec::new()))
                .1
                .push(d);
        }
    }
    let mut by_op: HashMap<String, f64> = HashMap::new();
    let mut by_node: HashMap<String, f64> = HashMap::new();
    for (name, (op, mut ds)) in runs {
        ds.sort_by(f64::total_cmp);
        let d = ds[ds.len() / 2];
        *by_op.entry(op).or_default() += d;
        by_node.insert(name, d);
    }
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.total_cmp(&a.1));
    let total: f64 = ops.iter().map(|o| o.1).sum();
    println!("total {total:.1} ms per step");
    for (o, t) in ops.iter().take(15) {
        println!("{o:>20} {t:8.1} ms");
    }
    let mut by_tag: HashMap<String, f64> = HashMap::new();
    for (k, v) in &by_node {
        let tag = k.split('_').next().unwrap_or("");
        *by_tag
            .entry(if tag.is_empty() {
                "forward".into()
            } else {
                tag.to_string()
            })
            .or_default() += v;
    }
    let mut tags: Vec<_> = by_tag.into_iter().collect();
    tags.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (o, t) in &tags {
        println!("{o:>24} {t:8.1} ms");
    }
    let mut nodes: Vec<_> = by_node.into_iter().collect();
    nodes.sort_by(|a, b| b.1.total_cmp(&a.1));
    let top = std::env::var("RMI_PROFILE_TOP")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(15);
    for (o, t) in nodes.iter().take(top) {
        if top > 15 {
            println!(
                "{o:>50} {t:8.1} ms {}",
                shapes.get(o).map_or("", |s| s.as_str())
            );
        } else {
            println!("{o:>50} {t:8.1} ms");
        }
    }
    Ok(())
}
