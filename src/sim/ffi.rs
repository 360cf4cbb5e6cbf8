//! Raw bindgen bindings to the linked MuJoCo: 4.1 (`bindings/mujoco_4_1.rs`, the default
//! `mujoco4` feature) or 2.2.2 (`bindings/mujoco.rs`); both regenerated with `--features regen-bindings`.
#![allow(warnings, clippy::all)]
#[cfg(not(feature = "mujoco4"))]
include!("../../bindings/mujoco.rs");
#[cfg(feature = "mujoco4")]
include!("../../bindings/mujoco_4_1.rs");

/// MuJoCo 4.1 names its enums without 2.2.2's trailing underscore (`typedef enum mjtObj`),
/// so bindgen prefixes their constants with `mjtObj_` where 2.2.2 has `mjtObj__`: the safe
/// layer's names, for the constants it uses.
#[cfg(feature = "mujoco4")]
mod names_of_2_2 {
    use super::*;
    pub const mjtObj__mjOBJ_BODY: mjtObj = mjtObj_mjOBJ_BODY;
    pub const mjtObj__mjOBJ_JOINT: mjtObj = mjtObj_mjOBJ_JOINT;
    pub const mjtObj__mjOBJ_GEOM: mjtObj = mjtObj_mjOBJ_GEOM;
    pub const mjtObj__mjOBJ_SITE: mjtObj = mjtObj_mjOBJ_SITE;
    pub const mjtObj__mjOBJ_CAMERA: mjtObj = mjtObj_mjOBJ_CAMERA;
    pub const mjtObj__mjOBJ_ACTUATOR: mjtObj = mjtObj_mjOBJ_ACTUATOR;
    pub const mjtObj__mjOBJ_KEY: mjtObj = mjtObj_mjOBJ_KEY;
    pub const mjtWarning__mjWARN_INERTIA: mjtWarning = mjtWarning_mjWARN_INERTIA;
    pub const mjtWarning__mjWARN_CONTACTFULL: mjtWarning = mjtWarning_mjWARN_CONTACTFULL;
    pub const mjtWarning__mjWARN_CNSTRFULL: mjtWarning = mjtWarning_mjWARN_CNSTRFULL;
    pub const mjtWarning__mjWARN_BADQPOS: mjtWarning = mjtWarning_mjWARN_BADQPOS;
    pub const mjtWarning__mjWARN_BADQVEL: mjtWarning = mjtWarning_mjWARN_BADQVEL;
    pub const mjtWarning__mjWARN_BADQACC: mjtWarning = mjtWarning_mjWARN_BADQACC;
    pub const mjtWarning__mjWARN_BADCTRL: mjtWarning = mjtWarning_mjWARN_BADCTRL;
    pub const mjtWarning__mjNWARNING: mjtWarning = mjtWarning_mjNWARNING;
}
#[cfg(feature = "mujoco4")]
pub use names_of_2_2::*;
