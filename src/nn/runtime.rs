//! ONNX Runtime provisioning: finding and loading the C library once per process, and sessions.
//!
//! The library is looked up, in order, at `$ORT_DYLIB_PATH`, `$RMI_CACHE/onnxruntime/libonnxruntime.so`
//! and `~/.cache/rmi/onnxruntime/libonnxruntime.so` (where `scripts/setup.sh` puts 1.24.3 from the
//! PyPI wheel). `ort` checks the version: a library older than the API level rmi is built for
//! (1.24) is refused with a clear error.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::session::builder::{GraphOptimizationLevel, SessionBuilder};
use ort::session::Session;
use ort::value::DynValue;

use super::nchwc::{Kernels, DOMAIN};
use super::onnx::{GraphProto, ModelProto, NodeProto, ValueInfoProto};
use super::{ort_err, Error};
use crate::nn::Result;

/// The ONNX Runtime library's file name.
pub const LIBRARY_NAME: &str = "libonnxruntime.so";

/// The places searched for the library, in order (only those whose variables are set).
pub fn candidate_paths() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        out.push(PathBuf::from(p));
    }
    if let Some(c) = std::env::var_os("RMI_CACHE").filter(|p| !p.is_empty()) {
        out.push(Path::new(&c).join("onnxruntime").join(LIBRARY_NAME));
    }
    if let Some(h) = std::env::var_os("HOME").filter(|p| !p.is_empty()) {
        out.push(
            Path::new(&h)
                .join(".cache/rmi/onnxruntime")
                .join(LIBRARY_NAME),
        );
    }
    out
}

/// The library to load: `$ORT_DYLIB_PATH` if set (even when it does not exist, so that a wrong
/// override is reported rather than silently replaced), else the first cache path that exists.
pub fn locate_library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        if !p.exists() {
            return Err(Error::RuntimeLoad {
                path: p,
                reason: "ORT_DYLIB_PATH names a file that does not exist".into(),
            });
        }
        return Ok(p);
    }
    let cands = candidate_paths();
    cands.iter().find(|p| p.exists()).cloned().ok_or_else(|| {
        let searched = if cands.is_empty() {
            "ORT_DYLIB_PATH, RMI_CACHE and HOME are all unset".to_string()
        } else {
            cands
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        Error::RuntimeMissing { searched }
    })
}

/// Loads the library at `path` and checks its version, without creating an environment.
///
/// Only the first successful load in a process counts (ONNX Runtime is process-global).
pub fn load_library(path: &Path) -> Result<()> {
    ort::init_from(path).map_err(|e| Error::RuntimeLoad {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    Ok(())
}

static ENV: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();

/// The process-wide ONNX Runtime environment, loading the library on first use.
pub fn environment() -> Result<&'static ort::environment::Environment> {
    let r = ENV.get_or_init(|| {
        let path = locate_library().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| {
            Error::RuntimeLoad {
                path: path.clone(),
                reason: e.to_string(),
            }
            .to_string()
        })?;
        builder.with_name("rmi").build().map_err(|e| {
            Error::RuntimeLoad {
                path: path.clone(),
                reason: e.to_string(),
            }
            .to_string()
        })
    });
    match r {
        Ok(env) => Ok(env),
        // The first failure is cached; re-derive a typed error carrying its message.
        Err(msg) => Err(Error::RuntimeLoad {
            path: locate_library().unwrap_or_else(|_| PathBuf::from(LIBRARY_NAME)),
            reason: msg.clone(),
        }),
    }
}

/// Session options for [`Model::load`].
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// Intra-op threads (0 = ONNX Runtime's default, one per core).
    pub threads: usize,
    /// Run ONNX Runtime's graph optimizations (constant folding, Conv+BN fusion...).
    pub optimize: bool,
    /// Kernels training graphs are lowered to (`None`: as `RMI_KERNELS` says, by default
    /// the fastest available, see [`super::nchwc::Kernels::from_env`]).
    pub kernels: Option<super::nchwc::Kernels>,
}

impl Default for SessionOptions {
    fn default() -> Self {
        SessionOptions {
            threads: 0,
            optimize: true,
            kernels: None,
        }
    }
}

/// A loaded ONNX model: a session plus the names of its inputs and outputs.
pub struct Model {
    session: Session,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish()
    }
}

