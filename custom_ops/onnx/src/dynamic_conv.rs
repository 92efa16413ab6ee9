//! `ai.phasornet.DynamicConv3x3` in a graph: the custom node, or the unfold (pad, nine slices,
//! concat) and a batched MatMul.

use phasor_graph::{Dim, Graph, PadMode, Value};
use phasor_ops::{DynamicConv3x3, Kernel};

use crate::{check_f32, symbolic, Emit, OpForm};

impl Emit for DynamicConv3x3 {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(vec![dynamic_conv3x3(g, inputs[0], inputs[1], form)?])
    }
}

/// Emits the per-sample 3x3 convolution of `x` (`[N, Cin, H, W]`) by `w` (`[N, Cout, Cin, 3,
/// 3]`): the custom node, or the standard unfold (pad, nine slices, concat, batched MatMul).
pub fn dynamic_conv3x3(
    g: &mut Graph,
    x: Value,
    w: Value,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    let ctx = g.begin(DynamicConv3x3::OP_TYPE);
    for v in [x, w] {
        check_f32(g, &ctx, v)?;
    }
    let shape = symbolic(g, &[x, w], |s| DynamicConv3x3.output_shape(s[0], s[1]))
        .map_err(|e| ctx.err(e.message))?;
    match form {
        OpForm::Custom => Ok(crate::custom_node(g, &ctx, &[x, w], vec![], vec![shape])?[0]),
        OpForm::Standard => {
            let cin = crate::channels_of(g, &ctx, x)?;
            let cout = shape[1].as_const().ok_or_else(|| {
                ctx.err("the standard-op form needs a constant Cout (W's axis 1)")
            })?;
            let nn = g.dim(x, 0);
            // the weight tap-major, [N, Cout, 3, 3, Cin] -> [N, Cout, 9 Cin], like the unfold
            let wt = g.transpose(w, &[0, 1, 3, 4, 2])?;
            let wt = g.reshape(wt, &[nn.clone(), Dim::from(cout), (9 * cin).into()])?;
            let xp = g.pad(x, &[0, 0, 1, 1, 0, 0, 1, 1], PadMode::Constant, 0.0)?;
            let end = |o: i64| match o {
                2 => Dim::from(i64::MAX),
                _ => Dim::from(o - 2),
            };
            let mut taps = Vec::with_capacity(9);
            for a in 0..3i64 {
                for e in 0..3i64 {
                    taps.push(
                        g.slice(xp, &[(2, Dim::from(a), end(a)), (3, Dim::from(e), end(e))])?,
                    );
                }
            }
            let cols = g.concat(&taps, 1)?;
            let hw = &shape[2] * &shape[3];
            let cols = g.reshape(cols, &[nn.clone(), (9 * cin).into(), hw])?;
            let y = g.matmul(wt, cols)?;
            g.reshape(y, &shape)
        }
    }
}
