//! Standard ONNX op constructors. Each checks its inputs' dtypes and shapes and infers its outputs,
//! so that a mistake fails here, naming the node, rather than inside a runtime.

use phasor_onnx_proto as pb;

use crate::dim::Dim;
use crate::graph::{format_shape, Graph, NodeCtx, Result, Value};
use crate::tensor::{DType, Tensor};

pub fn attr_int(name: &str, v: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: Some(name.into()),
        i: Some(v),
        r#type: Some(pb::AttributeType::Int as i32),
        ..Default::default()
    }
}

pub fn attr_float(name: &str, v: f32) -> pb::AttributeProto {
    pb::AttributeProto {
        name: Some(name.into()),
        f: Some(v),
        r#type: Some(pb::AttributeType::Float as i32),
        ..Default::default()
    }
}

pub fn attr_ints(name: &str, v: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: Some(name.into()),
        ints: v.to_vec(),
        r#type: Some(pb::AttributeType::Ints as i32),
        ..Default::default()
    }
}

pub fn attr_string(name: &str, v: &str) -> pb::AttributeProto {
    pb::AttributeProto {
        name: Some(name.into()),
        s: Some(v.as_bytes().to_vec()),
        r#type: Some(pb::AttributeType::String as i32),
        ..Default::default()
    }
}

/// Conv / ConvTranspose geometry for 2-D (or N-D) spatial axes.
#[derive(Clone, Debug)]
pub struct ConvOpts {
    pub strides: Vec<i64>,
    /// ONNX order: all begins, then all ends.
    pub pads: Vec<i64>,
    pub dilations: Vec<i64>,
    pub group: i64,
    /// ConvTranspose only.
    pub output_padding: Vec<i64>,
}

impl ConvOpts {
    /// A k x k conv with "same" padding for odd k at stride 1.
    pub fn same(k: i64) -> ConvOpts {
        let p = k / 2;
        ConvOpts {
            strides: vec![1, 1],
            pads: vec![p, p, p, p],
            dilations: vec![1, 1],
            group: 1,
            output_padding: vec![],
        }
    }

    pub fn valid() -> ConvOpts {
        ConvOpts {
            strides: vec![1, 1],
            pads: vec![0; 4],
            dilations: vec![1, 1],
            group: 1,
            output_padding: vec![],
        }
    }

    pub fn stride(mut self, s: i64) -> ConvOpts {
        self.strides = vec![s; self.strides.len()];
        self
    }

    pub fn pads(mut self, pads: &[i64]) -> ConvOpts {
        self.pads = pads.to_vec();
        self
    }

    pub fn groups(mut self, g: i64) -> ConvOpts {
        self.group = g;
        self
    }