/// A session builder with `opts` applied and rmi's fused kernels ([`super::fused`])
/// registered: what [`Model::load`] commits (tools that need more options, such as
/// ONNX Runtime's profiler, start from it and [`commit`] it).
pub fn session_builder(opts: &SessionOptions) -> Result<SessionBuilder> {
    let env = environment()?;
    let mut b = Session::builder(env).map_err(ort_err("creating a session builder"))?;
    if opts.threads > 0 {
        b = b
            .with_intra_threads(opts.threads)
            .map_err(ort_err("setting threads"))?;
    }
    let level = if opts.optimize {
        GraphOptimizationLevel::All
    } else {
        GraphOptimizationLevel::Disable
    };
    let kernels = super::fused::domain().map_err(ort_err("creating rmi's fused kernels"))?;
    b.with_optimization_level(level)
        .map_err(ort_err("setting the optimization level"))?
        .with_operators(kernels)
        .map_err(ort_err("registering rmi's fused kernels"))
}

/// Commits a builder from [`session_builder`] to a session of an encoded model. Sessions are
/// created one at a time: ONNX Runtime registers a session's custom-op domain in a
/// process-wide table without a lock, and two sessions created at once then fail with "the
/// domain is already exist".
pub fn commit(mut b: SessionBuilder, bytes: &[u8]) -> Result<Session> {
    static CREATING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = CREATING.lock().unwrap_or_else(|p| p.into_inner());
    b.commit_from_memory(bytes)
        .map_err(ort_err("loading an ONNX model"))
}

impl Model {
    /// Creates a session from an encoded ONNX model.
    pub fn load(bytes: &[u8], opts: &SessionOptions) -> Result<Self> {
        let session = commit(session_builder(opts)?, bytes)?;
        let inputs = session
            .inputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        let outputs = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        Ok(Model {
            session,
            inputs,
            outputs,
        })
    }

    /// Names of the model's inputs, in order.
    pub fn input_names(&self) -> &[String] {
        &self.inputs
    }

    /// Names of the model's outputs, in order.
    pub fn output_names(&self) -> &[String] {
        &self.outputs
    }

    /// Runs the model on named inputs and returns all outputs by name (owned values that
    /// outlive this call, so they can be fed back in without copying).
    pub fn run(&mut self, inputs: Vec<(String, &DynValue)>) -> Result<HashMap<String, DynValue>> {
        for (n, _) in &inputs {
            if !self.inputs.contains(n) {
                return Err(Error::UnknownName {
                    what: "input".into(),
                    name: n.clone(),
                    known: self.inputs.join(", "),
                });
            }
        }
        let ins: Vec<(
            std::borrow::Cow<'_, str>,
            ort::session::SessionInputValue<'_>,
        )> = inputs
            .into_iter()
            .map(|(n, v)| {
                (
                    std::borrow::Cow::Owned(n),
                    ort::session::SessionInputValue::from(v),
                )
            })
            .collect();
        let mut out = self.session.run(ins).map_err(ort_err("running a model"))?;
        let mut map = HashMap::new();
        for name in &self.outputs {
            if let Some(v) = out.remove(name.as_str()) {
                map.insert(name.clone(), v);
            }
        }
        Ok(map)
    }
}

/// A float32 ORT tensor from a shape and data.
pub fn tensor_f32(shape: &[usize], data: Vec<f32>) -> Result<DynValue> {
    // Creating a value calls into the library: load it (from rmi's search path) first, or
    // `ort` would try the bare name and panic when it is not on the loader path.
    environment()?;
    let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Ok(ort::value::Tensor::from_array((shape, data))
        .map_err(ort_err("creating a float tensor"))?
        .into_dyn())
}

/// A float64 ORT tensor from a shape and data.
pub fn tensor_f64(shape: &[usize], data: Vec<f64>) -> Result<DynValue> {
    environment()?; // see `tensor_f32`
    let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Ok(ort::value::Tensor::from_array((shape, data))
        .map_err(ort_err("creating a double tensor"))?
        .into_dyn())
}

/// An int64 ORT tensor from a shape and data.
pub fn tensor_i64(shape: &[usize], data: Vec<i64>) -> Result<DynValue> {
    environment()?; // see `tensor_f32`
    let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Ok(ort::value::Tensor::from_array((shape, data))
        .map_err(ort_err("creating an int64 tensor"))?
        .into_dyn())
}

