//! Finding libonnxruntime without anyone setting variables by hand.
//!
//! Order: `ORT_DYLIB_PATH`; a `libonnxruntime.so*` beside the executable or in `../lib` (a
//! deployed binary); the onnxruntime wheel in this checkout's `.venv` (what `scripts/setup.sh`
//! installs). The crate is built with ort's lowest API level (17), so any onnxruntime from 1.17 on
//! loads; the project tests 1.20 and 1.32.

use std::path::PathBuf;

use crate::library_search::{Library, Lookup};

pub const ENV_VAR: &str = "ORT_DYLIB_PATH";

const LIBRARY: Library = Library {
    env_var: ENV_VAR,
    stem: "libonnxruntime.so",
    wheel_dir: "onnxruntime/capi",
};

#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    #[error("{ENV_VAR} is set to `{0}`, but no file is there")]
    EnvPathMissing(PathBuf),
    #[error(
        "the onnxruntime library (libonnxruntime.so) was not found: set {ENV_VAR} to a \
         libonnxruntime.so of version 1.17 or newer, put one beside this binary or in ../lib, or \
         (in the checkout) run `scripts/setup.sh`, which installs the onnxruntime wheel into .venv. \
         Looked in: {}",
        .0.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NotFound(Vec<PathBuf>),
}

/// The path of the onnxruntime shared library to load.
pub fn find() -> Result<PathBuf, LibraryError> {
    match crate::library_search::find(&LIBRARY) {
        Lookup::At(p) => Ok(p),
        Lookup::EnvPathMissing(p) => Err(LibraryError::EnvPathMissing(p)),
        Lookup::NotFound(looked) => Err(LibraryError::NotFound(looked)),
    }
}
