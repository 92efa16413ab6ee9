//! Small graphs for the cross-runtime tests, deterministic weights, and plain-loop references
//! that share no code with the builder or the runtimes.

pub mod npy;

use ndarray::{ArrayD, IxDyn};
use phasor_graph::{ConvOpts, DType, Dim, Graph, Result, Tensor, Value, XorShift};
use phasor_ops::{wavelet::Wavelet, Kernel, OpForm, TensorView};
use phasor_runtime::{Backend, Options, Session};

/// A xorshift stream: the same numbers on every machine.
pub struct Rng(XorShift);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(XorShift::new(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
    }

    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0.signed_f32()
    }

    pub fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.uniform() * scale).collect()
    }

    pub fn array(&mut self, shape: &[usize], scale: f32) -> ArrayD<f32> {
        ArrayD::from_shape_vec(IxDyn(shape), self.vec(shape.iter().product(), scale)).unwrap()
    }
}

fn param(g: &mut Graph, rng: &mut Rng, leaf: &str, shape: &[usize], scale: f32) -> Result<Value> {
    let name = g.param_name(leaf);
    g.initializer(
        &name,
        Tensor::f32(shape, rng.vec(shape.iter().product(), scale)),
    )
}

pub fn nchw(g: &mut Graph, name: &str, c: usize) -> Result<Value> {
    g.input(
        name,
        DType::F32,
        &[Dim::sym("N"), c.into(), Dim::sym("H"), Dim::sym("W")],
    )
}

/// conv3x3 (+bias) -> LeakyReLU -> grouped strided conv -> ReLU -> ConvTranspose -> Sigmoid ->
/// 1x1 conv whose weight is computed at run time from the input.
pub fn conv_stack() -> Result<Graph> {
    let mut g = Graph::new("conv_stack");
    let mut rng = Rng::new(1);
    let x = nchw(&mut g, "x", 3)?;
    let w1 = param(&mut g, &mut rng, "conv1.weight", &[8, 3, 3, 3], 0.3)?;
    let b1 = param(&mut g, &mut rng, "conv1.bias", &[8], 0.1)?;
    let y = g.conv(x, w1, Some(b1), &ConvOpts::same(3))?;
    let y = g.leaky_relu(y, 0.1)?;
    let w2 = param(&mut g, &mut rng, "conv2.weight", &[8, 4, 3, 3], 0.3)?;
    let y = g.conv(y, w2, None, &ConvOpts::same(3).stride(2).groups(2))?;
    let y = g.relu(y)?;
    let w3 = param(&mut g, &mut rng, "up.weight", &[8, 4, 4, 4], 0.3)?;
    let b3 = param(&mut g, &mut rng, "up.bias", &[4], 0.1)?;
    let mut up = ConvOpts::valid().stride(2).pads(&[1, 1, 1, 1]);
    up.output_padding = vec![0, 0];
    let y = g.conv_transpose(y, w3, Some(b3), &up)?;
    let y = g.sigmoid(y)?;
    let w4 = param(&mut g, &mut rng, "mix.weight", &[2, 4, 1, 1], 0.5)?;
    let m = g.reduce_mean(x, &[0, 1, 2, 3], true)?;
    let s = g.sigmoid(m)?;
    let w4 = g.mul(w4, s)?;
    let y = g.conv(y, w4, None, &ConvOpts::valid())?;
    g.output(y, "y")?;
    Ok(g)
}

pub const ATTN_C: usize = 8;
pub const ATTN_HEADS: usize = 2;

