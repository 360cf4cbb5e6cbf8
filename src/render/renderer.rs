//! `Renderer`: MuJoCo's scene and GL render contexts for one model, producing RGB and metric depth frames of named cameras.
use std::sync::Arc;

use crate::sim::ffi;
use crate::sim::{CameraId, Data, Model};

use super::camera::CameraModel;
use super::gl::{GlBackend, GlContext};
use super::Error;

/// Serialises GL context creation and MuJoCo's render-context set-up and tear-down across
/// threads: MuJoCo's GL loader (glad) and the dlopen-ed EGL/OSMesa entry points are
/// process-global and filled on first use, which is not thread-safe.
static GL_SETUP: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Default frame size (the paper's 256 x 256).
pub const DEFAULT_SIZE: usize = 256;

/// One rendered camera image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// RGB, row-major, rows top-down: `rgb[3 * (v * width + u) + c]`.
    pub rgb: Vec<u8>,
    /// Metric depth along the camera's optical axis in metres, same layout as `rgb`
    /// (one value per pixel); `f32::INFINITY` where no surface was hit.
    pub depth: Vec<f32>,
}

impl Frame {
    /// The RGB value of pixel (u, v) (u right, v down).
    pub fn pixel(&self, u: usize, v: usize) -> [u8; 3] {
        let i = 3 * (v * self.width + u);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
    /// The metric depth at pixel (u, v).
    pub fn depth_at(&self, u: usize, v: usize) -> f32 {
        self.depth[v * self.width + u]
    }
    /// The RGB image as an `image` buffer (for PNG output).
    pub fn to_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.clone())
            .expect("frame buffer has width*height*3 bytes")
    }
}

/// Renders cameras of one model off-screen. Owns its GL context and MuJoCo's
/// `mjvScene`/`mjrContext`; the context is made current (and checked) before every frame,
/// so a renderer may move between threads.
pub struct Renderer {
    // Field order matters for Drop: MuJoCo's GL objects are freed (in `Drop`) while the
    // context is still alive; `gl` is dropped last.
    scene: Box<ffi::mjvScene>,
    context: Box<ffi::mjrContext>,
    option: ffi::mjvOption,
    perturb: ffi::mjvPerturb,
    model: Arc<Model>,
    width: usize,
    height: usize,
    rgb: Vec<u8>,
    depth_raw: Vec<f32>,
    /// Gains on the diffuse light of the scene's lights, in scene order (the headlight
    /// first when it is on); empty: as the model says.
    light_gains: Vec<f32>,
    gl: GlContext,
}

// SAFETY: the MuJoCo render structs are plain heap data tied to `gl`, which is `Send` and
// made current on the calling thread before any GL call (see `GlContext`).
unsafe impl Send for Renderer {}

impl Renderer {
    /// A renderer for `model` producing `width` x `height` frames, on the GL platform
    /// chosen by `RMI_GL` (EGL by default).
    pub fn new(model: &Arc<Model>, width: usize, height: usize) -> Result<Self, Error> {
        Self::with_backend(model, width, height, GlBackend::from_env()?)
    }

    /// As [`Renderer::new`] with an explicit GL platform.
    pub fn with_backend(
        model: &Arc<Model>,
        width: usize,
        height: usize,
        backend: GlBackend,
    ) -> Result<Self, Error> {
        let (ow, oh) = model.offscreen_size();
        if width == 0 || height == 0 || width > ow || height > oh {
            return Err(Error::Size {
                width,
                height,
                max_width: ow,
                max_height: oh,
            });
        }
        let _setup = GL_SETUP
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let mut gl = GlContext::new(backend, width, height)?;
        gl.make_current()?;
        crate::sim::install_handlers();
        let mut scene: Box<ffi::mjvScene> = Box::default();
        let mut context: Box<ffi::mjrContext> = Box::default();
        let mut option = ffi::mjvOption::default();
        let mut perturb = ffi::mjvPerturb::default();
        // SAFETY: the structs are valid (zeroed then defaulted by MuJoCo); the GL context is
        // current on this thread, as mjr_makeContext requires. The scene, context and
        // offscreen buffer are made by one guarded call that returns on a MuJoCo error.
        let rc = unsafe {
            ffi::mjv_defaultScene(&mut *scene);
            ffi::mjv_defaultOption(&mut option);
            ffi::mjv_defaultPerturb(&mut perturb);
            ffi::mjr_defaultContext(&mut *context);
            crate::sim::rmi_mjr_setup(
                model.as_ptr(),
                &mut *scene,
                2000,
                &mut *context,
                ffi::mjtFontScale__mjFONTSCALE_50 as i32,
            )
        };
        let setup = crate::sim::guarded(rc);
        // Sites (e.g. the grasp point) are markers, not scene objects: hide them.
        option.sitegroup = [0; 6];
        let r = Renderer {
            scene,
            context,
            option,
            perturb,
            model: Arc::clone(model),
            width,
            height,
            rgb: vec![0; width * height * 3],
            depth_raw: vec![0.0; width * height],
            light_gains: Vec::new(),
            gl,
        };
        if let Err(message) = setup {
            return Err(Error::Mujoco { message });
        }
        if r.context.currentBuffer != ffi::mjtFramebuffer__mjFB_OFFSCREEN as i32 {
            return Err(Error::Mujoco {
                message: "could not select MuJoCo's off-screen framebuffer".into(),
            });
        }
        Ok(r)
    }

