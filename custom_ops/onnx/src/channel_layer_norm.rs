//! `ai.phasornet.ChannelLayerNorm` in a graph: the custom node, or LayerNorm over axis 1 in
//! standard ops (ReduceMean, Sub, Mul, Sqrt, Div).

use phasor_graph::{Dim, Graph, Value};
use phasor_ops::{ChannelLayerNorm, Kernel};

use crate::{check_f32, symbolic, Emit, OpForm};

impl Emit for ChannelLayerNorm {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(vec![channel_layer_norm(
            g,
            inputs[0],
            inputs[1],
            inputs[2],
            self.epsilon,
            form,
        )?])
    }
}

/// Emits the channel LayerNorm of `x` (`[N, C, ...]`) with `scale` and `bias` (`[C]`): the custom
/// node, or its standard decomposition.
pub fn channel_layer_norm(
    g: &mut Graph,
    x: Value,
    scale: Value,
    bias: Value,
    epsilon: f32,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    let op = ChannelLayerNorm { epsilon };
    let ctx = g.begin(ChannelLayerNorm::OP_TYPE);
    for v in [x, scale, bias] {
        check_f32(g, &ctx, v)?;
    }
    let shape =
        symbolic(g, &[x, scale, bias], |s| op.output_shape(s)).map_err(|e| ctx.err(e.message))?;
    match form {
        OpForm::Custom => {
            let attrs = vec![phasor_graph::attr_float("epsilon", epsilon)];
            Ok(crate::custom_node(g, &ctx, &[x, scale, bias], attrs, vec![shape])?[0])
        }
        OpForm::Standard => {
            // [1, C, 1, ...]: the parameters broadcast along axis 1
            let mut dims = vec![Dim::from(1i64), shape[1].clone()];
            dims.resize(shape.len(), Dim::from(1i64));
            let mean = g.reduce_mean(x, &[1], true)?;
            let d = g.sub(x, mean)?;
            let sq = g.mul(d, d)?;
            let var = g.reduce_mean(sq, &[1], true)?;
            let var = g.add_scalar(var, epsilon)?;
            let sd = g.sqrt(var)?;
            let y = g.div(d, sd)?;
            let w = g.reshape(scale, &dims)?;
            let b = g.reshape(bias, &dims)?;
            let y = g.mul(y, w)?;
            g.add(y, b)
        }
    }
}
