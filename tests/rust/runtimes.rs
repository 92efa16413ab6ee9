//! Both runtimes run builder graphs and agree with plain-loop float64 references.
//!
//! Tolerance: 1e-5 of the output's scale. The graphs are float32; each output sums at most a few
//! hundred products of O(1) terms, so float32 rounding (6e-8 per operation) stays near 1e-6.

use phasor_runtime::{Backend, Options, Session};
use phasor_tests::*;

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
