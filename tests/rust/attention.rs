//! PhasorNet's attention blocks alone, against their definitions written out here in float64:
//! PAC with and without the phase (the paper's eqs. 2-6) and WQA in its three forms (eqs. 8-10,
//! and the symmetric and w/o-WQA ablations).
//!
//! The attention is Restormer's transposed attention, as docs/architecture.md says: q and k are
//! L2-normalised along H*W instead of divided by sqrt(d_k). The wavelet transforms and PhaseOnly
//! come from the kernels' direct evaluation, which the Python suite checks against PyWavelets and
//! numpy. Everything around them is written out here: which projection feeds which role, the
//! heads, the axes of the norms and the softmax, the subbands' convs, the crop and the residuals.
//!
//! The weights are random. The constant-initialised ones (LayerNorm, temperatures) are moved off
//! their defaults, and all are loaded from safetensors, as a user's would be. Each block runs in
//! both op forms, in tract and onnxruntime.
//!
//! Tolerance: 1e-5 of the output's scale. The graph is float32: sums of at most 70 products of
//! O(1) values, a softmax over at most 4 logits, and the kernels' float32 FFTs and filters. Each
//! rounds to about 1e-6 of the scale.

use std::collections::HashMap;

use ndarray::ArrayD;
use phasor_graph::{DType, Dim, Graph, Tensor, Value};
use phasor_ops::{wavelet::Wavelet, Dwt2, Idwt2, Kernel, PhaseOnly};
use phasor_ops_onnx::OpForm;
use phasor_tests::*;
use phasornet::{config::WqaForm, Config, Net, Weights};

type Params = HashMap<String, Tensor>;

const TOL: f64 = 1e-5;

/// Builds a block over inputs of `shapes`, first with seeded weights to learn its parameters, then
/// from a safetensors file of random ones. Returns the graph and the weights it was built with.
fn block(
    cfg: &Config,
    form: OpForm,
    shapes: &[[usize; 4]],
    seed: u64,
    body: impl Fn(&mut Net, &[Value]) -> Vec<Value>,
) -> (Graph, Params) {
    let make = |weights: &mut Weights| {
        let mut g = Graph::new("block");
        let xs: Vec<Value> = shapes
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let dims: Vec<Dim> = s.iter().map(|&d| Dim::from(d)).collect();
                g.input(&format!("x{i}"), DType::F32, &dims).unwrap()
            })
            .collect();
        let mut net = Net::new(g, weights, cfg, form).unwrap();
        for (i, y) in body(&mut net, &xs).into_iter().enumerate() {
            net.g.output(y, &format!("y{i}")).unwrap();
        }
        net.g
    };
    let mut seeded = Weights::seeded(seed);
    make(&mut seeded);
    let mut rng = Rng::new(seed + 1000);
    let params: Vec<(String, Tensor)> = seeded
        .finish()
        .unwrap()
        .into_iter()
        .map(|(name, t)| {
            let v = t.as_f32().unwrap();
            if v.iter().all(|&x| x == v[0]) {
                // LayerNorm's 1 and 0, a temperature's 1: c + U(-0.5, 0.5) keeps the 1s positive
                let moved = v.iter().map(|x| x + 0.5 * rng.uniform()).collect();
                (name, Tensor::f32(&t.shape, moved))
            } else {
                (name, t)
            }
        })
        .collect();
    let mut loaded = loaded_from_safetensors(&params);
    let g = make(&mut loaded);
    loaded.finish().unwrap();
    (g, params.into_iter().collect())
}

/// A kernel evaluated directly, on float64 arrays rounded to float32.
fn kernel(k: &impl Kernel, xs: &[&T4]) -> Vec<T4> {
    let arrays: Vec<ArrayD<f32>> = xs.iter().map(|x| x.to_f32()).collect();
    let refs: Vec<&ArrayD<f32>> = arrays.iter().collect();
    evaluate_directly(k, &refs).iter().map(T4::of).collect()
}

