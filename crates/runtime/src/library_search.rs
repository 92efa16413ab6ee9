//! Where a runtime's shared library is, without anyone setting variables by hand: an explicit
//! variable, then beside the executable or in `../lib` (a deployed binary), then, for a binary
//! that still lives in this checkout only, the Python wheel in the checkout's `.venv` that
//! `scripts/setup.sh` installs. A binary copied elsewhere never reaches back into the build tree.

use std::path::{Path, PathBuf};

/// What to look for: the variable that overrides the search, the library's file-name stem
/// (`libonnxruntime.so`, also matched with a version suffix) and the wheel folder holding it.
pub struct Library {
    pub env_var: &'static str,
    pub stem: &'static str,
    pub wheel_dir: &'static str,
}

pub enum Lookup {
    At(PathBuf),
    EnvPathMissing(PathBuf),
    NotFound(Vec<PathBuf>),
}

/// The checkout the binary was built in.
fn checkout() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The checkout's virtual environment, as `scripts/setup.sh` creates it.
fn checkout_venv() -> PathBuf {
    checkout().join(".venv")
}

/// Whether `exe` lies inside the checkout it was built in (its `target/`, say), both resolved.
fn in_checkout(exe: &Path) -> bool {
    match (exe.canonicalize(), checkout().canonicalize()) {
        (Ok(exe), Ok(root)) => exe.starts_with(root),
        _ => false,
    }
}

/// The newest `stem` or `stem.VERSION` in `dir`.
fn versioned_lib_in(dir: &Path, stem: &str) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n == stem
                    || n.strip_prefix(stem).is_some_and(|v| v.starts_with('.'))
                    || Some(n)
                        == stem
                            .strip_suffix(".so")
                            .map(|s| format!("{s}.dylib"))
                            .as_deref()
            })
        })
        .collect();
    found.sort();
    found.pop()
}

fn venv_library(venv: &Path, lib: &Library) -> Option<PathBuf> {
    let mut pythons: Vec<PathBuf> = std::fs::read_dir(venv.join("lib"))
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    pythons.sort();
    pythons
        .iter()
        .rev()
        .find_map(|py| versioned_lib_in(&py.join("site-packages").join(lib.wheel_dir), lib.stem))
}

pub fn find(lib: &Library) -> Lookup {
    if let Some(p) = std::env::var_os(lib.env_var).filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Lookup::At(p)
        } else {
            Lookup::EnvPathMissing(p)
        };
    }
    let mut looked = Vec::new();
    let exe = std::env::current_exe().ok();
    if let Some(exe_dir) = exe.as_ref().and_then(|e| e.parent().map(Path::to_path_buf)) {
        for dir in [exe_dir.clone(), exe_dir.join("../lib")] {
            if let Some(p) = versioned_lib_in(&dir, lib.stem) {
                return Lookup::At(p);
            }
            looked.push(dir);
        }
    }
    if !exe.as_deref().is_some_and(in_checkout) {
        return Lookup::NotFound(looked);
    }
    let venv = checkout_venv();
    if let Some(p) = venv_library(&venv, lib) {
        return Lookup::At(p);
    }
    looked.push(venv.join("lib/python3*/site-packages").join(lib.wheel_dir));
    Lookup::NotFound(looked)
}
