//! `MatMul`.

use super::*;
use crate::graph::{format_shape, Graph, Result, Value};
use crate::tensor::DType;

impl Graph {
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
}
