//! `ai.phasornet.UpsampleVolume` in a graph: the custom node, or a fixed 1x1 Conv that doubles the
//! hypotheses and a bilinear Resize.

use phasor_graph::{ConvOpts, Graph, ResizeMode, Tensor, Value};
use phasor_ops::{Kernel, UpsampleVolume};

use crate::{check_f32, symbolic, Emit, OpForm};

impl Emit for UpsampleVolume {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(vec![upsample_volume(g, inputs[0], form)?])
    }
}

/// Twice the hypotheses of a volume in the standard form: a fixed 1x1 conv, hypothesis 2i is i,
/// 2i+1 the mean of i and i+1, the last repeated. D must be known.
pub fn deepen_volume(g: &mut Graph, x: Value) -> phasor_graph::Result<Value> {
    let ctx = g.begin("DeepenVolume");
    let d = crate::channels_of(g, &ctx, x)?;
    let mut m = vec![0f32; 2 * d * d];
    for i in 0..d {
        m[(2 * i) * d + i] = 1.0;
        m[(2 * i + 1) * d + i] += 0.5;
        m[(2 * i + 1) * d + (i + 1).min(d - 1)] += 0.5;
    }
    let wv = g.constant(Tensor::f32(&[2 * d, d, 1, 1], m))?;
    g.conv(x, wv, None, &ConvOpts::valid())
}

/// Emits the upsampling of the volume `x` (`[N, D, H, W]`) to the next scale: the custom node,
/// or its standard form ([`deepen_volume`], then `Resize`).
pub fn upsample_volume(g: &mut Graph, x: Value, form: OpForm) -> phasor_graph::Result<Value> {
    let ctx = g.begin(UpsampleVolume::OP_TYPE);
    check_f32(g, &ctx, x)?;
    let shape =
        symbolic(g, &[x], |s| UpsampleVolume.output_shape(s[0])).map_err(|e| ctx.err(e.message))?;
    match form {
        OpForm::Custom => Ok(crate::custom_node(g, &ctx, &[x], vec![], vec![shape])?[0]),
        OpForm::Standard => {
            let deeper = deepen_volume(g, x)?;
            g.resize(deeper, &[2.0, 2.0], ResizeMode::Linear, "half_pixel")
        }
    }
}