fn conv1x1(x: &T4, p: &Params, name: &str) -> T4 {
    ref_conv(x, &p[&format!("{name}.weight")], None, 1, 0, 1)
}

/// A 1x1 conv then a 3x3 depthwise conv: the paper's lightweight projection.
fn projection(x: &T4, p: &Params, pointwise: &str, depthwise: &str) -> T4 {
    let y = conv1x1(x, p, pointwise);
    let w = &p[&format!("{depthwise}.weight")];
    ref_conv(&y, w, None, 1, 1, w.shape[0])
}

fn layer_norm(x: &T4, p: &Params, name: &str) -> T4 {
    let (w, b) = (&p[&format!("{name}.weight")], &p[&format!("{name}.bias")]);
    ref_layer_norm(x, &f64s(w), &f64s(b), 1e-5)
}

/// Restormer's gated-Dconv feed-forward: `project_out(gelu(x1) * x2)`, exact (erf) GELU.
fn gdfn(x: &T4, p: &Params) -> T4 {
    let y = projection(x, p, "ffn.project_in", "ffn.dwconv");
    let hidden = y.s[1] / 2;
    let (x1, x2) = (channels(&y, 0, hidden), channels(&y, hidden, hidden));
    let gated = T4 {
        s: x1.s,
        d: x1
            .d
            .iter()
            .zip(&x2.d)
            .map(|(a, b)| 0.5 * a * (1.0 + libm::erf(a / std::f64::consts::SQRT_2)) * b)
            .collect(),
    };
    conv1x1(&gated, p, "ffn.project_out")
}

/// eqs. 2-6: Q_L + phi(X_L) against K_R + phi(X_R); the one map A weighs V_L and V_R, each view
/// keeps its residual; then each view's `x + gdfn(norm2(x))`.
fn ref_pac(xl: &T4, xr: &T4, p: &Params, heads: usize, phase: bool) -> [T4; 2] {
    let c = xl.s[1];
    let qkv = |x: &T4| {
        projection(
            &layer_norm(x, p, "attn.norm"),
            p,
            "attn.qkv",
            "attn.qkv_dwconv",
        )
    };
    let (left, right) = (qkv(xl), qkv(xr));
    let (mut q, mut k) = (channels(&left, 0, c), channels(&right, c, c));
    if phase {
        let phi = |x: &T4| {
            let phi = kernel(&PhaseOnly { epsilon: 1e-5 }, &[x]).remove(0);
            conv1x1(&phi, p, "attn.phase_proj")
        };
        q = ref_add(&q, &phi(xl));
        k = ref_add(&k, &phi(xr));
    }
    let temperature = f64s(&p["attn.temperature"]);
    let out = |v: T4, x: &T4| {
        let av = ref_transposed_attention(&q, &k, &v, &temperature, heads);
        let y = ref_add(x, &conv1x1(&av, p, "attn.project_out"));
        let z = gdfn(&layer_norm(&y, p, "norm2"), p);
        ref_add(&y, &z)
    };
    [
        out(channels(&left, 2 * c, c), xl),
        out(channels(&right, 2 * c, c), xr),
    ]
}

/// The wavelet branch of eq. 9: each db3 subband through its 3x3 depthwise and 1x1 conv, the
/// inverse transform, and its top-left crop to x's size.
fn wavelet_branch(x: &T4, p: &Params, prefix: &str) -> T4 {
    let db3 = Wavelet::db3();
    let bands = kernel(
        &Dwt2 {
            wavelet: db3.clone(),
        },
        &[x],
    );
    let processed: Vec<T4> = bands
        .iter()
        .zip(["ll", "lh", "hl", "hh"])
        .map(|(b, name)| {
            let dw = &p[&format!("attn.{prefix}_{name}.depthwise.weight")];
            let y = ref_conv(b, dw, None, 1, 1, dw.shape[0]);
            conv1x1(&y, p, &format!("attn.{prefix}_{name}.pointwise"))
        })
        .collect();
    let refs: Vec<&T4> = processed.iter().collect();
    let y = kernel(&Idwt2 { wavelet: db3 }, &refs).remove(0);
    // the kernel's float32 output: converting back is exact
    let (h, w) = (x.s[2], x.s[3]);
    T4::of(
        &y.to_f32()
            .slice(ndarray::s![.., .., ..h, ..w])
            .to_owned()
            .into_dyn(),
    )
}

