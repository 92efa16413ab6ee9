//! OpenVINO through the `openvino` crate, the C library loaded at run time (no SDK at build
//! time). It runs the standard-op export (`phasor-export --ops standard`); OpenVINO cannot load
//! onnxruntime custom ops, so a model with `ai.phasornet` nodes is refused with that advice.
//!
//! The library: `OPENVINO_DYLIB_PATH`; a `libopenvino_c.so*` beside the executable or in
//! `../lib`; the `openvino` wheel in this checkout's `.venv`. Inference runs on the CPU device at
//! f32 (`INFERENCE_PRECISION_HINT`): the CPU plugin's default on CPUs with AMX or AVX512-BF16 is
//! bf16, which moves the disparity (docs/deploy.md).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::{ArrayD, ArrayViewD, IxDyn};
use openvino::{Core, DeviceType, ElementType, InferRequest, RwPropertyKey, Shape, Tensor};

use crate::library_search::{Library, Lookup};
use crate::{Options, Result, RuntimeError};

pub const ENV_VAR: &str = "OPENVINO_DYLIB_PATH";

const LIBRARY: Library = Library {
    env_var: ENV_VAR,
    stem: "libopenvino_c.so",
    wheel_dir: "openvino/libs",
};

fn err(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::OpenVino(e.to_string())
}