    pub fn dilation(mut self, d: i64) -> ConvOpts {
        self.dilations = vec![d; self.dilations.len()];
        self
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PadMode {
    Constant,
    Edge,
    Reflect,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResizeMode {
    Nearest,
    Linear,
}

/// Numpy broadcasting of two shapes; unequal symbolic dims are an error.
pub fn broadcast(ctx: &NodeCtx, a: &[Dim], b: &[Dim]) -> Result<Vec<Dim>> {
    let n = a.len().max(b.len());
    let one = Dim::from(1i64);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let da = if i + a.len() >= n {
            &a[i + a.len() - n]
        } else {
            &one
        };
        let db = if i + b.len() >= n {
            &b[i + b.len() - n]
        } else {
            &one
        };
        out.push(if da == db || *db == one {
            da.clone()
        } else if *da == one {
            db.clone()
        } else {
            return Err(ctx.err(format!(
                "cannot broadcast shapes {} and {}: dims {da} and {db} differ",
                format_shape(a),
                format_shape(b)
            )));
        });
    }
    Ok(out)
}

fn norm_axis(ctx: &NodeCtx, axis: i64, rank: usize) -> Result<usize> {
    let r = rank as i64;
    if axis < -r || axis >= r.max(1) {
        return Err(ctx.err(format!("axis {axis} is out of range for rank {rank}")));
    }
    Ok(if axis < 0 {
        (axis + r) as usize
    } else {
        axis as usize
    })
}

fn product(dims: &[Dim]) -> Dim {
    dims.iter().fold(Dim::from(1i64), |acc, d| &acc * d)
}

/// Elementwise arithmetic on the int64 values the builder follows, with broadcasting of size 1.
fn known_binary(
    a: Option<&[Dim]>,
    b: Option<&[Dim]>,
    f: impl Fn(&Dim, &Dim) -> Option<Dim>,
) -> Option<Vec<Dim>> {
    let (a, b) = (a?, b?);
    let n = a.len().max(b.len());
    if !(a.len() == n || a.len() == 1) || !(b.len() == n || b.len() == 1) {
        return None;
    }
    (0..n)
        .map(|i| {
            f(
                &a[if a.len() == 1 { 0 } else { i }],
                &b[if b.len() == 1 { 0 } else { i }],
            )
        })
        .collect()
}

macro_rules! unary_ops {
    ($($f:ident $op:literal),* $(,)?) => {$(
        #[doc = concat!("`", $op, "`, elementwise.")]
        pub fn $f(&mut self, x: Value) -> Result<Value> {
            self.unary($op, x, vec![])
        }
    )*};
}

macro_rules! binary_ops {
    ($($f:ident $op:literal),* $(,)?) => {$(
        #[doc = concat!("`", $op, "`, elementwise with numpy broadcasting.")]
        pub fn $f(&mut self, a: Value, b: Value) -> Result<Value> {
            self.binary($op, a, b)
        }
    )*};
}

impl Graph {
    fn single(
        &mut self,
        ctx: &NodeCtx,
        inputs: &[Option<Value>],
        attrs: Vec<pb::AttributeProto>,
        dt: DType,
        shape: Vec<Dim>,
    ) -> Result<Value> {
        Ok(self.emit(ctx, "", inputs, attrs, vec![(dt, shape)])?[0])
    }

    fn expect_dtype(&self, ctx: &NodeCtx, v: Value, what: &str, dts: &[DType]) -> Result<()> {
        let dt = self.dtype(v);
        if !dts.contains(&dt) {
            let want: Vec<String> = dts.iter().map(|d| d.to_string()).collect();
            return Err(ctx.err(format!(
                "{what} `{}` is {dt}, expected {}",
                self.name_of(v),
                want.join(" or ")
            )));
        }
        Ok(())
    }

    fn expect_rank(&self, ctx: &NodeCtx, v: Value, what: &str, rank: usize) -> Result<()> {
        if self.rank(v) != rank {
            return Err(ctx.err(format!(
                "{what} `{}` has shape {} (rank {}), expected rank {rank}",
                self.name_of(v),
                format_shape(self.shape(v)),
                self.rank(v)
            )));
        }
        Ok(())
    }

    fn unary(&mut self, op: &str, x: Value, attrs: Vec<pb::AttributeProto>) -> Result<Value> {
        let ctx = self.begin(op);
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let shape = self.shape(x).to_vec();
        self.single(&ctx, &[Some(x)], attrs, DType::F32, shape)
    }

    unary_ops!(relu "Relu", sigmoid "Sigmoid", exp "Exp", log "Log", sqrt "Sqrt", abs "Abs", neg "Neg",
        erf "Erf", tanh "Tanh", reciprocal "Reciprocal", floor "Floor", ceil "Ceil", identity "Identity",
        cos "Cos", sin "Sin");

    pub fn leaky_relu(&mut self, x: Value, alpha: f32) -> Result<Value> {
        self.unary("LeakyRelu", x, vec![attr_float("alpha", alpha)])
    }

    /// Exact (erf) GELU, `Gelu` of opset 20.
    pub fn gelu(&mut self, x: Value) -> Result<Value> {
        self.unary("Gelu", x, vec![attr_string("approximate", "none")])
    }

    fn binary(&mut self, op: &str, a: Value, b: Value) -> Result<Value> {
        let ctx = self.begin(op);
        let (da, db) = (self.dtype(a), self.dtype(b));
        if da != db {
            return Err(ctx.err(format!(
                "inputs `{}` ({da}) and `{}` ({db}) differ in dtype",
                self.name_of(a),
                self.name_of(b)
            )));
        }
        if da == DType::Bool {
            return Err(ctx.err("arithmetic on bool tensors"));
        }
        let shape = broadcast(&ctx, self.shape(a), self.shape(b))?;
        let v = self.single(&ctx, &[Some(a), Some(b)], vec![], da, shape)?;
        if da == DType::I64 {
            let (ka, kb) = (
                self.known(a).map(|k| k.to_vec()),
                self.known(b).map(|k| k.to_vec()),
            );
            let known = known_binary(ka.as_deref(), kb.as_deref(), |x, y| match op {
                "Add" => Some(x + y),
                "Sub" => Some(x - y),
                "Mul" => Some(x * y),
                "Div" => y.as_const().filter(|c| *c > 0).map(|c| x.div_floor(c)),
                "Max" => match (x.as_const(), y.as_const()) {
                    (Some(p), Some(q)) => Some(Dim::from(p.max(q))),
                    _ => None,
                },
                "Min" => match (x.as_const(), y.as_const()) {
                    (Some(p), Some(q)) => Some(Dim::from(p.min(q))),
                    _ => None,
                },
                _ => None,
            });
            if let Some(k) = known {
                self.set_known(v, k);
            }
        }
        Ok(v)
    }

    binary_ops!(add "Add", sub "Sub", mul "Mul", div "Div", pow "Pow", max "Max", min "Min");

    /// `Mod` of int64 tensors (`fmod` 0: the result takes the divisor's sign, as Python's `%`).
    pub fn modulo(&mut self, a: Value, b: Value) -> Result<Value> {
        let ctx = self.begin("Mod");
        self.expect_dtype(&ctx, a, "A", &[DType::I64])?;
        self.expect_dtype(&ctx, b, "B", &[DType::I64])?;
        let shape = broadcast(&ctx, self.shape(a), self.shape(b))?;
        self.single(&ctx, &[Some(a), Some(b)], vec![], DType::I64, shape)
    }

    /// `Range(0, n, 1)`: the int64 vector 0, 1, ..., n-1, for a length known only at run time.
    pub fn range(&mut self, n: &Dim) -> Result<Value> {
        let zero = self.scalar_i64(0)?;
        let one = self.scalar_i64(1)?;
        let limit = match n.as_const() {
            Some(c) => self.scalar_i64(c)?,
            None => {
                let v = self.dim_value(n)?;
                self.reshape(v, &[])?
            }
        };
        let ctx = self.begin("Range");
        self.single(
            &ctx,
            &[Some(zero), Some(limit), Some(one)],
            vec![],
            DType::I64,
            vec![n.clone()],
        )
    }

    /// `x + c`, `x * c`: arithmetic with a float scalar constant.
    pub fn add_scalar(&mut self, x: Value, c: f32) -> Result<Value> {
        let s = self.scalar_f32(c)?;
        self.add(x, s)
    }
    pub fn mul_scalar(&mut self, x: Value, c: f32) -> Result<Value> {
        let s = self.scalar_f32(c)?;
        self.mul(x, s)
    }

    fn compare(&mut self, op: &str, a: Value, b: Value) -> Result<Value> {
        let ctx = self.begin(op);
        if self.dtype(a) != self.dtype(b) {
            return Err(ctx.err(format!(
                "inputs `{}` and `{}` differ in dtype",
                self.name_of(a),
                self.name_of(b)
            )));
        }
        let shape = broadcast(&ctx, self.shape(a), self.shape(b))?;
        self.single(&ctx, &[Some(a), Some(b)], vec![], DType::Bool, shape)
    }
    pub fn equal(&mut self, a: Value, b: Value) -> Result<Value> {
        self.compare("Equal", a, b)
    }
    pub fn less(&mut self, a: Value, b: Value) -> Result<Value> {
        self.compare("Less", a, b)
    }
    pub fn greater(&mut self, a: Value, b: Value) -> Result<Value> {
        self.compare("Greater", a, b)
    }

    pub fn where_(&mut self, cond: Value, x: Value, y: Value) -> Result<Value> {
        let ctx = self.begin("Where");
        self.expect_dtype(&ctx, cond, "condition", &[DType::Bool])?;
        if self.dtype(x) != self.dtype(y) {
            return Err(ctx.err(format!(
                "branches `{}` and `{}` differ in dtype",
                self.name_of(x),
                self.name_of(y)
            )));
        }
        let s = broadcast(&ctx, self.shape(x), self.shape(y))?;
        let s = broadcast(&ctx, self.shape(cond), &s)?;
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(cond), Some(x), Some(y)], vec![], dt, s)
    }

