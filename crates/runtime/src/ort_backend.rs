//! onnxruntime through `ort`, the library loaded at run time ([`crate::ort_library`]), with the
//! `ai.phasornet` ops registered in-process through `phasor-ops-ort`.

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
                // SharedDomain makes the Arc Send and Sync (see its SAFETY note)
                #[allow(clippy::arc_with_non_send_sync)]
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
            let prefix = std::env::temp_dir().join(format!("phasor-ort-{}", std::process::id()));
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

/// The bytes of a profile event's `[{"float": [1, 32, 120, 160]}, ...]`; `None` where a type
/// or a dimension is not known.
fn tensor_bytes(list: &serde_json::Value) -> Option<f64> {
    let mut total = 0.0;
    for t in list.as_array()? {
        let (ty, dims) = t.as_object()?.iter().next()?;
        let size = match ty.as_str() {
            "float" | "int32" | "uint32" => 4.0,
            "double" | "int64" | "uint64" => 8.0,
            "float16" | "bfloat16" | "int16" | "uint16" => 2.0,
            "int8" | "uint8" | "bool" => 1.0,
            _ => return None,
        };
        let mut n = 1.0;
        for d in dims.as_array()? {
            n *= d.as_f64()?;
        }
        total += n * size;
    }
    Some(total)
}

/// The kernel times of the last run in onnxruntime's profiler JSON (Chrome trace events:
/// a `model_run` event per run, then `<node>_kernel_time` events), summed per node.
pub(crate) fn parse_profile(text: &str) -> std::result::Result<Vec<NodeTime>, String> {
    let events: Vec<serde_json::Value> = serde_json::from_str(text).map_err(|e| e.to_string())?;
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
        let bytes = tensor_bytes(&e["args"]["input_type_shape"])
            .zip(tensor_bytes(&e["args"]["output_type_shape"]))
            .map(|(i, o)| i + o);
        let i = *index.entry(node.to_string()).or_insert_with(|| {
            order.push(NodeTime {
                node: node.to_string(),
                op: op.to_string(),
                micros: 0.0,
                bytes,
            });
            order.len() - 1
        });
        order[i].micros += micros;
    }
    Ok(order)
}
