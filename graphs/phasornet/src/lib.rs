//! PhasorNet as an ONNX graph. The functions read like the paper's figure: [`Net::pat`] (the
//! phase-augmented transformer), [`Net::cost_volume`], [`Net::c2f_refine`], [`Net::gcfrm`] with
//! [`Net::wqa`] and [`Net::cdga`]. Parameter names are the safetensors (PyTorch) names.

pub mod config;
pub mod weights;

use phasor_graph::{ConvOpts, DType, Dim, Graph, PadMode, ResizeMode, Result, Tensor, Value};
use phasor_ops::{OpForm, Wavelet};

pub use config::Config;
pub use weights::{Init, Weights, WeightsError};

/// The input multiple the network needs: 1/4 features, the 1/8 GCFRM bottleneck whose WQA
/// wavelet pair must see even sizes, and headroom. Inputs are padded to it inside the graph.
pub const PAD_MULTIPLE: i64 = 32;

/// The size one image side is padded to inside the graph.
pub fn padded_size(v: usize) -> usize {
    v.div_ceil(PAD_MULTIPLE as usize) * PAD_MULTIPLE as usize
}
pub const MIN_SIZE: usize = 64;

/// What to build.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub config: Config,
    pub ops: OpForm,
    /// A fixed input size instead of symbolic H and W.
    pub size: Option<(usize, usize)>,
}

pub struct Net<'a> {
    pub g: Graph,
    pub w: &'a mut Weights,
    pub cfg: Config,
    pub form: OpForm,
    wavelet: Wavelet,
    /// Parameters already in the graph: both views share the feature weights.
    params: std::collections::HashMap<String, Value>,
}

/// Builds PhasorNet; the weights used are in `weights` afterwards (see [`Weights::finish`]).
pub fn build(opts: &ExportOptions, weights: &mut Weights) -> std::result::Result<Graph, String> {
    let mut net = Net::new(Graph::new("phasornet"), weights, &opts.config, opts.ops)?;
    net.phasornet(opts.size).map_err(|e| e.to_string())?;
    Ok(net.g)
}

impl<'a> Net<'a> {
    /// A builder of the network's blocks into `g`: [`build`] makes the whole network with it,
    /// and tests build single blocks (the cost volume, the soft-argmin) to check them alone.
    pub fn new(
        g: Graph,
        weights: &'a mut Weights,
        config: &Config,
        form: OpForm,
    ) -> std::result::Result<Net<'a>, String> {
        config
            .validate()
            .map_err(|e| format!("configuration: {e}"))?;
        let wavelet = Wavelet::new(&config.wavelet, "zero", "Dwt2").map_err(|e| e.to_string())?;
        Ok(Net {
            g,
            w: weights,
            cfg: config.clone(),
            form,
            wavelet,
            params: Default::default(),
        })
    }
}

fn c_of(g: &Graph, x: Value) -> usize {
    g.shape(x)[1]
        .as_const()
        .expect("channel counts are constant") as usize
}

