//! What `phasor check` certifies, and the model surgery it needs.
//!
//! Every op of a PhasorNet graph is continuous in its inputs except one kind: a peak choice, the
//! argmax that centres the d_init window (`ai.phasornet.SoftArgmin` with `window` > 0, or the
//! `ArgMax` of its standard form). Where a volume's two largest hypotheses are within rounding of
//! each other, two correct runtimes that sum in other orders pick different peaks, and d_init (and
//! the disparity refined from it) jumps by up to the distance between them. So the certificate
//! splits the model at each peak choice's volume:
//! 1. the volume itself, from each runtime, within the tolerance `t` of its scale;
//! 2. the model cut there (the volume an input, fed the reference's), every output within `t`
//!    everywhere: given one volume, the runtimes compute one function;
//! 3. the peaks: where the reference volume's top two differ by more than `2 t max|V|`, a volume
//!    that passed 1 has the same argmax (each entry moved by at most `t max|V|`), so only the
//!    positions with a smaller gap, the ambiguous ones, may flip. A flip elsewhere fails;
//! 4. end to end, every output within `t`, except that a run whose peaks flipped (at ambiguous
//!    positions) reports the outputs downstream of the flips apart: 2 and 3 certify them;
//! 5. each custom node of the model against its standard-op decomposition, in onnxruntime, on
//!    the inputs the model gives it: tract and onnxruntime run one kernel, so 1-4 alone cannot
//!    see a kernel's own error.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use anyhow::{bail, Context, Result};
use ndarray::{ArrayD, ArrayViewD, IxDyn};
use phasor_graph::{DType, Dim, Graph};
use phasor_onnx_proto::{self as pb, prost::Message};
use phasor_ops::{Attrs, DOMAIN};
use phasor_ops_onnx::OpForm;
use phasor_runtime::{Backend, Options, Session};

/// The largest model file read (protobuf's own limit on a message).
const MAX_MODEL_BYTES: u64 = 2 << 30;

pub fn read_model(path: &Path) -> Result<pb::ModelProto> {
    let bytes = phasor_io::read_input(path, MAX_MODEL_BYTES)
        .with_context(|| format!("reading {}", path.display()))?;
    let model = pb::ModelProto::decode(bytes.as_slice())
        .with_context(|| format!("{}: not an ONNX model", path.display()))?;
    let graph = model
        .graph
        .as_ref()
        .with_context(|| format!("{}: the model has no graph", path.display()))?;
    if let Some(t) = graph
        .initializer
        .iter()
        .find(|t| !t.external_data.is_empty())
    {
        bail!(
            "{}: initializer `{}` is stored in an external file; check needs the weights inside the model",
            path.display(),
            t.name.as_deref().unwrap_or("")
        );
    }
    Ok(model)
}

fn graph(m: &pb::ModelProto) -> &pb::GraphProto {
    m.graph.as_ref().expect("read_model checks the graph")
}

fn graph_mut(m: &mut pb::ModelProto) -> &mut pb::GraphProto {
    m.graph.as_mut().expect("read_model checks the graph")
}

fn node_name(n: &pb::NodeProto) -> &str {
    n.name.as_deref().unwrap_or("")
}

fn attr<'a>(n: &'a pb::NodeProto, name: &str) -> Option<&'a pb::AttributeProto> {
    n.attribute.iter().find(|a| a.name.as_deref() == Some(name))
}

/// A node whose output jumps where the largest value of its input along axis 1 changes hands.
#[derive(Clone, Debug)]
pub struct PeakChoice {
    pub node: String,
    /// The tensor the choice is made over, `[N, D, ...]`.
    pub volume: String,
}

/// Whether the node is `ai.phasornet.SoftArgmin` with a window, a peak choice of its own.
fn windowed_soft_argmin(n: &pb::NodeProto) -> bool {
    n.domain.as_deref() == Some(DOMAIN)
        && n.op_type.as_deref() == Some("SoftArgmin")
        && attr(n, "window").and_then(|a| a.i).unwrap_or(0) > 0
}

