//! MuJoCo 2.2.2: the generated FFI and a safe wrapper around it.
//!
//! This module is the only place in the crate with `unsafe` code. [`Model`] is a compiled
//! `mjModel` (from a file or an XML string), [`Data`] its simulation state. MuJoCo's fatal
//! errors become [`MujocoError`] values instead of exiting the process, and simulation
//! warnings (bad qacc, NaN in qpos, ...) are returned by the step that raised them.

mod ffi {
    #![allow(
        non_camel_case_types,
        non_snake_case,
        non_upper_case_globals,
        dead_code
    )]
    #![allow(clippy::all, unused_imports)]
    include!(concat!(env!("OUT_DIR"), "/mujoco_bindings.rs"));
}

mod data;
mod model;

pub use data::Data;
pub use model::{Model, ModelArray};

use std::cell::RefCell;
use std::ffi::CStr;
use std::os::raw::c_char;
use std::sync::Once;

/// An error raised by MuJoCo or by this wrapper.
#[derive(Debug, thiserror::Error)]
pub enum MujocoError {
    /// The XML could not be parsed or compiled; `message` is MuJoCo's own text.
    #[error("MuJoCo could not load model {source_name}: {message}")]
    Load {
        /// The file path, or the name given to an XML string.
        source_name: String,
        /// MuJoCo's error text.
        message: String,
    },
    /// `mju_error` was called (a fatal engine error).
    #[error("MuJoCo error: {0}")]
    Engine(String),
    /// The simulation raised a warning during a step (the state is no longer trustworthy).
    #[error("MuJoCo simulation warning at t={time:.4}: {kind} (info {info})")]
    Simulation {
        /// Which warning, e.g. "bad number in qacc".
        kind: &'static str,
        /// MuJoCo's warning detail (for bad-number warnings: the offending DOF).
        info: i32,
        /// Simulation time when the warning was raised.
        time: f64,
    },
    /// A state vector of the wrong length was passed.
    #[error("{what} has length {got}, the model expects {expected}")]
    Length {
        /// Which vector.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length the model needs.
        expected: usize,
    },
}

/// The MuJoCo library version, e.g. 222 for 2.2.2.
pub fn version() -> i32 {
    // SAFETY: a pure function of the library.
    unsafe { ffi::mj_version() }
}

thread_local! {
    /// The last `mju_error` message raised on this thread, taken by [`take_engine_error`].
    static ENGINE_ERROR: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Installs the error and warning handlers once per process, before any MuJoCo call that can
/// raise them. MuJoCo's default `mju_error` handler calls `exit(1)`.
fn install_handlers() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // SAFETY: the handlers are plain C-ABI functions that never unwind; MuJoCo reads the
        // pointers, which are written exactly once here before any other MuJoCo call of ours.
        unsafe {
            ffi::mju_user_error = Some(on_error);
            ffi::mju_user_warning = Some(on_warning);
        }
    });
}

/// MuJoCo's `mju_error` returns to its caller once a user handler returns. Load-time errors
/// come back through mj_loadXML's error buffer and are safe; an engine error inside a step
/// (e.g. an arena overflow) is reported as [`MujocoError::Engine`] after the call, and the
/// `Data` should be reset before further use.
extern "C" fn on_error(msg: *const c_char) {
    let text = c_text(msg);
    // Never unwind across the FFI: record the error, the caller turns it into a Result.
    let _ = std::panic::catch_unwind(|| {
        ENGINE_ERROR.with(|e| *e.borrow_mut() = Some(text));
    });
}

extern "C" fn on_warning(msg: *const c_char) {
    // Simulation warnings are reported per step through mjData's warning counters; the text
    // MuJoCo prints (first occurrence only) goes to stderr as MuJoCo would print it.
    eprintln!("MuJoCo warning: {}", c_text(msg));
}

fn c_text(msg: *const c_char) -> String {
    if msg.is_null() {
        return String::new();
    }
    // SAFETY: MuJoCo passes a NUL-terminated string valid for the duration of the call.
    unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned()
}

/// Returns and clears the `mju_error` message raised on this thread, if any.
fn take_engine_error() -> Result<(), MujocoError> {
    match ENGINE_ERROR.with(|e| e.borrow_mut().take()) {
        Some(message) => Err(MujocoError::Engine(message)),
        None => Ok(()),
    }
}
