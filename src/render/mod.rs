//! Off-screen rendering of MuJoCo cameras (EGL or OSMesa) and the pinhole camera model.
//!
//! Select the GL platform with `RMI_GL=egl|osmesa` (EGL by default); a process uses one.

mod camera;
mod gl;
mod renderer;

pub use camera::CameraModel;
pub use gl::GlBackend;
pub use renderer::{Frame, Renderer, DEFAULT_SIZE};

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The GL context could not be created or made current.
    #[error("cannot create a {backend:?} OpenGL context: {message} (run scripts/setup.sh, or try RMI_GL=osmesa)")]
    Context { backend: GlBackend, message: String },
    /// Rendering was attempted without this renderer's context current.
    #[error("no OpenGL context is current on this thread: refusing to render (it would return black frames)")]
    NoCurrentContext,
    /// A configuration value was rejected.
    #[error("{0}")]
    Config(String),
    /// The frame size does not fit the model's off-screen buffer.
    #[error("frame size {width}x{height} does not fit the model's off-screen buffer {max_width}x{max_height}: raise <visual><global offwidth offheight> in the MJCF or render smaller")]
    Size {
        width: usize,
        height: usize,
        max_width: usize,
        max_height: usize,
    },
    /// MuJoCo raised an error while rendering.
    #[error("MuJoCo rendering error: {message}")]
    Mujoco { message: String },
    /// OpenGL reported an error.
    #[error("OpenGL error 0x{code:x} while rendering")]
    Gl { code: i32 },
    /// The data passed belongs to another model.
    #[error("the Data passed to the renderer belongs to a different Model")]
    ModelMismatch,
}