/// The model's peak choices, in graph order, one per volume.
pub fn peak_choices(m: &pb::ModelProto) -> Result<Vec<PeakChoice>> {
    let mut found: Vec<PeakChoice> = Vec::new();
    for n in &graph(m).node {
        let domain = n.domain.as_deref().unwrap_or("");
        let op = n.op_type.as_deref().unwrap_or("");
        let chooses = match (domain, op) {
            (DOMAIN, "SoftArgmin") => windowed_soft_argmin(n),
            ("" | "ai.onnx", "ArgMax" | "ArgMin") => {
                let axis = attr(n, "axis").and_then(|a| a.i).unwrap_or(0);
                if axis != 1 {
                    bail!(
                        "node `{}`: {op} over axis {axis}; check splits at peak choices over axis 1 (the hypotheses)",
                        node_name(n)
                    );
                }
                true
            }
            _ => false,
        };
        if let (true, Some(volume)) = (chooses, n.input.first()) {
            if !found.iter().any(|c| &c.volume == volume) {
                found.push(PeakChoice {
                    node: node_name(n).to_string(),
                    volume: volume.clone(),
                });
            }
        }
    }
    Ok(found)
}

/// The names of the graph's outputs that depend on any of `from`.
pub fn downstream_outputs(m: &pb::ModelProto, from: &[String]) -> HashSet<String> {
    let mut reached: HashSet<&str> = from.iter().map(String::as_str).collect();
    // ONNX lists nodes in topological order
    for n in &graph(m).node {
        if n.input.iter().any(|i| reached.contains(i.as_str())) {
            reached.extend(n.output.iter().map(String::as_str));
        }
    }
    graph(m)
        .output
        .iter()
        .filter_map(|o| o.name.clone())
        .filter(|o| reached.contains(o.as_str()))
        .collect()
}

fn float_info(name: &str, dims: Option<&[usize]>) -> pb::ValueInfoProto {
    let shape = dims.map(|d| pb::TensorShapeProto {
        dim: d
            .iter()
            .map(|&v| pb::tensor_shape_proto::Dimension {
                value: Some(pb::tensor_shape_proto::dimension::Value::DimValue(v as i64)),
                denotation: None,
            })
            .collect(),
    });
    pb::ValueInfoProto {
        name: Some(name.to_string()),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: Some(pb::DataType::Float as i32),
                shape,
            })),
            denotation: None,
        }),
        doc_string: None,
        metadata_props: Vec::new(),
    }
}

/// The model with `names` (float32 tensors it computes) also as outputs, after its own.
pub fn with_outputs(m: &pb::ModelProto, names: &[String]) -> pb::ModelProto {
    let mut m = m.clone();
    let g = graph_mut(&mut m);
    for name in names {
        if !g.output.iter().any(|o| o.name.as_ref() == Some(name)) {
            g.output.push(float_info(name, None));
        }
    }
    m
}

/// The model with each volume of `volumes` an input (after the model's own inputs) instead of
/// computed, and the nodes that only fed the volumes dropped. The inputs take the concrete shapes
/// of this run (`input_shapes`, in order), and shape hints go, so that the runtimes infer every
/// shape from them: tract cannot prove a new symbolic input's size equal to the padded image's.
pub fn cut_at(
    m: &pb::ModelProto,
    volumes: &[(String, Vec<usize>)],
    input_shapes: &[Vec<usize>],
) -> Result<pb::ModelProto> {
    let mut m = m.clone();
    let g = graph_mut(&mut m);
    let initialized: HashSet<String> = g
        .initializer
        .iter()
        .filter_map(|t| t.name.clone())
        .collect();
    let inputs: Vec<&mut pb::ValueInfoProto> = g
        .input
        .iter_mut()
        .filter(|i| !initialized.contains(i.name.as_deref().unwrap_or("")))
        .collect();
    if inputs.len() != input_shapes.len() {
        bail!(
            "the model has {} inputs, {} shapes were given",
            inputs.len(),
            input_shapes.len()
        );
    }
    for (i, shape) in inputs.into_iter().zip(input_shapes) {
        *i = float_info(i.name.as_deref().unwrap_or(""), Some(shape));
    }
    for (volume, shape) in volumes {
        let producer = g
            .node
            .iter_mut()
            .find(|n| n.output.contains(volume))
            .with_context(|| format!("no node computes `{volume}`"))?;
        for o in producer
            .output
            .iter_mut()
            .filter(|o| o.as_str() == volume.as_str())
        {
            o.clear(); // an omitted output, as ONNX writes one
        }
        g.input.push(float_info(volume, Some(shape)));
    }
    g.value_info.clear();
    for o in &mut g.output {
        *o = float_info(o.name.as_deref().unwrap_or(""), None);
    }
    // keep what the outputs need
    let mut live: HashSet<String> = g.output.iter().filter_map(|o| o.name.clone()).collect();
    let mut keep = vec![false; g.node.len()];
    for (k, n) in g.node.iter().enumerate().rev() {
        if n.output.iter().any(|o| !o.is_empty() && live.contains(o)) {
            keep[k] = true;
            live.extend(n.input.iter().filter(|i| !i.is_empty()).cloned());
        }
    }
    let mut k = 0;
    g.node.retain(|_| {
        k += 1;
        keep[k - 1]
    });
    g.initializer
        .retain(|t| live.contains(t.name.as_deref().unwrap_or("")));
    Ok(m)
}

