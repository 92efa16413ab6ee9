//! Cross-dimensional gated attention (CDGA, eq. 11) and its omni-dimensional dynamic conv
//! (ODConv, CDC3, eq. 12).

use phasor_graph::{ConvOpts, Dim, Result, Tensor, Value};

use crate::{c_of, Init, Net};

impl Net<'_> {
    /// ODConv 3x3 (CDC3): kernel, filter, channel and spatial attention from a pooled
    /// descriptor; the per-sample weight is computed at run time and applied by
    /// `ai.phasornet.DynamicConv3x3` (or its standard unfold), so N stays symbolic. BatchNorm is
    /// folded into its 1x1 conv.
    pub fn odconv(&mut self, x: Value, cout: usize) -> Result<Value> {
        let cin = c_of(&self.g, x);
        let kn = self.cfg.odconv_kernels;
        let att = (cin as f32 * 0.0625) as usize;
        let att = att.max(16);
        self.scoped("odconv", |n| {
            let pooled = n.g.reduce_mean(x, &[2, 3], true)?;
            // fc (no bias) + BatchNorm folded: w' = w * s, b' = beta - mean * s, s = gamma / sqrt(var + eps)
            let fc_name = n.g.param_name("fc.weight");
            let fc =
                n.w.get_values(&fc_name, &[att, cin, 1, 1], Init::Uniform { fan_in: cin });
            let bn = |n: &mut Self, leaf: &str, init: f32| {
                let name = n.g.param_name(&format!("bn.{leaf}"));
                n.w.get_values(&name, &[att], Init::Const(init))
            };
            let (gamma, beta, mean, var) = (
                bn(n, "weight", 1.0),
                bn(n, "bias", 0.0),
                bn(n, "running_mean", 0.0),
                bn(n, "running_var", 1.0),
            );
            let scale: Vec<f32> = gamma
                .iter()
                .zip(&var)
                .map(|(g, v)| g / (v + 1e-5).sqrt())
                .collect();
            let fw: Vec<f32> = fc
                .chunks(cin)
                .zip(&scale)
                .flat_map(|(row, s)| row.iter().map(move |v| v * s))
                .collect();
            let fb: Vec<f32> = beta
                .iter()
                .zip(&mean)
                .zip(&scale)
                .map(|((b, m), s)| b - m * s)
                .collect();
            let fwv =
                n.g.initializer(&fc_name, Tensor::f32(&[att, cin, 1, 1], fw))?;
            let fb_name = n.g.param_name("bn.bias");
            let fbv = n.g.initializer(&fb_name, Tensor::f32(&[att], fb))?;
            let hid = n.g.conv(pooled, fwv, Some(fbv), &ConvOpts::valid())?;
            let hid = n.g.relu(hid)?;
            let channel = n.conv("channel_fc", hid, cin, 1, 1, 1, true)?;
            let channel = n.g.sigmoid(channel)?;
            let filter = n.conv("filter_fc", hid, cout, 1, 1, 1, true)?;
            let filter = n.g.sigmoid(filter)?;
            let spatial = n.conv("spatial_fc", hid, 9, 1, 1, 1, true)?;
            let spatial = n.g.sigmoid(spatial)?;
            let kernel = n.conv("kernel_fc", hid, kn, 1, 1, 1, true)?;
            let kernel = n.g.softmax(kernel, 1)?;
            // the per-sample weight [N, Cout, Cin, 3, 3]: the K kernels mixed by the kernel
            // attention, with the spatial, channel and filter attentions folded in. Scaling
            // input channel c by a or output o by b scales the weight's [o, c] taps alike, so the
            // full-resolution maps are never multiplied
            let w = n.param(
                "weight",
                &[kn, cout, cin, 3, 3],
                Init::Uniform { fan_in: cin * 9 },
            )?;
            let w = n.g.unsqueeze(w, &[0])?;
            let nn = n.g.dim(x, 0);
            let one = || Dim::from(1i64);
            let katt = [nn.clone(), kn.into(), one(), one(), one(), one()];
            let katt = n.g.reshape(kernel, &katt)?;
            let satt = [nn.clone(), one(), one(), one(), 3i64.into(), 3i64.into()];
            let satt = n.g.reshape(spatial, &satt)?;
            let w = n.g.mul(w, katt)?;
            let w = n.g.mul(w, satt)?;
            let w = n.g.reduce_sum(w, &[1], false)?;
            let catt = [nn.clone(), one(), cin.into(), one(), one()];
            let catt = n.g.reshape(channel, &catt)?;
            let fatt = [nn, cout.into(), one(), one(), one()];
            let fatt = n.g.reshape(filter, &fatt)?;
            let w = n.g.mul(w, catt)?;
            let w = n.g.mul(w, fatt)?;
            phasor_ops_onnx::dynamic_conv3x3(&mut n.g, x, w, n.form)
        })
    }

    /// CDGA: `Z = C3(a) * GELU(CDC3(a))`.
    pub fn cdga(&mut self, name: &str, a: Value) -> Result<Value> {
        let c = c_of(&self.g, a);
        self.scoped(name, |n| {
            let z = n.conv("conv", a, c, 3, 1, 1, true)?;
            let gate = n.odconv(a, c)?;
            let gate = n.g.gelu(gate)?;
            n.g.mul(z, gate)
        })
    }
}
