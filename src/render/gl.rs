//! Headless OpenGL contexts (EGL surfaceless or OSMesa) from `vendor/glctx.c`, one platform per process.
use std::ffi::CStr;
use std::os::raw::{c_char, c_int};
use std::sync::OnceLock;

use super::Error;

#[repr(C)]
struct RawGl {
    _private: [u8; 0],
}

unsafe extern "C" {
    fn rmi_gl_create(
        backend: c_int,
        width: c_int,
        height: c_int,
        err: *mut c_char,
        n: usize,
    ) -> *mut RawGl;
    fn rmi_gl_make_current(g: *mut RawGl, err: *mut c_char, n: usize) -> c_int;
    fn rmi_gl_is_current(g: *const RawGl) -> c_int;
    fn rmi_gl_destroy(g: *mut RawGl);
}

/// The off-screen GL platform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlBackend {
    /// EGL with Mesa's surfaceless platform (default).
    Egl,
    /// Mesa's OSMesa software rasteriser.
    OsMesa,
}

impl GlBackend {
    /// The backend named by `RMI_GL` (`egl` or `osmesa`), EGL when unset.
    pub fn from_env() -> Result<Self, Error> {
        match std::env::var("RMI_GL") {
            Err(_) => Ok(GlBackend::Egl),
            Ok(v) => v.parse(),
        }
    }
    fn raw(self) -> c_int {
        match self {
            GlBackend::Egl => 0,
            GlBackend::OsMesa => 1,
        }
    }
}

impl std::str::FromStr for GlBackend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s.to_ascii_lowercase().as_str() {
            "egl" | "" => Ok(GlBackend::Egl),
            "osmesa" => Ok(GlBackend::OsMesa),
            other => Err(Error::Config(format!(
                "RMI_GL={other:?} is not a GL platform: use egl or osmesa"
            ))),
        }
    }
}

/// The platform this process uses, fixed by the first context (MuJoCo's GL loader
/// initialises once per process).
static PROCESS_BACKEND: OnceLock<GlBackend> = OnceLock::new();

/// One GL context, made current on the calling thread by [`GlContext::make_current`].
pub(crate) struct GlContext {
    raw: *mut RawGl,
    pub(crate) backend: GlBackend,
}

// SAFETY: an EGL/OSMesa context may be moved to another thread; every use makes it
// current on the using thread first (`make_current`), and `&mut self` prevents two threads
// from using one context at once.
unsafe impl Send for GlContext {}

const ERR_LEN: usize = 512;

fn err_text(buf: &[c_char]) -> String {
    // SAFETY: the C side always NUL-terminates (snprintf) a zeroed buffer.
    unsafe { CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .into_owned()
}

impl GlContext {
    /// Creates a context of `backend` (with a `width` x `height` default buffer for OSMesa)
    /// and makes it current on this thread.
    pub(crate) fn new(backend: GlBackend, width: usize, height: usize) -> Result<Self, Error> {
        let chosen = *PROCESS_BACKEND.get_or_init(|| backend);
        if chosen != backend {
            return Err(Error::Config(format!(
                "this process already renders with {chosen:?}; MuJoCo loads one GL platform per process, so {backend:?} needs a separate process"
            )));
        }
        let mut err = vec![0 as c_char; ERR_LEN];
        // SAFETY: the buffer holds ERR_LEN bytes as passed; sizes are small positive ints.
        let raw = unsafe {
            rmi_gl_create(
                backend.raw(),
                width as c_int,
                height as c_int,
                err.as_mut_ptr(),
                ERR_LEN,
            )
        };
        if raw.is_null() {
            return Err(Error::Context {
                backend,
                message: err_text(&err),
            });
        }
        Ok(GlContext { raw, backend })
    }

    /// Makes the context current on this thread and checks that it is.
    pub(crate) fn make_current(&mut self) -> Result<(), Error> {
        let mut err = vec![0 as c_char; ERR_LEN];
        // SAFETY: `raw` is a live context; the buffer size is as passed.
        let ok = unsafe { rmi_gl_make_current(self.raw, err.as_mut_ptr(), ERR_LEN) };
        if ok == 0 {
            return Err(Error::Context {
                backend: self.backend,
                message: err_text(&err),
            });
        }
        if !self.is_current() {
            return Err(Error::NoCurrentContext);
        }
        Ok(())
    }

    /// Whether this context is current on the calling thread.
    pub(crate) fn is_current(&self) -> bool {
        // SAFETY: `raw` is a live context.
        unsafe { rmi_gl_is_current(self.raw) != 0 }
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        // SAFETY: `raw` came from rmi_gl_create and is destroyed exactly once.
        unsafe { rmi_gl_destroy(self.raw) }
    }
}
