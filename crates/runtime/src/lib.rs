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
pub mod ort_library;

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

enum Inner {
    Tract(tract_impl::TractSession),
    Ort(ort_impl::OrtSession),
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
                } else {
                    "no such file".into()
                },
            });
        }
        let inner = match backend {
            Backend::Tract => Inner::Tract(tract_impl::TractSession::load(path, opts)?),
            Backend::Ort => Inner::Ort(ort_impl::OrtSession::load(path, opts)?),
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
    pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<(String, ArrayD<f32>)>> {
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

mod tract_impl {
    use super::*;
    use std::collections::HashMap;
    use std::sync::Arc;
    use tract_linalg::multithread::Executor;
    use tract_onnx::prelude::*;
    use tract_onnx::tract_core::plan::SimpleState;
    use tract_onnx::tract_core::runtime::RunOptions;

    /// Plans kept per input shape; a new shape beyond this evicts the oldest.
    const PLANS: usize = 4;

    /// tract chooses its fastest kernels (depthwise convs above all: 13x slower through im2col
    /// at symbolic sizes) only for concrete shapes, so the session keeps the decluttered model
    /// with its symbols and optimises a plan for each input shape it meets.
    pub struct TractSession {
        path: PathBuf,
        model: TypedModel,
        run_options: RunOptions,
        plans: Vec<(Vec<Vec<usize>>, Arc<TypedSimplePlan>)>,
        profile: bool,
        /// The last profiled run's node times: (name, op, micros).
        times: Option<Vec<(String, String, f64)>>,
        pub inputs: Vec<String>,
        pub outputs: Vec<String>,
    }

    fn err(e: impl std::fmt::Display) -> RuntimeError {
        RuntimeError::Tract(e.to_string())
    }

    impl TractSession {
        pub fn load(path: &Path, opts: &Options) -> Result<TractSession> {
            let mut onnx = tract_onnx::onnx();
            phasor_ops_tract::register(&mut onnx);
            let model = onnx.model_for_path(path).map_err(|e| RuntimeError::Model {
                path: path.to_path_buf(),
                message: format!("{e:#}"),
            })?;
            let inputs = model
                .input_outlets()
                .map_err(err)?
                .iter()
                .map(|o| model.node(o.node).name.clone())
                .collect();
            let outputs = model
                .output_outlets()
                .map_err(err)?
                .iter()
                .map(|o| {
                    model
                        .outlet_label(*o)
                        .map(String::from)
                        .unwrap_or_else(|| model.node(o.node).name.clone())
                })
                .collect();
            let model = model
                .into_typed()
                .and_then(|m| m.into_decluttered())
                .map_err(|e| RuntimeError::Tract(format!("typing {}: {e:#}", path.display())))?;
            let threads = match opts.threads {
                0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
                n => n,
            };
            let run_options = RunOptions {
                executor: (threads > 1).then(|| Executor::multithread(threads)),
                ..Default::default()
            };
            Ok(TractSession {
                path: path.to_path_buf(),
                model,
                run_options,
                plans: Vec::new(),
                profile: opts.profile,
                times: None,
                inputs,
                outputs,
            })
        }

        /// The optimised plan for these input shapes: the model's symbols set from them.
        fn plan(&mut self, shapes: &[Vec<usize>]) -> Result<Arc<TypedSimplePlan>> {
            if let Some((_, p)) = self.plans.iter().find(|(s, _)| s == shapes) {
                return Ok(p.clone());
            }
            let mut values: HashMap<Symbol, TDim> = HashMap::new();
            for (i, (outlet, shape)) in self
                .model
                .input_outlets()
                .map_err(err)?
                .iter()
                .zip(shapes)
                .enumerate()
            {
                let fact = self.model.outlet_fact(*outlet).map_err(err)?;
                if fact.rank() != shape.len() {
                    return Err(RuntimeError::Input(format!(
                        "input `{}` has rank {}, the model expects {}",
                        self.inputs[i],
                        shape.len(),
                        fact.rank()
                    )));
                }
                for (d, &n) in fact.shape.iter().zip(shape) {
                    if let TDim::Sym(s) = d {
                        if let Some(prev) = values.insert(s.clone(), TDim::Val(n as i64)) {
                            if prev != TDim::Val(n as i64) {
                                return Err(RuntimeError::Input(format!(
                                    "input `{}`: dimension {s} is {n} here but {prev} in an \
                                     earlier input",
                                    self.inputs[i]
                                )));
                            }
                        }
                    } else if d.to_i64().is_ok_and(|v| v != n as i64) {
                        return Err(RuntimeError::Input(format!(
                            "input `{}` has shape {shape:?}, the model expects {:?}",
                            self.inputs[i], fact.shape
                        )));
                    }
                }
            }
            let plan = self
                .model
                .set_symbols(&values)
                .and_then(|m| m.into_optimized())
                .and_then(|m| m.into_runnable_with_options(&self.run_options))
                .map_err(|e| {
                    RuntimeError::Tract(format!(
                        "optimising {} for inputs {shapes:?}: {e:#}",
                        self.path.display()
                    ))
                })?;
            if self.plans.len() == PLANS {
                self.plans.remove(0);
            }
            self.plans.push((shapes.to_vec(), plan.clone()));
            Ok(plan)
        }

        pub fn take_profile(&mut self) -> Result<Vec<NodeTime>> {
            if !std::mem::take(&mut self.profile) {
                return Err(err(
                    "the session was not loaded with Options::profile, or its profile was taken",
                ));
            }
            let times = self
                .times
                .take()
                .ok_or_else(|| err("no run was profiled"))?;
            Ok(times
                .into_iter()
                .filter(|t| t.2 > 0.0)
                .map(|(node, op, micros)| NodeTime { node, op, micros })
                .collect())
        }

        pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<ArrayD<f32>>> {
            let shapes: Vec<Vec<usize>> = inputs.iter().map(|a| a.shape().to_vec()).collect();
            let plan = self.plan(&shapes)?;
            let tvals: TVec<TValue> = inputs
                .iter()
                .map(|a| {
                    // one copy: from a row-major view straight into tract's tensor
                    let a = a.as_standard_layout();
                    Tensor::from_shape(a.shape(), a.as_slice().expect("standard layout"))
                        .map(|t| t.into_tvalue())
                })
                .collect::<TractResult<_>>()
                .map_err(err)?;
            let outs = if self.profile {
                let mut times: Vec<(String, String, f64)> = plan
                    .model()
                    .nodes()
                    .iter()
                    .map(|n| (n.name.clone(), n.op().name().to_string(), 0.0))
                    .collect();
                let mut state = SimpleState::new(&plan).map_err(err)?;
                let outs = state.run_plan_with_eval(tvals, |ctx, op_state, node, inputs| {
                    let start = std::time::Instant::now();
                    let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, inputs);
                    times[node.id].2 += start.elapsed().as_secs_f64() * 1e6;
                    out
                });
                self.times = Some(times);
                outs
            } else {
                plan.run(tvals)
            }
            .map_err(|e| RuntimeError::Tract(format!("{e:#}")))?;
            outs.iter()
                .zip(&self.outputs)
                .map(|(t, name)| {
                    let view = t.to_plain_array_view::<f32>().map_err(|_| {
                        err(format!(
                            "model {}: output `{name}` is {:?}; the runtime reads float32 outputs only",
                            self.path.display(),
                            t.datum_type()
                        ))
                    })?;
                    let shape = view.shape().to_vec();
                    ArrayD::from_shape_vec(IxDyn(&shape), view.iter().copied().collect())
                        .map_err(err)
                })
                .collect()
        }
    }
}

mod ort_impl {
    use super::*;
    use ort::session::Session as OrtRaw;
    use ort::value::TensorRef;

    pub struct OrtSession {
        path: PathBuf,
        session: OrtRaw,
        pub inputs: Vec<String>,
        pub outputs: Vec<String>,
        profiling: bool,
    }

    fn err(e: impl std::fmt::Display) -> RuntimeError {
        RuntimeError::Ort(e.to_string())
    }

    static ENV: OnceLock<std::result::Result<(ort::environment::Environment, PathBuf), String>> =
        OnceLock::new();

    /// The process-wide onnxruntime environment; the library is loaded once, on first use.
    pub fn environment(opts: &Options) -> Result<&'static ort::environment::Environment> {
        let lib = match &opts.ort_library {
            Some(p) => p.clone(),
            None => match ENV.get() {
                Some(Ok((_, p))) => p.clone(),
                _ => ort_library::find()?,
            },
        };
        let entry = ENV.get_or_init(|| {
            let builder = ort::init_from(&lib).map_err(|e| e.to_string())?;
            builder
                .with_name("phasor")
                .build()
                .map(|env| (env, lib.clone()))
                .map_err(|e| e.to_string())
        });
        match entry {
            Ok((env, _)) => Ok(env),
            Err(e) => Err(RuntimeError::Ort(format!(
                "cannot load {}: {e}",
                lib.display()
            ))),
        }
    }

    /// The process's one `ai.phasornet` domain. onnxruntime records custom domains in a
    /// process-wide schema map: sessions created at once with separate domains of one name collide
    /// ("domain is already exist"), so every session shares this one and creation is serialised.
    struct SharedDomain(std::sync::Arc<ort::operator::OperatorDomain>);
    // SAFETY: the domain is immutable once built; onnxruntime only reads it, from any thread.
    unsafe impl Send for SharedDomain {}
    unsafe impl Sync for SharedDomain {}

    static DOMAIN: OnceLock<std::result::Result<SharedDomain, String>> = OnceLock::new();
    static CREATING: std::sync::Mutex<()> = std::sync::Mutex::new(());

    impl OrtSession {
        pub fn load(path: &Path, opts: &Options) -> Result<OrtSession> {
            check_domain_import(path)?;
            let env = environment(opts)?;
            let domain = DOMAIN
                .get_or_init(|| {
                    phasor_ops_ort::domain()
                        .map(|d| SharedDomain(std::sync::Arc::new(d)))
                        .map_err(|e| e.to_string())
                })
                .as_ref()
                .map_err(|e| RuntimeError::Ort(e.clone()))?
                .0
                .clone();
            let _creating = CREATING.lock().unwrap_or_else(|p| p.into_inner());
            // Memory patterns pre-plan one block per input shape on top of the arena: 3.4 GB
            // peak at 384x1248 with them, 1.9 GB without, at the same speed (docs/performance.md).
            let mut builder = OrtRaw::builder(env)
                .map_err(err)?
                .with_memory_pattern(false)
                .map_err(err)?;
            if opts.threads > 0 {
                builder = builder.with_intra_threads(opts.threads).map_err(err)?;
            }
            if opts.profile {
                // onnxruntime appends a timestamp and `.json` to this prefix
                let prefix =
                    std::env::temp_dir().join(format!("phasor-ort-{}", std::process::id()));
                builder = builder.with_profiling(prefix).map_err(err)?;
            }
            let session = builder
                .with_operators(domain)
                .map_err(err)?
                .commit_from_file(path)
                .map_err(|e| RuntimeError::Model {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })?;
            let inputs = session
                .inputs()
                .iter()
                .map(|o| o.name().to_string())
                .collect();
            let outputs = session
                .outputs()
                .iter()
                .map(|o| o.name().to_string())
                .collect();
            Ok(OrtSession {
                path: path.to_path_buf(),
                session,
                inputs,
                outputs,
                profiling: opts.profile,
            })
        }

        pub fn take_profile(&mut self) -> Result<Vec<NodeTime>> {
            if !std::mem::take(&mut self.profiling) {
                return Err(err(
                    "the session was not loaded with Options::profile, or its profile was taken",
                ));
            }
            let file = PathBuf::from(self.session.end_profiling().map_err(err)?);
            let text = std::fs::read_to_string(&file);
            let _ = std::fs::remove_file(&file);
            let text = text.map_err(|e| err(format!("profile {}: {e}", file.display())))?;
            parse_profile(&text).map_err(|e| err(format!("profile {}: {e}", file.display())))
        }

        pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<ArrayD<f32>>> {
            // onnxruntime reads row-major buffers; a strided view is copied once.
            let contiguous: Vec<ndarray::CowArray<f32, IxDyn>> =
                inputs.iter().map(|a| a.as_standard_layout()).collect();
            let mut values = Vec::with_capacity(inputs.len());
            for (name, a) in self.inputs.iter().zip(&contiguous) {
                let t = TensorRef::from_array_view(a.view()).map_err(err)?;
                values.push((
                    name.as_str(),
                    ort::session::SessionInputValue::from(t.into_dyn()),
                ));
            }
            let outputs = self.session.run(values).map_err(err)?;
            self.outputs
                .iter()
                .map(|name| {
                    let v = outputs
                        .get(name)
                        .ok_or_else(|| RuntimeError::Ort(format!("output `{name}` missing")))?;
                    Ok(v.try_extract_array::<f32>()
                        .map_err(|e| {
                            RuntimeError::Ort(format!(
                                "model {}: output `{name}` is not float32 ({e}); the runtime reads float32 outputs only",
                                self.path.display()
                            ))
                        })?
                        .to_owned())
                })
                .collect()
        }
    }

    /// The kernel times of the last run in onnxruntime's profiler JSON (Chrome trace events:
    /// a `model_run` event per run, then `<node>_kernel_time` events), summed per node.
    pub(crate) fn parse_profile(text: &str) -> std::result::Result<Vec<NodeTime>, String> {
        let events: Vec<serde_json::Value> =
            serde_json::from_str(text).map_err(|e| e.to_string())?;
        let last_run = events
            .iter()
            .filter(|e| e["name"] == "model_run")
            .filter_map(|e| e["ts"].as_f64())
            .fold(f64::NEG_INFINITY, f64::max);
        let mut order: Vec<NodeTime> = Vec::new();
        let mut index = std::collections::HashMap::new();
        for e in events
            .iter()
            .filter(|e| e["ts"].as_f64().is_some_and(|t| t >= last_run))
        {
            let (Some("Node"), Some(name)) = (e["cat"].as_str(), e["name"].as_str()) else {
                continue;
            };
            let Some(node) = name.strip_suffix("_kernel_time") else {
                continue;
            };
            let micros = e["dur"].as_f64().unwrap_or(0.0);
            let op = e["args"]["op_name"].as_str().unwrap_or("?");
            let i = *index.entry(node.to_string()).or_insert_with(|| {
                order.push(NodeTime {
                    node: node.to_string(),
                    op: op.to_string(),
                    micros: 0.0,
                });
                order.len() - 1
            });
            order[i].micros += micros;
        }
        Ok(order)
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
        let t = super::ort_impl::parse_profile(json).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(
            (t[0].node.as_str(), t[0].op.as_str(), t[0].micros),
            ("a/Conv", "Conv", 200.0)
        );
        assert_eq!((t[1].node.as_str(), t[1].micros), ("b/PhaseOnly", 50.0));
        assert!(super::ort_impl::parse_profile("{not json").is_err());
    }
}
