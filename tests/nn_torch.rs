//! PyTorch checkpoint reading without torch: the legacy-format EfficientNet-Lite0 file and
//! zip-format checkpoints (written here by Python's pickle in torch's layout), strided tensors
//! made contiguous, and clear errors for broken files.

mod nn_util;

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

#[test]
fn zip_checkpoint_with_strided_tensor_reads_contiguously() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ck.pth");
    nn_util::write_zip_checkpoint(&p, "(3, 2)", "(1, 3)");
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