/// A Restormer MDTA block: `x + project_out(attn(norm(x)))`, with the channel ("transposed")
/// attention `softmax(normalize(q) @ normalize(k)^T * temperature) @ v` per head.
pub fn channel_attention() -> Result<Graph> {
    let mut g = Graph::new("channel_attention");
    let mut rng = Rng::new(2);
    let (c, heads) = (ATTN_C, ATTN_HEADS);
    let x = nchw(&mut g, "x", c)?;
    let nhwc = g.transpose(x, &[0, 2, 3, 1])?;
    let lw = g.initializer(
        "norm.weight",
        Tensor::f32(&[c], (0..c).map(|i| 1.0 + 0.05 * i as f32).collect()),
    )?;
    let lb = param(&mut g, &mut rng, "norm.bias", &[c], 0.1)?;
    let n = g.layer_norm(nhwc, lw, Some(lb), -1, 1e-5)?;
    let n = g.transpose(n, &[0, 3, 1, 2])?;
    let wqkv = param(&mut g, &mut rng, "qkv.weight", &[3 * c, c, 1, 1], 0.4)?;
    let qkv = g.conv(n, wqkv, None, &ConvOpts::valid())?;
    let wdw = param(
        &mut g,
        &mut rng,
        "qkv_dwconv.weight",
        &[3 * c, 1, 3, 3],
        0.4,
    )?;
    let qkv = g.conv(qkv, wdw, None, &ConvOpts::same(3).groups(3 * c as i64))?;
    let parts = g.split(qkv, 1, &[c as i64; 3])?;
    let (nn, h, w) = (Dim::sym("N"), Dim::sym("H"), Dim::sym("W"));
    let hw = &h * &w;
    let heads_shape = [nn.clone(), heads.into(), (c / heads).into(), hw];
    let mut qkv3 = Vec::new();
    for p in parts {
        qkv3.push(g.reshape(p, &heads_shape)?);
    }
    let eps = g.scalar_f32(1e-12)?;
    let mut normed = Vec::new();
    for &t in &qkv3[..2] {
        let l2 = g.reduce_l2(t, &[-1], true)?;
        let l2 = g.max(l2, eps)?;
        normed.push(g.div(t, l2)?);
    }
    let kt = g.transpose(normed[1], &[0, 1, 3, 2])?;
    let logits = g.matmul(normed[0], kt)?;
    let temp = g.initializer("temperature", Tensor::f32(&[heads, 1, 1], vec![1.5, 0.75]))?;
    let logits = g.mul(logits, temp)?;
    let attn = g.softmax(logits, -1)?;
    let out = g.matmul(attn, qkv3[2])?;
    let out = g.reshape(out, &[nn, c.into(), h, w])?;
    let wp = param(&mut g, &mut rng, "project_out.weight", &[c, c, 1, 1], 0.4)?;
    let out = g.conv(out, wp, None, &ConvOpts::valid())?;
    let y = g.add(x, out)?;
    g.output(y, "y")?;
    Ok(g)
}

pub fn phase_only_graph(form: OpForm) -> Result<Graph> {
    phase_only_with_epsilon(form, phasor_ops::phase_only::DEFAULT_EPSILON)
}

/// PhaseOnly of an [N, C, H, W] input with a given `epsilon` attribute.
pub fn phase_only_with_epsilon(form: OpForm, epsilon: f32) -> Result<Graph> {
    let mut g = Graph::new(&format!("phase_only_{}", form.name()));
    let x = g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), Dim::sym("C"), Dim::sym("H"), Dim::sym("W")],
    )?;
    let y = phasor_ops::phase_only::phase_only(&mut g, x, epsilon, form)?;
    g.output(y, "y")?;
    Ok(g)
}

/// `Dwt2` of x, each subband an output, and `Idwt2` of them. The standard-op form needs a fixed
/// channel count (its depthwise weights are per channel).
pub fn wavelet_graph(wavelet: &str, channels: usize, form: OpForm) -> Result<Graph> {
    let mut g = Graph::new(&format!("wavelet_{wavelet}_{}", form.name()));
    let x = g.input(
        "x",
        DType::F32,
        &[Dim::sym("N"), channels.into(), Dim::sym("H"), Dim::sym("W")],
    )?;
    let w = Wavelet::new(wavelet, "zero", "Dwt2").map_err(|e| g.begin("Dwt2").err(e.message))?;
    let bands = phasor_ops::wavelet::dwt2(&mut g, x, &w, form)?;
    let y = phasor_ops::wavelet::idwt2(&mut g, bands, &w, form)?;
    for (b, name) in bands.iter().zip(["ll", "lh", "hl", "hh"]) {
        g.output(*b, name)?;
    }
    g.output(y, "y")?;
    Ok(g)
}

