//! MuJoCo's process-global error and warning hooks, routed into per-thread records that the safe layer turns into `Error`s.
//!
//! MuJoCo's default error handler prints "Press Enter to exit", waits on stdin and exits
//! the process. [`install`] replaces it, once, before any other MuJoCo call; the handler
//! records the message and returns (it never unwinds into C). Every safe wrapper calls
//! [`take_error`] after a C call that can raise and turns a recorded message into an error.
use std::cell::RefCell;
use std::ffi::CStr;
use std::os::raw::c_char;
use std::sync::Once;

use super::ffi;

thread_local! {
    static LAST_ERROR: RefCell<Option<String>> = const { RefCell::new(None) };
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

extern "C" fn on_error(msg: *const c_char) {
    // Never unwind into C: swallow a (practically impossible) panic while recording.
    let _ = std::panic::catch_unwind(|| {
        let m = message(msg);
        LAST_ERROR.with(|e| {
            let mut e = e.borrow_mut();
            if e.is_none() {
                *e = Some(m);
            }
        });
    });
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
            ffi::mju_user_error = Some(on_error);
            ffi::mju_user_warning = Some(on_warning);
        }
    });
}

/// The error MuJoCo raised on this thread since the last call, if any.
pub fn take_error() -> Option<String> {
    LAST_ERROR.with(|e| e.borrow_mut().take())
}

/// The warning texts MuJoCo printed on this thread since the last call.
pub fn take_warnings() -> Vec<String> {
    WARNINGS.with(|w| std::mem::take(&mut *w.borrow_mut()))
}
