//! The layers every block is made of: PyTorch-named convs (plain, over a concatenation, split
//! projections), 2x2 mean pooling, Restormer's LayerNorm, transposed attention and gated-Dconv
//! feed-forward.

use phasor_graph::{ConvOpts, Dim, Result, Tensor, Value};

use crate::{c_of, Init, Net};

impl Net<'_> {
    /// The parameters of `nn.Conv2d` (weight `[cout, cin/groups, kh, kw]`) or `nn.ConvTranspose2d`
    /// (`[cin, cout, kh, kw]`) `name`: `weight`, and `bias` of `bias` elements if asked, with
    /// PyTorch's uniform initialisation over the fan-in `shape[1] * kh * kw`.
    pub(crate) fn conv_params(
        &mut self,
        name: &str,
        shape: [usize; 4],
        bias: Option<usize>,
    ) -> Result<(Value, Option<Value>)> {
        let fan_in = shape[1] * shape[2] * shape[3];
        self.scoped(name, |n| {
            let w = n.param("weight", &shape, Init::Uniform { fan_in })?;
            let b = bias
                .map(|len| n.param("bias", &[len], Init::Uniform { fan_in }))
                .transpose()?;
            Ok((w, b))
        })
    }

    /// `nn.Conv2d(cin, cout, k, stride, padding=k//2, groups, bias)` named `name`.
    // The arguments are nn.Conv2d's, in its order, so a call reads like the twin's.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn conv(
        &mut self,
        name: &str,
        x: Value,
        cout: usize,
        k: usize,
        stride: usize,
        groups: usize,
        bias: bool,
    ) -> Result<Value> {
        let cin = c_of(&self.g, x);
        let (w, b) = self.conv_params(name, [cout, cin / groups, k, k], bias.then_some(cout))?;
        // PyTorch's padding=k//2. Strided, the end pad shrinks to k-s-k//2: for sizes divisible
        // by the stride (all of them here) the dropped row is never read, so the values are
        // PyTorch's, and the output size is an exact division that tract can prove.
        let (k, s) = (k as i64, stride as i64);
        let (pb, pe) = (k / 2, (k - s - k / 2).max(0));
        let pads = if s == 1 {
            [pb, pb, pb, pb]
        } else {
            [pb, pb, pe, pe]
        };
        let opts = ConvOpts::same(k)
            .pads(&pads)
            .stride(s)
            .groups(groups as i64);
        self.scoped(name, |n| n.g.conv(x, w, b, &opts))
    }

    /// `conv` over the channel concatenation of `parts` (stride 1, no groups), with the
    /// concatenation's weight: each part meets its slice of the weight and the convs are summed,
    /// so the concatenation (at full resolution, up to 225 channels) is never written.
    pub(crate) fn conv_over(
        &mut self,
        name: &str,
        parts: &[Value],
        cout: usize,
        k: usize,
        bias: bool,
    ) -> Result<Value> {
        let cins: Vec<usize> = parts.iter().map(|p| c_of(&self.g, *p)).collect();
        let cin: usize = cins.iter().sum();
        let (w, mut b) = self.conv_params(name, [cout, cin, k, k], bias.then_some(cout))?;
        let opts = ConvOpts::same(k as i64);
        self.scoped(name, |n| {
            let mut sum: Option<Value> = None;
            let mut start = 0i64;
            for (part, c) in parts.iter().zip(&cins) {
                let end = start + *c as i64;
                let wp = if parts.len() == 1 {
                    w
                } else {
                    n.g.slice(w, &[(1, Dim::from(start), Dim::from(end))])?
                };
                let y = n.g.conv(*part, wp, b.take(), &opts)?;
                sum = Some(match sum {
                    Some(acc) => n.g.add(acc, y)?,
                    None => y,
                });
                start = end;
            }
            sum.ok_or_else(|| n.g.begin("Conv").err("a conv over no inputs"))
        })
    }

    /// Output channels `[start, start + len)` of a pointwise conv followed by a 3x3 depthwise
    /// conv (Restormer's projections), from those rows of both weights. The parts of a split
    /// projection are computed apart: the same FLOPs, and no `Split` copies the full-resolution
    /// result (0.5 s in onnxruntime, 4 s of Slices in tract at 384x1248).
    pub(crate) fn projection_part(
        &mut self,
        x: Value,
        pointwise: Value,
        depthwise: Value,
        start: usize,
        len: usize,
    ) -> Result<Value> {
        let (a, b) = (Dim::from(start), Dim::from(start + len));
        let wp = self.g.slice(pointwise, &[(0, a.clone(), b.clone())])?;
        let wd = self.g.slice(depthwise, &[(0, a, b)])?;
        let y = self.g.conv(x, wp, None, &ConvOpts::valid())?;
        self.g
            .conv(y, wd, None, &ConvOpts::same(3).groups(len as i64))
    }

    /// LayerNorm over channels at each pixel (Restormer's WithBias LayerNorm): the fused custom op,
    /// or its decomposition in the standard form.
    pub(crate) fn norm(&mut self, name: &str, x: Value) -> Result<Value> {
        let c = c_of(&self.g, x);
        self.scoped(name, |n| {
            let w = n.param("weight", &[c], Init::Const(1.0))?;
            let b = n.param("bias", &[c], Init::Const(0.0))?;
            let eps = phasor_ops::channel_layer_norm::DEFAULT_EPSILON;
            phasor_ops_onnx::channel_layer_norm(&mut n.g, x, w, b, eps, n.form)
        })
    }

    /// The mean of each 2x2 block (`F.avg_pool2d(x, 2)`), as a constant depthwise conv: a
    /// pooling op would be one more op for every runtime to support.
    pub(crate) fn average_pool_2(&mut self, x: Value) -> Result<Value> {
        let c = c_of(&self.g, x);
        let w = self
            .g
            .constant(Tensor::f32(&[c, 1, 2, 2], vec![0.25; 4 * c]))?;
        let opts = ConvOpts::valid().stride(2).groups(c as i64);
        self.g.conv(x, w, None, &opts)
    }

    pub(crate) fn lrelu(&mut self, x: Value) -> Result<Value> {
        self.g.leaky_relu(x, 0.1)
    }

    /// Restormer's transposed attention: per head a (C/h x C/h) map from L2-normalised q and k
    /// along H*W, scaled by a learnable temperature. Returns the attention weights.
    pub(crate) fn attention_weights(&mut self, q: Value, k: Value, heads: usize) -> Result<Value> {
        let c = c_of(&self.g, q);
        let s = self.g.shape(q).to_vec();
        let hw = &s[2] * &s[3];
        let dims = [s[0].clone(), heads.into(), (c / heads).into(), hw];
        let eps = self.g.scalar_f32(1e-12)?;
        let mut unit = Vec::new();
        for t in [q, k] {
            let t = self.g.reshape(t, &dims)?;
            let l2 = self.g.reduce_l2(t, &[-1], true)?;
            let l2 = self.g.max(l2, eps)?;
            unit.push(self.g.div(t, l2)?);
        }
        let kt = self.g.transpose(unit[1], &[0, 1, 3, 2])?;
        let logits = self.g.matmul(unit[0], kt)?;
        let temp = self.param("temperature", &[heads, 1, 1], Init::Const(1.0))?;
        let logits = self.g.mul(logits, temp)?;
        self.g.softmax(logits, -1)
    }

    /// `A @ V` back to [N, C, H, W].
    pub(crate) fn apply_attention(&mut self, a: Value, v: Value, heads: usize) -> Result<Value> {
        let c = c_of(&self.g, v);
        let s = self.g.shape(v).to_vec();
        let hw = &s[2] * &s[3];
        let vr = self
            .g
            .reshape(v, &[s[0].clone(), heads.into(), (c / heads).into(), hw])?;
        let out = self.g.matmul(a, vr)?;
        self.g.reshape_as(out, v)
    }

    /// Restormer's gated-Dconv feed-forward: `project_out(gelu(x1) * x2)`.
    pub(crate) fn feed_forward(&mut self, x: Value) -> Result<Value> {
        let c = c_of(&self.g, x);
        let hidden = (c as f32 * self.cfg.ffn_factor) as usize;
        self.scoped("ffn", |n| {
            let w_in = n.conv_params("project_in", [2 * hidden, c, 1, 1], None)?.0;
            let w_dw = n.conv_params("dwconv", [2 * hidden, 1, 3, 3], None)?.0;
            let x1 = n.projection_part(x, w_in, w_dw, 0, hidden)?;
            let x2 = n.projection_part(x, w_in, w_dw, hidden, hidden)?;
            let a = n.g.gelu(x1)?;
            let y = n.g.mul(a, x2)?;
            n.conv("project_out", y, c, 1, 1, 1, false)
        })
    }
}