    /// Scales the diffuse light of the scene's lights by `gains` (in scene order: the
    /// headlight first when it is on, then the model's lights) in every frame from now on;
    /// empty restores the model's. A gain must be finite and non-negative.
    pub fn set_light_gains(&mut self, gains: &[f32]) -> Result<(), Error> {
        if let Some(g) = gains.iter().find(|g| !(g.is_finite() && **g >= 0.0)) {
            return Err(Error::Mujoco {
                message: format!("light gain {g}: a gain must be finite and at least 0"),
            });
        }
        self.light_gains = gains.to_vec();
        Ok(())
    }

    /// Shows or hides the model's geoms of `group` (MuJoCo's geom groups 0-5) in every frame
    /// from now on; all groups MuJoCo shows by default are shown until this is called.
    pub fn set_geom_group_visible(&mut self, group: usize, visible: bool) -> Result<(), Error> {
        let n = self.option.geomgroup.len();
        let slot = self
            .option
            .geomgroup
            .get_mut(group)
            .ok_or_else(|| Error::Mujoco {
                message: format!("geom group {group}: MuJoCo has groups 0 to {}", n - 1),
            })?;
        *slot = u8::from(visible);
        Ok(())
    }

    /// The frame size.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The GL platform in use.
    pub fn backend(&self) -> GlBackend {
        self.gl.backend
    }

    /// The camera model (intrinsics and current extrinsics) of a camera at this size.
    pub fn camera_model(&self, data: &Data, cam: CameraId) -> CameraModel {
        CameraModel::from_data(data, cam, self.width, self.height)
    }

    /// Renders camera `cam` in the state `data` (which must belong to this renderer's model).
    pub fn render(&mut self, data: &mut Data, cam: CameraId) -> Result<Frame, Error> {
        let mut frame = Frame {
            width: self.width,
            height: self.height,
            rgb: Vec::new(),
            depth: Vec::new(),
        };
        self.render_into(data, cam, &mut frame)?;
        Ok(frame)
    }

    /// Renders into an existing frame, reusing its buffers.
    pub fn render_into(
        &mut self,
        data: &mut Data,
        cam: CameraId,
        frame: &mut Frame,
    ) -> Result<(), Error> {
        if !Arc::ptr_eq(data.model(), &self.model) {
            return Err(Error::ModelMismatch);
        }
        if cam.index() >= self.model.ncam() {
            return Err(Error::Mujoco {
                message: format!("camera {} out of range", cam.index()),
            });
        }
        self.gl.make_current()?;
        let mut camera = ffi::mjvCamera {
            type_: ffi::mjtCamera__mjCAMERA_FIXED as i32,
            fixedcamid: cam.index() as i32,
            ..Default::default()
        };
        let viewport = ffi::mjrRect {
            left: 0,
            bottom: 0,
            width: self.width as i32,
            height: self.height as i32,
        };
        let gains = match self.light_gains.is_empty() {
            true => std::ptr::null(),
            false => self.light_gains.as_ptr(),
        };
        // The four calls run as one guarded call that returns on a MuJoCo error. `gains`
        // points to `light_gains.len()` floats (or is null), read only during the call.
        // SAFETY: model and data belong together (checked above), all structs were made
        // for this model, the context is current, and the buffers hold width*height
        // pixels (3 bytes RGB, one f32 depth) as mjr_readPixels writes for this viewport.
        let rc = unsafe {
            crate::sim::rmi_mjr_frame(
                self.model.as_ptr(),
                data.as_mut_ptr(),
                &self.option,
                &self.perturb,
                &mut camera,
                &mut *self.scene,
                &mut *self.context,
                viewport,
                self.rgb.as_mut_ptr(),
                self.depth_raw.as_mut_ptr(),
                gains,
                self.light_gains.len() as std::os::raw::c_int,
            )
        };
        if let Err(message) = crate::sim::guarded(rc) {
            return Err(Error::Mujoco { message });
        }
        // SAFETY: plain GL error query on the current context.
        let gl_err = unsafe { ffi::mjr_getError() };
        if gl_err != 0 {
            return Err(Error::Gl { code: gl_err });
        }
        let (w, h) = (self.width, self.height);
        let (near, far) = self.model.clip_planes();
        frame.width = w;
        frame.height = h;
        frame.rgb.resize(w * h * 3, 0);
        frame.depth.resize(w * h, 0.0);
        // mjr_readPixels rows are bottom-up: flip to top-down while converting depth
        // from the [0, 1] buffer to metric distance along the optical axis (at most the far plane's).
        for row in 0..h {
            let src = h - 1 - row;
            frame.rgb[row * w * 3..(row + 1) * w * 3]
                .copy_from_slice(&self.rgb[src * w * 3..(src + 1) * w * 3]);
            for col in 0..w {
                let d = self.depth_raw[src * w + col] as f64;
                // Nothing within the far clipping plane: its distance, so depth is bounded.
                frame.depth[row * w + col] = if d >= 1.0 {
                    far as f32
                } else {
                    ((near * far / (far - d * (far - near))) as f32).min(far as f32)
                };
            }
        }
        Ok(())
    }
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("backend", &self.gl.backend)
            .finish()
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // Free GL objects with our context current; if that fails, MuJoCo's GL calls would
        // hit another context, so leak them instead (the context is destroyed next anyway).
        let _setup = GL_SETUP
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if self.gl.make_current().is_ok() {
            // SAFETY: both structs were made by MuJoCo for this context, freed once.
            unsafe {
                ffi::mjr_freeContext(&mut *self.context);
                ffi::mjv_freeScene(&mut *self.scene);
            }
        }
    }
}
