//! The `rmi_gym._rmi` Python extension (cargo feature `python`, built by maturin): the registered environments as a pyo3 class.
//!
//! The Python package `rmi_gym` (in `python/`) wraps [`PyEnv`] in a `gymnasium.Env`
//! and registers every preset of [`presets`] (and the configurable `rmi/PickPlace-v0`) with
//! gymnasium. This layer only moves data across
//! the boundary:
//!
//! - arrays leave Rust as numpy arrays (rust-numpy) that take over the buffers of the
//!   [`Observation`](crate::env::Observation)'s value (itself a copy of the renderer's
//!   buffers) without another copy, so nothing a caller holds ever aliases the simulator;
//! - `info` is the [`Info`](crate::env::Info) struct through serde, as plain dicts, lists
//!   and numbers;
//! - every [`crate::Error`] becomes a Python exception carrying its message: `OSError`
//!   for I/O, `ValueError` for bad input such as an action outside the action space,
//!   `rmi_gym.MujocoError` and `rmi_gym.UnstableSimulation` for the simulator,
//!   `rmi_gym.RmiError` (their base class) otherwise; and a panic inside the environment is caught here and raised as
//!   `RmiError` rather than unwinding into the interpreter.
//!
//! Threads: the environment (MuJoCo model and data, the renderer with its own GL
//! context) is `Send` but not `Sync`; the renderer makes its context current on the
//! calling thread before every frame. The class therefore keeps the environment in a
//! `Mutex` (which makes the class `Send + Sync`, as pyo3 requires of a `#[pyclass]`
//! that any Python thread may use) rather than being `unsendable` (which would raise on
//! access from any thread but the creator's). `reset` and `step` release the GIL
//! (`allow_threads`) and take the lock only after releasing it, so a second Python
//! thread waiting for the same environment never blocks the interpreter.
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use numpy::PyArrayMethods;
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use pyo3::IntoPyObjectExt;

use crate::agent::rm_source::{AgentLabeler, AgentRm};
use crate::agent::RmChoice;
use crate::env::{
    DType, Env, EnvConfig, Info, ObservationValue, PickPlaceEnv, RewardMachineEnv, Space,
    TimeLimit, Value, DEFAULT_GAMMA,
};
use crate::task::Task;

pyo3::create_exception!(
    _rmi,
    RmiError,
    PyRuntimeError,
    "An error of the rmi environment (simulation, rendering, task); the message says what and where."
);

pyo3::create_exception!(
    _rmi,
    MujocoError,
    RmiError,
    "MuJoCo or its renderer raised an error inside a call (the state is unusable until reset)."
);

pyo3::create_exception!(
    _rmi,
    UnstableSimulation,
    RmiError,
    "The simulation diverged (a MuJoCo physics warning); MuJoCo reset the state: restart the episode."
);

/// The environment `rmi_gym` builds: a task's pick-and-place environment under a reward
/// machine (the ground truth, labelled from poses, or an `rmi infer` folder, labelled from
/// the front camera by eq. 5), with potential-based shaping and no time limit of its own:
/// gymnasium's `TimeLimit` (the spec's `max_episode_steps`) truncates.
type PyInner = TimeLimit<RewardMachineEnv<PickPlaceEnv, AgentLabeler>>;

