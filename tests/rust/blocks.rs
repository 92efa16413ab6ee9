//! PhasorNet's fixed blocks alone, against their definitions computed here in float64: the cost
//! volume (its sign above all), the soft-argmin, and the input normalisation; and square conv and
//! ConvTranspose weights, where a transposed weight keeps every shape right.
//!
//! Each runs in tract and onnxruntime. Tolerances: float32 sums of at most 54 products of O(1)
//! values, about 1e-6 relative; 1e-5 of the scale leaves room and fails on any wrong index.

use ndarray::ArrayD;
use phasor_graph::{ConvOpts, DType, Dim, Graph, Tensor};
use phasor_ops_onnx::OpForm;
use phasor_tests::*;
use phasornet::{Config, Net, Weights};

fn input(g: &mut Graph, name: &str, shape: &[usize]) -> phasor_graph::Value {
    let dims: Vec<Dim> = shape.iter().map(|&d| Dim::from(d)).collect();
    g.input(name, DType::F32, &dims).unwrap()
}

const C: usize = 32;
const H: usize = 3;
const W: usize = 24;
const D: usize = 6;

#[test]
fn the_cost_volume_correlates_left_with_the_right_view_shifted_left() {
    // eq. 1: CV(d, h, w) = <f_L(h, w), f_R(h, w - d)> / C, zero where w - d < 0. The right view
    // is the left one moved by s = 4 px (f_R(w) = f_L(w + s)), so the volume peaks at d = s and
    // a sharpened soft-argmin returns s; correlating with w + d instead would not.
    let s = 4;
    let mut g = Graph::new("cost_volume");
    let fl = input(&mut g, "fl", &[1, C, H, W]);
    let fr = input(&mut g, "fr", &[1, C, H, W]);
    let mut weights = Weights::seeded(0);
    let mut net = Net::new(g, &mut weights, &Config::default(), OpForm::Custom).unwrap();
    let cv = net.cost_volume(fl, fr, D).unwrap();
    // x 100: the true hypothesis scores about 100 * 1/3 (features U(-1, 1), E[x^2] = 1/3), the
    // others 0 +- 100 * 0.06 over 32 channels, so the soft-argmin is the argmax to about 1e-3
    let sharp = net.g.constant(Tensor::f32(&[1], vec![100.0])).unwrap();
    let sharp = net.g.mul(cv, sharp).unwrap();
    let d = net.soft_argmin(sharp, 1.0, 0).unwrap();
    net.g.output(cv, "cv").unwrap();
    net.g.output(d, "d").unwrap();
    let g = net.g;

    let mut rng = Rng::new(21);
    let left = rng.array(&[1, C, H, W], 1.0);
    let mut right = rng.array(&[1, C, H, W], 1.0);
    for c in 0..C {
        for h in 0..H {
            for w in 0..W - s {
                right[[0, c, h, w]] = left[[0, c, h, w + s]];
            }
        }
    }
    let mut want = vec![0f64; D * H * W];
    for k in 0..D {
        for h in 0..H {
            for w in k..W {
                let dot: f64 = (0..C)
                    .map(|c| left[[0, c, h, w]] as f64 * right[[0, c, h, w - k]] as f64)
                    .sum();
                want[(k * H + h) * W + w] = dot / C as f64;
            }
        }
    }
    for (b, outs) in run_both(&g, &[left.clone(), right.clone()]) {
        let (cv, d) = (&outs[0], &outs[1]);
        assert_eq!(cv.shape(), &[1, D, H, W], "{b}");
        let scale = want.iter().fold(0f64, |m, v| m.max(v.abs()));
        let err = max_abs_error(cv.iter().zip(&want).map(|(a, b)| (*a as f64, *b)));
        assert!(err < 1e-5 * scale, "{b}: cost volume off by {err:e}");
        // where every hypothesis is valid, the disparity is the shift
        for h in 0..H {
            for w in D..W - s {
                let v = d[[0, 0, h, w]];
                assert!((v - s as f32).abs() < 0.05, "{b}: d({h}, {w}) = {v}");
            }
        }
    }
}

