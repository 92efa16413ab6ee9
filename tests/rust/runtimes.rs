//! Both runtimes run builder graphs and agree with plain-loop float64 references.
//!
//! Tolerance: 1e-5 of the output's scale. The graphs are float32; each output sums at most a few
//! hundred products of O(1) terms, so float32 rounding (6e-8 per operation) stays near 1e-6.

use phasor_runtime::{Backend, Options, Session};
use phasor_tests::*;
use tract_onnx::prelude::*;

const TOL: f64 = 1e-5;

fn check(name: &str, g: &phasor_graph::Graph, reference: impl Fn(&T4) -> T4, c: usize) {
    let path = save_temp(g, name);
    let mut rng = Rng::new(7);
    for shape in [[1, c, 16, 24], [2, c, 13, 9]] {
        let x = rng.array(&shape, 1.0);
        let want = reference(&T4::of(&x));
        for backend in [Backend::Tract, Backend::Ort] {
            let mut s = Session::load(&path, backend, &Options::default())
                .unwrap_or_else(|e| panic!("{backend}: {e}"));
            let out = s
                .run(&[x.view()])
                .unwrap_or_else(|e| panic!("{backend}: {e}"));
            let err = scaled_error(&out[0].1, &want);
            assert!(err < TOL, "{name} {shape:?} {backend}: error {err:e}");
        }
    }
}

#[test]
fn conv_stack_matches_the_reference_in_both_runtimes() {
    let g = conv_stack().unwrap();
    check("conv_stack", &g, |x| ref_conv_stack(&g, x), 3);
}

#[test]
fn channel_attention_matches_the_reference_in_both_runtimes() {
    let g = channel_attention().unwrap();
    check(
        "channel_attention",
        &g,
        |x| ref_channel_attention(&g, x),
        ATTN_C,
    );
}

/// The reference of [`pointwise_convs`]'s eight outputs, in the graph's order.
fn ref_pointwise_convs(g: &phasor_graph::Graph, x: &T4) -> Vec<T4> {
    let w = weights(g);
    // pads as ONNX writes them, [top, left, bottom, right]
    let conv = |x: &T4, name: &str, stride, pads, group| {
        let bias = w.get(&format!("{name}.bias"));
        ref_conv_pads(x, &w[&format!("{name}.weight")], bias, stride, pads, group)
    };
    let with_bias = conv(x, "with_bias", 1, [0; 4], 1);
    let without_bias = conv(&with_bias, "without_bias", 1, [0; 4], 1);
    let to_one = conv(x, "to_one", 1, [0; 4], 1);
    let strided = conv(&without_bias, "strided", 2, [0; 4], 1);
    let grouped = conv(&without_bias, "grouped", 1, [0; 4], 7);
    let padded = conv(x, "padded", 1, [1; 4], 1);
    let padded_after = conv(x, "padded_after", 1, [0, 0, 1, 2], 1);
    let padded_before = conv(x, "padded_before", 1, [2, 1, 0, 0], 1);
    vec![
        with_bias,
        without_bias,
        to_one,
        strided,
        grouped,
        padded,
        padded_after,
        padded_before,
    ]
}

#[test]
fn pointwise_convs_match_the_reference_in_both_runtimes() {
    let g = pointwise_convs().unwrap();
    let mut rng = Rng::new(8);
    // a plane of one position, and two items of an odd plane
    for shape in [[1, 6, 16, 24], [2, 6, 13, 9], [1, 6, 1, 1]] {
        let x = rng.array(&shape, 1.0);
        let want = ref_pointwise_convs(&g, &T4::of(&x));
        for (backend, outs) in run_both(&g, &[x]) {
            assert_eq!(outs.len(), want.len());
            for (i, (got, want)) in outs.iter().zip(&want).enumerate() {
                let err = scaled_error(got, want);
                assert!(err < TOL, "output {i} {shape:?} {backend}: error {err:e}");
            }
        }
    }
}

/// tract's session replaces the plain 1x1 convs with constant weights, and only those.
#[test]
fn tract_runs_exactly_the_plain_1x1_convs_natively() {
    let count = |g: &phasor_graph::Graph| {
        let path = save_temp(g, "natively");
        let mut m = tract_onnx::onnx()
            .model_for_path(&path)
            .unwrap()
            .into_typed()
            .unwrap();
        let replaced = phasor_ops_tract::run_pointwise_convs_natively(&mut m).unwrap();
        let m = m.into_decluttered().unwrap();
        let kept = m
            .nodes()
            .iter()
            .filter(|n| n.op.name() == "PointwiseConv")
            .count();
        (replaced, kept)
    };
    // with_bias, without_bias and to_one; not the strided, grouped or padded ones (either side)
    assert_eq!(count(&pointwise_convs().unwrap()), (3, 3));
    // conv_stack's 1x1 conv has a weight computed at run time
    assert_eq!(count(&conv_stack().unwrap()), (0, 0));
}

#[test]
fn a_missing_model_is_a_clear_error() {
    let err = Session::load(
        "/nonexistent/model.onnx".as_ref(),
        Backend::Tract,
        &Options::default(),
    )
    .err()
    .unwrap();
    assert_eq!(
        err.to_string(),
        "cannot read model /nonexistent/model.onnx: no such file"
    );
}

/// `Range` to a symbolic length, int64 `Mod` with Python's sign rule, `Cos` and `Sin`: the ops
/// the standard PhaseOnly form builds its DFT matrices from, with the input's W known only at run
/// time. Every runtime that runs the standard form must agree on them.
#[test]
fn range_mod_cos_and_sin_over_a_symbolic_length_in_every_runtime() {
    use phasor_graph::{DType, Dim, Graph};
    let mut g = Graph::new("range_mod");
    let x = g
        .input("x", DType::F32, &[Dim::sym("N"), Dim::sym("W")])
        .unwrap();
    let w = Dim::sym("W");
    let k = g.range(&w).unwrap();
    let three = g.const_i64(&[3]).unwrap();
    let five = g.const_i64(&[5]).unwrap();
    let shifted = g.sub(k, three).unwrap();
    let m = g.modulo(shifted, five).unwrap(); // (k - 3) mod 5, in 0..5 also for k < 3
    let m = g.cast(m, DType::F32).unwrap();
    let c = g.cos(x).unwrap();
    let s = g.sin(m).unwrap();
    let y = g.add(c, s).unwrap();
    let y = g.add(y, m).unwrap();
    g.output(y, "y").unwrap();
    let path = save_temp(&g, "range_mod");
    for width in [1usize, 7, 12] {
        let x = Rng::new(3).array(&[2, width], 3.0);
        let want: Vec<f64> = x
            .indexed_iter()
            .map(|(i, &v)| {
                let m = (i[1] as i64 - 3).rem_euclid(5) as f64;
                (v as f64).cos() + m.sin() + m
            })
            .collect();
        for backend in [Backend::Tract, Backend::Ort, Backend::OpenVino] {
            let mut sess = Session::load(&path, backend, &Options::default())
                .unwrap_or_else(|e| panic!("{backend}: {e}"));
            let out = sess
                .run(&[x.view()])
                .unwrap_or_else(|e| panic!("{backend}: {e}"));
            let got = &out[0].1;
            assert_eq!(got.shape(), x.shape(), "{backend}");
            for (g, w) in got.iter().zip(&want) {
                // float32 cos and sin of O(1) arguments: a few ulps of values below 6
                assert!(
                    (*g as f64 - w).abs() < 1e-5,
                    "{backend} width {width}: {g} vs {w}"
                );
            }
        }
    }
}