/// Idwt2 alone, its four subbands free to differ in shape (to test the op's own check).
pub fn idwt_only_graph() -> Result<Graph> {
    let mut g = Graph::new("idwt_only");
    let mut bands = Vec::new();
    for name in ["ll", "lh", "hl", "hh"] {
        let s = |d: &str| Dim::sym(&format!("{d}_{name}"));
        bands.push(g.input(name, DType::F32, &[s("N"), s("C"), s("h"), s("w")])?);
    }
    phasor_ops::import_domain(&mut g);
    let ctx = g.begin("Idwt2");
    let attrs = vec![
        phasor_graph::attr_string("wavelet", "db3"),
        phasor_graph::attr_string("mode", "zero"),
    ];
    let out = vec![(
        DType::F32,
        vec![Dim::sym("N"), Dim::sym("C"), Dim::sym("Ho"), Dim::sym("Wo")],
    )];
    let y = g.emit(
        &ctx,
        phasor_ops::DOMAIN,
        &bands.iter().map(|b| Some(*b)).collect::<Vec<_>>(),
        attrs,
        out,
    )?[0];
    g.output(y, "y")?;
    Ok(g)
}

/// A Dwt2 node with an arbitrary wavelet attribute, bypassing the builder's own check.
pub fn dwt_with_attr(wavelet: &str) -> Result<Graph> {
    raw_op(
        "Dwt2",
        vec![phasor_graph::attr_string("wavelet", wavelet)],
        Some(phasor_ops::DOMAIN_VERSION),
    )
}

/// One `PhaseOnly` or `Dwt2` node on an [N, 1, H, W] input with the attributes given as they are,
/// in a model importing `ai.phasornet` at `domain_version` (or not at all).
pub fn raw_op(
    op: &str,
    attrs: Vec<phasor_graph::proto::AttributeProto>,
    domain_version: Option<i64>,
) -> Result<Graph> {
    let mut g = Graph::new("raw_op");
    let x = nchw(&mut g, "x", 1)?;
    if let Some(v) = domain_version {
        g.set_opset(phasor_ops::DOMAIN, v);
    }
    let ctx = g.begin(op);
    let (n, s) = if op == "Dwt2" {
        (
            4,
            vec![Dim::sym("N"), 1.into(), Dim::sym("h"), Dim::sym("w")],
        )
    } else {
        (1, g.shape(x).to_vec())
    };
    let outs = g.emit(
        &ctx,
        phasor_ops::DOMAIN,
        &[Some(x)],
        attrs,
        vec![(DType::F32, s); n],
    )?;
    g.output(outs[0], "y")?;
    Ok(g)
}

/// Every graph the Python tests read, by file stem.
pub fn zoo() -> Result<Vec<(String, Graph)>> {
    let mut v = vec![
        ("conv_stack".to_string(), conv_stack()?),
        ("channel_attention".to_string(), channel_attention()?),
    ];
    for form in [OpForm::Custom, OpForm::Standard] {
        v.push((
            format!("phase_only_{}", form.name()),
            phase_only_graph(form)?,
        ));
        for eps in [1, 10] {
            v.push((
                format!("phase_only_eps{eps}_{}", form.name()),
                phase_only_with_epsilon(form, eps as f32)?,
            ));
        }
        for w in ["haar", "db2", "db3", "db4"] {
            v.push((
                format!("wavelet_{w}_{}", form.name()),
                wavelet_graph(w, 3, form)?,
            ));
        }
    }
    v.push(("idwt_only".into(), idwt_only_graph()?));
    v.push(("dwt_bad_wavelet".into(), dwt_with_attr("sym9")?));
    Ok(v)
}

// ---- references: plain loops in f64 ----

/// The float initializers of a graph, by name.
pub fn weights(g: &Graph) -> std::collections::HashMap<String, Tensor> {
    g.initializers()
        .map(|(n, t)| (n.to_string(), t.clone()))
        .collect()
}

/// A 4-D array in f64.
#[derive(Clone, Debug)]
pub struct T4 {
    pub s: [usize; 4],
    pub d: Vec<f64>,
}

impl T4 {
    pub fn zeros(s: [usize; 4]) -> T4 {
        T4 {
            s,
            d: vec![0.0; s.iter().product()],
        }
    }
    pub fn from_f32(s: &[usize], d: &[f32]) -> T4 {
        T4 {
            s: [s[0], s[1], s[2], s[3]],
            d: d.iter().map(|&v| v as f64).collect(),
        }
    }
    pub fn of(a: &ArrayD<f32>) -> T4 {
        let a = a.as_standard_layout();
        T4::from_f32(a.shape(), a.as_slice().unwrap())
    }
    pub fn idx(&self, n: usize, c: usize, h: usize, w: usize) -> usize {
        ((n * self.s[1] + c) * self.s[2] + h) * self.s[3] + w
    }
    pub fn at(&self, n: usize, c: usize, h: usize, w: usize) -> f64 {
        self.d[self.idx(n, c, h, w)]
    }
    /// The values rounded to float32, as an array.
    pub fn to_f32(&self) -> ArrayD<f32> {
        ArrayD::from_shape_vec(IxDyn(&self.s), self.d.iter().map(|&v| v as f32).collect()).unwrap()
    }
    pub fn map(mut self, f: impl Fn(f64) -> f64) -> T4 {
        self.d.iter_mut().for_each(|v| *v = f(*v));
        self
    }
}

