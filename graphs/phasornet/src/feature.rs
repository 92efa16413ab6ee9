//! The phase-augmented transformer (PAT): feature extraction with phase-augmented
//! cross-attention (PAC) between the views, the paper's eqs. 2-6.

use phasor_graph::{Result, Value};

use crate::{c_of, Net};

impl Net<'_> {
    /// One PAC block: phase-augmented cross-attention between the views, then the GDFN; the
    /// same weights serve both views.
    pub fn pac_block(&mut self, xl: Value, xr: Value, heads: usize) -> Result<(Value, Value)> {
        let c = c_of(&self.g, xl);
        let (ol, or) = self.scoped("attn", |n| {
            let nl = n.norm("norm", xl)?;
            let nr = n.norm("norm", xr)?;
            // Only Q_L, K_R, V_L and V_R are used: each is computed alone from its rows of the
            // shared qkv projection (q, k, v), Q_R and K_L not at all.
            let w_qkv = n.conv_params("qkv", [3 * c, c, 1, 1], None)?.0;
            let w_dw = n.conv_params("qkv_dwconv", [3 * c, 1, 3, 3], None)?.0;
            let q_l = n.projection_part(nl, w_qkv, w_dw, 0, c)?;
            let v_l = n.projection_part(nl, w_qkv, w_dw, 2 * c, c)?;
            let k_r = n.projection_part(nr, w_qkv, w_dw, c, c)?;
            let v_r = n.projection_part(nr, w_qkv, w_dw, 2 * c, c)?;
            // phi(x) = Re(IFFT2(F/(|F|+eps))), projected to the embedding, added to Q_L and K_R
            // (without it, the "w/o PAC" ablation: plain cross-attention)
            let (ql, kr) = if n.cfg.phase {
                let mut phase = Vec::new();
                for t in [xl, xr] {
                    let phi = phasor_ops_onnx::phase_only(&mut n.g, t, 1e-5, n.form)?;
                    phase.push(n.conv("phase_proj", phi, c, 1, 1, 1, false)?);
                }
                (n.g.add(q_l, phase[0])?, n.g.add(k_r, phase[1])?)
            } else {
                (q_l, k_r)
            };
            let a = n.attention_weights(ql, kr, heads)?;
            let mut outs = Vec::new();
            for (v, x) in [(v_l, xl), (v_r, xr)] {
                let av = n.apply_attention(a, v, heads)?;
                let p = n.conv("project_out", av, c, 1, 1, 1, false)?;
                outs.push(n.g.add(p, x)?);
            }
            Ok::<_, phasor_graph::GraphError>((outs[0], outs[1]))
        })?;
        let mut res = Vec::new();
        for x in [ol, or] {
            let y = self.norm("norm2", x)?;
            let y = self.feed_forward(y)?;
            res.push(self.g.add(x, y)?);
        }
        Ok((res[0], res[1]))
    }

    /// The phase-augmented transformer: left and right features at 1, 1/2, 1/4 with C, 2C, 4C
    /// channels, shared weights.
    pub fn feature(&mut self, left: Value, right: Value) -> Result<[(Value, Value); 3]> {
        let c = self.cfg.feature_channels;
        self.scoped("feature", |n| {
            let mut xl = n.conv("stem", left, c, 3, 1, 1, true)?;
            xl = n.lrelu(xl)?;
            let mut xr = n.conv("stem", right, c, 3, 1, 1, true)?;
            xr = n.lrelu(xr)?;
            let mut out = Vec::new();
            for level in 0..3 {
                if level > 0 {
                    let ch = c << level;
                    let name = format!("down.{level}");
                    xl = n.conv(&name, xl, ch, 3, 2, 1, true)?;
                    xl = n.lrelu(xl)?;
                    xr = n.conv(&name, xr, ch, 3, 2, 1, true)?;
                    xr = n.lrelu(xr)?;
                }
                for b in 0..n.cfg.feature_blocks[level] {
                    let heads = n.cfg.feature_heads[level];
                    (xl, xr) = n.scoped(&format!("stages.{level}.{b}"), |n| {
                        n.pac_block(xl, xr, heads)
                    })?;
                }
                n.probe(format!("feature.{level}.left"), xl);
                n.probe(format!("feature.{level}.right"), xr);
                out.push((xl, xr));
            }
            Ok([out[0], out[1], out[2]])
        })
    }
}
