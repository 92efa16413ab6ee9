//! The graph under construction: values, nodes, initializers, scopes, and the ModelProto it becomes.

use std::collections::{BTreeMap, HashMap, HashSet};

use pb::type_proto;
use phasor_onnx_proto as pb;

use crate::dim::{Dim, DimAtom};
use crate::tensor::{DType, Tensor};

/// The default-domain opset written by the builder. Opset 20 is the first with `Gelu` and the
/// lowest where `DFT` takes its axis as an input (tract mishandles opset-17 DFT on axes other
/// than 1); onnxruntime supports it from 1.17 on, tract 0.23 fully.
pub const DEFAULT_OPSET: i64 = 20;

/// A handle to a tensor in the graph: a graph input, an initializer or a node output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Value(pub(crate) usize);

#[derive(Clone, Debug)]
pub(crate) struct ValueData {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<Dim>,
    /// The elements of a small int64 tensor whose values the builder can follow (shapes, sizes).
    pub known: Option<Vec<Dim>>,
    /// The constant behind this value, if it is one.
    pub constant: Option<Tensor>,
}

#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub name: String,
    pub op_type: String,
    pub domain: String,
    pub inputs: Vec<Option<Value>>,
    pub outputs: Vec<Value>,
    pub attrs: Vec<pb::AttributeProto>,
}

/// A shape or dtype mistake found while the graph is built, naming the node.
#[derive(Debug, Clone, thiserror::Error)]
#[error("node `{node}` ({op}): {message}")]
pub struct GraphError {
    pub node: String,
    pub op: String,
    pub message: String,
}

pub type Result<T, E = GraphError> = std::result::Result<T, E>;

/// The name and op of a node being built, for its error messages.
#[derive(Clone, Debug)]
pub struct NodeCtx {
    pub name: String,
    pub op: String,
}

impl NodeCtx {
    pub fn err(&self, message: impl Into<String>) -> GraphError {
        GraphError {
            node: self.name.clone(),
            op: self.op.clone(),
            message: message.into(),
        }
    }
}