pub fn ref_conv(
    x: &T4,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    pad: usize,
    group: usize,
) -> T4 {
    let ws = &w.shape;
    let wd = w.as_f32().unwrap();
    let (cout, cin_g, kh, kw) = (ws[0], ws[1], ws[2], ws[3]);
    let ho = (x.s[2] + 2 * pad - kh) / stride + 1;
    let wo = (x.s[3] + 2 * pad - kw) / stride + 1;
    let mut y = T4::zeros([x.s[0], cout, ho, wo]);
    let cout_g = cout / group;
    for n in 0..x.s[0] {
        for o in 0..cout {
            let gi = o / cout_g;
            for i in 0..ho {
                for j in 0..wo {
                    let mut acc = b.map_or(0.0, |b| b.as_f32().unwrap()[o] as f64);
                    for ci in 0..cin_g {
                        let c = gi * cin_g + ci;
                        for a in 0..kh {
                            for e in 0..kw {
                                let (r, q) = (
                                    (i * stride + a) as isize - pad as isize,
                                    (j * stride + e) as isize - pad as isize,
                                );
                                if r >= 0
                                    && q >= 0
                                    && (r as usize) < x.s[2]
                                    && (q as usize) < x.s[3]
                                {
                                    acc += wd[((o * cin_g + ci) * kh + a) * kw + e] as f64
                                        * x.at(n, c, r as usize, q as usize);
                                }
                            }
                        }
                    }
                    let id = y.idx(n, o, i, j);
                    y.d[id] = acc;
                }
            }
        }
    }
    y
}