/// Per position of a volume `[N, D, ...]`: the first index of the largest value (as ArgMax and
/// the SoftArgmin kernel take it) and the gap to the second largest.
pub fn peaks_and_gaps(v: &ArrayViewD<f32>) -> (Vec<usize>, Vec<f32>) {
    let (n, d) = (v.shape()[0], v.shape()[1]);
    let hw: usize = v.shape()[2..].iter().product();
    let data = v.as_standard_layout();
    let data = data.as_slice().expect("standard layout");
    let (mut peaks, mut gaps) = (Vec::with_capacity(n * hw), Vec::with_capacity(n * hw));
    for item in 0..n {
        for p in 0..hw {
            let (mut best, mut at, mut second) = (f32::NEG_INFINITY, 0, f32::NEG_INFINITY);
            for k in 0..d {
                let x = data[(item * d + k) * hw + p];
                if x > best {
                    (second, best, at) = (best, x, k);
                } else if x > second {
                    second = x;
                }
            }
            peaks.push(at);
            gaps.push(best - second);
        }
    }
    (peaks, gaps)
}

/// A comparison of one tensor: the largest and mean |difference|, its share of the reference's
/// max |value|, and where the largest is.
#[derive(Clone, Debug)]
pub struct Diff {
    pub max: f64,
    pub mean: f64,
    pub relative: f64,
    pub at: Vec<usize>,
}

/// `a` against the reference `b`; a NaN on either side is an infinite difference.
pub fn diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> Result<Diff> {
    if a.shape() != b.shape() {
        bail!(
            "shape {:?} against the reference's {:?}",
            a.shape(),
            b.shape()
        );
    }
    let (mut max, mut at, mut sum) = (0f64, 0usize, 0f64);
    for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
        let d = (*x as f64 - *y as f64).abs();
        let d = if d.is_nan() { f64::INFINITY } else { d };
        sum += d;
        if d > max || i == 0 {
            (max, at) = (d, i);
        }
    }
    let scale = scale_of(b).max(f64::MIN_POSITIVE);
    Ok(Diff {
        max,
        mean: sum / b.len().max(1) as f64,
        relative: max / scale,
        at: unravel(at, b.shape()),
    })
}

/// max |value| of a tensor.
pub fn scale_of(b: &ArrayD<f32>) -> f64 {
    b.iter().fold(0f64, |m, v| m.max(v.abs() as f64))
}

/// The multi-index of flat position `at` in a row-major `shape`.
pub fn unravel(mut at: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (i, &d) in shape.iter().enumerate().rev() {
        if d > 0 {
            idx[i] = at % d;
            at /= d;
        }
    }
    idx
}

/// A node's attributes as the kernels read them.
struct NodeAttrs<'a>(&'a pb::NodeProto);