/// Builds [`PyInner`]: `task` a built-in name or a task file, `rm` `ground-truth` or a
/// folder written by `rmi infer` (from demonstrations of that task, at `image_size`).
/// The episode ends only on the machine's goal state, for the ground truth as for an
/// inferred machine: the simulator's pose-based success never ends it (one source of
/// termination).
fn make_env(
    task: &str,
    rm: &str,
    image_size: usize,
    start_radius: Option<f64>,
    perturb: Option<&str>,
) -> crate::Result<PyInner> {
    let task = Task::load(task)?;
    let perturbation = perturb
        .map(|p| {
            p.parse::<crate::env::Perturbation>()
                .map_err(|e| crate::Error::Usage(format!("perturb={p:?}: {e}")))
        })
        .transpose()?;
    let choice = RmChoice::parse(rm);
    if let RmChoice::Inferred(dir) = &choice {
        if !dir.is_dir() {
            return Err(crate::Error::Usage(format!(
                "rm={rm:?} is neither \"ground-truth\" nor a folder written by `rmi infer`"
            )));
        }
    }
    let cfg = EnvConfig {
        size: image_size,
        start_radius,
        end_on_success: false,
        perturbation,
        ..EnvConfig::default()
    };
    let mut inner = PickPlaceEnv::new(task.clone(), cfg)?;
    let agent_rm = AgentRm::load(&choice, &task, DEFAULT_GAMMA, inner.workcell_mut())?;
    Ok(TimeLimit::new(
        RewardMachineEnv::new(inner, agent_rm.rm, agent_rm.labeler),
        usize::MAX,
    )?)
}

/// The message of `e` with every cause after it.
fn message(e: &dyn std::error::Error) -> String {
    let mut msg = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
        source = s.source();
    }
    msg
}

/// Which Python exception an rmi error becomes (see [`to_py_err`]).
#[derive(Clone, Copy)]
enum PyKind {
    Io,
    Value,
    Unstable,
    Mujoco,
    Other,
}

fn sim_kind(e: &crate::sim::Error) -> PyKind {
    match e {
        crate::sim::Error::Unstable { .. } => PyKind::Unstable,
        _ => PyKind::Mujoco,
    }
}

fn robot_kind(e: &crate::robot::Error) -> PyKind {
    match e {
        crate::robot::Error::Sim(s) => sim_kind(s),
        _ => PyKind::Other,
    }
}

fn task_kind(e: &crate::task::Error) -> PyKind {
    match e {
        crate::task::Error::Io { .. } => PyKind::Io,
        _ => PyKind::Value,
    }
}

fn env_kind(e: &crate::env::Error) -> PyKind {
    use crate::env::Error as E;
    match e {
        E::InvalidAction { .. } | E::NotReset | E::UnknownId { .. } | E::InvalidArgument { .. } => {
            PyKind::Value
        }
        E::Task(t) => task_kind(t),
        E::Scene(_) => PyKind::Value,
        E::Sim(s) => sim_kind(s),
        E::Render(_) => PyKind::Mujoco,
        E::Robot(r) => robot_kind(r),
        E::Labeler(_) | E::Rm(_) => PyKind::Other,
    }
}

fn demo_kind(e: &crate::demo::DatasetError) -> PyKind {
    use crate::demo::DatasetError as D;
    match e {
        D::InvalidSetting(_) => PyKind::Value,
        D::Io(_) => PyKind::Io,
        D::Env(e) => env_kind(e),
        D::Robot(r) => robot_kind(r),
        D::Sim(s) => sim_kind(s),
        D::Render(_) => PyKind::Mujoco,
        D::Task(t) => task_kind(t),
        _ => PyKind::Other,
    }
}

/// The Python exception for an rmi error: `OSError` for I/O, `ValueError` for bad
/// arguments (actions, ids, settings, task files), `MujocoError` and `UnstableSimulation`
/// for the simulator, `RmiError` (their base) for the rest. Each module returns its own
/// error, wrapping those of the modules below it, so the kind is read through the wrappers.
fn to_py_err(e: impl Into<crate::Error>) -> PyErr {
    use crate::Error as E;
    let e: crate::Error = e.into();
    let msg = message(&e);
    let kind = match &e {
        E::Io { .. } => PyKind::Io,
        E::Usage(_) | E::Scene(_) => PyKind::Value,
        E::Env(e) => env_kind(e),
        E::Task(t) => task_kind(t),
        E::Demo(d) => demo_kind(d),
        E::Sim(s) => sim_kind(s),
        E::Render(_) => PyKind::Mujoco,
        E::Robot(r) => robot_kind(r),
        E::Infer(crate::infer::Error::Io(_)) | E::Recording(crate::recording::Error::Io(_)) => {
            PyKind::Io
        }
        _ => PyKind::Other,
    };
    match kind {
        PyKind::Io => PyOSError::new_err(msg),
        PyKind::Value => PyValueError::new_err(msg),
        PyKind::Unstable => UnstableSimulation::new_err(msg),
        PyKind::Mujoco => MujocoError::new_err(msg),
        PyKind::Other => RmiError::new_err(msg),
    }
}

