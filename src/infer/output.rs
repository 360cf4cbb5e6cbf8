//! The folder `rmi infer` writes: the loadable [`Inference`] with rm.txt (up to 52 propositions), rm.dot, rm.png, params.json and report.txt, published whole.
use std::path::Path;

use super::inference::front_file;
use super::{Inference, InferenceParams, InferenceResult};
use crate::atomic::write_file as write_atomic;
use crate::rm::DotOptions;

/// Writes everything `rmi infer --out DIR` writes: the [`Inference`] (inference.json,
/// rm.json, labeling.json, prototypes/) and rm.txt (when the machine has at most 52
/// propositions, the `reward_machines` format's limit), rm.dot, rm.png (when Graphviz is
/// installed), params.json (`requested`: the parameters as given, with `crop` set to the crop
/// the inference used, `inference.crop`) and
/// report.txt. The folder is written as `DIR.part` and renamed to `DIR` when complete, so
/// an interrupted run never leaves a half-written folder under `DIR`, and a `DIR` from an
/// earlier run stays whole until the new one replaces it.
pub fn write_inference_dir(
    out: &Path,
    result: &InferenceResult,
    inference: &Inference,
    requested: &InferenceParams,
) -> crate::infer::Result<()> {
    let name = out.file_name().ok_or_else(|| {
        crate::infer::Error::Output(format!("--out {} names no folder", out.display()))
    })?;
    let part = out.with_file_name(format!("{}.part", name.to_string_lossy()));
    if part.exists() {
        std::fs::remove_dir_all(&part).map_err(|e| {
            crate::io_error::IoError::new(format!("removing the unfinished {}", part.display()), e)
        })?;
    }
    write_folder(&part, result, inference, requested)?;
    Ok(crate::atomic::publish_dir(&part, out)?)
}

/// rm.png: the machine with each state's front prototype inside its node, drawn by Graphviz
/// `dot` in `out` (where the prototypes' relative paths resolve) from a DOT text that names
/// the pictures; rm.dot itself names none, so it draws anywhere. Where the pictured graph
/// cannot be drawn, rm.png is drawn from rm.dot; without Graphviz it is left out, with a
/// warning.
fn draw_picture(out: &Path, result: &InferenceResult) {
    let pictured = result.rm.to_dot_with_images(DotOptions::default(), |u| {
        let file = front_file(u.0);
        out.join(&file).is_file().then_some(file)
    });
    let dot = |input: Option<&str>| -> bool {
        use std::io::Write;
        let mut cmd = std::process::Command::new("dot");
        cmd.current_dir(out)
            .args(["-Tpng", "-o", "rm.png"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null());
        match input {
            Some(_) => cmd.stdin(std::process::Stdio::piped()),
            None => cmd.arg("rm.dot").stdin(std::process::Stdio::null()),
        };
        let Ok(mut child) = cmd.spawn() else {
            return false;
        };
        if let (Some(text), Some(mut stdin)) = (input, child.stdin.take()) {
            if stdin.write_all(text.as_bytes()).is_err() {
                let _ = child.kill();
                let _ = child.wait();
                return false;
            }
        }
        child.wait().is_ok_and(|s| s.success())
    };
    if !dot(Some(&pictured)) && !dot(None) {
        tracing::warn!("Graphviz `dot` is not available; rm.png was not drawn (rm.dot is written)");
    }
}

fn write_folder(
    out: &Path,
    result: &InferenceResult,
    inference: &Inference,
    requested: &InferenceParams,
) -> crate::infer::Result<()> {
    // rm.txt is an export for another project's format, which cannot name more than 52
    // propositions: a larger machine is still written whole, without it.
    let rm_text = match result.rm.to_reward_machines_text() {
        Ok(text) => Some(text),
        Err(e @ crate::rm::Error::TooManyPropositionsForText { .. }) => {
            tracing::warn!("rm.txt was not written: {e} (rm.json and rm.dot are)");
            None
        }
        Err(e) => return Err(e.into()),
    };
    inference.save(out)?;
    if let Some(text) = rm_text {
        write_atomic(&out.join("rm.txt"), text.as_bytes())?;
    }
    let dot_path = out.join("rm.dot");
    write_atomic(
        &dot_path,
        result.rm.to_dot(DotOptions::default()).as_bytes(),
    )?;
    draw_picture(out, result);
    let requested = InferenceParams {
        crop: inference.crop,
        ..requested.clone()
    };
    let params_json = serde_json::json!({ "requested": requested, "chosen": result.params });
    write_atomic(
        &out.join("params.json"),
        serde_json::to_string_pretty(&params_json)
            .expect("plain data")
            .as_bytes(),
    )?;
    Ok(write_atomic(
        &out.join("report.txt"),
        result.report().as_bytes(),
    )?)
}
