//! `ai.phasornet.SoftArgmin` in a graph: the custom node, or its decomposition (ReduceMax, the
//! window's mask, Exp and one 1x1 Conv for both sums).

use phasor_graph::{ConvOpts, DType, Dim, Graph, Tensor, Value};
use phasor_ops::{Kernel, SoftArgmin};

use crate::{check_f32, symbolic, Emit, OpForm};

impl Emit for SoftArgmin {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(vec![soft_argmin(
            g,
            inputs[0],
            self.step,
            self.window,
            form,
        )?])
    }
}

/// Emits the soft-argmin of the volume `x` (`[N, D, ...]`) with hypotheses `step` apart, over
/// the hypotheses within `window` of the largest (0: all): the custom node, or its standard
/// decomposition (which needs D known).
pub fn soft_argmin(
    g: &mut Graph,
    x: Value,
    step: f32,
    window: u32,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    let ctx = g.begin(SoftArgmin::OP_TYPE);
    check_f32(g, &ctx, x)?;
    let op = SoftArgmin::new(step, window).map_err(|e| ctx.err(e.message))?;
    let shape = symbolic(g, &[x], |s| op.output_shape(s[0])).map_err(|e| ctx.err(e.message))?;
    match form {
        OpForm::Custom => {
            let mut attrs = vec![phasor_graph::attr_float("step", step)];
            if window > 0 {
                // absent is 0, so a model without a window reads as it did before the attribute
                attrs.push(phasor_graph::attr_int("window", window.into()));
            }
            Ok(crate::custom_node(g, &ctx, &[x], attrs, vec![shape])?[0])
        }
        OpForm::Standard if shape.len() != 4 => {
            // the sums' 1x1 Conv is 2-D: [N, D, ...] runs as [N, D, 1, S], S the positions
            let dims = g.shape(x).to_vec();
            let positions = dims[2..].iter().fold(Dim::from(1i64), |acc, d| &acc * d);
            let planar = [dims[0].clone(), dims[1].clone(), Dim::from(1i64), positions];
            let x = g.reshape(x, &planar)?;
            let y = soft_argmin(g, x, step, window, form)?;
            g.reshape(y, &shape)
        }
        OpForm::Standard => {
            let d = crate::channels_of(g, &ctx, x)?;
            let rank = shape.len();
            let m = g.reduce_max(x, &[1], true)?;
            let x = match window {
                0 => x,
                r => {
                    let peak = g.argmax(x, 1, true)?;
                    let peak = g.cast(peak, DType::F32)?;
                    let mut ishape = vec![1, d];
                    ishape.resize(rank, 1);
                    let index =
                        g.constant(Tensor::f32(&ishape, (0..d).map(|i| i as f32).collect()))?;
                    let offset = g.sub(index, peak)?;
                    let distance = g.abs(offset)?;
                    let r = g.scalar_f32(r as f32)?;
                    let outside = g.less(r, distance)?;
                    let outside = g.cast(outside, DType::F32)?;
                    // 1e30 below any finite value of a volume: exp(x - 1e30 - m) is exactly 0
                    let below = g.scalar_f32(-1e30)?;
                    let outside = g.mul(outside, below)?;
                    g.add(x, outside)?
                }
            };
            let shifted = g.sub(x, m)?;
            let e = g.exp(shifted)?;
            // one 1x1 conv gives both sums: onnxruntime's Softmax over a non-last axis
            // transposes the whole volume twice
            let weights = (0..d)
                .map(|_| 1.0)
                .chain((0..d).map(|i| i as f32 * step))
                .collect();
            let mut wshape = vec![2, d];
            wshape.resize(rank, 1);
            let weights = g.constant(Tensor::f32(&wshape, weights))?;
            let sums = g.conv(e, weights, None, &ConvOpts::valid())?;
            let parts = g.split(sums, 1, &[1, 1])?;
            g.div(parts[1], parts[0])
        }
    }
}
