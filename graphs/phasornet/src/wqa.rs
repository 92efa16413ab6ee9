//! Wavelet query attention (WQA, eqs. 8-10) and the transformer block built on it.

use phasor_graph::{Result, Value};

use crate::config::WqaForm;
use crate::{c_of, Net};

impl Net<'_> {
    /// `IDWT(psi_b(DWT(x)))` with a depthwise-separable 3x3 per subband named `{prefix}_{band}`,
    /// cropped to x's size, from the subbands `bands` of x.
    fn wavelet_branch(&mut self, prefix: &str, x: Value, bands: &[Value; 4]) -> Result<Value> {
        let c = c_of(&self.g, x);
        let mut processed = Vec::new();
        for (b, name) in bands.iter().zip(["ll", "lh", "hl", "hh"]) {
            let y = self.conv(&format!("{prefix}_{name}.depthwise"), *b, c, 3, 1, c, false)?;
            processed.push(self.conv(
                &format!("{prefix}_{name}.pointwise"),
                y,
                c,
                1,
                1,
                1,
                false,
            )?);
        }
        let bands = [processed[0], processed[1], processed[2], processed[3]];
        let wavelet = self.wavelet.clone();
        let y = phasor_ops_onnx::idwt2(&mut self.g, bands, &wavelet, self.form)?;
        // the inverse of an odd length is one longer; the crop also gives tract x's dims
        self.g.crop_like(y, x, &[2, 3])
    }

    /// WQA: the query from the wavelet subbands (DWT, a depthwise-separable 3x3 per subband,
    /// IDWT), keys and values from a 1x1 + 3x3 depthwise conv, transposed attention. The
    /// ablations: Q, K and V all from the wavelet branch (`symmetric`), or all from one 1x1 +
    /// 3x3 depthwise `qkv` projection (`none`, Restormer's attention).
    pub fn wavelet_query_attention(&mut self, x: Value, heads: usize) -> Result<Value> {
        let c = c_of(&self.g, x);
        let wavelet = self.wavelet.clone();
        let form = self.cfg.wqa;
        self.scoped("attn", |n| {
            let (q, k, v) = match form {
                WqaForm::Asymmetric | WqaForm::Symmetric => {
                    let bands = phasor_ops_onnx::dwt2(&mut n.g, x, &wavelet, n.form)?;
                    let q = n.wavelet_branch("q", x, &bands)?;
                    if form == WqaForm::Symmetric {
                        let k = n.wavelet_branch("k", x, &bands)?;
                        (q, k, n.wavelet_branch("v", x, &bands)?)
                    } else {
                        let w_kv = n.conv_params("kv", [2 * c, c, 1, 1], None)?.0;
                        let w_dw = n.conv_params("kv_dwconv", [2 * c, 1, 3, 3], None)?.0;
                        let k = n.projection_part(x, w_kv, w_dw, 0, c)?;
                        (q, k, n.projection_part(x, w_kv, w_dw, c, c)?)
                    }
                }
                WqaForm::None => {
                    let w = n.conv_params("qkv", [3 * c, c, 1, 1], None)?.0;
                    let w_dw = n.conv_params("qkv_dwconv", [3 * c, 1, 3, 3], None)?.0;
                    let q = n.projection_part(x, w, w_dw, 0, c)?;
                    let k = n.projection_part(x, w, w_dw, c, c)?;
                    (q, k, n.projection_part(x, w, w_dw, 2 * c, c)?)
                }
            };
            let a = n.attention_weights(q, k, heads)?;
            let y = n.apply_attention(a, v, heads)?;
            n.conv("project_out", y, c, 1, 1, 1, false)
        })
    }

    /// A transformer block with WQA: `x + wqa(norm1(x))`, then `x + feed_forward(norm2(x))` (GDFN).
    pub(crate) fn wqa_block(&mut self, name: &str, x: Value, heads: usize) -> Result<Value> {
        self.scoped(name, |n| {
            let y = n.norm("norm1", x)?;
            let y = n.wavelet_query_attention(y, heads)?;
            let x = n.g.add(x, y)?;
            let y = n.norm("norm2", x)?;
            let y = n.feed_forward(y)?;
            n.g.add(x, y)
        })
    }
}
