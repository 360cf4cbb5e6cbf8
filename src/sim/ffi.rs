//! Raw bindgen bindings to MuJoCo 2.2.2 (`bindings/mujoco.rs`, regenerated with `--features regen-bindings`).
#![allow(warnings, clippy::all)]
include!("../../bindings/mujoco.rs");
