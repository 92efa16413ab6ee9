//! `Conv` and `ConvTranspose`, and their geometry.

use super::*;
use crate::graph::{format_shape, Graph, NodeCtx, Result, Value};
use crate::tensor::DType;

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
}

impl Graph {
    /// `Conv`. The weight may be an initializer or a value computed in the graph.
    pub fn conv(&mut self, x: Value, w: Value, b: Option<Value>, o: &ConvOpts) -> Result<Value> {
        let ctx = self.begin("Conv");
        let (sp, kernel) = self.check_conv(&ctx, "Conv", x, w, o)?;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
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
        self.check_bias(&ctx, b, &ws[0])?;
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
        let attrs = geometry_attrs(&kernel, o);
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
        let (sp, kernel) = self.check_conv(&ctx, "ConvTranspose", x, w, o)?;
        let (xs, ws) = (self.shape(x).to_vec(), self.shape(w).to_vec());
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
        self.check_bias(&ctx, b, &cout)?;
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
        let mut attrs = geometry_attrs(&kernel, o);
        if opad.iter().any(|&p| p != 0) {
            attrs.push(attr_ints("output_padding", &opad));
        }
        self.single(&ctx, &[Some(x), Some(w), b], attrs, DType::F32, shape)
    }

    /// What `Conv` and `ConvTranspose` check alike: a float32 input `[N, C, spatial...]`, a
    /// float32 weight of the same rank with a constant kernel, and geometry that fits. Returns the
    /// number of spatial axes and the kernel.
    fn check_conv(
        &self,
        ctx: &NodeCtx,
        op: &str,
        x: Value,
        w: Value,
        o: &ConvOpts,
    ) -> Result<(usize, Vec<i64>)> {
        self.expect_dtype(ctx, x, "input", &[DType::F32])?;
        self.expect_dtype(ctx, w, "weight", &[DType::F32])?;
        let rank = self.rank(x);
        if rank < 3 {
            return Err(ctx.err(format!(
                "input `{}` has rank {rank}; {op} needs [N, C, spatial...]",
                self.name_of(x)
            )));
        }
        self.expect_rank(ctx, w, "weight", rank)?;
        let sp = rank - 2;
        check_geometry(ctx, o, sp, op == "ConvTranspose")?;
        let ws = self.shape(w);
        let kernel = ws[2..]
            .iter()
            .map(|d| {
                d.as_const().ok_or_else(|| {
                    ctx.err(format!(
                        "weight has symbolic kernel size {}",
                        format_shape(ws)
                    ))
                })
            })
            .collect::<Result<_>>()?;
        Ok((sp, kernel))
    }

    /// An optional bias must be `[channels]`.
    fn check_bias(&self, ctx: &NodeCtx, b: Option<Value>, channels: &Dim) -> Result<()> {
        match b {
            Some(b) if self.shape(b) != [channels.clone()] => Err(ctx.err(format!(
                "bias `{}` has shape {}, expected [{channels}]",
                self.name_of(b),
                format_shape(self.shape(b))
            ))),
            _ => Ok(()),
        }
    }
}

/// The attributes `Conv` and `ConvTranspose` share, in the order both write them.
fn geometry_attrs(kernel: &[i64], o: &ConvOpts) -> Vec<pb::AttributeProto> {
    vec![
        attr_ints("kernel_shape", kernel),
        attr_ints("strides", &o.strides),
        attr_ints("pads", &o.pads),
        attr_ints("dilations", &o.dilations),
        attr_int("group", o.group),
    ]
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
