//! `Softmax`, `LayerNormalization` and the reductions.

use super::*;
use crate::dim::Dim;
use crate::graph::{format_shape, Graph, Result, Value};
use crate::tensor::DType;

impl Graph {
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
    /// `log(sum(exp(x)))` over `axes`, which runtimes compute without overflow.
    pub fn reduce_log_sum_exp(&mut self, x: Value, axes: &[i64], keepdims: bool) -> Result<Value> {
        self.reduce("ReduceLogSumExp", x, axes, keepdims)
    }

    /// `ArgMax` along `axis`: the first index of the largest value, int64.
    pub fn argmax(&mut self, x: Value, axis: i64, keepdims: bool) -> Result<Value> {
        let ctx = self.begin("ArgMax");
        self.expect_dtype(&ctx, x, "input", &[DType::F32])?;
        let a = norm_axis(&ctx, axis, self.rank(x))?;
        let mut shape = self.shape(x).to_vec();
        if keepdims {
            shape[a] = Dim::from(1i64);
        } else {
            shape.remove(a);
        }
        self.single(
            &ctx,
            &[Some(x)],
            vec![
                attr_int("axis", axis),
                attr_int("keepdims", keepdims as i64),
            ],
            DType::I64,
            shape,
        )
    }
}