impl NodeAttrs<'_> {
    fn typed(
        &self,
        name: &str,
        want: pb::AttributeType,
    ) -> Result<Option<&pb::AttributeProto>, String> {
        match attr(self.0, name) {
            None => Ok(None),
            Some(a) if a.r#type == Some(want as i32) => Ok(Some(a)),
            Some(a) => {
                let found = a
                    .r#type
                    .and_then(|t| pb::AttributeType::try_from(t).ok())
                    .map(|t| format!("{t:?}").to_uppercase())
                    .unwrap_or_else(|| "UNDEFINED".into());
                let want = format!("{want:?}").to_uppercase();
                Err(phasor_ops::wrong_type(&found, &want))
            }
        }
    }
}

impl Attrs for NodeAttrs<'_> {
    fn float(&self, name: &str) -> Result<Option<f32>, String> {
        Ok(self
            .typed(name, pb::AttributeType::Float)?
            .map(|a| a.f.unwrap_or(0.0)))
    }
    fn int(&self, name: &str) -> Result<Option<i64>, String> {
        Ok(self
            .typed(name, pb::AttributeType::Int)?
            .map(|a| a.i.unwrap_or(0)))
    }
    fn string(&self, name: &str) -> Result<Option<String>, String> {
        self.typed(name, pb::AttributeType::String)?
            .map(|a| {
                String::from_utf8(a.s.clone().unwrap_or_default())
                    .map_err(|_| "is not UTF-8".to_string())
            })
            .transpose()
    }
}

/// A float32 initializer's values.
fn initializer_values(t: &pb::TensorProto) -> Result<ArrayD<f32>> {
    let name = t.name.as_deref().unwrap_or("");
    if t.data_type != Some(pb::DataType::Float as i32) {
        bail!("initializer `{name}` is not float32");
    }
    let shape: Vec<usize> = t.dims.iter().map(|&d| d.max(0) as usize).collect();
    let values: Vec<f32> = match &t.raw_data {
        Some(raw) => raw
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        None => t.float_data.clone(),
    };
    ArrayD::from_shape_vec(IxDyn(&shape), values)
        .with_context(|| format!("initializer `{name}`: its data does not fill its dims"))
}

/// One custom node held to its standard-op form.
#[derive(Clone, Debug)]
pub struct NodeCheck {
    pub node: String,
    pub op_type: String,
    /// The worst of its outputs, relative to its bound.
    pub diff: Diff,
    /// The bound on `diff.max`: [`node_bound`].
    pub bound: f64,
}

/// Positions (N x H x W of the model's input) per capture run: a run holds every tensor that its
/// nodes read and write, tens of them at full resolution.
const CAPTURE_PIXELS: usize = 1 << 17;

/// The bound on a custom node's kernel against its standard form, the largest of: `tol` of the
/// kernel output's max |value| (`scale`); 8 times the standard form's own spread under 1-ulp
/// noise on its inputs (the formula's sensitivity to rounding: PhaseOnly's F / |F| amplifies it
/// at frequencies of small |F|); and 8 sqrt(`terms`) float32 ulps of the scale (the rounding of
/// sums of that many terms, which grows with a transform's length and which input noise does not
/// show: the DFT-matrix form rounds its twiddles once for all inputs). Both sides are float32
/// evaluations of one formula; 8 is the twin tests' allowance for an order that rounds a few
/// times worse than the one measured (tests/python/test_twin.py).
pub fn node_bound(tol: f64, scale: f64, spread: f64, terms: usize) -> f64 {
    let ulp = f32::EPSILON as f64 / 2.0;
    (tol * scale)
        .max(8.0 * spread)
        .max(8.0 * (terms as f64).sqrt() * ulp * scale)
}

/// The array with each value moved by one float32 ulp, up or down by a seeded stream.
fn nudged(x: &ArrayD<f32>, rng: &mut phasor_io::XorShift) -> ArrayD<f32> {
    x.mapv(|v| {
        if rng.unit_f64() < 0.5 {
            v.next_up()
        } else {
            v.next_down()
        }
    })
}