/// Runs `f` without letting a panic unwind into Python: a panic becomes an `RmiError`.
fn guarded<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let detail = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(RmiError::new_err(format!(
                "internal error in {what}: {detail} (the environment may be broken: create a new one)"
            )))
        }
    }
}

/// A [`Value`] as Python data: arrays as numpy arrays that take over the Rust buffer
/// (rust-numpy's `from_vec`, then a C-order reshape: no copy), integers as `int`, lists of
/// integers as `list`, dicts as `dict` (in the space's key order).
fn value_to_py(py: Python<'_>, v: Value) -> PyResult<PyObject> {
    fn array<'py, T: numpy::Element + Clone>(
        py: Python<'py>,
        a: ndarray::ArrayD<T>,
    ) -> PyResult<PyObject> {
        let shape = a.shape().to_vec();
        // A standard-layout array hands over its buffer; any other is copied in C order.
        let data = if a.is_standard_layout() {
            let (v, offset) = a.into_raw_vec_and_offset();
            debug_assert_eq!(offset.unwrap_or(0), 0);
            v
        } else {
            a.iter().cloned().collect()
        };
        numpy::PyArray1::from_vec(py, data)
            .reshape(shape)?
            .into_py_any(py)
    }
    match v {
        Value::U8(a) => array(py, a),
        Value::F32(a) => array(py, a),
        Value::Int(x) => x.into_py_any(py),
        Value::Ints(xs) => PyList::new(py, xs)?.into_py_any(py),
        Value::Dict(items) => {
            let d = PyDict::new(py);
            for (k, v) in items {
                d.set_item(k, value_to_py(py, v)?)?;
            }
            d.into_py_any(py)
        }
    }
}

/// A [`Space`] as Python data: `("box", shape, low, high, dtype)`, `("discrete", n)`,
/// `("multi_discrete", nvec)` or `("dict", [(key, space), ...])`.
fn space_to_py(py: Python<'_>, s: &Space) -> PyResult<PyObject> {
    match s {
        Space::Box {
            shape,
            low,
            high,
            dtype,
        } => {
            let dtype = match dtype {
                DType::U8 => "uint8",
                DType::F32 => "float32",
            };
            ("box", PyTuple::new(py, shape)?, *low, *high, dtype).into_py_any(py)
        }
        Space::Discrete { n } => ("discrete", *n).into_py_any(py),
        Space::MultiDiscrete { nvec } => ("multi_discrete", PyList::new(py, nvec)?).into_py_any(py),
        Space::Dict(items) => {
            let list = PyList::empty(py);
            for (k, s) in items {
                list.append((k, space_to_py(py, s)?))?;
            }
            ("dict", list).into_py_any(py)
        }
    }
}