/// ConvTranspose with group 1: each input pixel scatters its kernel.
pub fn ref_conv_transpose(x: &T4, w: &Tensor, b: &Tensor, stride: usize, pad: usize) -> T4 {
    let ws = &w.shape;
    let wd = w.as_f32().unwrap();
    let (cin, cout, kh, kw) = (ws[0], ws[1], ws[2], ws[3]);
    let full_h = (x.s[2] - 1) * stride + kh;
    let full_w = (x.s[3] - 1) * stride + kw;
    let mut full = T4::zeros([x.s[0], cout, full_h, full_w]);
    for n in 0..x.s[0] {
        for ci in 0..cin {
            for i in 0..x.s[2] {
                for j in 0..x.s[3] {
                    let v = x.at(n, ci, i, j);
                    for o in 0..cout {
                        for a in 0..kh {
                            for e in 0..kw {
                                let id = full.idx(n, o, i * stride + a, j * stride + e);
                                full.d[id] += v * wd[((ci * cout + o) * kh + a) * kw + e] as f64;
                            }
                        }
                    }
                }
            }
        }
    }
    let (ho, wo) = (full_h - 2 * pad, full_w - 2 * pad);
    let mut y = T4::zeros([x.s[0], cout, ho, wo]);
    for n in 0..x.s[0] {
        for o in 0..cout {
            for i in 0..ho {
                for j in 0..wo {
                    let id = y.idx(n, o, i, j);
                    y.d[id] = full.at(n, o, i + pad, j + pad) + b.as_f32().unwrap()[o] as f64;
                }
            }
        }
    }
    y
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

pub fn ref_conv_stack(g: &Graph, x: &T4) -> T4 {
    let w = weights(g);
    let y = ref_conv(x, &w["conv1.weight"], Some(&w["conv1.bias"]), 1, 1, 1).map(|v| {
        if v < 0.0 {
            0.1 * v
        } else {
            v
        }
    });
    let y = ref_conv(&y, &w["conv2.weight"], None, 2, 1, 2).map(|v| v.max(0.0));
    let y = ref_conv_transpose(&y, &w["up.weight"], &w["up.bias"], 2, 1).map(sigmoid);
    let mean = x.d.iter().sum::<f64>() / x.d.len() as f64;
    let s = sigmoid(mean);
    let mix = &w["mix.weight"];
    let scaled = Tensor::f32(
        &mix.shape,
        mix.as_f32()
            .unwrap()
            .iter()
            .map(|&v| (v as f64 * s) as f32)
            .collect(),
    );
    // the run-time weight is formed in float32 in the graph as well
    ref_conv(&y, &scaled, None, 1, 0, 1)
}

pub fn ref_channel_attention(g: &Graph, x: &T4) -> T4 {
    let w = weights(g);
    let c = x.s[1];
    let n = ref_layer_norm(x, &f64s(&w["norm.weight"]), &f64s(&w["norm.bias"]));
    let qkv = ref_conv(&n, &w["qkv.weight"], None, 1, 0, 1);
    let qkv = ref_conv(&qkv, &w["qkv_dwconv.weight"], None, 1, 1, 3 * c);
    let out = ref_transposed_attention(
        &channels(&qkv, 0, c),
        &channels(&qkv, c, c),
        &channels(&qkv, 2 * c, c),
        &f64s(&w["temperature"]),
        ATTN_HEADS,
    );
    let proj = ref_conv(&out, &w["project_out.weight"], None, 1, 0, 1);
    ref_add(x, &proj)
}

/// A tensor's values in f64.
pub fn f64s(t: &Tensor) -> Vec<f64> {
    t.as_f32().unwrap().iter().map(|&v| v as f64).collect()
}

/// Channels `[start, start + len)`.
pub fn channels(x: &T4, start: usize, len: usize) -> T4 {
    let [nb, _, h, w] = x.s;
    let mut y = T4::zeros([nb, len, h, w]);
    for n in 0..nb {
        for c in 0..len {
            for i in 0..h * w {
                let id = y.idx(n, c, i / w, i % w);
                y.d[id] = x.at(n, start + c, i / w, i % w);
            }
        }
    }
    y
}

pub fn ref_add(a: &T4, b: &T4) -> T4 {
    assert_eq!(a.s, b.s, "shapes differ");
    T4 {
        s: a.s,
        d: a.d.iter().zip(&b.d).map(|(x, y)| x + y).collect(),
    }
}

/// Restormer's WithBias LayerNorm: over the channels at each pixel, biased variance, eps 1e-5.
pub fn ref_layer_norm(x: &T4, weight: &[f64], bias: &[f64]) -> T4 {
    let [nb, c, h, wd] = x.s;
    let mut y = x.clone();
    for b in 0..nb {
        for i in 0..h {
            for j in 0..wd {
                let vals: Vec<f64> = (0..c).map(|ch| x.at(b, ch, i, j)).collect();
                let mean = vals.iter().sum::<f64>() / c as f64;
                let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / c as f64;
                for ch in 0..c {
                    let id = y.idx(b, ch, i, j);
                    y.d[id] = (vals[ch] - mean) / (var + 1e-5).sqrt() * weight[ch] + bias[ch];
                }
            }
        }
    }
    y
}

/// Restormer's transposed attention: per head, the (C/h x C/h) map
/// `softmax_rows(temperature[head] * q' k'^T)` with q and k L2-normalised along H*W (norms
/// floored at 1e-12), applied to v.
pub fn ref_transposed_attention(q: &T4, k: &T4, v: &T4, temperature: &[f64], heads: usize) -> T4 {
    let [nb, c, h, wd] = q.s;
    let ch = c / heads;
    let hw = h * wd;
    let mut out = T4::zeros(v.s);
    for b in 0..nb {
        for (hd, &temp) in temperature.iter().enumerate().take(heads) {
            let row = |t: &T4, r: usize| -> Vec<f64> {
                (0..hw)
                    .map(|p| t.at(b, hd * ch + r, p / wd, p % wd))
                    .collect()
            };
            let unit = |v: Vec<f64>| {
                let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-12);
                v.into_iter().map(|a| a / norm).collect::<Vec<f64>>()
            };
            let qs: Vec<Vec<f64>> = (0..ch).map(|r| unit(row(q, r))).collect();
            let ks: Vec<Vec<f64>> = (0..ch).map(|r| unit(row(k, r))).collect();
            let vs: Vec<Vec<f64>> = (0..ch).map(|r| row(v, r)).collect();
            for (r, q_row) in qs.iter().enumerate() {
                let logits: Vec<f64> = ks
                    .iter()
                    .map(|k_row| q_row.iter().zip(k_row).map(|(a, b)| a * b).sum::<f64>() * temp)
                    .collect();
                let m = logits.iter().cloned().fold(f64::MIN, f64::max);
                let e: Vec<f64> = logits.iter().map(|l| (l - m).exp()).collect();
                let z: f64 = e.iter().sum();
                for p in 0..hw {
                    let val: f64 = e.iter().zip(&vs).map(|(es, v_row)| es / z * v_row[p]).sum();
                    let id = out.idx(b, hd * ch + r, p / wd, p % wd);
                    out.d[id] = val;
                }
            }
        }
    }
    out
}