impl Net<'_> {
    fn scoped<T>(&mut self, part: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        self.g.push_scope(part);
        let out = f(self);
        self.g.pop_scope();
        out
    }

    fn param(&mut self, leaf: &str, shape: &[usize], init: Init) -> Result<Value> {
        let name = self.g.param_name(leaf);
        if let Some(v) = self.params.get(&name) {
            return Ok(*v);
        }
        let t = self.w.get(&name, shape, init);
        let v = self.g.initializer(&name, t)?;
        self.params.insert(name, v);
        Ok(v)
    }

    /// The parameters of `nn.Conv2d` (weight `[cout, cin/groups, kh, kw]`) or `nn.ConvTranspose2d`
    /// (`[cin, cout, kh, kw]`) `name`: `weight`, and `bias` of `bias` elements if asked, with
    /// PyTorch's uniform initialisation over the fan-in `shape[1] * kh * kw`.
    fn conv_params(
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
    fn conv(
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
    fn conv_over(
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
    fn projection_part(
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

    /// A constant [1, C, 1, 1] view of a per-channel parameter.
    fn per_channel(&mut self, leaf: &str, c: usize, init: Init) -> Result<Value> {
        let p = self.param(leaf, &[c], init)?;
        self.g
            .reshape(p, &[1i64.into(), c.into(), 1i64.into(), 1i64.into()])
    }

    /// LayerNorm over channels at each pixel (Restormer's WithBias LayerNorm).
    fn norm(&mut self, name: &str, x: Value) -> Result<Value> {
        let c = c_of(&self.g, x);
        self.scoped(name, |n| {
            let g = &mut n.g;
            let mean = g.reduce_mean(x, &[1], true)?;
            let d = g.sub(x, mean)?;
            let sq = g.mul(d, d)?;
            let var = g.reduce_mean(sq, &[1], true)?;
            let var = g.add_scalar(var, 1e-5)?;
            let sd = g.sqrt(var)?;
            let y = g.div(d, sd)?;
            let w = n.per_channel("weight", c, Init::Const(1.0))?;
            let b = n.per_channel("bias", c, Init::Const(0.0))?;
            let y = n.g.mul(y, w)?;
            n.g.add(y, b)
        })
    }

    fn lrelu(&mut self, x: Value) -> Result<Value> {
        self.g.leaky_relu(x, 0.1)
    }

    /// Restormer's transposed attention: per head a (C/h x C/h) map from L2-normalised q and k
    /// along H*W, scaled by a learnable temperature. Returns the attention weights.
    fn attention_weights(&mut self, q: Value, k: Value, heads: usize) -> Result<Value> {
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
    fn apply_attention(&mut self, a: Value, v: Value, heads: usize) -> Result<Value> {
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
    fn gdfn(&mut self, x: Value) -> Result<Value> {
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

    /// One PAC block: phase-augmented cross-attention between the views, then the GDFN; the
    /// same weights serve both views.
    fn pac_block(&mut self, xl: Value, xr: Value, heads: usize) -> Result<(Value, Value)> {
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
            let mut phase = Vec::new();
            for t in [xl, xr] {
                let phi = phasor_ops::phase_only::phase_only(&mut n.g, t, 1e-5, n.form)?;
                phase.push(n.conv("phase_proj", phi, c, 1, 1, 1, false)?);
            }
            let ql = n.g.add(q_l, phase[0])?;
            let kr = n.g.add(k_r, phase[1])?;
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
            let y = self.gdfn(y)?;
            res.push(self.g.add(x, y)?);
        }
        Ok((res[0], res[1]))
    }

    /// The phase-augmented transformer: left and right features at 1, 1/2, 1/4 with C, 2C, 4C
    /// channels, shared weights.
    pub fn pat(&mut self, left: Value, right: Value) -> Result<[(Value, Value); 3]> {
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
                out.push((xl, xr));
            }
            Ok([out[0], out[1], out[2]])
        })
    }

    /// The correlation volume, eq. 1: `CV(d, h, w) = <f_L(h, w), f_R(h, w - d)> / C` for
    /// d in 0..D/4, zero where w - d falls outside the image.
    pub fn cost_volume(&mut self, fl: Value, fr: Value, hypotheses: usize) -> Result<Value> {
        self.g.scoped("cost_volume", |g| {
            let d = hypotheses as i64;
            let pr = g.pad(fr, &[0, 0, 0, d, 0, 0, 0, 0], PadMode::Constant, 0.0)?;
            let mut planes = Vec::with_capacity(hypotheses);
            for k in 0..d {
                // columns [d - k, W + d - k) of the padded right features: f_R(w - k)
                let end = if k == 0 {
                    Dim::from(i64::MAX)
                } else {
                    Dim::from(-k)
                };
                let shifted = g.slice(pr, &[(3, Dim::from(d - k), end)])?;
                let prod = g.mul(fl, shifted)?;
                planes.push(g.reduce_mean(prod, &[1], true)?);
            }
            g.concat(&planes, 1)
        })
    }

    /// Soft-argmin over the hypothesis axis: `step * sum_d softmax(cv)_d * d`, in input pixels.
    /// Written as max, exp and one 1x1 conv giving both sums: onnxruntime's Softmax over a
    /// non-last axis transposes the whole volume twice (6.6 of 20 s at 384x1248).
    pub fn soft_argmin(&mut self, cv: Value, step: f32) -> Result<Value> {
        let d = c_of(&self.g, cv);
        let m = self.g.reduce_max(cv, &[1], true)?;
        let shifted = self.g.sub(cv, m)?;
        let e = self.g.exp(shifted)?;
        let sums = (0..d)
            .map(|_| 1.0)
            .chain((0..d).map(|i| i as f32 * step))
            .collect();
        let sums = self.g.constant(Tensor::f32(&[2, d, 1, 1], sums))?;
        let sums = self.g.conv(e, sums, None, &ConvOpts::valid())?;
        let parts = self.g.split(sums, 1, &[1, 1])?;
        self.g.div(parts[1], parts[0])
    }

    /// Upsamples a volume by two along disparity (linear, a fixed 1x1 conv: hypothesis 2i is i,
    /// 2i+1 the mean of i and i+1), then in space (bilinear). The two maps commute; this order
    /// runs the conv at a quarter of the pixels.
    fn upsample_volume(&mut self, cv: Value) -> Result<Value> {
        let d = c_of(&self.g, cv);
        let mut m = vec![0f32; 2 * d * d];
        for i in 0..d {
            m[(2 * i) * d + i] = 1.0;
            m[(2 * i + 1) * d + i] += 0.5;
            m[(2 * i + 1) * d + (i + 1).min(d - 1)] += 0.5;
        }
        let wv = self.g.constant(Tensor::f32(&[2 * d, d, 1, 1], m))?;
        let deeper = self.g.conv(cv, wv, None, &ConvOpts::valid())?;
        self.g
            .resize(deeper, &[2.0, 2.0], ResizeMode::Linear, "half_pixel")
    }

    /// CVR: fuse a volume with the left features, refine with light convs and LeakyReLU, as a
    /// residual on the volume. `bottleneck` uses 1x1-3x3-1x1 (the full-resolution stage).
    fn cvr(
        &mut self,
        name: &str,
        cv: Value,
        feat: Value,
        hidden: usize,
        bottleneck: bool,
    ) -> Result<Value> {
        let d = c_of(&self.g, cv);
        self.scoped(name, |n| {
            let k_outer = if bottleneck { 1 } else { 3 };
            let y = n.conv_over("0", &[cv, feat], hidden, k_outer, true)?;
            let y = n.lrelu(y)?;
            let y = n.conv("1", y, hidden, 3, 1, 1, true)?;
            let y = n.lrelu(y)?;
            let y = n.conv("2", y, d, k_outer, 1, 1, true)?;
            n.g.add(cv, y)
        })
    }

    /// Coarse-to-fine cost volume refinement: 1/4 -> 1/2 -> 1, a disparity at each scale.
    /// Returns the full-resolution volume and the disparities (1/4, 1/2, 1).
    pub fn c2f_refine(&mut self, cv4: Value, feats: [Value; 3]) -> Result<(Value, [Value; 3])> {
        let (h, hf) = (self.cfg.cvr_channels, self.cfg.cvr_full_channels);
        self.scoped("c2f", |n| {
            let cv4 = n.cvr("cvr4", cv4, feats[2], h, false)?;
            let d4 = n.soft_argmin(cv4, 4.0)?;
            let cv2 = n.upsample_volume(cv4)?;
            let cv2 = n.cvr("cvr2", cv2, feats[1], h, false)?;
            let d2 = n.soft_argmin(cv2, 2.0)?;
            let cv1 = n.upsample_volume(cv2)?;
            let cv1 = n.cvr("cvr1", cv1, feats[0], hf, true)?;
            let d1 = n.soft_argmin(cv1, 1.0)?;
            Ok((cv1, [d4, d2, d1]))
        })
    }

    /// WQA: the query from the wavelet subbands (DWT, a depthwise-separable 3x3 per subband,
    /// IDWT), keys and values from a 1x1 + 3x3 depthwise conv, transposed attention.
    pub fn wqa(&mut self, x: Value, heads: usize) -> Result<Value> {
        let c = c_of(&self.g, x);
        let wavelet = self.wavelet.clone();
        self.scoped("attn", |n| {
            let bands = phasor_ops::wavelet::dwt2(&mut n.g, x, &wavelet, n.form)?;
            let mut processed = Vec::new();
            for (b, name) in bands.iter().zip(["ll", "lh", "hl", "hh"]) {
                let y = n.conv(&format!("q_{name}.depthwise"), *b, c, 3, 1, c, false)?;
                processed.push(n.conv(&format!("q_{name}.pointwise"), y, c, 1, 1, 1, false)?);
            }
            let bands = [processed[0], processed[1], processed[2], processed[3]];
            let q = phasor_ops::wavelet::idwt2(&mut n.g, bands, &wavelet, n.form)?;
            // the inverse of an odd length is one longer; the crop also gives tract x's dims
            let q = n.g.crop_like(q, x, &[2, 3])?;
            let w_kv = n.conv_params("kv", [2 * c, c, 1, 1], None)?.0;
            let w_dw = n.conv_params("kv_dwconv", [2 * c, 1, 3, 3], None)?.0;
            let k = n.projection_part(x, w_kv, w_dw, 0, c)?;
            let v = n.projection_part(x, w_kv, w_dw, c, c)?;
            let a = n.attention_weights(q, k, heads)?;
            let y = n.apply_attention(a, v, heads)?;
            n.conv("project_out", y, c, 1, 1, 1, false)
        })
    }

    /// A transformer block with WQA: `x + wqa(norm1(x))`, then `x + gdfn(norm2(x))`.
    fn wqa_block(&mut self, name: &str, x: Value, heads: usize) -> Result<Value> {
        self.scoped(name, |n| {
            let y = n.norm("norm1", x)?;
            let y = n.wqa(y, heads)?;
            let x = n.g.add(x, y)?;
            let y = n.norm("norm2", x)?;
            let y = n.gdfn(y)?;
            n.g.add(x, y)
        })
    }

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
                n.w.get(&fc_name, &[att, cin, 1, 1], Init::Uniform { fan_in: cin });
            let bn = |n: &mut Self, leaf: &str, init: f32| {
                let name = n.g.param_name(&format!("bn.{leaf}"));
                n.w.get(&name, &[att], Init::Const(init))
            };
            let (gamma, beta, mean, var) = (
                bn(n, "weight", 1.0),
                bn(n, "bias", 0.0),
                bn(n, "running_mean", 0.0),
                bn(n, "running_var", 1.0),
            );
            let scale: Vec<f32> = gamma
                .as_f32()
                .unwrap()
                .iter()
                .zip(var.as_f32().unwrap())
                .map(|(g, v)| g / (v + 1e-5).sqrt())
                .collect();
            let fw: Vec<f32> = fc
                .as_f32()
                .unwrap()
                .chunks(cin)
                .zip(&scale)
                .flat_map(|(row, s)| row.iter().map(move |v| v * s))
                .collect();
            let fb: Vec<f32> = beta
                .as_f32()
                .unwrap()
                .iter()
                .zip(mean.as_f32().unwrap())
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

    /// pi: three 3x3 convs with ReLU (Stream-1 stage) over the concatenation of `parts`.
    fn pi(&mut self, name: &str, parts: &[Value]) -> Result<Value> {
        let cs = self.cfg.stream1_channels;
        self.scoped(name, |n| {
            let mut y = n.conv_over("0", parts, cs, 3, true)?;
            y = n.g.relu(y)?;
            for i in 1..3 {
                y = n.conv(&i.to_string(), y, cs, 3, 1, 1, true)?;
                y = n.g.relu(y)?;
            }
            Ok(y)
        })
    }

    /// Phi_down: a Stream-1 map (full resolution) brought to 1/2^level by a strided conv.
    fn phi_down(&mut self, name: &str, x: Value, level: usize, cout: usize) -> Result<Value> {
        if level == 0 {
            return self.conv(name, x, cout, 1, 1, 1, true);
        }
        let s = 1usize << level;
        let cin = c_of(&self.g, x);
        let (w, b) = self.conv_params(name, [cout, cin, s, s], Some(cout))?;
        self.scoped(name, |n| {
            n.g.conv(x, w, b, &ConvOpts::valid().stride(s as i64))
        })
    }

    /// A Stream-2 map at 1/2^level projected to Stream-1's width and upsampled to full size.
    fn to_stream1(&mut self, name: &str, y: Value, level: usize) -> Result<Value> {
        let cs = self.cfg.stream1_channels;
        let p = self.conv(name, y, cs, 1, 1, 1, true)?;
        if level == 0 {
            return Ok(p);
        }
        let s = (1usize << level) as f32;
        self.g.resize(p, &[s, s], ResizeMode::Linear, "half_pixel")
    }

    /// GCFRM: the full-resolution conv stream (x0..x6) coupled with the wavelet transformer
    /// encoder-decoder (1 -> 1/8 -> 1); the residual is added to d_init.
    pub fn gcfrm(&mut self, cv1: Value, f1: Value, d_init: Value) -> Result<Value> {
        let (cg, cs) = (self.cfg.refine_channels, self.cfg.stream1_channels);
        let heads = self.cfg.refine_heads;
        self.scoped("refine", |n| {
            // Stream-1 input and Stream-2 input projection
            let s1_in = n.conv_over("stream1.input", &[f1, d_init], cs, 1, true)?;
            let mut x = n.pi("stream1.stages.0", &[s1_in])?;
            let mut cur = n.conv_over("input", &[cv1, f1, d_init], cg, 1, true)?;
            let mut skips = Vec::new();
            let mut stage = 1;
            for level in 0..3 {
                let c = cg << level;
                let xd = n.phi_down(&format!("encoder.{level}.down_stream1"), x, level, cs)?;
                let fused =
                    n.conv_over(&format!("encoder.{level}.fuse"), &[cur, xd], c, 1, true)?;
                let e = n.wqa_block(&format!("encoder.{level}.block"), fused, heads[level])?;
                let y = n.to_stream1(&format!("stream1.from_stream2.{stage}"), e, level)?;
                x = n.pi(&format!("stream1.stages.{stage}"), &[x, y])?;
                stage += 1;
                skips.push(e);
                cur = n.conv(
                    &format!("encoder.{level}.downsample"),
                    e,
                    2 * c,
                    3,
                    2,
                    1,
                    true,
                )?;
            }
            let mut z = n.wqa_block("bottleneck", cur, heads[3])?;
            for level in (0..3).rev() {
                let c = cg << level;
                let up_name = format!("decoder.{level}.up");
                let cin = c_of(&n.g, z);
                let (w, b) = n.conv_params(&up_name, [cin, 2 * c, 2, 2], Some(2 * c))?;
                let up = n.scoped(&up_name, |n| {
                    n.g.conv_transpose(z, w, b, &ConvOpts::valid().stride(2))
                })?;
                let skip = n.cdga(&format!("decoder.{level}.cdga"), skips[level])?;
                let xd = n.phi_down(&format!("decoder.{level}.down_stream1"), x, level, c)?;
                let fused = n.conv_over(
                    &format!("decoder.{level}.fuse"),
                    &[up, skip, xd],
                    c,
                    1,
                    true,
                )?;
                z = n.wqa_block(&format!("decoder.{level}.block"), fused, heads[level])?;
                let y = n.to_stream1(&format!("stream1.from_stream2.{stage}"), z, level)?;
                x = n.pi(&format!("stream1.stages.{stage}"), &[x, y])?;
                stage += 1;
            }
            let residual = n.conv_over("output", &[z, x], 1, 1, true)?;
            n.g.add(d_init, residual)
        })
    }

    /// Normalises 0..255 RGB with the ImageNet mean and deviation.
    pub fn normalise(&mut self, x: Value) -> Result<Value> {
        let mean = [0.485f32, 0.456, 0.406];
        let std = [0.229f32, 0.224, 0.225];
        let scale = self.g.constant(Tensor::f32(
            &[1, 3, 1, 1],
            std.iter().map(|s| 1.0 / (255.0 * s)).collect(),
        ))?;
        let shift = self.g.constant(Tensor::f32(
            &[1, 3, 1, 1],
            mean.iter().zip(&std).map(|(m, s)| -m / s).collect(),
        ))?;
        let y = self.g.mul(x, scale)?;
        self.g.add(y, shift)
    }

    /// Pads to a multiple of 32 with the edge values: a constant pad of 31, then a slice to
    /// `ceil(size/32)*32` (a pad computed from Shape would not optimise in tract).
    fn pad_to_multiple(&mut self, x: Value) -> Result<Value> {
        let m = PAD_MULTIPLE;
        let p = self
            .g
            .pad(x, &[0, 0, 0, 0, 0, 0, m - 1, m - 1], PadMode::Edge, 0.0)?;
        let (h, w) = (self.g.dim(x, 2), self.g.dim(x, 3));
        let hp = (&h + (m - 1)).div_floor(m) * m;
        let wp = (&w + (m - 1)).div_floor(m) * m;
        self.g
            .slice(p, &[(2, Dim::from(0i64), hp), (3, Dim::from(0i64), wp)])
    }

    /// The crop of a map at 1/`scale` to the input's `ceil(size/scale)`.
    fn crop(&mut self, x: Value, h: &Dim, w: &Dim, scale: i64) -> Result<Value> {
        let (hc, wc) = (
            (h + (scale - 1)).div_floor(scale),
            (w + (scale - 1)).div_floor(scale),
        );
        self.g
            .slice(x, &[(2, Dim::from(0i64), hc), (3, Dim::from(0i64), wc)])
    }

    pub fn phasornet(&mut self, size: Option<(usize, usize)>) -> Result<()> {
        let (h, w) = match size {
            Some((h, w)) => (Dim::from(h), Dim::from(w)),
            None => (Dim::sym("H"), Dim::sym("W")),
        };
        let shape = [Dim::sym("N"), 3i64.into(), h.clone(), w.clone()];
        let left = self.g.input("left", DType::F32, &shape)?;
        let right = self.g.input("right", DType::F32, &shape)?;
        let mut views = Vec::new();
        for x in [left, right] {
            let x = self.normalise(x)?;
            views.push(self.pad_to_multiple(x)?);
        }
        let feats = self.pat(views[0], views[1])?;
        let cv4 = self.cost_volume(feats[2].0, feats[2].1, self.cfg.max_disp / 4)?;
        let (cv1, [d4, d2, d1]) = self.c2f_refine(cv4, [feats[0].0, feats[1].0, feats[2].0])?;
        let d = self.gcfrm(cv1, feats[0].0, d1)?;
        let out = self.crop(d, &h, &w, 1)?;
        self.g.output(out, "disparity")?;
        for (v, s, name) in [
            (d1, 1, "disparity_init"),
            (d2, 2, "disparity_half"),
            (d4, 4, "disparity_quarter"),
        ] {
            let c = self.crop(v, &h, &w, s)?;
            self.g.output(c, name)?;
        }
        Ok(())
    }
}