/// Shape and float32 data of an ORT tensor (copied).
pub fn read_f32(v: &DynValue) -> Result<(Vec<usize>, Vec<f32>)> {
    let (shape, data) = v
        .try_extract_tensor::<f32>()
        .map_err(ort_err("reading a float tensor"))?;
    Ok((shape.iter().map(|&d| d as usize).collect(), data.to_vec()))
}

/// Shape and float64 data of an ORT tensor (copied).
pub fn read_f64(v: &DynValue) -> Result<(Vec<usize>, Vec<f64>)> {
    let (shape, data) = v
        .try_extract_tensor::<f64>()
        .map_err(ort_err("reading a double tensor"))?;
    Ok((shape.iter().map(|&d| d as usize).collect(), data.to_vec()))
}

/// A u8 ORT tensor from a shape and data.
pub fn tensor_u8(shape: &[usize], data: Vec<u8>) -> Result<DynValue> {
    environment()?; // see `tensor_f32`
    let shape: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Ok(ort::value::Tensor::from_array((shape, data))
        .map_err(ort_err("creating a u8 tensor"))?
        .into_dyn())
}

// --- Which kernels this process's ONNX Runtime has: found by running a session -------------

static BLOCK: OnceLock<Option<i64>> = OnceLock::new();

/// The NCHWc block size of this process's ONNX Runtime (8 with AVX2, 16 with AVX-512), or
/// `None` when its CPU provider has no NCHWc kernels (or a block size rmi's fused kernels
/// are not compiled for, [`super::fused::BLOCKS`]). Measured, not guessed: a `ReorderInput`
/// of a 4-channel tensor pads the channels to one block.
pub fn block_size() -> Option<i64> {
    *BLOCK.get_or_init(|| probe().ok().flatten())
}

fn probe() -> Result<Option<i64>> {
    let node = NodeProto {
        input: vec!["x".into()],
        output: vec!["y".into()],
        name: "probe".into(),
        op_type: "ReorderInput".into(),
        domain: DOMAIN.into(),
        ..Default::default()
    };
    let mut model = ModelProto::new(GraphProto {
        node: vec![node],
        name: "nchwc_probe".into(),
        input: vec![ValueInfoProto::tensor(
            "x",
            super::onnx::data_type::FLOAT,
            &[Ok(1), Ok(4), Ok(1), Ok(1)],
        )],
        output: vec![ValueInfoProto::tensor(
            "y",
            super::onnx::data_type::FLOAT,
            &[Ok(1), Err("C".into()), Ok(1), Ok(1)],
        )],
        ..Default::default()
    });
    super::nchwc::add_domain(&mut model);
    let mut m = Model::load(&model.to_bytes(), &SessionOptions::default())?;
    let x = tensor_f32(&[1, 4, 1, 1], vec![1.0, 2.0, 3.0, 4.0])?;
    let out = m.run(vec![("x".into(), &x)])?;
    let (shape, data) = read_f32(&out["y"])?;
    let b = shape.get(1).copied().unwrap_or(0);
    // The layout must be the documented one: the 4 channels first, then zeros.
    let ok = b >= 4 && data.len() == b && data[..4] == [1.0, 2.0, 3.0, 4.0];
    Ok(Some(b as i64).filter(|b| ok && super::fused::BLOCKS.contains(b)))
}

impl Kernels {
    /// The fastest kernels this process's ONNX Runtime offers: blocked when [`block_size`]
    /// finds them, else portable.
    pub fn auto() -> Kernels {
        match block_size() {
            Some(b) => Kernels::Blocked(b),
            None => Kernels::Portable,
        }
    }

    /// The kernels `RMI_KERNELS` asks for: unset, empty or `auto` = [`Kernels::auto`],
    /// `portable` = standard ops, `nchwc` = the NCHWc kernels (an error where they are
    /// missing).
    pub fn from_env() -> Result<Kernels> {
        let v = std::env::var("RMI_KERNELS").unwrap_or_default();
        match v.as_str() {
            "" | "auto" => Ok(Kernels::auto()),
            "portable" => Ok(Kernels::Portable),
            "nchwc" => block_size().map(Kernels::Blocked).ok_or_else(|| {
                super::graph_err(
                    "RMI_KERNELS=nchwc",
                    "this ONNX Runtime has no NCHWc CPU kernels (its ReorderInput probe failed); \
                     unset RMI_KERNELS or set it to portable",
                )
            }),
            other => Err(super::graph_err(
                "RMI_KERNELS",
                format!("unknown value {other:?}: use auto, portable or nchwc"),
            )),
        }
    }
}
