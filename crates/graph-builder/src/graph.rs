//! The graph under construction: values, nodes, initializers, scopes, and the ModelProto it becomes.

use std::collections::{BTreeMap, HashMap, HashSet};

use phasor_onnx_proto as pb;

use crate::dim::Dim;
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
    pub(crate) initializers: Vec<Value>,
    pub(crate) inputs: Vec<Value>,
    pub(crate) outputs: Vec<Value>,
    pub(crate) scope: Vec<String>,
    pub(crate) node_names: HashSet<String>,
    pub(crate) value_names: HashSet<String>,
    pub(crate) opsets: BTreeMap<String, i64>,
    /// Where each symbol of the graph inputs can be read at run time: (input, axis).
    pub(crate) dim_sources: HashMap<String, (Value, usize)>,
    pub(crate) shape_cache: HashMap<Value, Value>,
    pub(crate) dim_cache: HashMap<Dim, Value>,
    pub(crate) const_i64_cache: HashMap<Vec<i64>, Value>,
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
}