#[test]
fn the_soft_argmin_of_a_one_hot_volume_is_its_index_times_the_step() {
    let mut g = Graph::new("soft_argmin");
    let cv = input(&mut g, "cv", &[2, D, H, W]);
    let mut weights = Weights::seeded(0);
    let mut net = Net::new(g, &mut weights, &Config::default(), OpForm::Custom).unwrap();
    let d = net.soft_argmin(cv, 4.0, 0).unwrap();
    net.g.output(d, "d").unwrap();
    let g = net.g;
    let mut volume = ArrayD::<f32>::zeros(vec![2, D, H, W]);
    let index = |n: usize, h: usize, w: usize| (n * 5 + h * 3 + w * 7) % D;
    for n in 0..2 {
        for h in 0..H {
            for w in 0..W {
                // 100 above the rest: the other hypotheses weigh e^-100
                volume[[n, index(n, h, w), h, w]] = 100.0;
            }
        }
    }
    for (b, outs) in run_both(&g, std::slice::from_ref(&volume)) {
        for n in 0..2 {
            for h in 0..H {
                for w in 0..W {
                    let want = 4.0 * index(n, h, w) as f32;
                    let got = outs[0][[n, 0, h, w]];
                    assert!(
                        (got - want).abs() < 1e-4,
                        "{b}: ({n}, {h}, {w}) {got} != {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn inputs_are_normalised_with_the_imagenet_statistics() {
    // torchvision's ImageNet mean and standard deviation, on RGB in 0..1: (x / 255 - mean) / std
    let mean = [0.485f64, 0.456, 0.406];
    let std = [0.229f64, 0.224, 0.225];
    let mut g = Graph::new("normalise");
    let x = input(&mut g, "x", &[1, 3, 2, 5]);
    let mut weights = Weights::seeded(0);
    let mut net = Net::new(g, &mut weights, &Config::default(), OpForm::Custom).unwrap();
    let y = net.normalise(x).unwrap();
    net.g.output(y, "y").unwrap();
    let g = net.g;
    let mut rng = Rng::new(4);
    let img = rng.array(&[1, 3, 2, 5], 127.5).mapv(|v| v + 127.5);
    for (b, outs) in run_both(&g, std::slice::from_ref(&img)) {
        for ((idx, &v), &got) in img.indexed_iter().zip(outs[0].iter()) {
            let c = idx[1];
            let want = (v as f64 / 255.0 - mean[c]) / std[c];
            // float32 of values up to about 2.6: 1e-6 absolute is a few ulps
            assert!(
                (got as f64 - want).abs() < 1e-6,
                "{b} {idx:?}: {got} != {want}"
            );
        }
    }
}

#[test]
fn square_conv_and_conv_transpose_weights_keep_their_roles() {
    // [Cout, Cin, k, k] for Conv and [Cin, Cout, k, k] for ConvTranspose with Cin = Cout: a
    // transposed weight has the same shape, so only the values can tell
    let c = 6;
    let mut rng = Rng::new(8);
    let wc = Tensor::f32(&[c, c, 3, 3], rng.vec(c * c * 9, 0.4));
    let wt = Tensor::f32(&[c, c, 2, 2], rng.vec(c * c * 4, 0.4));
    let bias = Tensor::f32(&[c], rng.vec(c, 0.1));
    let mut g = Graph::new("square");
    let x = input(&mut g, "x", &[1, c, 5, 7]);
    let wcv = g.initializer("conv.weight", wc.clone()).unwrap();
    let bv = g.initializer("conv.bias", bias.clone()).unwrap();
    let wtv = g.initializer("up.weight", wt.clone()).unwrap();
    let y = g.conv(x, wcv, Some(bv), &ConvOpts::same(3)).unwrap();
    let up = g
        .conv_transpose(x, wtv, Some(bv), &ConvOpts::valid().stride(2))
        .unwrap();
    g.output(y, "y").unwrap();
    g.output(up, "up").unwrap();
    let xin = rng.array(&[1, c, 5, 7], 1.0);
    let want_conv = ref_conv(&T4::of(&xin), &wc, Some(&bias), 1, 1, 1);
    let want_up = ref_conv_transpose(&T4::of(&xin), &wt, &bias, 2, 0);
    // the weights transposed must give other values, or the test could not tell
    let transposed = |t: &Tensor, k: usize| {
        let v = t.as_f32().unwrap();
        let mut out = vec![0f32; v.len()];
        for o in 0..c {
            for i in 0..c {
                for p in 0..k * k {
                    out[(i * c + o) * k * k + p] = v[(o * c + i) * k * k + p];
                }
            }
        }
        Tensor::f32(&[c, c, k, k], out)
    };
    let wrong = ref_conv(&T4::of(&xin), &transposed(&wc, 3), Some(&bias), 1, 1, 1);
    assert!(max_diff(&want_conv, &wrong) > 0.1);
    let wrong = ref_conv_transpose(&T4::of(&xin), &transposed(&wt, 2), &bias, 2, 0);
    assert!(max_diff(&want_up, &wrong) > 0.1);
    for (b, outs) in run_both(&g, std::slice::from_ref(&xin)) {
        assert!(scaled_error(&outs[0], &want_conv) < 1e-5, "{b} conv");
        assert!(
            scaled_error(&outs[1], &want_up) < 1e-5,
            "{b} conv transpose"
        );
    }
}

fn max_diff(a: &T4, b: &T4) -> f64 {
    max_abs_error(a.d.iter().copied().zip(b.d.iter().copied()))
}

/// ODConv as the paper and the ODConv authors define it, with the BatchNorm of its attention
/// trunk unfolded: `hid = relu(gamma * (fc . mean_hw(x) - mean) / sqrt(var + 1e-5) + beta)`, four
/// attentions from `hid`, and a 3x3 convolution (zero padding 1) with the attended kernel mixture.
fn ref_odconv(x: &ArrayD<f32>, p: &std::collections::HashMap<String, Tensor>, cout: usize) -> T4 {
    let t = |n: &str| -> Vec<f64> {
        p[&format!("odconv.{n}")]
            .as_f32()
            .unwrap()
            .iter()
            .map(|&v| v as f64)
            .collect()
    };
    let (nb, cin, h, w) = (x.shape()[0], x.shape()[1], x.shape()[2], x.shape()[3]);
    let (fc, gamma, beta, mean, var) = (
        t("fc.weight"),
        t("bn.weight"),
        t("bn.bias"),
        t("bn.running_mean"),
        t("bn.running_var"),
    );
    let att = gamma.len();
    let weight = t("weight");
    let kn = weight.len() / (cout * cin * 9);
    let sigmoid = |v: f64| 1.0 / (1.0 + (-v).exp());
    let head = |name: &str, hid: &[f64], m: usize| -> Vec<f64> {
        let (wt, b) = (t(&format!("{name}.weight")), t(&format!("{name}.bias")));
        (0..m)
            .map(|o| b[o] + (0..att).map(|a| wt[o * att + a] * hid[a]).sum::<f64>())
            .collect()
    };
    let mut y = T4::zeros([nb, cout, h, w]);
    for n in 0..nb {
        let pooled: Vec<f64> = (0..cin)
            .map(|c| {
                let s: f64 = (0..h * w).map(|i| x[[n, c, i / w, i % w]] as f64).sum();
                s / (h * w) as f64
            })
            .collect();
        let hid: Vec<f64> = (0..att)
            .map(|a| {
                let z: f64 = (0..cin).map(|c| fc[a * cin + c] * pooled[c]).sum();
                let bn = gamma[a] * (z - mean[a]) / (var[a] + 1e-5).sqrt() + beta[a];
                bn.max(0.0)
            })
            .collect();
        let channel: Vec<f64> = head("channel_fc", &hid, cin)
            .into_iter()
            .map(sigmoid)
            .collect();
        let filter: Vec<f64> = head("filter_fc", &hid, cout)
            .into_iter()
            .map(sigmoid)
            .collect();
        let spatial: Vec<f64> = head("spatial_fc", &hid, 9)
            .into_iter()
            .map(sigmoid)
            .collect();
        let logits = head("kernel_fc", &hid, kn);
        let top = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = logits.iter().map(|v| (v - top).exp()).collect();
        let kernel: Vec<f64> = e.iter().map(|v| v / e.iter().sum::<f64>()).collect();
        for o in 0..cout {
            for i in 0..h {
                for j in 0..w {
                    let mut acc = 0.0;
                    for c in 0..cin {
                        for a in 0..3 {
                            for b in 0..3 {
                                let (yy, xx) = (i as i64 + a as i64 - 1, j as i64 + b as i64 - 1);
                                if yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                                    continue;
                                }
                                let mixed: f64 = (0..kn)
                                    .map(|k| {
                                        kernel[k]
                                            * weight[(((k * cout + o) * cin + c) * 3 + a) * 3 + b]
                                    })
                                    .sum();
                                acc += mixed
                                    * spatial[a * 3 + b]
                                    * channel[c]
                                    * x[[n, c, yy as usize, xx as usize]] as f64;
                            }
                        }
                    }
                    y.d[((n * cout + o) * h + i) * w + j] = acc * filter[o];
                }
            }
        }
    }
    y
}

#[test]
fn odconv_with_batchnorm_folded_equals_the_unfolded_definition() {
    // Non-trivial BatchNorm statistics (seeded weights have gamma 1, beta 0, mean 0, var 1, for
    // which folding is the identity), saved and loaded as a PyTorch user's file would be.
    let (cin, cout) = (16, 12);
    let shape = [2, cin, 5, 6];
    let odconv_graph = |weights: &mut Weights| {
        let mut g = Graph::new("odconv");
        let x = input(&mut g, "x", &shape);
        let mut net = Net::new(g, weights, &Config::default(), OpForm::Custom).unwrap();
        let y = net.odconv(x, cout).unwrap();
        net.g.output(y, "y").unwrap();
        net.g
    };
    let mut seeded = Weights::seeded(3);
    odconv_graph(&mut seeded);
    let mut rng = Rng::new(9);
    let mut params = std::collections::HashMap::new();
    for (name, t) in seeded.finish().unwrap() {
        let leaf = name.rsplit('.').next().unwrap();
        let mut v = match leaf {
            _ if !name.contains(".bn.") => t.as_f32().unwrap().to_vec(),
            "running_var" => rng.vec(t.len(), 0.5).iter().map(|v| 1.0 + v).collect(),
            _ => rng.vec(t.len(), 0.8),
        };
        // Two nearly dead channels, variance 1e-5 and 1e-4, where BatchNorm's eps of 1e-5 is
        // not negligible; small gammas keep their normalised values O(1).
        if name.contains(".bn.") {
            match leaf {
                "running_var" => (v[0], v[1]) = (1e-5, 1e-4),
                "weight" => (v[0], v[1]) = (0.005, 0.01),
                _ => {}
            }
        }
        params.insert(name, Tensor::f32(&t.shape, v));
    }
    let list: Vec<(String, Tensor)> = params.iter().map(|(n, t)| (n.clone(), t.clone())).collect();
    let mut loaded = loaded_from_safetensors(&list);
    let g = odconv_graph(&mut loaded);
    loaded.finish().unwrap();

    let x = Rng::new(10).array(&shape, 1.0);
    let want = ref_odconv(&x, &params, cout);
    for (b, outs) in run_both(&g, std::slice::from_ref(&x)) {
        let e = scaled_error(&outs[0], &want);
        // float32 sums of 9 * 16 products and a folded affine map: about 1e-6 of the scale
        assert!(e < 1e-5, "{b}: {e:e}");
    }
}

#[test]
fn upsample_volume_doubles_the_hypotheses_linearly_then_the_pixels_bilinearly() {
    // Hypothesis 2i is hypothesis i, 2i+1 the mean of i and i+1 (the last one repeated). Then
    // PyTorch's bilinear x2 with align_corners=False: a source coordinate of (o + 0.5) / 2 - 0.5,
    // clamped at 0, its upper neighbour clamped at the last row or column.
    let (nb, d, h, w) = (2, 5, 3, 4);
    let mut g = Graph::new("upsample_volume");
    let cv = input(&mut g, "cv", &[nb, d, h, w]);
    let mut weights = Weights::seeded(0);
    let mut net = Net::new(g, &mut weights, &Config::default(), OpForm::Custom).unwrap();
    let up = net.upsample_volume(cv).unwrap();
    net.g.output(up, "up").unwrap();
    let g = net.g;
    let volume = Rng::new(12).array(&[nb, d, h, w], 1.0);
    let x = T4::of(&volume);
    let hypothesis = |n: usize, k: usize, i: usize, j: usize| {
        let (lo, hi) = (k / 2, (k / 2 + 1).min(d - 1));
        if k.is_multiple_of(2) {
            x.at(n, lo, i, j)
        } else {
            (x.at(n, lo, i, j) + x.at(n, hi, i, j)) / 2.0
        }
    };
    let source = |o: usize, len: usize| {
        let s = ((o as f64 + 0.5) / 2.0 - 0.5).max(0.0);
        let i0 = s.floor() as usize;
        (i0, (i0 + 1).min(len - 1), s - i0 as f64)
    };
    let mut want = T4::zeros([nb, 2 * d, 2 * h, 2 * w]);
    for n in 0..nb {
        for k in 0..2 * d {
            for oy in 0..2 * h {
                let (y0, y1, fy) = source(oy, h);
                for ox in 0..2 * w {
                    let (x0, x1, fx) = source(ox, w);
                    let top = hypothesis(n, k, y0, x0) * (1.0 - fx) + hypothesis(n, k, y0, x1) * fx;
                    let bottom =
                        hypothesis(n, k, y1, x0) * (1.0 - fx) + hypothesis(n, k, y1, x1) * fx;
                    let id = want.idx(n, k, oy, ox);
                    want.d[id] = top * (1.0 - fy) + bottom * fy;
                }
            }
        }
    }
    for (b, outs) in run_both(&g, std::slice::from_ref(&volume)) {
        // a 1x1 conv with weights of 1 and 0.5 and a 4-tap interpolation: a few ulps
        let e = scaled_error(&outs[0], &want);
        assert!(e < 1e-6, "{b}: {e:e}");
    }
}

#[test]
fn depth_to_space_is_pixel_shuffle_in_both_runtimes() {
    // CRD order: output channel c, row 2y + i, column 2x + j is input channel 4c + 2i + j. With
    // two output channels this differs from DCR (input channel 2(2i + j) + c).
    let (nb, c, h, w) = (2, 8, 3, 5);
    let mut g = Graph::new("depth_to_space");
    let x = input(&mut g, "x", &[nb, c, h, w]);
    let y = g.depth_to_space(x, 2).unwrap();
    assert_eq!(g.shape(y), [2, 2, 6, 10].map(Dim::from).as_slice());
    g.output(y, "y").unwrap();
    let a = Rng::new(5).array(&[nb, c, h, w], 1.0);
    let t = T4::of(&a);
    let mut want = T4::zeros([nb, c / 4, 2 * h, 2 * w]);
    for (n, k, oy, ox) in indices([nb, c / 4, 2 * h, 2 * w]) {
        let id = want.idx(n, k, oy, ox);
        want.d[id] = t.at(n, 4 * k + 2 * (oy % 2) + ox % 2, oy / 2, ox / 2);
    }
    for (b, outs) in run_both(&g, std::slice::from_ref(&a)) {
        // a permutation: exact
        assert_eq!(scaled_error(&outs[0], &want), 0.0, "{b}");
    }
}

fn indices(s: [usize; 4]) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    (0..s[0]).flat_map(move |a| {
        (0..s[1])
            .flat_map(move |b| (0..s[2]).flat_map(move |c| (0..s[3]).map(move |d| (a, b, c, d))))
    })
}
