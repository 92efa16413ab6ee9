//! Plain loops in float64, the references the runtimes are held to. They share no code with
//! the builder or the runtimes.

use ndarray::{ArrayD, IxDyn};
use phasor_graph::{Graph, Tensor};

use crate::ATTN_HEADS;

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
    ref_conv_pads(x, w, b, stride, [pad; 4], group)
}

/// [`ref_conv`] with ONNX's pads, `[top, left, bottom, right]`, one side each.
pub fn ref_conv_pads(
    x: &T4,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    [top, left, bottom, right]: [usize; 4],
    group: usize,
) -> T4 {
    let ws = &w.shape;
    let wd = w.as_f32().unwrap();
    let (cout, cin_g, kh, kw) = (ws[0], ws[1], ws[2], ws[3]);
    let ho = (x.s[2] + top + bottom - kh) / stride + 1;
    let wo = (x.s[3] + left + right - kw) / stride + 1;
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
                                    (i * stride + a) as isize - top as isize,
                                    (j * stride + e) as isize - left as isize,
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
    let n = ref_layer_norm(x, &f64s(&w["norm.weight"]), &f64s(&w["norm.bias"]), 1e-5);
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

/// Restormer's WithBias LayerNorm: over the channels at each pixel, biased variance (the
/// model's `eps` is 1e-5).
pub fn ref_layer_norm(x: &T4, weight: &[f64], bias: &[f64], eps: f64) -> T4 {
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
                    y.d[id] = (vals[ch] - mean) / (var + eps).sqrt() * weight[ch] + bias[ch];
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
