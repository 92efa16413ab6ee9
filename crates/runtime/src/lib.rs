//! One interface over two ONNX runtimes: tract (pure Rust) and onnxruntime (through `ort`), both
//! with the `ai.phasornet` custom operators registered in-process.
//!
//! ```no_run
//! use ndarray::ArrayD;
//! use phasor_runtime::{Backend, Options, Session};
//! let mut session = Session::load("model.onnx".as_ref(), Backend::Tract, &Options::default())?;
//! let left = ArrayD::<f32>::zeros(vec![1, 3, 96, 160]);
//! let right = left.clone();
//! let outputs = session.run(&[left.view(), right.view()])?;
//! println!("{} has shape {:?}", outputs[0].0, outputs[0].1.shape());
//! # Ok::<(), phasor_runtime::RuntimeError>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::{ArrayD, ArrayViewD, IxDyn};

pub mod ort_library;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    Tract,
    Ort,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Tract => "tract",
            Backend::Ort => "onnxruntime",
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
    /// Intra-op threads; 0 leaves the backend's default.
    pub threads: usize,
    /// The onnxruntime library to load; found by [`ort_library::find`] when unset.
    pub ort_library: Option<PathBuf>,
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
    #[error("input: {0}")]
    Input(String),
}

pub type Result<T, E = RuntimeError> = std::result::Result<T, E>;

enum Inner {
    Tract(tract_impl::TractSession),
    Ort(ort_impl::OrtSession),
}

/// A model loaded once and run many times.
pub struct Session {
    inner: Inner,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl Session {
    pub fn load(path: &Path, backend: Backend, opts: &Options) -> Result<Session> {
        if !path.is_file() {
            return Err(RuntimeError::Model {
                path: path.to_path_buf(),
                message: "no such file".into(),
            });
        }
        let (inner, inputs, outputs) = match backend {
            Backend::Tract => {
                let s = tract_impl::TractSession::load(path, opts)?;
                let (i, o) = (s.inputs.clone(), s.outputs.clone());
                (Inner::Tract(s), i, o)
            }
            Backend::Ort => {
                let s = ort_impl::OrtSession::load(path, opts)?;
                let (i, o) = (s.inputs.clone(), s.outputs.clone());
                (Inner::Ort(s), i, o)
            }
        };
        Ok(Session {
            inner,
            inputs,
            outputs,
        })
    }

    pub fn backend(&self) -> Backend {
        match self.inner {
            Inner::Tract(_) => Backend::Tract,
            Inner::Ort(_) => Backend::Ort,
        }
    }

    pub fn input_names(&self) -> &[String] {
        &self.inputs
    }

    pub fn output_names(&self) -> &[String] {
        &self.outputs
    }

    /// Runs the model on float32 inputs given in the graph's input order; returns every output,
    /// named, in the graph's output order.
    pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<(String, ArrayD<f32>)>> {
        if inputs.len() != self.inputs.len() {
            return Err(RuntimeError::Input(format!(
                "the model takes {} inputs ({}), {} were given",
                self.inputs.len(),
                self.inputs.join(", "),
                inputs.len()
            )));
        }
        let arrays = match &mut self.inner {
            Inner::Tract(s) => s.run(inputs)?,
            Inner::Ort(s) => s.run(inputs)?,
        };
        Ok(self.outputs.iter().cloned().zip(arrays).collect())
    }
}

mod tract_impl {
    use super::*;
    use tract_onnx::prelude::*;

    pub struct TractSession {
        plan: std::sync::Arc<TypedSimplePlan>,
        pub inputs: Vec<String>,
        pub outputs: Vec<String>,
    }

    fn err(e: impl std::fmt::Display) -> RuntimeError {
        RuntimeError::Tract(e.to_string())
    }

    impl TractSession {
        pub fn load(path: &Path, _opts: &Options) -> Result<TractSession> {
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
            let plan = model
                .into_optimized()
                .and_then(|m| m.into_runnable())
                .map_err(|e| {
                    RuntimeError::Tract(format!("optimising {}: {e:#}", path.display()))
                })?;
            Ok(TractSession {
                plan,
                inputs,
                outputs,
            })
        }

        pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<ArrayD<f32>>> {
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
            let outs = self
                .plan
                .run(tvals)
                .map_err(|e| RuntimeError::Tract(format!("{e:#}")))?;
            outs.iter()
                .map(|t| {
                    let view = t.to_plain_array_view::<f32>().map_err(err)?;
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
        session: OrtRaw,
        pub inputs: Vec<String>,
        pub outputs: Vec<String>,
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
            let mut builder = OrtRaw::builder(env).map_err(err)?;
            if opts.threads > 0 {
                builder = builder.with_intra_threads(opts.threads).map_err(err)?;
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
                session,
                inputs,
                outputs,
            })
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
                    Ok(v.try_extract_array::<f32>().map_err(err)?.to_owned())
                })
                .collect()
        }
    }
}
