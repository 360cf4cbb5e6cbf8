//! rmi: reward machines inferred from robot demonstrations.
//!
//! The crate simulates a Franka Emika Panda doing block manipulation in MuJoCo (4.1, or
//! 2.2.2 without the default `mujoco4` feature) ([`sim`], [`render`], [`scene`]), infers a reward machine from recorded camera
//! frames with no predefined propositions ([`rm`], [`infer`]) and runs the neural
//! networks of the method through ONNX Runtime ([`nn`]).
//!
//! It follows Baert, Leroux and Simoens, *Reward Machine Inference for Robotic
//! Manipulation* (the paper in `shared/paper`), and uses its names throughout.

pub mod agent;
pub mod atomic;
pub mod demo;
pub mod embed;
pub mod env;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod frame_io;
pub mod infer;
pub mod io_error;
pub mod nn;
#[cfg(feature = "python")]
pub mod python;
pub mod recording;
pub mod render;
pub mod rm;
pub mod robot;
pub mod scene;
pub mod sim;
pub mod task;

pub use error::{Error, Result};