/// The largest |a - b|, infinite where either is NaN: `f64::max` skips a NaN, so an output of
/// NaNs would otherwise pass.
pub fn max_abs_error(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    pairs.fold(0.0, |m, (a, b)| {
        let d = (a - b).abs();
        if d.is_nan() {
            f64::INFINITY
        } else {
            m.max(d)
        }
    })
}

/// Max |a - b| over max(1, max |b|): the error relative to the output's scale.
pub fn scaled_error(a: &ArrayD<f32>, b: &T4) -> f64 {
    let a = a.as_standard_layout();
    assert_eq!(a.shape(), &b.s[..], "shapes differ");
    let scale = b.d.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    max_abs_error(a.iter().zip(&b.d).map(|(x, y)| (*x as f64, *y))) / scale
}

fn max_abs_diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    assert_eq!(a.shape(), b.shape(), "shapes differ");
    max_abs_error(a.iter().zip(b.iter()).map(|(x, y)| (*x as f64, *y as f64)))
}

fn max_abs(b: &ArrayD<f32>) -> f64 {
    b.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64))
}

/// Max |a - b| over max(1, max |b|) between two float32 arrays.
pub fn scaled_diff(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    max_abs_diff(a, b) / max_abs(b).max(1.0)
}

/// Max |a - b| over max |b|: for outputs whose scale is far from 1 (PhaseOnly's is ~1/sqrt(H*W)).
pub fn relative_to_scale(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    max_abs_diff(a, b) / max_abs(b)
}

/// Saves `g` as a temporary `name-*.onnx`, removed when the returned path is dropped.
pub fn save_temp(g: &Graph, name: &str) -> tempfile::TempPath {
    let path = tempfile::Builder::new()
        .prefix(&format!("{name}-"))
        .suffix(".onnx")
        .tempfile()
        .unwrap()
        .into_temp_path();
    g.save(&path).unwrap();
    path
}

/// Runs `g`, saved to a temporary file, in tract and in onnxruntime.
pub fn run_both(g: &Graph, inputs: &[ArrayD<f32>]) -> Vec<(Backend, Vec<ArrayD<f32>>)> {
    let path = save_temp(g, "graph");
    [Backend::Tract, Backend::Ort]
        .into_iter()
        .map(|b| {
            let mut s =
                Session::load(&path, b, &Options::default()).unwrap_or_else(|e| panic!("{b}: {e}"));
            let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
            let outs = s
                .run(&views)
                .unwrap_or_else(|e| panic!("{b}: {e}"))
                .into_iter()
                .map(|(_, a)| a)
                .collect();
            (b, outs)
        })
        .collect()
}

/// `params` saved as a safetensors file and loaded back, as a user's checkpoint would be.
pub fn loaded_from_safetensors(params: &[(String, Tensor)]) -> phasornet::Weights {
    let file = tempfile::Builder::new()
        .suffix(".safetensors")
        .tempfile()
        .unwrap()
        .into_temp_path();
    phasornet::weights::save_safetensors(&file, params).unwrap();
    phasornet::Weights::from_file(&file).unwrap()
}

/// A kernel evaluated directly, outside any runtime.
pub fn evaluate_directly<K: Kernel>(k: &K, inputs: &[&ArrayD<f32>]) -> Vec<ArrayD<f32>> {
    let views: Vec<TensorView> = inputs
        .iter()
        .map(|a| TensorView {
            shape: a.shape(),
            data: a.as_slice().unwrap(),
        })
        .collect();
    k.evaluate(&views)
        .unwrap()
        .into_iter()
        .map(|(s, d)| ArrayD::from_shape_vec(s, d).unwrap())
        .collect()
}
