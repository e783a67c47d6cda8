//! The MuJoCo wrapper: the only place in the crate that touches the C API, and the only place
//! with `unsafe` code.
//!
//! - [`Model`] is a compiled model (`mjModel`), loaded from MJCF XML. After loading it is
//!   immutable, so one `Arc<Model>` is shared read-only by every environment on every thread.
//! - [`Data`] is one simulation state (`mjData`). Each environment owns its own; a `Data` holds
//!   an `Arc` to its model, so it can never outlive it.
//! - Joints, sites and actuators are looked up by name ([`Model::joint`], [`Model::site`],
//!   [`Model::actuator`]); nothing in the crate hard-codes a MuJoCo index.
//!
//! The physics backend is chosen at build time ([`backend`] names it): Debian's MuJoCo 2.2.2 by
//! default, MuJoCo 3.3.7 from the PyPI wheel with the `mujoco-3` feature. The bindings of each
//! are generated once from its headers and committed (`bindings_2_2_2.rs`, `bindings_3_3_7.rs`,
//! see `build.rs`). Only API that 2.2.2 and 3.x share is used, so the same code drives both. At
//! load time the library's `mj_version()` is checked against the headers the bindings came
//! from, because struct layouts differ between releases.
//!
//! - [`Renderer`] draws a state with MuJoCo's own offscreen renderer on a headless EGL context
//!   (a GPU's driver, or Mesa's software OpenGL), through a small C shim compiled against the
//!   backend's headers (`render_shim.c`), since the renderer's structs differ between releases.
//!
//! Not here: anything about the kitchen, tasks, observations or actions (see `crate::env`).

mod data;
mod ffi;
mod model;
mod render;

pub use data::{Data, Warning};
pub use model::{Joint, JointKind, Model};
pub use render::{Image, Renderer};

use std::path::PathBuf;

/// What can go wrong in the simulation layer.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("MuJoCo could not load the model {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error(
        "the MuJoCo library loaded at run time is version {library}, but this build's bindings \
         ({backend}) were generated from version {headers} headers, and struct layouts differ \
         between releases. Build the backend that matches the library (default: Debian's \
         libmujoco-dev 2.2.2; `--features mujoco-3` after `scripts/setup.sh --mujoco 3.3.7`), or \
         regenerate the bindings for it (`scripts/regenerate-bindings.sh`, see build.rs)"
    )]
    VersionMismatch { library: i32, headers: i32, backend: &'static str },
    #[error("the model {path} has no {kind} named {name:?}")]
    UnknownName { path: PathBuf, kind: &'static str, name: String },
    #[error("{what} has length {got}, but the model needs {expected}")]
    Length { what: &'static str, expected: usize, got: usize },
    #[error("cannot render headless: {0}")]
    Render(String),
}

/// Where this build's MuJoCo comes from, fixed at build time by the `mujoco-3` feature (or
/// wherever `MUJOCO_LIB_DIR` pointed, when the bindings were regenerated for the default build).
pub const BACKEND_SOURCE: &str = if cfg!(feature = "mujoco-3") {
    "PyPI wheel"
} else if cfg!(feature = "regenerate-bindings") {
    "regenerated bindings"
} else {
    "Debian libmujoco-dev"
};

/// The physics backend this binary runs on, name and version, e.g. "MuJoCo 3.3.7 (PyPI wheel)"
/// or "MuJoCo 2.2.2 (Debian libmujoco-dev)"; the version is the loaded library's own.
pub fn backend() -> String {
    format!("MuJoCo {} ({BACKEND_SOURCE})", library_version_string())
}

/// The version of the MuJoCo library loaded at run time, e.g. 222 for 2.2.2.
pub fn library_version() -> i32 {
    // SAFETY: mj_version takes no arguments and only returns a compiled-in constant.
    unsafe { ffi::mj_version() }
}

/// The version of the headers the bindings were generated from.
pub fn header_version() -> i32 {
    ffi::mjVERSION_HEADER as i32
}

/// The library version as text, e.g. "2.2.2".
pub fn library_version_string() -> String {
    // SAFETY: mj_versionString returns a pointer to a static NUL-terminated string owned by the
    // library; we copy it before returning.
    unsafe { std::ffi::CStr::from_ptr(ffi::mj_versionString()) }
        .to_string_lossy()
        .into_owned()
}

/// Errors unless the loaded library matches the headers the bindings came from.
pub fn check_version() -> Result<(), SimError> {
    let (library, headers) = (library_version(), header_version());
    if library == headers {
        Ok(())
    } else {
        Err(SimError::VersionMismatch { library, headers, backend: BACKEND_SOURCE })
    }
}