/// eqs. 8-10: Q from the wavelet branch, K and V from the projection `kv`; or Q, K and V all
/// from wavelet branches (symmetric); or all from one projection `qkv` (w/o WQA).
fn ref_wqa(x: &T4, p: &Params, heads: usize, form: WqaForm) -> T4 {
    let c = x.s[1];
    let (q, k, v) = match form {
        WqaForm::Asymmetric => {
            let kv = projection(x, p, "attn.kv", "attn.kv_dwconv");
            (
                wavelet_branch(x, p, "q"),
                channels(&kv, 0, c),
                channels(&kv, c, c),
            )
        }
        WqaForm::Symmetric => (
            wavelet_branch(x, p, "q"),
            wavelet_branch(x, p, "k"),
            wavelet_branch(x, p, "v"),
        ),
        WqaForm::None => {
            let qkv = projection(x, p, "attn.qkv", "attn.qkv_dwconv");
            (
                channels(&qkv, 0, c),
                channels(&qkv, c, c),
                channels(&qkv, 2 * c, c),
            )
        }
    };
    let temperature = f64s(&p["attn.temperature"]);
    let y = ref_transposed_attention(&q, &k, &v, &temperature, heads);
    conv1x1(&y, p, "attn.project_out")
}

#[test]
fn pac_equals_its_definition_with_and_without_the_phase() {
    // two heads of 4 channels, two images, sizes that are not powers of two
    let (shape, heads) = ([2, 8, 6, 10], 2);
    for phase in [true, false] {
        let cfg = Config {
            phase,
            ..Config::default()
        };
        for form in [OpForm::Custom, OpForm::Standard] {
            let (g, p) = block(&cfg, form, &[shape, shape], 5, |net, xs| {
                let (l, r) = net.pac_block(xs[0], xs[1], heads).unwrap();
                vec![l, r]
            });
            let mut rng = Rng::new(6);
            let (xl, xr) = (rng.array(&shape, 1.0), rng.array(&shape, 1.0));
            let want = ref_pac(&T4::of(&xl), &T4::of(&xr), &p, heads, phase);
            for (b, outs) in run_both(&g, &[xl.clone(), xr.clone()]) {
                for (view, (got, want)) in ["left", "right"].iter().zip(outs.iter().zip(&want)) {
                    let e = scaled_error(got, want);
                    assert!(e < TOL, "{b} {form:?} phase {phase}, {view}: {e:e}");
                }
            }
        }
    }
}

#[test]
fn wqa_equals_its_definition_in_each_form() {
    // 7 rows: the inverse transform gives 8 and the crop takes the top 7
    let (shape, heads) = ([2, 8, 7, 10], 2);
    for wqa in [WqaForm::Asymmetric, WqaForm::Symmetric, WqaForm::None] {
        let cfg = Config {
            wqa,
            ..Config::default()
        };
        for form in [OpForm::Custom, OpForm::Standard] {
            let (g, p) = block(&cfg, form, &[shape], 7, |net, xs| {
                vec![net.wavelet_query_attention(xs[0], heads).unwrap()]
            });
            let x = Rng::new(8).array(&shape, 1.0);
            let want = ref_wqa(&T4::of(&x), &p, heads, wqa);
            for (b, outs) in run_both(&g, std::slice::from_ref(&x)) {
                let e = scaled_error(&outs[0], &want);
                assert!(e < TOL, "{b} {form:?} {wqa:?}: {e:e}");
            }
        }
    }
}
