//! Standard ONNX op constructors. Each checks its inputs' dtypes and shapes and infers its outputs,
//! so that a mistake fails here, naming the node, rather than inside a runtime.

use phasor_onnx_proto as pb;

mod conv;
mod elementwise;
mod matmul;
mod reduce;
mod resize;
mod shape;

pub use conv::ConvOpts;

use crate::dim::Dim;
use crate::graph::{format_shape, Graph, NodeCtx, Result, Value};
use crate::tensor::DType;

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

pub(crate) fn norm_axis(ctx: &NodeCtx, axis: i64, rank: usize) -> Result<usize> {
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

pub(crate) fn product(dims: &[Dim]) -> Dim {
    dims.iter().fold(Dim::from(1i64), |acc, d| &acc * d)
}

/// Elementwise arithmetic on the int64 values the builder follows, with broadcasting of size 1.
pub(crate) fn known_binary(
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

impl Graph {
    pub(crate) fn single(
        &mut self,
        ctx: &NodeCtx,
        inputs: &[Option<Value>],
        attrs: Vec<pb::AttributeProto>,
        dt: DType,
        shape: Vec<Dim>,
    ) -> Result<Value> {
        Ok(self.emit(ctx, "", inputs, attrs, vec![(dt, shape)])?[0])
    }

    pub(crate) fn expect_dtype(
        &self,
        ctx: &NodeCtx,
        v: Value,
        what: &str,
        dts: &[DType],
    ) -> Result<()> {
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

    pub(crate) fn expect_rank(
        &self,
        ctx: &NodeCtx,
        v: Value,
        what: &str,
        rank: usize,
    ) -> Result<()> {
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
}