pub fn format_shape(shape: &[Dim]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

#[derive(Default)]
pub struct Graph {
    pub(crate) name: String,
    pub(crate) values: Vec<ValueData>,
    pub(crate) nodes: Vec<Node>,
    initializers: Vec<Value>,
    inputs: Vec<Value>,
    outputs: Vec<Value>,
    scope: Vec<String>,
    node_names: HashSet<String>,
    value_names: HashSet<String>,
    opsets: BTreeMap<String, i64>,
    /// Where each symbol of the graph inputs can be read at run time: (input, axis).
    dim_sources: HashMap<String, (Value, usize)>,
    shape_cache: HashMap<Value, Value>,
    dim_cache: HashMap<Dim, Value>,
    const_i64_cache: HashMap<Vec<i64>, Value>,
    pub producer_name: String,
    pub producer_version: String,
    pub doc_string: String,
    pub metadata: Vec<(String, String)>,
}

impl Graph {
    pub fn new(name: &str) -> Graph {
        let mut g = Graph {
            name: name.to_string(),
            ..Default::default()
        };
        g.opsets.insert(String::new(), DEFAULT_OPSET);
        g.producer_name = "phasor-graph".into();
        g.producer_version = env!("CARGO_PKG_VERSION").into();
        g
    }

    pub fn set_opset(&mut self, domain: &str, version: i64) {
        self.opsets.insert(domain.to_string(), version);
    }

    pub fn opset(&self, domain: &str) -> Option<i64> {
        self.opsets.get(domain).copied()
    }

    // ---- scopes and names ----

    pub fn push_scope(&mut self, part: impl Into<String>) {
        self.scope.push(part.into());
    }

    pub fn pop_scope(&mut self) {
        self.scope.pop();
    }

    /// Runs `f` with `part` appended to the scope: node and parameter names follow the module path.
    pub fn scoped<T>(&mut self, part: impl Into<String>, f: impl FnOnce(&mut Graph) -> T) -> T {
        self.push_scope(part);
        let out = f(self);
        self.pop_scope();
        out
    }

    /// The dotted name of a parameter in the current scope: `feature.pat.0` + `qkv.weight`.
    pub fn param_name(&self, leaf: &str) -> String {
        let mut parts: Vec<&str> = self
            .scope
            .iter()
            .map(|s| s.as_str())
            .filter(|s| !s.is_empty())
            .collect();
        parts.push(leaf);
        parts.join(".")
    }

    /// Reserves a unique node name for `op` in the current scope.
    pub fn begin(&mut self, op: &str) -> NodeCtx {
        let prefix = self.scope.join(".");
        let base = if prefix.is_empty() {
            op.to_string()
        } else {
            format!("{prefix}/{op}")
        };
        let mut name = base.clone();
        let mut k = 1;
        while self.node_names.contains(&name) || self.value_names.contains(&name) {
            k += 1;
            name = format!("{base}_{k}");
        }
        self.node_names.insert(name.clone());
        NodeCtx {
            name,
            op: op.to_string(),
        }
    }

    fn unique_value_name(&mut self, want: &str) -> String {
        let mut name = want.to_string();
        let mut k = 1;
        while self.value_names.contains(&name) {
            k += 1;
            name = format!("{want}_{k}");
        }
        self.value_names.insert(name.clone());
        name
    }

    // ---- values ----

    pub(crate) fn data(&self, v: Value) -> &ValueData {
        &self.values[v.0]
    }

    pub fn shape(&self, v: Value) -> &[Dim] {
        &self.values[v.0].shape
    }

    pub fn rank(&self, v: Value) -> usize {
        self.values[v.0].shape.len()
    }

    pub fn dtype(&self, v: Value) -> DType {
        self.values[v.0].dtype
    }

    pub fn name_of(&self, v: Value) -> &str {
        &self.values[v.0].name
    }

    /// The int64 elements the builder knows for a shape-like value.
    pub fn known(&self, v: Value) -> Option<&[Dim]> {
        self.values[v.0].known.as_deref()
    }

    pub fn constant_of(&self, v: Value) -> Option<&Tensor> {
        self.values[v.0].constant.as_ref()
    }

    /// Axis `axis` of `v`, negative counting from the end.
    pub fn dim(&self, v: Value, axis: i64) -> Dim {
        let s = self.shape(v);
        let a = if axis < 0 {
            s.len() as i64 + axis
        } else {
            axis
        } as usize;
        s[a].clone()
    }

    fn new_value(&mut self, name: String, dtype: DType, shape: Vec<Dim>) -> Value {
        self.values.push(ValueData {
            name,
            dtype,
            shape,
            known: None,
            constant: None,
        });
        Value(self.values.len() - 1)
    }

    pub(crate) fn set_known(&mut self, v: Value, known: Vec<Dim>) {
        self.values[v.0].known = Some(known);
    }

    /// A graph input. Symbolic dims (`Dim::sym("H")`) become ONNX dim_params.
    pub fn input(&mut self, name: &str, dtype: DType, shape: &[Dim]) -> Result<Value> {
        if self.value_names.contains(name) {
            return Err(GraphError {
                node: name.into(),
                op: "input".into(),
                message: "name already used".into(),
            });
        }
        self.value_names.insert(name.to_string());
        let v = self.new_value(name.to_string(), dtype, shape.to_vec());
        for (axis, d) in shape.iter().enumerate() {
            if let [s] = d.symbols().as_slice() {
                if *d == Dim::sym(s) {
                    self.dim_sources.entry(s.clone()).or_insert((v, axis));
                }
            }
        }
        self.inputs.push(v);
        Ok(v)
    }

    /// A float32 or int64 initializer under its full name (the safetensors name for parameters).
    pub fn initializer(&mut self, name: &str, t: Tensor) -> Result<Value> {
        if self.value_names.contains(name) {
            return Err(GraphError {
                node: name.into(),
                op: "initializer".into(),
                message: "an initializer or value of this name already exists".into(),
            });
        }
        self.value_names.insert(name.to_string());
        let shape = t.shape.iter().map(|&d| Dim::from(d)).collect();
        let v = self.new_value(name.to_string(), t.dtype(), shape);
        if let Some(ints) = t.as_i64() {
            if t.shape.len() <= 1 {
                self.set_known(v, ints.iter().map(|&i| Dim::from(i)).collect());
            }
        }
        self.values[v.0].constant = Some(t);
        self.initializers.push(v);
        Ok(v)
    }

    /// Marks `v` as a graph output named `name` (an Identity is inserted when `v` cannot be renamed).
    pub fn output(&mut self, v: Value, name: &str) -> Result<Value> {
        let renamable = !self.inputs.contains(&v)
            && !self.initializers.contains(&v)
            && !self.outputs.contains(&v)
            && self.values[v.0].constant.is_none();
        let out = if renamable {
            v
        } else {
            let ctx = self.begin("Identity");
            let (dt, sh) = (self.dtype(v), self.shape(v).to_vec());
            self.emit(&ctx, "", &[Some(v)], vec![], vec![(dt, sh)])?[0]
        };
        if self.values[out.0].name != name {
            if self.value_names.contains(name) {
                return Err(GraphError {
                    node: name.into(),
                    op: "output".into(),
                    message: "name already used".into(),
                });
            }
            let old = std::mem::replace(&mut self.values[out.0].name, name.to_string());
            self.value_names.remove(&old);
            self.value_names.insert(name.to_string());
        }
        self.outputs.push(out);
        Ok(out)
    }

    /// Appends a node whose outputs' dtypes and shapes the caller has inferred.
    pub fn emit(
        &mut self,
        ctx: &NodeCtx,
        domain: &str,
        inputs: &[Option<Value>],
        attrs: Vec<pb::AttributeProto>,
        outputs: Vec<(DType, Vec<Dim>)>,
    ) -> Result<Vec<Value>> {
        if !self.opsets.contains_key(domain) {
            return Err(ctx.err(format!(
                "domain `{domain}` has no opset import; call set_opset first"
            )));
        }
        let n = outputs.len();
        let mut outs = Vec::with_capacity(n);
        for (i, (dt, sh)) in outputs.into_iter().enumerate() {
            let want = if n == 1 {
                ctx.name.clone()
            } else {
                format!("{}:{i}", ctx.name)
            };
            let name = self.unique_value_name(&want);
            outs.push(self.new_value(name, dt, sh));
        }
        self.nodes.push(Node {
            name: ctx.name.clone(),
            op_type: ctx.op.clone(),
            domain: domain.to_string(),
            inputs: inputs.to_vec(),
            outputs: outs.clone(),
            attrs,
        });
        Ok(outs)
    }

    // ---- constants and run-time dims ----

    /// A small int64 1-D constant (shared between uses).
    pub fn const_i64(&mut self, values: &[i64]) -> Result<Value> {
        if let Some(v) = self.const_i64_cache.get(values) {
            return Ok(*v);
        }
        let v = self.constant(Tensor::i64(&[values.len()], values.to_vec()))?;
        self.const_i64_cache.insert(values.to_vec(), v);
        Ok(v)
    }

    pub fn scalar_i64(&mut self, value: i64) -> Result<Value> {
        self.constant(Tensor::i64(&[], vec![value]))
    }

    pub fn scalar_f32(&mut self, value: f32) -> Result<Value> {
        self.constant(Tensor::scalar_f32(value))
    }

    /// A Constant node holding `t`.
    pub fn constant(&mut self, t: Tensor) -> Result<Value> {
        let ctx = self.begin("Constant");
        let shape: Vec<Dim> = t.shape.iter().map(|&d| Dim::from(d)).collect();
        let attr = pb::AttributeProto {
            name: Some("value".into()),
            t: Some(t.to_proto("")),
            r#type: Some(pb::AttributeType::Tensor as i32),
            ..Default::default()
        };
        let v = self.emit(&ctx, "", &[], vec![attr], vec![(t.dtype(), shape)])?[0];
        if let Some(ints) = t.as_i64() {
            if t.shape.len() <= 1 {
                self.set_known(v, ints.iter().map(|&i| Dim::from(i)).collect());
            }
        }
        self.values[v.0].constant = Some(t);
        Ok(v)
    }

    /// The run-time `Shape` of `v` (one node per value).
    pub fn shape_of(&mut self, v: Value) -> Result<Value> {
        if let Some(s) = self.shape_cache.get(&v) {
            return Ok(*s);
        }
        let ctx = self.begin("Shape");
        let rank = self.rank(v);
        let s = self.emit(
            &ctx,
            "",
            &[Some(v)],
            vec![],
            vec![(DType::I64, vec![Dim::from(rank)])],
        )?[0];
        let known = self.shape(v).to_vec();
        self.set_known(s, known);
        self.shape_cache.insert(v, s);
        Ok(s)
    }

    /// A 1-element int64 tensor holding `d` at run time, computed from the graph inputs' shapes.
    pub fn dim_value(&mut self, d: &Dim) -> Result<Value> {
        if let Some(c) = d.as_const() {
            return self.const_i64(&[c]);
        }
        if let Some(v) = self.dim_cache.get(d) {
            return Ok(*v);
        }
        let terms: Vec<(Vec<DimAtomOwned>, i64)> = d
            .terms()
            .map(|(atoms, c)| {
                (
                    atoms
                        .into_iter()
                        .map(|a| match a {
                            DimAtom::Sym(s) => DimAtomOwned::Sym(s.to_string()),
                            DimAtom::FloorDiv(inner, k) => DimAtomOwned::FloorDiv(inner.clone(), k),
                        })
                        .collect(),
                    c,
                )
            })
            .collect();
        let mut total: Option<Value> = None;
        for (atoms, coef) in terms {
            let mut term: Option<Value> = None;
            for a in atoms {
                let f = match a {
                    DimAtomOwned::Sym(s) => {
                        let Some(&(src, axis)) = self.dim_sources.get(&s) else {
                            let ctx = self.begin("Shape");
                            return Err(ctx.err(format!(
                                "symbol `{s}` is not a dimension of any graph input"
                            )));
                        };
                        let shape = self.shape_of(src)?;
                        let idx = self.const_i64(&[axis as i64])?;
                        self.gather(shape, idx, 0)?
                    }
                    DimAtomOwned::FloorDiv(inner, k) => {
                        let x = self.dim_value(&inner)?;
                        let kv = self.const_i64(&[k])?;
                        self.div(x, kv)?
                    }
                };
                term = Some(match term {
                    None => f,
                    Some(t) => self.mul(t, f)?,
                });
            }
            let term = match term {
                None => self.const_i64(&[coef])?,
                Some(t) if coef == 1 => t,
                Some(t) => {
                    let c = self.const_i64(&[coef])?;
                    self.mul(t, c)?
                }
            };
            total = Some(match total {
                None => term,
                Some(acc) => self.add(acc, term)?,
            });
        }
        let v = total.expect("non-constant dim has terms");
        self.set_known(v, vec![d.clone()]);
        self.dim_cache.insert(d.clone(), v);
        Ok(v)
    }

    /// A 1-D int64 tensor holding `dims`, constant when they all are.
    pub fn dims_value(&mut self, dims: &[Dim]) -> Result<Value> {
        if let Some(c) = dims
            .iter()
            .map(|d| d.as_const())
            .collect::<Option<Vec<i64>>>()
        {
            return self.const_i64(&c);
        }
        let parts = dims
            .iter()
            .map(|d| self.dim_value(d))
            .collect::<Result<Vec<_>>>()?;
        self.concat(&parts, 0)
    }

    // ---- output ----

    fn value_info(&self, v: Value) -> pb::ValueInfoProto {
        let d = self.data(v);
        let dims = d
            .shape
            .iter()
            .map(|dim| pb::tensor_shape_proto::Dimension {
                value: Some(match dim.as_const() {
                    Some(c) => pb::tensor_shape_proto::dimension::Value::DimValue(c),
                    None => pb::tensor_shape_proto::dimension::Value::DimParam(dim.to_string()),
                }),
                denotation: None,
            })
            .collect();
        pb::ValueInfoProto {
            name: Some(d.name.clone()),
            r#type: Some(pb::TypeProto {
                value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                    elem_type: Some(d.dtype.onnx() as i32),
                    shape: Some(pb::TensorShapeProto { dim: dims }),
                })),
                denotation: None,
            }),
            ..Default::default()
        }
    }

    /// Floating-point operations (2 per multiply-add) of each Conv, ConvTranspose and MatMul node,
    /// and of `ai.phasornet.DynamicConv3x3` (a Conv whose weight is per sample, the same count
    /// as the standard form's MatMul), with the symbols given values: `(node name, op type,
    /// flops)`. Other ops are not counted.
    pub fn node_flops(&self, symbols: &dyn Fn(&str) -> Option<i64>) -> Vec<(String, String, f64)> {
        let dims = |v: Value| -> Option<Vec<f64>> {
            self.shape(v)
                .iter()
                .map(|d| d.eval(symbols).map(|x| x as f64))
                .collect()
        };
        self.nodes
            .iter()
            .filter_map(|n| {
                let flops = match n.op_type.as_str() {
                    "Conv" => {
                        let (w, y) = (dims(n.inputs[1]?)?, dims(n.outputs[0])?);
                        // per output element: Cin/group * k*k multiply-adds
                        2.0 * y.iter().product::<f64>() * w[1..].iter().product::<f64>()
                    }
                    "ConvTranspose" => {
                        // each input element scatters Cout/group * k*k multiply-adds
                        let (x, w) = (dims(n.inputs[0]?)?, dims(n.inputs[1]?)?);
                        2.0 * x.iter().product::<f64>() * w[1..].iter().product::<f64>()
                    }
                    "MatMul" => {
                        let (a, y) = (dims(n.inputs[0]?)?, dims(n.outputs[0])?);
                        2.0 * y.iter().product::<f64>() * a[a.len() - 1]
                    }
                    "DynamicConv3x3" if n.domain == "ai.phasornet" => {
                        // W [N, Cout, Cin, 3, 3]: Cin * 9 multiply-adds per output element
                        let (w, y) = (dims(n.inputs[1]?)?, dims(n.outputs[0])?);
                        2.0 * y.iter().product::<f64>() * w[2..].iter().product::<f64>()
                    }
                    _ => return None,
                };
                Some((n.name.clone(), n.op_type.clone(), flops))
            })
            .collect()
    }

    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of float parameters held in initializers.
    pub fn num_parameters(&self) -> usize {
        self.initializers
            .iter()
            .map(|v| self.data(*v).constant.as_ref().map_or(0, |t| t.len()))
            .sum()
    }

    /// The initializers in creation order, with their names.
    pub fn initializers(&self) -> impl Iterator<Item = (&str, &Tensor)> + '_ {
        self.initializers.iter().map(|v| {
            let d = self.data(*v);
            (
                d.name.as_str(),
                d.constant.as_ref().expect("initializer holds a constant"),
            )
        })
    }

    pub fn to_model(&self) -> Result<pb::ModelProto> {
        if self.outputs.is_empty() {
            return Err(GraphError {
                node: self.name.clone(),
                op: "graph".into(),
                message: "the graph has no outputs".into(),
            });
        }
        let name = |v: &Option<Value>| v.map(|v| self.data(v).name.clone()).unwrap_or_default();
        let nodes = self
            .nodes
            .iter()
            .map(|n| pb::NodeProto {
                // trailing absent optional inputs are left out, not written as ""
                input: {
                    let used = n
                        .inputs
                        .iter()
                        .rposition(|i| i.is_some())
                        .map_or(0, |p| p + 1);
                    n.inputs[..used].iter().map(name).collect()
                },
                output: n
                    .outputs
                    .iter()
                    .map(|v| self.data(*v).name.clone())
                    .collect(),
                name: Some(n.name.clone()),
                op_type: Some(n.op_type.clone()),
                attribute: n.attrs.clone(),
                domain: if n.domain.is_empty() {
                    None
                } else {
                    Some(n.domain.clone())
                },
                ..Default::default()
            })
            .collect();
        let initializer = self
            .initializers
            .iter()
            .map(|v| {
                let d = self.data(*v);
                d.constant
                    .as_ref()
                    .expect("initializer holds a constant")
                    .to_proto(&d.name)
            })
            .collect();
        let graph = pb::GraphProto {
            node: nodes,
            name: Some(self.name.clone()),
            initializer,
            input: self.inputs.iter().map(|v| self.value_info(*v)).collect(),
            output: self.outputs.iter().map(|v| self.value_info(*v)).collect(),
            ..Default::default()
        };
        Ok(pb::ModelProto {
            ir_version: Some(pb::IR_VERSION),
            producer_name: Some(self.producer_name.clone()),
            producer_version: Some(self.producer_version.clone()),
            doc_string: if self.doc_string.is_empty() {
                None
            } else {
                Some(self.doc_string.clone())
            },
            graph: Some(graph),
            opset_import: self
                .opsets
                .iter()
                .map(|(d, v)| pb::OperatorSetIdProto {
                    domain: Some(d.clone()),
                    version: Some(*v),
                })
                .collect(),
            metadata_props: self
                .metadata
                .iter()
                .map(|(k, v)| pb::StringStringEntryProto::new(k, v))
                .collect(),
            ..Default::default()
        })
    }

    /// The model's protobuf encoding: the bytes of a `.onnx` file.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        Ok(pb::prost::Message::encode_to_vec(&self.to_model()?))
    }
}

enum DimAtomOwned {
    Sym(String),
    FloorDiv(Dim, i64),
}
