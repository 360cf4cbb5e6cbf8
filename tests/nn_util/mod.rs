//! Helpers shared by the nn integration tests: the ONNX checker through $RMI_PYTHON, seeded data.
#![allow(dead_code)]

use std::io::Write;
use std::process::Command;

use rand::{Rng, SeedableRng};

/// The venv Python with onnx and scikit-image; the tests need it (run scripts/setup.sh).
pub fn python() -> String {
    match std::env::var("RMI_PYTHON") {
        Ok(p) if !p.is_empty() => p,
        _ => panic!("RMI_PYTHON is not set: run scripts/setup.sh and `source ~/.cache/rmi/env.sh`"),
    }
}

/// Runs `onnx.checker.check_model(model, full_check=True)` on encoded model bytes; panics with
/// the checker's message on failure.
pub fn onnx_check(bytes: &[u8]) {
    let mut f = tempfile::NamedTempFile::new().expect("temp file");
    f.write_all(bytes).expect("write model");
    let out = Command::new(python())
        .arg("-c")
        .arg("import onnx, sys; m = onnx.load(sys.argv[1]); onnx.checker.check_model(m, full_check=True); print('ok')")
        .arg(f.path())
        .output()
        .expect("running the ONNX checker through $RMI_PYTHON");
    assert!(
        out.status.success(),
        "onnx.checker rejected the model:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Seeded uniform values in [-1, 1).
pub fn rand_vec(seed: u64, n: usize) -> Vec<f32> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| r.random_range(-1.0f32..1.0)).collect()
}

/// Loss and gradients (by parameter name, in `net.trainable()` order) of the Q-network's
/// gradient model on `kernels`, fed `batch` and the parameters' current values.
pub fn q_loss_and_grads(
    net: &rmi::nn::qnet::QNetwork,
    proto: &rmi::nn::onnx::ModelProto,
    batch: &[(String, ort::value::DynValue)],
) -> (f32, Vec<(String, Vec<f32>)>) {
    use rmi::nn::autodiff::{grad_name, LOSS};
    use rmi::nn::runtime::{read_f32, tensor_f32, Model, SessionOptions};
    let g = net.graph();
    let mut m = Model::load(&proto.to_bytes(), &SessionOptions::default()).unwrap();
    let params: Vec<(String, ort::value::DynValue)> = net
        .trainable()
        .iter()
        .map(|&p| {
            let v = g.value(p).unwrap();
            (
                g.name(p).to_string(),
                tensor_f32(&v.shape, v.data.clone()).unwrap(),
            )
        })
        .collect();
    let mut ins: Vec<(String, &ort::value::DynValue)> =
        batch.iter().map(|(k, v)| (k.clone(), v)).collect();
    ins.extend(params.iter().map(|(k, v)| (k.clone(), v)));
    let out = m.run(ins).unwrap();
    let loss = read_f32(&out[LOSS]).unwrap().1[0];
    let grads = net
        .trainable()
        .iter()
        .map(|&p| {
            let n = g.name(p).to_string();
            let d = read_f32(&out[&grad_name(&n)]).unwrap().1;
            (n, d)
        })
        .collect();
    (loss, grads)
}

/// Writes a zip-format checkpoint the way torch.save does (data.pkl with persistent storage
/// ids, one file per storage), without torch: fake `torch` modules make pickle emit torch's
/// globals. Tensor "t" has `size` and `stride` (Python tuples) over a storage of 7 floats,
/// from offset 1 (`(3, 2)`, `(1, 3)`: the transpose of a 2x3 block).
pub fn write_zip_checkpoint(path: &std::path::Path, size: &str, stride: &str) {
    let script = r#"
import sys, types, pickle, zipfile, struct, collections
torch = types.ModuleType("torch"); utils = types.ModuleType("torch._utils")
sys.modules["torch"] = torch; sys.modules["torch._utils"] = utils
class FloatStorage: pass
class LongStorage: pass
FloatStorage.__module__ = "torch"; LongStorage.__module__ = "torch"
torch.FloatStorage = FloatStorage; torch.LongStorage = LongStorage
def _rebuild_tensor_v2(*a): pass
_rebuild_tensor_v2.__module__ = "torch._utils"; utils._rebuild_tensor_v2 = _rebuild_tensor_v2
torch._utils = utils
class Storage:
    def __init__(s, key, cls, n): s.key, s.cls, s.n = key, cls, n
class T:
    def __init__(s, st, off, size, stride): s.a = (st, off, size, stride, False, collections.OrderedDict())
    def __reduce__(s): return (_rebuild_tensor_v2, s.a)
class P(pickle.Pickler):
    def persistent_id(s, o):
        return ("storage", o.cls, o.key, "cpu", o.n) if isinstance(o, Storage) else None
s0 = Storage("0", FloatStorage, 7); s1 = Storage("1", LongStorage, 1)
sd = collections.OrderedDict()
sd["t"] = T(s0, 1, SIZE, STRIDE)          # (3, 2), (1, 3): the transpose of the 2x3 block at element 1
sd["v"] = T(s0, 0, (4,), (1,))
sd["bn.num_batches_tracked"] = T(s1, 0, (), ())
import io
buf = io.BytesIO(); P(buf, protocol=2).dump({"state_dict": sd}); 
with zipfile.ZipFile(sys.argv[1], "w") as z:
    z.writestr("archive/data.pkl", buf.getvalue())
    z.writestr("archive/data/0", struct.pack("<7f", 0, 1, 2, 3, 4, 5, 6))
    z.writestr("archive/data/1", struct.pack("<q", 42))
    z.writestr("archive/version", "3\n")
"#;
    let script = script.replace("SIZE", size).replace("STRIDE", stride);
    let out = std::process::Command::new(python())
        .arg("-c")
        .arg(&script)
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
