//! The `phasor` subcommands, one file each, and the arguments they share.

use clap::ValueEnum;
use phasor_runtime::Backend;

use crate::limits;

pub mod bench;
pub mod check;
pub mod color;
pub mod depth;
pub mod eval;
pub mod export;
pub mod infer;
pub mod models;
pub mod rectify;
pub mod synth;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// tract, pure Rust
    Tract,
    /// onnxruntime (the library from the onnxruntime wheel, or ORT_DYLIB_PATH)
    Ort,
    /// OpenVINO on the CPU at f32 (the openvino wheel's library, or OPENVINO_DYLIB_PATH); runs
    /// `phasor-export --ops standard` models
    Openvino,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Backend {
        match b {
            BackendArg::Tract => Backend::Tract,
            BackendArg::Ort => Backend::Ort,
            BackendArg::Openvino => Backend::OpenVino,
        }
    }
}

#[derive(clap::Args)]
pub struct ThreadArgs {
    /// Intra-op threads (0: the backend's default, one per core); at most 4 per core unless
    /// --force-threads
    #[arg(long = "threads", value_name = "T", default_value_t = 0)]
    count: usize,
    /// Allow --threads beyond 4 per core
    #[arg(long)]
    force_threads: bool,
}

impl ThreadArgs {
    /// The thread count, once it is within the limit.
    pub fn checked(&self) -> anyhow::Result<usize> {
        limits::check_threads(self.count, self.force_threads)?;
        Ok(self.count)
    }
}