    pub fn clip(&mut self, x: Value, min: Option<f32>, max: Option<f32>) -> Result<Value> {
        let lo = min.map(|m| self.scalar_f32(m)).transpose()?;
        let hi = max.map(|m| self.scalar_f32(m)).transpose()?;
        let ctx = self.begin("Clip");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let shape = self.shape(x).to_vec();
        self.single(&ctx, &[Some(x), lo, hi], vec![], DType::F32, shape)
    }

    pub fn cast(&mut self, x: Value, to: DType) -> Result<Value> {
        let ctx = self.begin("Cast");
        let shape = self.shape(x).to_vec();
        let known = self.known(x).map(|k| k.to_vec());
        let v = self.single(
            &ctx,
            &[Some(x)],
            vec![attr_int("to", to.onnx() as i64)],
            to,
            shape,
        )?;
        if let (Some(k), DType::I64) = (known, to) {
            self.set_known(v, k);
        }
        Ok(v)
    }

    pub fn softmax(&mut self, x: Value, axis: i64) -> Result<Value> {
        let ctx = self.begin("Softmax");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        norm_axis(&ctx, axis, self.rank(x))?;
        let shape = self.shape(x).to_vec();
        self.single(
            &ctx,
            &[Some(x)],
            vec![attr_int("axis", axis)],
            DType::F32,
            shape,
        )
    }

    /// `LayerNormalization` (opset 17) over the axes from `axis` on.
    pub fn layer_norm(
        &mut self,
        x: Value,
        scale: Value,
        bias: Option<Value>,
        axis: i64,
        epsilon: f32,
    ) -> Result<Value> {
        let ctx = self.begin("LayerNormalization");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let a = norm_axis(&ctx, axis, self.rank(x))?;
        let tail = self.shape(x)[a..].to_vec();
        for (what, p) in [("scale", Some(scale)), ("bias", bias)] {
            if let Some(p) = p {
                if self.shape(p) != tail.as_slice() {
                    return Err(ctx.err(format!(
                        "{what} `{}` has shape {}, expected {} (the normalised axes of {})",
                        self.name_of(p),
                        format_shape(self.shape(p)),
                        format_shape(&tail),
                        format_shape(self.shape(x))
                    )));
                }
            }
        }
        let shape = self.shape(x).to_vec();
        self.single(
            &ctx,
            &[Some(x), Some(scale), bias],
            vec![attr_int("axis", axis), attr_float("epsilon", epsilon)],
            DType::F32,
            shape,
        )
    }