/// A JSON value as Python data (`None`, `bool`, `int`, `float`, `str`, `list`, `dict`).
fn json_to_py(py: Python<'_>, v: &serde_json::Value) -> PyResult<PyObject> {
    use serde_json::Value as J;
    match v {
        J::Null => Ok(py.None()),
        J::Bool(b) => b.into_py_any(py),
        J::Number(n) => match (n.as_i64(), n.as_u64(), n.as_f64()) {
            (Some(i), _, _) => i.into_py_any(py),
            (_, Some(u), _) => u.into_py_any(py),
            (_, _, Some(f)) => f.into_py_any(py),
            _ => Err(RmiError::new_err(format!("number {n} has no Python form"))),
        },
        J::String(s) => s.into_py_any(py),
        J::Array(items) => {
            let list = PyList::empty(py);
            for x in items {
                list.append(json_to_py(py, x)?)?;
            }
            list.into_py_any(py)
        }
        J::Object(map) => {
            let d = PyDict::new(py);
            for (k, x) in map {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_py_any(py)
        }
    }
}

fn info_to_py(py: Python<'_>, info: &Info) -> PyResult<PyObject> {
    let v = serde_json::to_value(info)
        .map_err(|e| RmiError::new_err(format!("info cannot be serialized: {e}")))?;
    json_to_py(py, &v)
}

fn obs_to_py(py: Python<'_>, obs: impl ObservationValue) -> PyResult<PyObject> {
    value_to_py(py, obs.into_value())
}

/// One environment: a task's pick-and-place environment under its ground-truth or an
/// inferred reward machine, with shaping ([`PyInner`]).
/// Use it through `gymnasium.make(id)` (the `rmi_gym` package) rather than directly.
#[pyclass(name = "Env", module = "rmi_gym._rmi", frozen)]
pub struct PyEnv {
    id: String,
    max_steps: usize,
    num_rm_states: usize,
    reward_machine_json: String,
    observation_space: Space,
    action_space: Space,
    env: Mutex<PyInner>,
    /// Wall seconds (f64 bits) of the last `reset`/`step` inside the Rust environment.
    last_seconds: AtomicU64,
}

impl PyEnv {
    /// Runs `f` on the environment with the GIL released and panics caught.
    fn with_env<T: Send, E: Into<crate::Error>>(
        &self,
        py: Python<'_>,
        what: &str,
        f: impl FnOnce(&mut PyInner) -> Result<T, E> + Send,
    ) -> PyResult<T> {
        let id = &self.id;
        py.allow_threads(|| {
            guarded(what, || {
                let mut env = self.env.lock().map_err(|_| {
                    RmiError::new_err(format!(
                        "environment {id} was broken by an earlier internal error: create a new one"
                    ))
                })?;
                let t0 = Instant::now();
                let r = f(&mut env).map_err(to_py_err);
                let dt = t0.elapsed().as_secs_f64();
                self.last_seconds.store(dt.to_bits(), Ordering::Relaxed);
                r
            })
        })
    }
}

#[pymethods]
impl PyEnv {
    /// Builds the environment of `task` (a built-in name or a task file) under `rm`
    /// (`"ground-truth"` or an `rmi infer` folder), rendering `image_size` pixels square,
    /// with every block's start drawn per episode (seeded by `reset`) uniformly in a disc of
    /// `start_radius` metres around the task's start (`None`: the task's radius), every
    /// episode perturbed by `perturb` (`"hold:random:3"`, ...; `None`: none). `id` names it
    /// in messages.
    #[new]
    #[pyo3(signature = (task, rm="ground-truth", image_size=256, start_radius=None, id=None, perturb=None))]
    fn new(
        py: Python<'_>,
        task: &str,
        rm: &str,
        image_size: usize,
        start_radius: Option<f64>,
        id: Option<String>,
        perturb: Option<String>,
    ) -> PyResult<Self> {
        let env = py.allow_threads(|| {
            guarded("environment construction", || {
                make_env(task, rm, image_size, start_radius, perturb.as_deref()).map_err(to_py_err)
            })
        })?;
        let max_steps = crate::env::max_steps(env.inner.inner.task().num_blocks());
        let rm = env.inner.reward_machine();
        Ok(PyEnv {
            id: id.unwrap_or_else(|| task.to_string()),
            max_steps,
            num_rm_states: rm.num_states(),
            reward_machine_json: rm.to_json(),
            observation_space: env.observation_space(),
            action_space: env.action_space(),
            env: Mutex::new(env),
            last_seconds: AtomicU64::new(0f64.to_bits()),
        })
    }

    /// The env id.
    #[getter]
    fn id(&self) -> &str {
        &self.id
    }

    /// The task's usual episode limit (three attempts per block): the registered specs'
    /// `max_episode_steps`.
    #[getter]
    fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// Number of states of the environment's reward machine.
    #[getter]
    fn num_rm_states(&self) -> usize {
        self.num_rm_states
    }

    /// The ground-truth reward machine, in rmi's JSON format.
    #[getter]
    fn reward_machine_json(&self) -> &str {
        &self.reward_machine_json
    }

    /// Wall seconds the last `reset`, `step` or `expert_action` spent in the Rust
    /// environment itself (without crossing the boundary or converting its result).
    #[getter]
    fn last_call_seconds(&self) -> f64 {
        f64::from_bits(self.last_seconds.load(Ordering::Relaxed))
    }

    /// The observation space as nested tuples (see the `rmi_gym` package).
    fn observation_space(&self, py: Python<'_>) -> PyResult<PyObject> {
        space_to_py(py, &self.observation_space)
    }

    /// The action space as nested tuples.
    fn action_space(&self, py: Python<'_>) -> PyResult<PyObject> {
        space_to_py(py, &self.action_space)
    }

    /// Starts an episode: `(obs, info)`. The same seed gives the same episode; `None`
    /// continues the environment's seed stream; `start_radius` (metres) is this episode's
    /// start radius (gymnasium's `options={"start_radius": ...}`).
    #[pyo3(signature = (seed=None, start_radius=None))]
    fn reset(
        &self,
        py: Python<'_>,
        seed: Option<u64>,
        start_radius: Option<f64>,
    ) -> PyResult<(PyObject, PyObject)> {
        let options = crate::env::ResetOptions { start_radius };
        let (obs, info) = self.with_env(py, "reset", |env| env.reset_with(seed, &options))?;
        Ok((obs_to_py(py, obs)?, info_to_py(py, &info)?))
    }

    /// Executes the pick-and-place action `(u_pick, v_pick, u_place, v_place)`:
    /// `(obs, reward, terminated, truncated, info)`.
    fn step(
        &self,
        py: Python<'_>,
        action: Vec<i64>,
    ) -> PyResult<(PyObject, f64, bool, bool, PyObject)> {
        let s = self.with_env(py, "step", |env| {
            let a = env.action_from_value(&Value::Ints(action))?;
            env.step(&a)
        })?;
        Ok((
            obs_to_py(py, s.obs)?,
            s.reward,
            s.terminated,
            s.truncated,
            info_to_py(py, &s.info)?,
        ))
    }

    /// The expert demonstrator's action moving `block` from where it is now to its goal
    /// (pixels of the current top-down image), for scripted agents and tests.
    fn expert_action(&self, py: Python<'_>, block: usize) -> PyResult<[i64; 4]> {
        self.with_env(py, "expert_action", |env| {
            let cell = env.inner.inner.workcell();
            if block >= cell.task.num_blocks() {
                return Err(crate::Error::Usage(format!(
                    "block {block} does not exist: the task has {} blocks",
                    cell.task.num_blocks()
                )));
            }
            let a = crate::demo::action_for(cell, block)?;
            Ok([a.pick[0], a.pick[1], a.place[0], a.place[1]])
        })
    }

    fn __repr__(&self) -> String {
        format!("<rmi_gym._rmi.Env {}>", self.id)
    }
}

/// Every built-in task's env id and task name (`("rmi/Place3-v0", "place3")`, ...).
#[pyfunction]
fn presets() -> PyResult<Vec<(String, String)>> {
    crate::task::Task::builtin_ids()
        .iter()
        .map(|t| {
            let task = Task::load(t).map_err(to_py_err)?;
            Ok((task.env_id(), t.to_string()))
        })
        .collect()
}

/// The usual episode limit of `task` (a built-in name or a task file): three attempts per
/// block.
#[pyfunction]
fn default_max_episode_steps(task: &str) -> PyResult<usize> {
    let task = Task::load(task).map_err(to_py_err)?;
    Ok(crate::env::max_steps(task.num_blocks()))
}

/// The extension module `rmi_gym._rmi`.
#[pymodule]
#[pyo3(name = "_rmi")]
fn rmi_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEnv>()?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(default_max_episode_steps, m)?)?;
    m.add("RmiError", m.py().get_type::<RmiError>())?;
    m.add("MujocoError", m.py().get_type::<MujocoError>())?;
    m.add(
        "UnstableSimulation",
        m.py().get_type::<UnstableSimulation>(),
    )?;
    Ok(())
}
