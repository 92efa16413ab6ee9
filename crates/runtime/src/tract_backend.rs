//! tract, pure Rust, with the `ai.phasornet` ops registered through `phasor-ops-tract`.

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
            .and_then(|mut m| {
                phasor_ops_tract::run_pointwise_convs_natively(&mut m)?;
                m.into_decluttered()
            })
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
            .map(|(node, op, micros)| NodeTime {
                node,
                op,
                micros,
                bytes: None,
            })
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
                ArrayD::from_shape_vec(IxDyn(&shape), view.iter().copied().collect()).map_err(err)
            })
            .collect()
    }
}
