//! The safe MuJoCo layer (4.1 with the default `mujoco4` feature, 2.2.2 without it): models, data, typed ids, stepping, contacts, Jacobians.
//!
//! All of rmi's `unsafe` code for physics lives in this module (the GL/rendering half
//! lives in [`crate::render`]). Every entry point installs MuJoCo error and warning
//! handlers first, so MuJoCo never waits on stdin or exits the process.

mod data;
pub(crate) mod ffi;
mod handler;
mod model;

pub use data::{Contact, Data, SimState};
pub(crate) use handler::{guarded, install as install_handlers};
pub(crate) use handler::{rmi_mjr_frame, rmi_mjr_setup};
pub use model::{ActuatorId, BodyId, CameraId, GeomId, JointId, KeyId, Model, SiteId};

/// `Result` with this module's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The kinds of named MuJoCo objects rmi resolves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjKind {
    Body,
    Joint,
    Geom,
    Site,
    Camera,
    Actuator,
    Key,
}

impl ObjKind {
    fn raw(self) -> i32 {
        (match self {
            ObjKind::Body => ffi::mjtObj__mjOBJ_BODY,
            ObjKind::Joint => ffi::mjtObj__mjOBJ_JOINT,
            ObjKind::Geom => ffi::mjtObj__mjOBJ_GEOM,
            ObjKind::Site => ffi::mjtObj__mjOBJ_SITE,
            ObjKind::Camera => ffi::mjtObj__mjOBJ_CAMERA,
            ObjKind::Actuator => ffi::mjtObj__mjOBJ_ACTUATOR,
            ObjKind::Key => ffi::mjtObj__mjOBJ_KEY,
        }) as i32
    }
}

impl std::fmt::Display for ObjKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = match self {
            ObjKind::Body => "body",
            ObjKind::Joint => "joint",
            ObjKind::Geom => "geom",
            ObjKind::Site => "site",
            ObjKind::Camera => "camera",
            ObjKind::Actuator => "actuator",
            ObjKind::Key => "keyframe",
        };
        f.write_str(s)
    }
}

/// MuJoCo's warning kinds (`mjtWarning`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Warning {
    Inertia,
    ContactFull,
    ConstraintFull,
    VisualGeomFull,
    BadQpos,
    BadQvel,
    BadQacc,
    BadCtrl,
}

impl Warning {
    /// The kind of MuJoCo's warning counter `i` (an `mjtWarning` value). MuJoCo 4.1 has no
    /// visual-geom counter, so the indices after it differ between the two versions.
    fn from_index(i: usize) -> Self {
        use Warning::*;
        let i = i as u32;
        #[cfg(not(feature = "mujoco4"))]
        if i == ffi::mjtWarning__mjWARN_VGEOMFULL {
            return VisualGeomFull;
        }
        match i {
            ffi::mjtWarning__mjWARN_INERTIA => Inertia,
            ffi::mjtWarning__mjWARN_CONTACTFULL => ContactFull,
            ffi::mjtWarning__mjWARN_CNSTRFULL => ConstraintFull,
            ffi::mjtWarning__mjWARN_BADQPOS => BadQpos,
            ffi::mjtWarning__mjWARN_BADQVEL => BadQvel,
            ffi::mjtWarning__mjWARN_BADQACC => BadQacc,
            _ => BadCtrl, // mjWARN_BADCTRL, the last counter
        }
    }
    /// Whether the warning means the physics can no longer be trusted.
    pub fn is_unstable(self) -> bool {
        !matches!(self, Warning::Inertia | Warning::VisualGeomFull)
    }
}

/// Errors of the simulator layer.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The MJCF could not be loaded or compiled; `message` is MuJoCo's text.
    #[error("cannot load MuJoCo model {source_name}: {message}")]
    Load {
        source_name: String,
        message: String,
    },
    /// MuJoCo raised an error inside a call.
    #[error("MuJoCo error in {call}: {message}")]
    Mujoco { call: &'static str, message: String },
    /// A state whose earlier MuJoCo call raised an error: MuJoCo left the call's bookkeeping
    /// (its scratch stack, partial results) as it was, so the state is unusable until reset.
    #[error("the simulation state is unusable after MuJoCo's error in {call} ({message}): reset it (Data::reset, or the environment's reset) before stepping it again")]
    Poisoned { call: &'static str, message: String },
    /// The simulation diverged or overflowed a buffer; MuJoCo reset the state.
    #[error("simulation unstable at t = {time:.4} s: MuJoCo warning {warning:?} (info {info}); the state was reset: lower the time step, gains or velocities, or restart the episode")]
    Unstable {
        warning: Warning,
        info: i32,
        time: f64,
    },
    /// A name that the model does not contain.
    #[error("the model has no {kind} named {name:?} (available: {})", available.join(", "))]
    NotFound {
        kind: ObjKind,
        name: String,
        available: Vec<String>,
    },
    /// An array of the wrong length.
    #[error("{what} has length {got}, the model needs {expected}")]
    SizeMismatch {
        what: String,
        got: usize,
        expected: usize,
    },
    /// An argument rejected before calling MuJoCo.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

/// The MuJoCo library this process loaded (from `/proc/self/maps`): the PyPI wheel's
/// `libmujoco.so.4.1.0`, or (without the `mujoco4` feature) the AVX build of
/// `scripts/build_mujoco.sh` or Debian's `libmujoco.so.2.2.2`. `None` where the maps file
/// cannot be read (not Linux).
pub fn library_path() -> Option<std::path::PathBuf> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| {
            std::path::Path::new(p)
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libmujoco.so"))
        })
        .map(std::path::PathBuf::from)
}

/// The linked MuJoCo's version string (`mj_versionString`): "4.1.0", or "2.2.2" without the
/// `mujoco4` feature.
pub fn version() -> String {
    // SAFETY: mj_versionString takes no argument, cannot raise, and returns a pointer to a
    // static NUL-terminated string.
    let v = unsafe { std::ffi::CStr::from_ptr(ffi::mj_versionString()) };
    v.to_string_lossy().into_owned()
}

/// Whether `path` is the AVX build (`scripts/build_mujoco.sh`: its folder sits next to a
/// `BUILD-INFO` file) rather than Debian's library.
pub fn is_avx_build(path: &std::path::Path) -> bool {
    path.parent()
        .and_then(|lib| lib.parent())
        .is_some_and(|dir| dir.join("BUILD-INFO").is_file())
}