/// Step 5: every `ai.phasornet` node of `m` run as its standard decomposition, in onnxruntime, on
/// the inputs one onnxruntime run of `m` on `inputs` gives it, against the kernel's outputs in
/// that run. Nodes are captured in groups of about [`CAPTURE_PIXELS`] positions' worth, one run
/// of the model per group.
pub fn check_nodes(
    m: &pb::ModelProto,
    inputs: &[ArrayViewD<f32>],
    tol: f64,
    opts: &Options,
    dir: &Path,
) -> Result<Vec<NodeCheck>> {
    let g = graph(m);
    let custom: Vec<&pb::NodeProto> = g
        .node
        .iter()
        .filter(|n| n.domain.as_deref() == Some(DOMAIN))
        .collect();
    if custom.is_empty() {
        return Ok(Vec::new());
    }
    let pixels: usize = inputs
        .first()
        .map(|x| {
            x.shape()
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != 1)
                .map(|(_, d)| d)
                .product()
        })
        .unwrap_or(1);
    let groups = pixels.div_ceil(CAPTURE_PIXELS).clamp(1, custom.len());
    let per_group = custom.len().div_ceil(groups);
    let mut checks = Vec::new();
    for group in custom.chunks(per_group) {
        checks.extend(check_group(m, group, inputs, tol, opts, dir)?);
    }
    Ok(checks)
}

