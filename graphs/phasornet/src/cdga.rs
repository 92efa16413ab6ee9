//! Cross-dimensional gated attention (CDGA, eq. 11) and its omni-dimensional dynamic conv
//! (ODConv, CDC3, eq. 12).

use phasor_graph::{ConvOpts, Dim, PadMode, Result, Tensor, Value};

use crate::{c_of, Init, Net};

impl Net<'_> {
    /// ODConv 3x3 (CDC3): kernel, filter, channel and spatial attention from a pooled
    /// descriptor; the per-sample weight is computed at run time and applied as a batched MatMul
    /// over an unfolded input, so N stays symbolic. BatchNorm is folded into its 1x1 conv.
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
            // weight [K, Cout, Cin, 3, 3] -> [1, K, Cout, 3, 3, Cin] (tap-major like the unfold)
            let w = n.param(
                "weight",
                &[kn, cout, cin, 3, 3],
                Init::Uniform { fan_in: cin * 9 },
            )?;
            let w = n.g.transpose(w, &[0, 1, 3, 4, 2])?;
            let w = n.g.unsqueeze(w, &[0])?;
            let nn = n.g.dim(x, 0);
            let one = Dim::from(1i64);
            let katt = n.g.reshape(
                kernel,
                &[
                    nn.clone(),
                    kn.into(),
                    one.clone(),
                    one.clone(),
                    one.clone(),
                    one.clone(),
                ],
            )?;
            let satt = n.g.reshape(
                spatial,
                &[
                    nn.clone(),
                    one.clone(),
                    one.clone(),
                    3i64.into(),
                    3i64.into(),
                    one.clone(),
                ],
            )?;
            let w = n.g.mul(w, katt)?;
            let w = n.g.mul(w, satt)?;
            let w = n.g.reduce_sum(w, &[1], false)?;
            let w =
                n.g.reshape(w, &[nn.clone(), cout.into(), (9 * cin).into()])?;
            // unfold the channel-attended input: 9 shifted views, tap-major
            let xa = n.g.mul(x, channel)?;
            let xp =
                n.g.pad(xa, &[0, 0, 1, 1, 0, 0, 1, 1], PadMode::Constant, 0.0)?;
            let mut taps = Vec::with_capacity(9);
            for a in 0..3i64 {
                for e in 0..3i64 {
                    let end = |o: i64| {
                        if o == 2 {
                            Dim::from(i64::MAX)
                        } else {
                            Dim::from(o - 2)
                        }
                    };
                    taps.push(
                        n.g.slice(xp, &[(2, Dim::from(a), end(a)), (3, Dim::from(e), end(e))])?,
                    );
                }
            }
            let cols = n.g.concat(&taps, 1)?;
            let s = n.g.shape(x).to_vec();
            let hw = &s[2] * &s[3];
            let cols = n.g.reshape(cols, &[nn.clone(), (9 * cin).into(), hw])?;
            let y = n.g.matmul(w, cols)?;
            let y =
                n.g.reshape(y, &[nn, cout.into(), s[2].clone(), s[3].clone()])?;
            n.g.mul(y, filter)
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
