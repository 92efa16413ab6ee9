//! One interface over three ONNX runtimes: tract (pure Rust) and onnxruntime (through `ort`), both
//! with the `ai.phasornet` custom operators registered in-process, and OpenVINO (through the
//! `openvino` crate), which runs the standard-op export.
//!
//! Load a model once, run it on many inputs. tract optimises one plan per input shape on its
//! first run at that shape; onnxruntime is loaded from the library [`ort_library::find`] locates.
//!
//! ```no_run
//! use ndarray::Array4;
//! use phasor_runtime::{Backend, Options, Session};
//!
//! let opts = Options { threads: 2, ..Default::default() };
//! let mut session = Session::load("model.onnx".as_ref(), Backend::Tract, &opts)?;
//! assert_eq!(session.input_names(), ["left", "right"]);
//! // any size: float32 [N, 3, H, W], RGB in 0..255
//! for (h, w) in [(375, 1242), (376, 1241)] {
//!     let left = Array4::<f32>::from_elem((1, 3, h, w), 128.0).into_dyn();
//!     let right = left.clone();
//!     let outputs = session.run(&[left.view(), right.view()])?;
//!     let (name, disparity) = &outputs[0];
//!     assert_eq!((name.as_str(), disparity.shape()), ("disparity", &[1, 1, h, w][..]));
//! }
//! // the same file in onnxruntime, with the ops in-process (no plugin file)
//! let _ort = Session::load("model.onnx".as_ref(), Backend::Ort, &opts)?;
//! # Ok::<(), phasor_runtime::RuntimeError>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::{ArrayD, ArrayViewD, IxDyn};

mod library_search;
pub mod openvino_backend;
mod ort_backend;
pub mod ort_library;
mod tract_backend;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    Tract,
    Ort,
    OpenVino,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Tract => "tract",
            Backend::Ort => "onnxruntime",
            Backend::OpenVino => "openvino",
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Clone, Debug, Default)]
pub struct Options {
    /// Intra-op threads. 0: onnxruntime's default (one per physical core), and for tract one per
    /// available core. tract threads its matrix products (tract-linalg `multithread-mm`).
    pub threads: usize,
    /// The onnxruntime library to load; found by [`ort_library::find`] when unset.
    pub ort_library: Option<PathBuf>,
    /// Record the time of every node, for [`Session::take_profile`]. onnxruntime writes its
    /// profiler's JSON to a temporary file, read and removed by `take_profile`.
    pub profile: bool,
}

/// Time spent in one node of the executed (optimised) graph in the last profiled run.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeTime {
    /// The node's name after the backend's optimisations: the exported name, sometimes with a
    /// suffix (onnxruntime's `_nchwc`, tract's `.conv`) or a generated name for inserted nodes.
    pub node: String,
    /// The kernel's op type as the backend names it (`Conv`, `FusedConv`, `PhaseOnly`, ...).
    pub op: String,
    pub micros: f64,
    /// The bytes of the node's inputs (parameters included) and outputs, each counted once: the
    /// least a pass over them moves. onnxruntime's profile gives the shapes; tract's does not.
    pub bytes: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("cannot read model {}: {message}", path.display())]
    Model { path: PathBuf, message: String },
    #[error(transparent)]
    Library(#[from] ort_library::LibraryError),
    #[error("onnxruntime: {0}")]
    Ort(String),
    #[error("tract: {0}")]
    Tract(String),
    #[error("openvino: {0}")]
    OpenVino(String),
    #[error("input: {0}")]
    Input(String),
}

pub type Result<T, E = RuntimeError> = std::result::Result<T, E>;

/// A run's outputs, named, in the model's output order.
pub type Outputs = Vec<(String, ArrayD<f32>)>;

enum Inner {
    // boxed: a tract session is several times the size of the others
    Tract(Box<tract_backend::TractSession>),
    Ort(ort_backend::OrtSession),
    OpenVino(openvino_backend::OpenVinoSession),
}

/// A model loaded once and run many times.
pub struct Session {
    inner: Inner,
}

impl Session {
    pub fn load(path: &Path, backend: Backend, opts: &Options) -> Result<Session> {
        if !path.is_file() {
            return Err(RuntimeError::Model {
                path: path.to_path_buf(),
                message: if path.is_dir() {
                    "is a directory".into()
                } else if path.exists() {
                    // a FIFO would block the runtime's reader; a device would stream
                    "is not a regular file (a FIFO, socket or device)".into()
                } else {
                    "no such file".into()
                },
            });
        }
        let inner = match backend {
            Backend::Tract => {
                Inner::Tract(Box::new(tract_backend::TractSession::load(path, opts)?))
            }
            Backend::Ort => Inner::Ort(ort_backend::OrtSession::load(path, opts)?),
            Backend::OpenVino => {
                Inner::OpenVino(openvino_backend::OpenVinoSession::load(path, opts)?)
            }
        };
        Ok(Session { inner })
    }

    pub fn backend(&self) -> Backend {
        match self.inner {
            Inner::Tract(_) => Backend::Tract,
            Inner::Ort(_) => Backend::Ort,
            Inner::OpenVino(_) => Backend::OpenVino,
        }
    }

    pub fn input_names(&self) -> &[String] {
        match &self.inner {
            Inner::Tract(s) => &s.inputs,
            Inner::Ort(s) => &s.inputs,
            Inner::OpenVino(s) => &s.inputs,
        }
    }

    pub fn output_names(&self) -> &[String] {
        match &self.inner {
            Inner::Tract(s) => &s.outputs,
            Inner::Ort(s) => &s.outputs,
            Inner::OpenVino(s) => &s.outputs,
        }
    }