fn check_group(
    m: &pb::ModelProto,
    custom: &[&pb::NodeProto],
    inputs: &[ArrayViewD<f32>],
    tol: f64,
    opts: &Options,
    dir: &Path,
) -> Result<Vec<NodeCheck>> {
    let g = graph(m);
    let initializers: HashMap<&str, &pb::TensorProto> = g
        .initializer
        .iter()
        .map(|t| (t.name.as_deref().unwrap_or(""), t))
        .collect();
    let graph_inputs: Vec<String> = g
        .input
        .iter()
        .filter_map(|i| i.name.clone())
        .filter(|n| !initializers.contains_key(n.as_str()))
        .collect();
    // every tensor these nodes read or write, captured in one run
    let mut wanted: Vec<String> = Vec::new();
    for n in custom {
        for t in n.input.iter().chain(&n.output) {
            let known = initializers.contains_key(t.as_str()) || graph_inputs.contains(t);
            if !t.is_empty() && !known && !wanted.contains(t) {
                wanted.push(t.clone());
            }
        }
    }
    let capture = dir.join("capture.onnx");
    phasor_io::write_atomic(&capture, &with_outputs(m, &wanted).encode_to_vec())?;
    let mut run = Session::load(&capture, Backend::Ort, opts)?.run(inputs)?;
    let own = run.len() - wanted.len();
    let mut values: HashMap<String, ArrayD<f32>> = run.split_off(own).into_iter().collect();
    drop(run);
    for (name, x) in graph_inputs.iter().zip(inputs) {
        values.insert(name.clone(), x.to_owned());
    }
    for n in custom {
        for t in &n.input {
            if let (false, Some(init)) = (values.contains_key(t), initializers.get(t.as_str())) {
                values.insert(t.clone(), initializer_values(init)?);
            }
        }
    }
    // the standard forms of all of them, in one graph
    let mut sg = Graph::new("standard_forms");
    let mut feeds: Vec<&str> = Vec::new();
    let mut outputs: Vec<(usize, &str)> = Vec::new(); // (node, captured output)
    for (k, n) in custom.iter().enumerate() {
        let mut args = Vec::new();
        for (j, t) in n.input.iter().enumerate() {
            let x = values.get(t).with_context(|| {
                format!("node `{}`: tensor `{t}` was not captured", node_name(n))
            })?;
            let dims: Vec<Dim> = x.shape().iter().map(|&d| Dim::from(d)).collect();
            args.push(sg.input(&format!("n{k}.in{j}"), DType::F32, &dims)?);
            feeds.push(t);
        }
        let op = n.op_type.as_deref().unwrap_or("");
        let ys = phasor_ops_onnx::emit_node(op, &NodeAttrs(n), &mut sg, &args, OpForm::Standard)
            .with_context(|| {
                format!(
                    "node `{}`: {DOMAIN}.{op} is not an op of these kernels",
                    node_name(n)
                )
            })?
            .map_err(|e| anyhow::anyhow!("node `{}`: {e}", node_name(n)))?;
        for (y, name) in ys.into_iter().zip(&n.output) {
            sg.output(y, &format!("n{k}.out{}", outputs.len()))?;
            outputs.push((k, name));
        }
    }
    let path = dir.join("standard_forms.onnx");
    crate::save_model(&sg, &path)?;
    let mut session = Session::load(&path, Backend::Ort, opts)?;
    let views: Vec<ArrayViewD<f32>> = feeds.iter().map(|t| values[*t].view()).collect();
    let got = session.run(&views)?;
    let mut rng = phasor_io::XorShift::new(0x5EED);
    let spread = {
        let noisy: Vec<ArrayD<f32>> = feeds
            .iter()
            .map(|t| nudged(&values[*t], &mut rng))
            .collect();
        let views: Vec<ArrayViewD<f32>> = noisy.iter().map(|x| x.view()).collect();
        session.run(&views)?
    };
    let mut checks: Vec<NodeCheck> = Vec::new();
    for (((_, y), (_, y2)), &(k, name)) in got.iter().zip(&spread).zip(&outputs) {
        let n = custom[k];
        let kernel = &values[name];
        let d =
            diff(y, kernel).with_context(|| format!("node `{}` output `{name}`", node_name(n)))?;
        // a peak choice jumps under noise: it has no spread to measure, and on one input both
        // forms take the same first largest
        let spread = if windowed_soft_argmin(n) {
            0.0
        } else {
            diff(y2, y)?.max
        };
        let shapes: Vec<&[usize]> = n.input.iter().map(|t| values[t].shape()).collect();
        let terms =
            phasor_ops::summed_terms(n.op_type.as_deref().unwrap_or(""), &NodeAttrs(n), &shapes)
                .unwrap_or(1);
        let b = node_bound(tol, scale_of(kernel), spread, terms);
        let worse = |c: &NodeCheck| d.max / b > c.diff.max / c.bound;
        match checks.last_mut() {
            Some(c) if c.node == node_name(n) => {
                if worse(c) {
                    (c.diff, c.bound) = (d, b);
                }
            }
            _ => checks.push(NodeCheck {
                node: node_name(n).to_string(),
                op_type: n.op_type.clone().unwrap_or_default(),
                diff: d,
                bound: b,
            }),
        }
    }
    Ok(checks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasor_ops_onnx::soft_argmin;

    /// x [1, 4, 2, 2] -> a = LeakyRelu(x) -> v = a + a -> SoftArgmin(v, window) as `disparity`;
    /// and x -> LeakyRelu -> `side`, which does not read v.
    fn model(form: OpForm, window: u32) -> pb::ModelProto {
        let mut g = Graph::new("cut");
        let dims: Vec<Dim> = [1usize, 4, 2, 2].iter().map(|&d| Dim::from(d)).collect();
        let x = g.input("x", DType::F32, &dims).unwrap();
        let a = g.leaky_relu(x, 0.1).unwrap();
        let v = g.add(a, a).unwrap();
        let d = soft_argmin(&mut g, v, 1.0, window, form).unwrap();
        g.output(d, "disparity").unwrap();
        let s = g.leaky_relu(x, 0.2).unwrap();
        g.output(s, "side").unwrap();
        g.to_model().unwrap()
    }

    fn volume_of(m: &pb::ModelProto) -> String {
        let c = peak_choices(m).unwrap();
        assert_eq!(c.len(), 1, "{c:?}");
        c[0].volume.clone()
    }

    #[test]
    fn peaks_take_the_first_largest_and_gaps_the_distance_to_the_next() {
        // positions 0 and 1 of a [1, 3, 1, 2] volume: (1, 3, 3) and (5, 2, 4)
        let v = ArrayD::from_shape_vec(IxDyn(&[1, 3, 1, 2]), vec![1.0, 5.0, 3.0, 2.0, 3.0, 4.0])
            .unwrap();
        let (peaks, gaps) = peaks_and_gaps(&v.view());
        assert_eq!(peaks, [1, 0]);
        assert_eq!(gaps, [0.0, 1.0]);
    }

    #[test]
    fn a_windowed_soft_argmin_and_an_argmax_are_peak_choices_and_a_plain_one_is_not() {
        assert!(peak_choices(&model(OpForm::Custom, 0)).unwrap().is_empty());
        let custom = model(OpForm::Custom, 1);
        let standard = model(OpForm::Standard, 1);
        for m in [&custom, &standard] {
            let v = volume_of(m);
            let producer = graph(m).node.iter().find(|n| n.output.contains(&v));
            assert_eq!(producer.unwrap().op_type.as_deref(), Some("Add"));
        }
        // an ArgMax over another axis is not a choice among hypotheses
        let mut other = standard.clone();
        let argmax = graph_mut(&mut other)
            .node
            .iter_mut()
            .find(|n| n.op_type.as_deref() == Some("ArgMax"))
            .unwrap();
        argmax
            .attribute
            .iter_mut()
            .find(|a| a.name.as_deref() == Some("axis"))
            .unwrap()
            .i = Some(2);
        let e = peak_choices(&other).unwrap_err().to_string();
        assert!(e.contains("ArgMax over axis 2"), "{e}");
    }

    #[test]
    fn only_the_outputs_that_read_the_volume_are_downstream() {
        let m = model(OpForm::Custom, 1);
        let down = downstream_outputs(&m, &[volume_of(&m)]);
        assert_eq!(down, HashSet::from(["disparity".to_string()]));
    }

    #[test]
    fn a_cut_feeds_the_volume_at_concrete_shapes_and_drops_what_only_fed_it() {
        for form in [OpForm::Custom, OpForm::Standard] {
            let m = model(form, 1);
            let v = volume_of(&m);
            let cut = cut_at(&m, &[(v.clone(), vec![1, 4, 2, 2])], &[vec![1, 4, 2, 2]]).unwrap();
            let g = graph(&cut);
            let inputs: Vec<&str> = g.input.iter().map(|i| i.name.as_deref().unwrap()).collect();
            assert_eq!(inputs, ["x", v.as_str()]);
            for i in &g.input {
                let Some(pb::type_proto::Value::TensorType(t)) = &i.r#type.as_ref().unwrap().value
                else {
                    panic!("{i:?} is no tensor")
                };
                let dims: Vec<_> = t
                    .shape
                    .as_ref()
                    .unwrap()
                    .dim
                    .iter()
                    .map(|d| d.value.clone())
                    .collect();
                let four = Some(pb::tensor_shape_proto::dimension::Value::DimValue(4));
                assert_eq!(dims[1], four);
            }
            // the Add that made v and the LeakyRelu that fed it go; the side branch stays
            assert!(!g.node.iter().any(|n| n.output.contains(&v)));
            let relus = g
                .node
                .iter()
                .filter(|n| n.op_type.as_deref() == Some("LeakyRelu"))
                .count();
            assert_eq!(relus, 1);
            assert!(g.value_info.is_empty());
            // every node input is an input, an initializer or a kept node's output
            let mut known: HashSet<&str> = inputs.iter().copied().collect();
            known.extend(g.initializer.iter().filter_map(|t| t.name.as_deref()));
            for n in &g.node {
                for i in n.input.iter().filter(|i| !i.is_empty()) {
                    assert!(known.contains(i.as_str()), "{i} is dangling");
                }
                known.extend(n.output.iter().map(String::as_str));
            }
        }
    }

    #[test]
    fn a_probed_model_adds_the_volume_after_its_own_outputs_once() {
        let m = model(OpForm::Custom, 1);
        let v = volume_of(&m);
        let once = std::slice::from_ref(&v);
        let p = with_outputs(&with_outputs(&m, once), once);
        let names: Vec<&str> = graph(&p)
            .output
            .iter()
            .map(|o| o.name.as_deref().unwrap())
            .collect();
        assert_eq!(names, ["disparity", "side", v.as_str()]);
    }

    #[test]
    fn the_node_bound_grows_with_the_terms_summed_and_the_measured_spread() {
        let ulp = 2f64.powi(-24);
        assert_eq!(node_bound(1e-5, 2.0, 0.0, 1), 2e-5);
        assert_eq!(node_bound(1e-5, 2.0, 1e-3, 1), 8e-3);
        // a transform of 2^20 terms: 8 x 1024 ulps of the scale, above 1e-5 of it
        assert!((node_bound(1e-5, 2.0, 0.0, 1 << 20) - 8.0 * 1024.0 * ulp * 2.0).abs() < 1e-15);
    }
}
