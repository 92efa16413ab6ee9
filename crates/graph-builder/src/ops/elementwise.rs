//! Elementwise ops: activations, arithmetic with broadcasting, comparisons, `Clip`, `Cast`.

use phasor_onnx_proto as pb;

use super::*;
use crate::dim::Dim;
use crate::graph::{Graph, Result, Value};
use crate::tensor::DType;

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

    /// `x + c` with a float scalar constant.
    pub fn add_scalar(&mut self, x: Value, c: f32) -> Result<Value> {
        let s = self.scalar_f32(c)?;
        self.add(x, s)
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
}