    /// The per-node times of the last run of a session loaded with [`Options::profile`]. Ends
    /// profiling (onnxruntime profiles one span per session).
    pub fn take_profile(&mut self) -> Result<Vec<NodeTime>> {
        match &mut self.inner {
            Inner::Tract(s) => s.take_profile(),
            Inner::Ort(s) => s.take_profile(),
            Inner::OpenVino(_) => Err(RuntimeError::OpenVino(
                "no per-node profile: the openvino crate does not expose OpenVINO's profiling info"
                    .into(),
            )),
        }
    }

    /// Runs the model on float32 inputs given in the graph's input order; returns every output,
    /// named, in the graph's output order.
    pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Outputs> {
        let names = self.input_names();
        if inputs.len() != names.len() {
            return Err(RuntimeError::Input(format!(
                "the model takes {} inputs ({}), {} were given",
                names.len(),
                names.join(", "),
                inputs.len()
            )));
        }
        let arrays = match &mut self.inner {
            Inner::Tract(s) => s.run(inputs)?,
            Inner::Ort(s) => s.run(inputs)?,
            Inner::OpenVino(s) => s.run(inputs)?,
        };
        Ok(self.output_names().iter().cloned().zip(arrays).collect())
    }
}

/// The model's op types, domains and imports only (its weights are skipped).
fn read_ops(path: &Path) -> Result<phasor_onnx_proto::ModelOps> {
    use prost::Message;
    let fail = |message: String| RuntimeError::Model {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
    phasor_onnx_proto::ModelOps::decode(bytes.as_slice())
        .map_err(|e| fail(format!("not an ONNX model: {e}")))
}

/// Refuses a model that uses `ai.phasornet` ops without importing the domain at the version the
/// kernels implement. tract's op builders check this per node; onnxruntime cannot (it matches
/// custom kernels by name whatever version the model imports), so its loader calls this first.
fn check_domain_import(path: &Path) -> Result<()> {
    use phasor_ops::{DOMAIN, DOMAIN_VERSION};
    let fail = |message: String| RuntimeError::Model {
        path: path.to_path_buf(),
        message,
    };
    let model = read_ops(path)?;
    let nodes = model.graph.iter().flat_map(|g| &g.node);
    let Some(node) = nodes
        .into_iter()
        .find(|n| n.domain.as_deref() == Some(DOMAIN))
    else {
        return Ok(());
    };
    let imported = model
        .opset_import
        .iter()
        .find(|o| o.domain.as_deref() == Some(DOMAIN))
        .map(|o| o.version.unwrap_or(0));
    let name = node.name.as_deref().unwrap_or("");
    match imported {
        Some(DOMAIN_VERSION) => Ok(()),
        Some(v) => Err(fail(format!(
            "node `{name}`: the model imports {DOMAIN} version {v}; these kernels implement version {DOMAIN_VERSION} only"
        ))),
        None => Err(fail(format!(
            "node `{name}`: op {DOMAIN}.{} is used but the model does not import the {DOMAIN} domain",
            node.op_type.as_deref().unwrap_or("?")
        ))),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn profile_events_sum_per_node() {
        // two runs: only the second (from ts 1000) counts
        let json = r#"[
            {"cat":"Session","name":"model_run","ts":0,"dur":900},
            {"cat":"Node","name":"a/Conv_kernel_time","ts":10,"dur":999,"args":{"op_name":"Conv"}},
            {"cat":"Session","name":"model_run","ts":1000,"dur":900},
            {"cat":"Node","name":"a/Conv_kernel_time","ts":1010,"dur":120,"args":{"op_name":"Conv"}},
            {"cat":"Node","name":"a/Conv_fence_before","ts":1011,"dur":3,"args":{"op_name":"Conv"}},
            {"cat":"Node","name":"b/PhaseOnly_kernel_time","ts":1200,"dur":50,"args":{"op_name":"PhaseOnly"}},
            {"cat":"Node","name":"a/Conv_kernel_time","ts":1300,"dur":80,"args":{"op_name":"Conv"}}
        ]"#;
        let t = super::ort_backend::parse_profile(json).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(
            (t[0].node.as_str(), t[0].op.as_str(), t[0].micros),
            ("a/Conv", "Conv", 200.0)
        );
        assert_eq!((t[1].node.as_str(), t[1].micros), ("b/PhaseOnly", 50.0));
        assert!(super::ort_backend::parse_profile("{not json").is_err());
        assert_eq!(t[0].bytes, None, "no shapes in these events");
    }

    #[test]
    fn profile_events_give_the_bytes_of_a_nodes_inputs_and_outputs() {
        let json = r#"[
            {"cat":"Session","name":"model_run","ts":0,"dur":900},
            {"cat":"Node","name":"a/Add_kernel_time","ts":10,"dur":5,"args":{"op_name":"Add",
             "input_type_shape":[{"float":[1,2,3,4]},{"float":[1]}],
             "output_type_shape":[{"float":[1,2,3,4]}]}},
            {"cat":"Node","name":"b/ArgMax_kernel_time","ts":20,"dur":5,"args":{"op_name":"ArgMax",
             "input_type_shape":[{"float":[2,8]}],"output_type_shape":[{"int64":[2,1]}]}},
            {"cat":"Node","name":"c/X_kernel_time","ts":30,"dur":5,"args":{"op_name":"X",
             "input_type_shape":[{"string":[4]}],"output_type_shape":[{"float":[4]}]}}
        ]"#;
        let t = super::ort_backend::parse_profile(json).unwrap();
        // 24 + 1 floats in, 24 out; 16 floats in, 2 int64 out; a string's size is not known
        assert_eq!(t[0].bytes, Some(49.0 * 4.0));
        assert_eq!(t[1].bytes, Some(16.0 * 4.0 + 2.0 * 8.0));
        assert_eq!(t[2].bytes, None);
    }
}
