//! MuJoCo's process-global error and warning hooks: errors end guarded calls (the C shim in `vendor/mjguard.c`), warnings are recorded per thread.
//!
//! MuJoCo's default error handler prints "Press Enter to exit", waits on stdin and exits
//! the process, and MuJoCo documents that a user error handler must not return. [`install`]
//! sets, once, before any other MuJoCo call, the shim's handler: it `longjmp`s back into
//! the guarded C call that raised (only C frames lie between), which returns an error code;
//! [`guarded`] turns it into MuJoCo's message. Every call of the safe layer that can raise
//! goes through one of the shim's `rmi_*` functions.
use std::cell::RefCell;
use std::ffi::CStr;
use std::os::raw::{c_char, c_int};
use std::sync::Once;

use super::ffi;

thread_local! {
    static WARNINGS: RefCell<Vec<String>> = const { RefCell::new(Vec::new()) };
}

static INSTALL: Once = Once::new();

fn message(msg: *const c_char) -> String {
    if msg.is_null() {
        return String::from("(no message)");
    }
    // SAFETY: MuJoCo passes a NUL-terminated string that lives for the duration of the call.
    unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .trim()
        .to_string()
}

// The guarded calls of `vendor/mjguard.c`: each returns 0, or 1 after a MuJoCo error.
extern "C" {
    fn rmi_mj_install_error_handler();
    fn rmi_mj_error_message() -> *const c_char;
    pub(crate) fn rmi_mj_loadXML(
        filename: *const c_char,
        vfs: *const ffi::mjVFS,
        error: *mut c_char,
        error_sz: c_int,
        out: *mut *mut ffi::mjModel,
    ) -> c_int;
    pub(crate) fn rmi_mj_makeData(m: *const ffi::mjModel, out: *mut *mut ffi::mjData) -> c_int;
    pub(crate) fn rmi_mj_copyData(
        m: *const ffi::mjModel,
        src: *const ffi::mjData,
        out: *mut *mut ffi::mjData,
    ) -> c_int;
    pub(crate) fn rmi_mj_step(m: *const ffi::mjModel, d: *mut ffi::mjData) -> c_int;
    pub(crate) fn rmi_mj_forward(m: *const ffi::mjModel, d: *mut ffi::mjData) -> c_int;
    pub(crate) fn rmi_mj_resetData(m: *const ffi::mjModel, d: *mut ffi::mjData) -> c_int;
    pub(crate) fn rmi_mj_resetDataKeyframe(
        m: *const ffi::mjModel,
        d: *mut ffi::mjData,
        key: c_int,
    ) -> c_int;
    pub(crate) fn rmi_mj_contactForce(
        m: *const ffi::mjModel,
        d: *const ffi::mjData,
        id: c_int,
        result: *mut f64,
    ) -> c_int;
    pub(crate) fn rmi_mj_jacSite(
        m: *const ffi::mjModel,
        d: *const ffi::mjData,
        jacp: *mut f64,
        jacr: *mut f64,
        site: c_int,
    ) -> c_int;
    pub(crate) fn rmi_mj_jacBody(
        m: *const ffi::mjModel,
        d: *const ffi::mjData,
        jacp: *mut f64,
        jacr: *mut f64,
        body: c_int,
    ) -> c_int;
    pub(crate) fn rmi_mjr_setup(
        m: *const ffi::mjModel,
        scn: *mut ffi::mjvScene,
        maxgeom: c_int,
        con: *mut ffi::mjrContext,
        fontscale: c_int,
    ) -> c_int;
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn rmi_mjr_frame(
        m: *const ffi::mjModel,
        d: *mut ffi::mjData,
        opt: *const ffi::mjvOption,
        pert: *const ffi::mjvPerturb,
        cam: *mut ffi::mjvCamera,
        scn: *mut ffi::mjvScene,
        con: *mut ffi::mjrContext,
        viewport: ffi::mjrRect,
        rgb: *mut u8,
        depth: *mut f32,
        gain: *const f32,
        ngain: c_int,
    ) -> c_int;
}

/// The outcome of a guarded call's return code: MuJoCo's message after an error.
pub(crate) fn guarded(rc: c_int) -> Result<(), String> {
    if rc == 0 {
        return Ok(());
    }
    // SAFETY: the shim returns its thread-local, NUL-terminated message buffer.
    Err(message(unsafe { rmi_mj_error_message() }))
}

extern "C" fn on_warning(msg: *const c_char) {
    let _ = std::panic::catch_unwind(|| {
        let m = message(msg);
        WARNINGS.with(|w| w.borrow_mut().push(m));
    });
}

/// Installs rmi's MuJoCo error and warning handlers (idempotent, thread-safe).
pub fn install() {
    INSTALL.call_once(|| {
        // SAFETY: the hooks are process-global function pointers read by MuJoCo when it
        // raises; they are written exactly once here, before rmi makes any other MuJoCo
        // call (every entry point of the safe layer calls `install` first).
        unsafe {
            rmi_mj_install_error_handler();
            ffi::mju_user_warning = Some(on_warning);
        }
    });
}

/// The warning texts MuJoCo printed on this thread since the last call.
pub fn take_warnings() -> Vec<String> {
    WARNINGS.with(|w| std::mem::take(&mut *w.borrow_mut()))
}
