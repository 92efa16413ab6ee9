//! Finding libonnxruntime without anyone setting variables by hand.
//!
//! Order: `ORT_DYLIB_PATH`; a `libonnxruntime.so*` beside the executable or in `../lib` (a
//! deployed binary); the onnxruntime wheel in this checkout's `.venv` (what `scripts/setup.sh`
//! installs). The crate is built with ort's lowest API level (17), so any onnxruntime from 1.17 on
//! loads; the project tests 1.20 and 1.32.

use std::path::{Path, PathBuf};

pub const ENV_VAR: &str = "ORT_DYLIB_PATH";

#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    #[error("{ENV_VAR} is set to `{0}`, but no file is there")]
    EnvPathMissing(PathBuf),
    #[error(
        "the onnxruntime library (libonnxruntime.so) was not found; run `scripts/setup.sh`, which installs \
         the onnxruntime wheel into .venv, or set {ENV_VAR} to a libonnxruntime.so of version 1.17 or newer. \
         Looked in: {}",
        .0.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NotFound(Vec<PathBuf>),
}

/// The checkout's virtual environment, as `scripts/setup.sh` creates it.
fn checkout_venv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv")
}

fn versioned_lib_in(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n == "libonnxruntime.so"
                    || n.starts_with("libonnxruntime.so.")
                    || n == "libonnxruntime.dylib"
            })
        })
        .collect();
    found.sort();
    found.pop()
}

fn venv_library(venv: &Path) -> Option<PathBuf> {
    let lib = venv.join("lib");
    let mut pythons: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    pythons.sort();
    pythons
        .iter()
        .rev()
        .find_map(|py| versioned_lib_in(&py.join("site-packages/onnxruntime/capi")))
}

/// The path of the onnxruntime shared library to load.
pub fn find() -> Result<PathBuf, LibraryError> {
    if let Some(p) = std::env::var_os(ENV_VAR).filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(LibraryError::EnvPathMissing(p))
        };
    }
    let mut looked = Vec::new();
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        for dir in [exe_dir.clone(), exe_dir.join("../lib")] {
            if let Some(p) = versioned_lib_in(&dir) {
                return Ok(p);
            }
            looked.push(dir);
        }
    }
    let venv = checkout_venv();
    if let Some(p) = venv_library(&venv) {
        return Ok(p);
    }
    looked.push(venv.join("lib/python3*/site-packages/onnxruntime/capi"));
    Err(LibraryError::NotFound(looked))
}
