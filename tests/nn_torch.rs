//! PyTorch checkpoint reading without torch: the legacy-format EfficientNet-Lite0 file and
//! zip-format checkpoints (written here by Python's pickle in torch's layout), strided tensors
//! made contiguous, and clear errors for broken files.

mod nn_util;

use std::process::Command;

use rmi::nn::backbone::BackboneKind;
use rmi::nn::torch::StateDict;

#[test]
fn legacy_lite0_checkpoint_reads_all_tensors_contiguously() {
    let path = BackboneKind::EfficientNetLite0.default_weights().unwrap();
    let sd = StateDict::load(&path).unwrap();
    assert_eq!(
        sd.tensors.len(),
        296,
        "the state dict lists 296 tensors (num_batches_tracked included)"
    );
    let n: usize = sd
        .tensors
        .iter()
        .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
        .map(|(_, v)| v.data.len())
        .sum();
    assert!((4_600_000..4_700_000).contains(&n), "{n} values");
    let stem = sd.get("_conv_stem.weight").unwrap();
    assert_eq!(stem.shape, vec![32, 3, 3, 3]);
    assert!(sd
        .get("_fc.bias")
        .unwrap()
        .data
        .iter()
        .all(|v| v.is_finite()));
}

/// Writes a zip-format checkpoint the way torch.save does (data.pkl with persistent storage
/// ids, one file per storage), without torch: fake `torch` modules make pickle emit torch's
/// globals. Tensor "t" is a transposed (strided) view of a 2x3 storage at offset 1.
fn write_zip_checkpoint(path: &std::path::Path) {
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
sd["t"] = T(s0, 1, (3, 2), (1, 3))          # transpose of the 2x3 block starting at element 1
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
    let out = Command::new(nn_util::python())
        .arg("-c")
        .arg(script)
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn zip_checkpoint_with_strided_tensor_reads_contiguously() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ck.pth");
    write_zip_checkpoint(&p);
    let sd = StateDict::load(&p).unwrap();
    let t = sd.get("t").unwrap();
    assert_eq!(t.shape, vec![3, 2]);
    // storage[1..7] viewed as 2x3 = [[1,2,3],[4,5,6]]; its transpose row-major is 1,4,2,5,3,6.
    assert_eq!(t.data, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    assert_eq!(sd.get("v").unwrap().data, vec![0.0, 1.0, 2.0, 3.0]);
    assert_eq!(sd.get("bn.num_batches_tracked").unwrap().data, vec![42.0]);
}

#[test]
fn broken_checkpoints_give_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("junk.pth");
    std::fs::write(&p, b"not a checkpoint at all").unwrap();
    let e = StateDict::load(&p).unwrap_err().to_string();
    assert!(e.contains("junk.pth"), "{e}");
    let real = std::fs::read(BackboneKind::EfficientNetLite0.default_weights().unwrap()).unwrap();
    let cut = dir.path().join("cut.pth");
    std::fs::write(&cut, &real[..real.len() / 2]).unwrap();
    let e = StateDict::load(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.pth") && e.contains("truncated"), "{e}");
}