    fn reduce(&mut self, op: &str, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        let axes_v = self.const_i64(axes)?;
        let ctx = self.begin(op);
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let rank = self.rank(x);
        let norm: Vec<usize> = axes
            .iter()
            .map(|&a| norm_axis(&ctx, a, rank))
            .collect::<Result<_>>()?;
        let mut shape = Vec::new();
        for (i, d) in self.shape(x).iter().enumerate() {
            if norm.contains(&i) {
                if keepdims {
                    shape.push(Dim::from(1i64));
                }
            } else {
                shape.push(d.clone());
            }
        }
        self.single(
            &ctx,
            &[Some(x), Some(axes_v)],
            vec![attr_int("keepdims", keepdims as i64)],
            DType::F32,
            shape,
        )
    }

    pub fn reduce_mean(&mut self, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        self.reduce("ReduceMean", x, axes, keepdims)
    }
    pub fn reduce_sum(&mut self, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        self.reduce("ReduceSum", x, axes, keepdims)
    }
    pub fn reduce_l2(&mut self, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        self.reduce("ReduceL2", x, axes, keepdims)
    }
    pub fn reduce_max(&mut self, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        self.reduce("ReduceMax", x, axes, keepdims)
    }

    /// `Conv`. The weight may be an initializer or a value computed in the graph.
    pub fn conv(&mut self, x: Value, w: Value, b: Option<Value>, o: &ConvOpts) -> Result<Value> {
        let ctx = self.begin("Conv");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        self.expect_dtype(&ctx, w, "weight", &[DType::F32])?;
        let rank = self.rank(x);
        if rank < 3 {
            return Err(ctx.err(format!(
                "input `{}` has rank {rank}; Conv needs [N, C, spatial...]",
                self.name_of(x)
            )));
        }
        self.expect_rank(&ctx, w, "weight", rank)?;
        let sp = rank - 2;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
        let kernel: Vec<i64> = ws[2..]
            .iter()
            .map(|d| {
                d.as_const().ok_or_else(|| {
                    ctx.err(format!(
                        "weight has symbolic kernel size {}",
                        format_shape(&ws)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        check_geometry(&ctx, o, sp, false)?;
        let cin = &ws[1] * o.group;
        if cin != xs[1] {
            return Err(ctx.err(format!(
                "input `{}` has {} channels but weight `{}` {} with group {} expects {cin}",
                self.name_of(x),
                xs[1],
                self.name_of(w),
                format_shape(&ws),
                o.group
            )));
        }
        if let Some(c) = ws[0].as_const() {
            if c % o.group != 0 {
                return Err(ctx.err(format!(
                    "{c} output channels are not divisible by group {}",
                    o.group
                )));
            }
        }
        if let Some(b) = b {
            if self.shape(b) != [ws[0].clone()] {
                return Err(ctx.err(format!(
                    "bias `{}` has shape {}, expected [{}]",
                    self.name_of(b),
                    format_shape(self.shape(b)),
                    ws[0]
                )));
            }
        }
        let mut shape = vec![xs[0].clone(), ws[0].clone()];
        for i in 0..sp {
            let span = o.dilations[i] * (kernel[i] - 1) + 1;
            let padded = &xs[2 + i] + (o.pads[i] + o.pads[sp + i] - span);
            if let Some(c) = padded.as_const() {
                if c < 0 {
                    return Err(ctx.err(format!(
                        "spatial axis {i} of size {} is smaller than the kernel span {span}",
                        xs[2 + i]
                    )));
                }
            }
            shape.push(padded.div_floor(o.strides[i]) + 1);
        }
        let attrs = vec![
            attr_ints("kernel_shape", &kernel),
            attr_ints("strides", &o.strides),
            attr_ints("pads", &o.pads),
            attr_ints("dilations", &o.dilations),
            attr_int("group", o.group),
        ];
        self.single(&ctx, &[Some(x), Some(w), b], attrs, DType::F32, shape)
    }

    /// `ConvTranspose`, weight `[C_in, C_out/group, k...]`.
    pub fn conv_transpose(
        &mut self,
        x: Value,
        w: Value,
        b: Option<Value>,
        o: &ConvOpts,
    ) -> Result<Value> {
        let ctx = self.begin("ConvTranspose");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let rank = self.rank(x);
        if rank < 3 {
            return Err(ctx.err(format!(
                "input `{}` has rank {rank}; ConvTranspose needs [N, C, spatial...]",
                self.name_of(x)
            )));
        }
        self.expect_rank(&ctx, w, "weight", rank)?;
        let sp = rank - 2;
        check_geometry(&ctx, o, sp, true)?;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
        let kernel: Vec<i64> = ws[2..]
            .iter()
            .map(|d| {
                d.as_const()
                    .ok_or_else(|| ctx.err("weight has a symbolic kernel size"))
            })
            .collect::<Result<_>>()?;
        if ws[0] != xs[1] {
            return Err(ctx.err(format!(
                "input `{}` has {} channels but weight {} expects {}",
                self.name_of(x),
                xs[1],
                format_shape(&ws),
                ws[0]
            )));
        }
        let cout = &ws[1] * o.group;
        if let Some(b) = b {
            if self.shape(b) != [cout.clone()] {
                return Err(ctx.err(format!(
                    "bias `{}` has shape {}, expected [{cout}]",
                    self.name_of(b),
                    format_shape(self.shape(b))
                )));
            }
        }
        let opad = if o.output_padding.is_empty() {
            vec![0; sp]
        } else {
            o.output_padding.clone()
        };
        let mut shape = vec![xs[0].clone(), cout];
        for i in 0..sp {
            let d = &(&xs[2 + i] - 1) * o.strides[i]
                + (opad[i] + o.dilations[i] * (kernel[i] - 1) + 1 - o.pads[i] - o.pads[sp + i]);
            shape.push(d);
        }
        let mut attrs = vec![
            attr_ints("kernel_shape", &kernel),
            attr_ints("strides", &o.strides),
            attr_ints("pads", &o.pads),
            attr_ints("dilations", &o.dilations),
            attr_int("group", o.group),
        ];
        if opad.iter().any(|&p| p != 0) {
            attrs.push(attr_ints("output_padding", &opad));
        }
        self.single(&ctx, &[Some(x), Some(w), b], attrs, DType::F32, shape)
    }

    /// `MatMul` with broadcast batch axes; both inputs of rank >= 2.
    pub fn matmul(&mut self, a: Value, b: Value) -> Result<Value> {
        let ctx = self.begin("MatMul");
        self.expect_dtype(&ctx, a, "A", &[DType::F32])?;
        self.expect_dtype(&ctx, b, "B", &[DType::F32])?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        if sa.len() < 2 || sb.len() < 2 {
            return Err(ctx.err(format!(
                "inputs {} and {} must have rank >= 2",
                format_shape(&sa),
                format_shape(&sb)
            )));
        }
        if sa[sa.len() - 1] != sb[sb.len() - 2] {
            return Err(ctx.err(format!(
                "inner dims differ: A `{}` {} and B `{}` {}",
                self.name_of(a),
                format_shape(&sa),
                self.name_of(b),
                format_shape(&sb)
            )));
        }
        let mut shape = broadcast(&ctx, &sa[..sa.len() - 2], &sb[..sb.len() - 2])?;
        shape.push(sa[sa.len() - 2].clone());
        shape.push(sb[sb.len() - 1].clone());
        self.single(&ctx, &[Some(a), Some(b)], vec![], DType::F32, shape)
    }

    /// `Reshape` to `dims`. Dims equal to the input's at the same axis are written as 0 and one
    /// other symbolic dim as -1, so the shape stays a constant; otherwise it is computed from the
    /// graph inputs' shapes at run time.
    pub fn reshape(&mut self, x: Value, dims: &[Dim]) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let probe = self.begin("Reshape");
        let (pin, pout) = (product(&xs), product(dims));
        if pin != pout {
            return Err(probe.err(format!(
                "cannot reshape {} to {}: element counts {pin} and {pout} are not provably equal",
                format_shape(&xs),
                format_shape(dims)
            )));
        }
        let mut spec = Vec::with_capacity(dims.len());
        let mut inferred = false;
        for (i, d) in dims.iter().enumerate() {
            if let Some(c) = d.as_const() {
                if c == 0 {
                    return Err(probe.err("zero-sized reshape dims are not supported"));
                }
                spec.push(Some(c));
            } else if i < xs.len() && xs[i] == *d {
                spec.push(Some(0));
            } else if !inferred {
                inferred = true;
                spec.push(Some(-1));
            } else {
                spec.push(None);
            }
        }
        let shape_v = match spec.iter().copied().collect::<Option<Vec<i64>>>() {
            Some(c) => self.const_i64(&c)?,
            None => self.dims_value(dims)?,
        };
        let known = self.known(x).map(|k| k.to_vec());
        let dt = self.dtype(x);
        let v = self.single(&probe, &[Some(x), Some(shape_v)], vec![], dt, dims.to_vec())?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Slice` of `x` to `[0, size)` on `axes`, the sizes read at run time from `like`'s shape, so
    /// every runtime sees the output dims as exactly `like`'s.
    pub fn crop_like(&mut self, x: Value, like: Value, axes: &[i64]) -> Result<Value> {
        let shape = self.shape_of(like)?;
        let idx = self.const_i64(axes)?;
        let ends = self.gather(shape, idx, 0)?;
        let starts = self.const_i64(&vec![0; axes.len()])?;
        let av = self.const_i64(axes)?;
        let ctx = self.begin("Slice");
        let (xs, ls) = (self.shape(x).to_vec(), self.shape(like).to_vec());
        if xs.len() != ls.len() {
            return Err(ctx.err(format!(
                "cannot crop {} like {}: ranks differ",
                format_shape(&xs),
                format_shape(&ls)
            )));
        }
        let mut out = xs.clone();
        for &a in axes {
            let a = norm_axis(&ctx, a, xs.len())?;
            out[a] = ls[a].clone();
        }
        let dt = self.dtype(x);
        self.single(
            &ctx,
            &[Some(x), Some(starts), Some(ends), Some(av)],
            vec![],
            dt,
            out,
        )
    }

    /// `Reshape` of `x` to the run-time shape of `like`.
    pub fn reshape_as(&mut self, x: Value, like: Value) -> Result<Value> {
        let shape_v = self.shape_of(like)?;
        let ctx = self.begin("Reshape");
        let (xs, ls) = (self.shape(x).to_vec(), self.shape(like).to_vec());
        let (pin, pout) = (product(&xs), product(&ls));
        if pin != pout {
            return Err(ctx.err(format!(
                "cannot reshape {} like {}: element counts {pin} and {pout} are not provably equal",
                format_shape(&xs),
                format_shape(&ls)
            )));
        }
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x), Some(shape_v)], vec![], dt, ls)
    }

    pub fn transpose(&mut self, x: Value, perm: &[i64]) -> Result<Value> {
        let ctx = self.begin("Transpose");
        let xs = self.shape(x).to_vec();
        let mut seen = vec![false; xs.len()];
        if perm.len() != xs.len()
            || perm.iter().any(|&p| {
                p < 0 || p as usize >= xs.len() || std::mem::replace(&mut seen[p as usize], true)
            })
        {
            return Err(ctx.err(format!(
                "perm {perm:?} is not a permutation of the axes of {}",
                format_shape(&xs)
            )));
        }
        let shape = perm.iter().map(|&p| xs[p as usize].clone()).collect();
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x)], vec![attr_ints("perm", perm)], dt, shape)
    }

    pub fn concat(&mut self, xs: &[Value], axis: i64) -> Result<Value> {
        let ctx = self.begin("Concat");
        let Some(&first) = xs.first() else {
            return Err(ctx.err("no inputs"));
        };
        let rank = self.rank(first);
        let a = norm_axis(&ctx, axis, rank)?;
        let dt = self.dtype(first);
        let mut shape = self.shape(first).to_vec();
        let mut total = Dim::from(0i64);
        let mut known = Some(Vec::new());
        for &x in xs {
            let s = self.shape(x);
            if self.dtype(x) != dt
                || s.len() != rank
                || (0..rank).any(|i| i != a && s[i] != shape[i])
            {
                return Err(ctx.err(format!(
                    "input `{}` {} {} does not match {} {} outside axis {a}",
                    self.name_of(x),
                    self.dtype(x),
                    format_shape(s),
                    dt,
                    format_shape(&shape)
                )));
            }
            total = &total + &s[a];
            known = match (known, self.known(x)) {
                (Some(mut k), Some(kx)) => {
                    k.extend_from_slice(kx);
                    Some(k)
                }
                _ => None,
            };
        }
        shape[a] = total;
        let inputs: Vec<Option<Value>> = xs.iter().map(|&x| Some(x)).collect();
        let v = self.single(&ctx, &inputs, vec![attr_int("axis", axis)], dt, shape)?;
        if let (Some(k), true) = (known, rank == 1) {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Split` into pieces of the given (constant) sizes along `axis`.
    pub fn split(&mut self, x: Value, axis: i64, sizes: &[i64]) -> Result<Vec<Value>> {
        let split = self.const_i64(sizes)?;
        let ctx = self.begin("Split");
        let xs = self.shape(x).to_vec();
        let a = norm_axis(&ctx, axis, xs.len())?;
        let total: i64 = sizes.iter().sum();
        if Dim::from(total) != xs[a] {
            return Err(ctx.err(format!(
                "sizes {sizes:?} sum to {total}, but axis {a} of {} is {}",
                format_shape(&xs),
                xs[a]
            )));
        }
        let dt = self.dtype(x);
        let outs = sizes
            .iter()
            .map(|&s| {
                let mut sh = xs.clone();
                sh[a] = Dim::from(s);
                (dt, sh)
            })
            .collect();
        self.emit(
            &ctx,
            "",
            &[Some(x), Some(split)],
            vec![attr_int("axis", axis)],
            outs,
        )
    }

    /// `Slice` of `[start, end)` along each listed axis, step 1. Constant negative bounds count
    /// from the end and constant bounds are clamped as ONNX does; symbolic bounds are taken to lie
    /// within the axis.
    pub fn slice(&mut self, x: Value, ranges: &[(i64, Dim, Dim)]) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let probe = self.begin("Slice");
        let mut shape = xs.clone();
        let (mut starts, mut ends, mut axes) = (Vec::new(), Vec::new(), Vec::new());
        for (axis, start, end) in ranges {
            let a = norm_axis(&probe, *axis, xs.len())?;
            let n = &xs[a];
            let resolve = |b: &Dim| -> Dim {
                match (b.as_const(), n.as_const()) {
                    (Some(c), Some(nc)) => {
                        Dim::from(if c < 0 { (nc + c).max(0) } else { c.min(nc) })
                    }
                    (Some(c), None) if c < 0 => n + c,
                    (Some(c), None) if c == i64::MAX => n.clone(),
                    _ => b.clone(),
                }
            };
            let (s, e) = (resolve(start), resolve(end));
            let len = &e - &s;
            if let Some(c) = len.as_const() {
                if c < 0 {
                    return Err(probe.err(format!(
                        "empty or reversed range {start}..{end} on axis {a} of {}",
                        format_shape(&xs)
                    )));
                }
            }
            shape[a] = len;
            starts.push(start.clone());
            ends.push(end.clone());
            axes.push(*axis);
        }
        let sv = self.dims_value(&starts)?;
        let ev = self.dims_value(&ends)?;
        let av = self.const_i64(&axes)?;
        let dt = self.dtype(x);
        let known = match (self.known(x).map(|k| k.to_vec()), xs.len(), ranges) {
            (Some(k), 1, [(_, s, e)]) => match (s.as_const(), e.as_const()) {
                (Some(s), Some(e)) => {
                    let n = k.len() as i64;
                    let s = if s < 0 { (n + s).max(0) } else { s.min(n) } as usize;
                    let e = if e < 0 { (n + e).max(0) } else { e.min(n) } as usize;
                    Some(k[s..e.max(s)].to_vec())
                }
                _ => None,
            },
            _ => None,
        };
        let v = self.single(
            &probe,
            &[Some(x), Some(sv), Some(ev), Some(av)],
            vec![],
            dt,
            shape,
        )?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    /// `Pad` with constant pads (ONNX order: all begins, then all ends).
    pub fn pad(&mut self, x: Value, pads: &[i64], mode: PadMode, value: f32) -> Result<Value> {
        let pv = self.const_i64(pads)?;
        let cv = if mode == PadMode::Constant {
            Some(self.scalar_f32(value)?)
        } else {
            None
        };
        let ctx = self.begin("Pad");
        let xs = self.shape(x).to_vec();
        if pads.len() != 2 * xs.len() {
            return Err(ctx.err(format!(
                "{} pads for rank {} ({})",
                pads.len(),
                xs.len(),
                format_shape(&xs)
            )));
        }
        let r = xs.len();
        let shape = (0..r).map(|i| &xs[i] + (pads[i] + pads[r + i])).collect();
        let m = match mode {
            PadMode::Constant => "constant",
            PadMode::Edge => "edge",
            PadMode::Reflect => "reflect",
        };
        let dt = self.dtype(x);
        self.single(
            &ctx,
            &[Some(x), Some(pv), cv],
            vec![attr_string("mode", m)],
            dt,
            shape,
        )
    }

    /// `Gather` along `axis` with int64 `indices`.
    pub fn gather(&mut self, x: Value, indices: Value, axis: i64) -> Result<Value> {
        let ctx = self.begin("Gather");
        self.expect_dtype(&ctx, indices, "indices", &[DType::I64])?;
        let xs = self.shape(x).to_vec();
        let a = norm_axis(&ctx, axis, xs.len())?;
        let mut shape = xs[..a].to_vec();
        shape.extend_from_slice(self.shape(indices));
        shape.extend_from_slice(&xs[a + 1..]);
        let known = match (
            self.known(x),
            self.constant_of(indices).and_then(|t| t.as_i64()),
        ) {
            (Some(k), Some(idx)) if xs.len() == 1 => idx
                .iter()
                .map(|&i| {
                    let n = k.len() as i64;
                    let i = if i < 0 { i + n } else { i };
                    (0..n).contains(&i).then(|| k[i as usize].clone())
                })
                .collect::<Option<Vec<_>>>(),
            _ => None,
        };
        if let Some(idx) = self.constant_of(indices).and_then(|t| t.as_i64()) {
            if let Some(n) = xs[a].as_const() {
                if let Some(bad) = idx.iter().find(|&&i| i < -n || i >= n) {
                    return Err(ctx.err(format!(
                        "index {bad} is out of range for axis {a} of size {n}"
                    )));
                }
            }
        }
        let dt = self.dtype(x);
        let v = self.single(
            &ctx,
            &[Some(x), Some(indices)],
            vec![attr_int("axis", axis)],
            dt,
            shape,
        )?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    pub fn unsqueeze(&mut self, x: Value, axes: &[i64]) -> Result<Value> {
        let av = self.const_i64(axes)?;
        let ctx = self.begin("Unsqueeze");
        let xs = self.shape(x).to_vec();
        let out_rank = xs.len() + axes.len();
        let norm: Vec<usize> = axes
            .iter()
            .map(|&a| norm_axis(&ctx, a, out_rank))
            .collect::<Result<_>>()?;
        let mut it = xs.iter();
        let shape = (0..out_rank)
            .map(|i| {
                if norm.contains(&i) {
                    Dim::from(1i64)
                } else {
                    it.next().unwrap().clone()
                }
            })
            .collect();
        let dt = self.dtype(x);
        let known = self.known(x).map(|k| k.to_vec());
        let v = self.single(&ctx, &[Some(x), Some(av)], vec![], dt, shape)?;
        if let Some(k) = known {
            self.set_known(v, k);
        }
        Ok(v)
    }

    pub fn squeeze(&mut self, x: Value, axes: &[i64]) -> Result<Value> {
        let av = self.const_i64(axes)?;
        let ctx = self.begin("Squeeze");
        let xs = self.shape(x).to_vec();
        let norm: Vec<usize> = axes
            .iter()
            .map(|&a| norm_axis(&ctx, a, xs.len()))
            .collect::<Result<_>>()?;
        for &a in &norm {
            if xs[a] != Dim::from(1i64) {
                return Err(ctx.err(format!("axis {a} of {} is not 1", format_shape(&xs))));
            }
        }
        let shape = xs
            .iter()
            .enumerate()
            .filter(|(i, _)| !norm.contains(i))
            .map(|(_, d)| d.clone())
            .collect();
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x), Some(av)], vec![], dt, shape)
    }

    /// `Resize` of the spatial axes (2..) by per-axis scales. Symbolic axes need integer scales
    /// or scales 1/k.
    pub fn resize(
        &mut self,
        x: Value,
        spatial_scales: &[f32],
        mode: ResizeMode,
        coordinate_mode: &str,
    ) -> Result<Value> {
        let xs = self.shape(x).to_vec();
        let mut scales = vec![1.0f32; 2];
        scales.extend_from_slice(spatial_scales);
        let sv = self.constant(Tensor::f32(&[scales.len()], scales.clone()))?;
        let ctx = self.begin("Resize");
        if scales.len() != xs.len() {
            return Err(ctx.err(format!(
                "{} spatial scales for input {}",
                spatial_scales.len(),
                format_shape(&xs)
            )));
        }
        let mut shape = Vec::new();
        for (d, &s) in xs.iter().zip(&scales) {
            shape.push(if let Some(c) = d.as_const() {
                Dim::from((c as f64 * s as f64).floor() as i64)
            } else if s >= 1.0 && s.fract() == 0.0 {
                d * (s as i64)
            } else if s < 1.0 && (1.0 / s).fract() == 0.0 {
                d.div_floor((1.0 / s) as i64)
            } else {
                return Err(ctx.err(format!("scale {s} on symbolic axis {d}")));
            });
        }
        let mut attrs = vec![
            attr_string(
                "mode",
                match mode {
                    ResizeMode::Nearest => "nearest",
                    ResizeMode::Linear => "linear",
                },
            ),
            attr_string("coordinate_transformation_mode", coordinate_mode),
        ];
        if mode == ResizeMode::Nearest {
            attrs.push(attr_string("nearest_mode", "floor"));
        }
        let dt = self.dtype(x);
        self.single(&ctx, &[Some(x), None, Some(sv)], attrs, dt, shape)
    }

    /// `DFT` (opset 20) along `axis`; the input's last axis is 1 (real) or 2 (complex).
    pub fn dft(&mut self, x: Value, axis: i64, inverse: bool, onesided: bool) -> Result<Value> {
        let axis_v = self.scalar_i64(axis)?;
        let ctx = self.begin("DFT");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let xs = self.shape(x).to_vec();
        let r = xs.len();
        let last = xs.last().and_then(|d| d.as_const());
        if r < 2 || !matches!(last, Some(1) | Some(2)) {
            return Err(ctx.err(format!(
                "input {} must end in an axis of 1 (real) or 2 (complex)",
                format_shape(&xs)
            )));
        }
        let a = norm_axis(&ctx, axis, r)?;
        if a == r - 1 {
            return Err(ctx.err("the transform axis cannot be the real/imaginary axis"));
        }
        if inverse && onesided {
            return Err(ctx.err("an inverse DFT cannot be onesided"));
        }
        let mut shape = xs.clone();
        if onesided {
            shape[a] = xs[a].div_floor(2) + 1;
        }
        shape[r - 1] = Dim::from(2i64);
        let attrs = vec![
            attr_int("inverse", inverse as i64),
            attr_int("onesided", onesided as i64),
        ];
        self.single(
            &ctx,
            &[Some(x), None, Some(axis_v)],
            attrs,
            DType::F32,
            shape,
        )
    }
}

fn check_geometry(ctx: &NodeCtx, o: &ConvOpts, sp: usize, transpose: bool) -> Result<()> {
    if o.strides.len() != sp || o.dilations.len() != sp || o.pads.len() != 2 * sp {
        return Err(ctx.err(format!(
            "strides {:?}, dilations {:?} and pads {:?} do not fit {sp} spatial axes",
            o.strides, o.dilations, o.pads
        )));
    }
    if transpose && !o.output_padding.is_empty() && o.output_padding.len() != sp {
        return Err(ctx.err(format!(
            "output_padding {:?} does not fit {sp} spatial axes",
            o.output_padding
        )));
    }
    if o.group < 1
        || o.strides.iter().chain(&o.dilations).any(|&s| s < 1)
        || o.pads.iter().any(|&p| p < 0)
    {
        return Err(ctx.err("group, strides and dilations must be positive and pads non-negative"));
    }
    Ok(())
}