/// The path of the OpenVINO C library to load.
pub fn find_library() -> Result<PathBuf> {
    match crate::library_search::find(&LIBRARY) {
        Lookup::At(p) => Ok(p),
        Lookup::EnvPathMissing(p) => Err(err(format!(
            "{ENV_VAR} is set to `{}`, but no file is there",
            p.display()
        ))),
        Lookup::NotFound(looked) => Err(err(format!(
            "the OpenVINO C library (libopenvino_c.so) was not found; run `scripts/setup.sh --dev`, which \
             installs the openvino wheel into .venv, or set {ENV_VAR}. Looked in: {}",
            looked
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

/// The C functions the backend calls. openvino-sys binds whatever the library has and panics at
/// the first call to a function it lacks, so a library without them is refused first.
const REQUIRED: [&str; 12] = [
    "ov_core_create",
    "ov_core_set_property",
    "ov_core_read_model",
    "ov_core_compile_model",
    "ov_model_inputs_size",
    "ov_model_outputs_size",
    "ov_compiled_model_create_infer_request",
    "ov_infer_request_set_input_tensor_by_index",
    "ov_infer_request_infer",
    "ov_infer_request_get_output_tensor_by_index",
    "ov_tensor_data",
    "ov_get_last_err_msg",
];

fn check_symbols(lib: &Path) -> std::result::Result<(), String> {
    // SAFETY: opening the library runs its initialisers, as openvino-sys's own load would.
    let library = unsafe { libloading::Library::new(lib) }
        .map_err(|e| format!("cannot load {}: {e}", lib.display()))?;
    let missing: Vec<&str> = REQUIRED
        .iter()
        // SAFETY: the symbol is only looked up, never called or dereferenced.
        .filter(|name| unsafe { library.get::<*const ()>(name.as_bytes()) }.is_err())
        .copied()
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    Err(format!(
        "{} is not OpenVINO's C library (libopenvino_c.so): it lacks {}{}; point {ENV_VAR} at \
         libopenvino_c.so",
        lib.display(),
        missing[..missing.len().min(3)].join(", "),
        if missing.len() > 3 { ", ..." } else { "" }
    ))
}

static LOADED: OnceLock<std::result::Result<PathBuf, String>> = OnceLock::new();

fn load_library() -> Result<()> {
    let lib = match LOADED.get() {
        Some(_) => None,
        None => Some(find_library()?),
    };
    let entry = LOADED.get_or_init(|| {
        let lib = lib.expect("found before the first load");
        check_symbols(&lib)?;
        openvino_sys::library::load_from(&lib)
            .map(|()| lib.clone())
            .map_err(|e| format!("cannot load {}: {e}", lib.display()))
    });
    entry.as_ref().map(|_| ()).map_err(|e| err(e.clone()))
}

/// The first `ai.phasornet` node of the model, as (name, op type); OpenVINO cannot run them.
fn first_custom_node(path: &Path) -> Result<Option<(String, String)>> {
    let model = crate::read_ops(path)?;
    let custom = model
        .graph
        .iter()
        .flat_map(|g| &g.node)
        .find(|n| n.domain.as_deref() == Some(phasor_ops::DOMAIN));
    Ok(custom.map(|n| {
        (
            n.name.clone().unwrap_or_default(),
            n.op_type.clone().unwrap_or_default(),
        )
    }))
}

/// Whether the model has `ai.phasornet` nodes (a custom-op export), which OpenVINO cannot run.
pub fn uses_custom_ops(path: &Path) -> Result<bool> {
    Ok(first_custom_node(path)?.is_some())
}

/// Refuses a custom-op export before OpenVINO's reader fails on it less clearly.
fn check_standard_ops(path: &Path) -> Result<()> {
    match first_custom_node(path)? {
        Some((name, op)) => Err(RuntimeError::Model {
            path: path.to_path_buf(),
            message: format!(
                "node `{name}` is the custom op {}.{op}, which OpenVINO cannot run; export with \
                 `phasor-export --ops standard` for OpenVINO",
                phasor_ops::DOMAIN
            ),
        }),
        None => Ok(()),
    }
}

pub struct OpenVinoSession {
    request: InferRequest,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
}

// SAFETY: an infer request is used by one thread at a time (`run` takes `&mut self`); OpenVINO's
// objects are reference-counted handles that may move between threads.
unsafe impl Send for OpenVinoSession {}

impl OpenVinoSession {
    pub fn load(path: &Path, opts: &Options) -> Result<OpenVinoSession> {
        check_standard_ops(path)?;
        load_library()?;
        let mut core = Core::new().map_err(err)?;
        let cpu = DeviceType::CPU;
        core.set_property(&cpu, &RwPropertyKey::HintInferencePrecision, "f32")
            .map_err(err)?;
        if opts.threads > 0 {
            core.set_property(
                &cpu,
                &RwPropertyKey::InferenceNumThreads,
                &opts.threads.to_string(),
            )
            .map_err(err)?;
        }
        let text = path.to_str().ok_or_else(|| RuntimeError::Model {
            path: path.to_path_buf(),
            message: "OpenVINO takes UTF-8 paths only".into(),
        })?;
        let model = core
            .read_model_from_file(text, "")
            .map_err(|e| RuntimeError::Model {
                path: path.to_path_buf(),
                message: format!("OpenVINO: {e}"),
            })?;
        let names =
            |n: usize,
             get: &dyn Fn(
                usize,
            )
                -> std::result::Result<openvino::Node, openvino::InferenceError>| {
                (0..n)
                    .map(|i| get(i).and_then(|node| node.get_name()).map_err(err))
                    .collect::<Result<Vec<String>>>()
            };
        let inputs = names(model.get_inputs_len().map_err(err)?, &|i| {
            model.get_input_by_index(i)
        })?;
        let outputs = names(model.get_outputs_len().map_err(err)?, &|i| {
            model.get_output_by_index(i)
        })?;
        let mut compiled = core.compile_model(&model, cpu).map_err(err)?;
        let request = compiled.create_infer_request().map_err(err)?;
        Ok(OpenVinoSession {
            request,
            inputs,
            outputs,
        })
    }

    pub fn run(&mut self, inputs: &[ArrayViewD<f32>]) -> Result<Vec<ArrayD<f32>>> {
        for (name, a) in self.inputs.iter().zip(inputs) {
            let dims: Vec<i64> = a.shape().iter().map(|&d| d as i64).collect();
            let mut t =
                Tensor::new(ElementType::F32, &Shape::new(&dims).map_err(err)?).map_err(err)?;
            let data = t.get_data_mut::<f32>().map_err(err)?;
            for (d, s) in data.iter_mut().zip(a.iter()) {
                *d = *s;
            }
            self.request.set_tensor(name, &t).map_err(err)?;
        }
        self.request.infer().map_err(err)?;
        self.outputs
            .iter()
            .map(|name| {
                let t = self.request.get_tensor(name).map_err(err)?;
                if t.get_element_type().map_err(err)? != ElementType::F32 {
                    return Err(err(format!(
                        "output `{name}` is not float32; the runtime reads float32 outputs only"
                    )));
                }
                let shape: Vec<usize> = t
                    .get_shape()
                    .map_err(err)?
                    .get_dimensions()
                    .iter()
                    .map(|&d| d as usize)
                    .collect();
                let data = t.get_data::<f32>().map_err(err)?.to_vec();
                ArrayD::from_shape_vec(IxDyn(&shape), data).map_err(err)
            })
            .collect()
    }
}
