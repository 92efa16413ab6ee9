//! The ai.phasornet ops in tract and in onnxruntime (in-process), custom and standard-op forms,
//! against the kernels' direct evaluation and each other; and their errors.
//!
//! Tolerance: 1e-5 of the output's scale (max |y|): float32 FFTs, float32 DFT-matrix products
//! (the standard PhaseOnly form) and 2-D filters of at most 8x8 taps on O(1) data round to about
//! 1e-6 of the scale. Measured for the DFT-matrix form against float64 numpy: 4.0e-7 at 16x16,
//! 7.1e-7 at 37x53, 1.1e-6 at 96x312 and 1.8e-6 at 384x1248 in onnxruntime, 1.8e-6 at 96x312 in
//! OpenVINO.

use ndarray::ArrayD;
use phasor_ops::{
    wavelet::Wavelet, Dwt2, DynamicConv3x3, Idwt2, PhaseOnly, SoftArgmin, UpsampleVolume,
};
use phasor_ops_onnx::OpForm;
use phasor_runtime::{Backend, Options, Session};
use phasor_tests::*;

const TOL: f64 = 1e-5;
const SHAPES: [[usize; 4]; 3] = [[1, 3, 96, 312], [2, 3, 37, 53], [1, 3, 16, 16]];

/// tract and onnxruntime, and OpenVINO too for a standard-op graph (it cannot load the plugin).
fn run_all(
    path: &std::path::Path,
    form: OpForm,
    x: &ArrayD<f32>,
) -> Vec<(Backend, Vec<ArrayD<f32>>)> {
    run_all_on(path, form, std::slice::from_ref(x))
}

fn run_all_on(
    path: &std::path::Path,
    form: OpForm,
    inputs: &[ArrayD<f32>],
) -> Vec<(Backend, Vec<ArrayD<f32>>)> {
    let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
    let backends: &[Backend] = if form == OpForm::Standard {
        &[Backend::Tract, Backend::Ort, Backend::OpenVino]
    } else {
        &[Backend::Tract, Backend::Ort]
    };
    backends
        .iter()
        .copied()
        .map(|b| {
            let mut s = Session::load(path, b, &Options::default())
                .unwrap_or_else(|e| panic!("{b} {}: {e}", path.display()));
            (
                b,
                s.run(&views)
                    .unwrap_or_else(|e| panic!("{b}: {e}"))
                    .into_iter()
                    .map(|(_, a)| a)
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn phase_only_custom_and_standard_agree_in_every_runtime() {
    let custom = save_temp(&phase_only_graph(OpForm::Custom).unwrap(), "po_custom");
    let standard = save_temp(&phase_only_graph(OpForm::Standard).unwrap(), "po_standard");
    let mut rng = Rng::new(11);
    for shape in SHAPES {
        let x = rng.array(&shape, 1.0);
        let want = evaluate_directly(&PhaseOnly::default(), &[&x]).remove(0);
        for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
            for (b, outs) in run_all(path, form, &x) {
                let err = relative_to_scale(&outs[0], &want);
                assert!(
                    err < TOL,
                    "{} {shape:?} {b}: error {err:e} of the output's scale",
                    path.display()
                );
            }
        }
    }
}

/// PhaseOnly over the last two axes of a rank-2 and a rank-5 input: the standard form flattens the
/// leading axes into planes, and must find H and W at ranks other than the model's 4.
#[test]
fn phase_only_of_rank_2_and_rank_5_inputs_in_every_runtime_and_form() {
    use phasor_graph::{DType, Dim, Graph};
    let mut rng = Rng::new(13);
    for shape in [vec![37usize, 53], vec![2, 1, 3, 16, 24]] {
        let x = rng.array(&shape, 1.0);
        let want = evaluate_directly(&PhaseOnly::default(), &[&x]).remove(0);
        for form in [OpForm::Custom, OpForm::Standard] {
            let mut g = Graph::new("phase_only_rank");
            let dims: Vec<Dim> = (0..shape.len())
                .map(|i| Dim::sym(&format!("D{i}")))
                .collect();
            let xv = g.input("x", DType::F32, &dims).unwrap();
            let y = phasor_ops_onnx::phase_only(
                &mut g,
                xv,
                phasor_ops::phase_only::DEFAULT_EPSILON,
                form,
            )
            .unwrap();
            g.output(y, "y").unwrap();
            let path = save_temp(&g, &format!("po_rank{}_{}", shape.len(), form.name()));
            for (b, out) in run_all(&path, form, &x) {
                assert_eq!(out[0].shape(), x.shape(), "{b} {}", form.name());
                let e = relative_to_scale(&out[0], &want);
                assert!(
                    e < TOL,
                    "rank {} {} form, {b}: {e:e}",
                    shape.len(),
                    form.name()
                );
            }
        }
    }
}

#[test]
fn phase_only_epsilon_reaches_the_kernel_in_every_runtime_and_form() {
    // The kernel with the same epsilon is the reference here; tests/python/test_custom_ops.py
    // holds the kernel (through the plugin) to numpy at these epsilons. Tolerances as above.
    let x = Rng::new(5).array(&[2, 3, 37, 53], 1.0);
    for eps in [1f32, 10.0] {
        let want = evaluate_directly(&PhaseOnly { epsilon: eps }, &[&x]).remove(0);
        let default = evaluate_directly(&PhaseOnly::default(), &[&x]).remove(0);
        assert!(
            relative_to_scale(&default, &want) > 0.1,
            "epsilon {eps} changes little"
        );
        for form in [OpForm::Custom, OpForm::Standard] {
            let path = save_temp(
                &phase_only_with_epsilon(form, eps).unwrap(),
                &format!("po_eps_{}", form.name()),
            );
            for (b, out) in run_all(&path, form, &x) {
                let e = relative_to_scale(&out[0], &want);
                assert!(e < TOL, "epsilon {eps}, {} form, {b}: {e:e}", form.name());
            }
        }
    }
}

#[test]
fn wavelet_pair_custom_and_standard_agree_in_every_runtime() {
    let mut rng = Rng::new(12);
    for name in ["haar", "db2", "db3", "db4"] {
        let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
        let custom = save_temp(
            &wavelet_graph(name, 3, OpForm::Custom).unwrap(),
            &format!("wv_{name}_custom"),
        );
        let standard = save_temp(
            &wavelet_graph(name, 3, OpForm::Standard).unwrap(),
            &format!("wv_{name}_standard"),
        );
        for shape in SHAPES {
            let x = rng.array(&shape, 1.0);
            let mut want = evaluate_directly(&Dwt2 { wavelet: w.clone() }, &[&x]);
            let refs: Vec<&ArrayD<f32>> = want.iter().collect();
            let y = evaluate_directly(&Idwt2 { wavelet: w.clone() }, &refs).remove(0);
            want.push(y);
            let l = w.len();
            assert_eq!(
                want[0].shape(),
                &[shape[0], 3, (shape[2] + l - 1) / 2, (shape[3] + l - 1) / 2]
            );
            assert_eq!(want[4].shape()[2], 2 * ((shape[2] + l - 1) / 2) + 2 - l);
            for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
                for (b, outs) in run_all(path, form, &x) {
                    for (i, (got, exp)) in outs.iter().zip(&want).enumerate() {
                        let err = scaled_diff(got, exp);
                        assert!(
                            err < TOL,
                            "{name} {} {shape:?} {b} output {i}: error {err:e}",
                            path.display()
                        );
                    }
                }
            }
        }
    }
}

/// The contract's formula in float64 (`ref_layer_norm`), rounded to float32.
fn channel_layer_norm_reference(
    x: &ArrayD<f32>,
    scale: &ArrayD<f32>,
    bias: &ArrayD<f32>,
    eps: f64,
) -> ArrayD<f32> {
    let f64s = |p: &ArrayD<f32>| p.iter().map(|&v| f64::from(v)).collect::<Vec<f64>>();
    ref_layer_norm(&T4::of(x), &f64s(scale), &f64s(bias), eps).to_f32()
}

#[test]
fn channel_layer_norm_custom_and_standard_equal_the_formula_in_every_runtime() {
    // Tolerance TOL of max |y| (a few units here): sums over at most 192 channels in float32
    // round to about 1e-6 of it. Shapes: the model's 32 channels over several kernel blocks,
    // odd sizes, and 192 channels (the block shrinks to 160 positions).
    let mut rng = Rng::new(21);
    for eps in [phasor_ops::channel_layer_norm::DEFAULT_EPSILON, 1.0] {
        let custom = save_temp(
            &channel_layer_norm_graph(OpForm::Custom, eps).unwrap(),
            "cln_custom",
        );
        let standard = save_temp(
            &channel_layer_norm_graph(OpForm::Standard, eps).unwrap(),
            "cln_standard",
        );
        for shape in [[1usize, 32, 96, 312], [2, 3, 37, 53], [1, 192, 5, 7]] {
            let c = shape[1];
            // per-channel offsets and a spread of 0.3: a wrong mean or a dropped epsilon shows
            let offsets = rng.array(&[1, c, 1, 1], 2.0);
            let x = rng.array(&shape, 0.3) + &offsets;
            let scale = rng.array(&[c], 1.5);
            let bias = rng.array(&[c], 1.0);
            let want = channel_layer_norm_reference(&x, &scale, &bias, eps as f64);
            let other_eps = channel_layer_norm_reference(&x, &scale, &bias, 1.0 - eps as f64);
            assert!(
                relative_to_scale(&other_eps, &want) > 0.05,
                "epsilon matters"
            );
            let inputs = [x, scale, bias];
            for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
                for (b, outs) in run_all_on(path, form, &inputs) {
                    assert_eq!(outs[0].shape(), &shape);
                    let err = relative_to_scale(&outs[0], &want);
                    assert!(
                        err < TOL,
                        "{} {shape:?} eps {eps} {b}: error {err:e} of the output's scale",
                        form.name()
                    );
                }
            }
        }
    }
}

#[test]
fn channel_layer_norm_parameters_of_another_length_are_refused_by_both_runtimes() {
    let path = save_temp(
        &channel_layer_norm_graph(OpForm::Custom, 1e-5).unwrap(),
        "cln_bad",
    );
    let z = |s: &[usize]| ArrayD::<f32>::zeros(s.to_vec());
    for b in [Backend::Tract, Backend::Ort] {
        let e = run_err(&path, b, &[z(&[1, 4, 2, 2]), z(&[3]), z(&[4])]);
        assert!(
            e.contains("ai.phasornet.ChannelLayerNorm: input Scale has shape [3]; [4] (X's channels) is required"),
            "{b}: {e}"
        );
    }
}

#[test]
fn soft_argmin_custom_and_standard_agree_in_every_runtime() {
    // Volumes scaled by 8: peaked enough that a hypothesis off by one, a wrong step or a
    // missing maximum moves Y by far more than the tolerance, which is TOL of the disparity
    // range step * (D - 1) (float32 sums of up to 192 exponentials round to a few 1e-7 of it).
    // With a window (d_init's 8 at 192 hypotheses, and 3 at 48 four apart) the volume's many
    // near-maximal hypotheses far from the largest make the window move Y by far more too.
    let mut rng = Rng::new(31);
    for (d, step, window) in [
        (192usize, 1.0f32, 0u32),
        (48, 4.0, 0),
        (192, 1.0, 8),
        (48, 4.0, 3),
    ] {
        let graph = |form| soft_argmin_graph(form, d, step, window).unwrap();
        let custom = save_temp(&graph(OpForm::Custom), "sa_custom");
        let standard = save_temp(&graph(OpForm::Standard), "sa_standard");
        for shape in [[1usize, d, 24, 78], [2, d, 5, 7]] {
            let x = rng.array(&shape, 8.0);
            let op = SoftArgmin::new(step, window).unwrap();
            let want = evaluate_directly(&op, &[&x]).remove(0);
            let range = f64::from(step) * (d - 1) as f64;
            for wrong in [
                SoftArgmin::new(step * 0.9, window).unwrap(),
                SoftArgmin::new(step, if window == 0 { 4 } else { window + 1 }).unwrap(),
            ] {
                let wrong = evaluate_directly(&wrong, &[&x]).remove(0);
                assert!(max_abs_diff(&wrong, &want) > 100.0 * TOL * range, "{op:?}");
            }
            for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
                for (b, outs) in run_all(path, form, &x) {
                    assert_eq!(outs[0].shape(), &[shape[0], 1, shape[2], shape[3]]);
                    let err = max_abs_diff(&outs[0], &want) / range;
                    assert!(
                        err < TOL,
                        "{} D {d} {shape:?} {b}: error {err:e} of the range",
                        form.name()
                    );
                }
            }
        }
    }
}

#[test]
fn soft_argmin_of_rank_2_3_and_5_volumes_runs_in_both_forms() {
    // the contract allows [N, D, ...] of any rank >= 2, and the standard form's sums are a 2-D
    // Conv, so other ranks run as [N, D, 1, S]. The tolerance is the test above's
    use phasor_graph::{DType, Dim, Graph};
    let mut rng = Rng::new(37);
    for (shape, window) in [
        (vec![3usize, 12], 0u32),
        (vec![3, 12], 2),
        (vec![2, 12, 7], 0),
        (vec![1, 12, 2, 3, 5], 2),
    ] {
        let mut dims: Vec<Dim> = (0..shape.len())
            .map(|i| Dim::sym(&format!("S{i}")))
            .collect();
        dims[1] = 12.into();
        let x = rng.array(&shape, 8.0);
        let op = SoftArgmin::new(2.0, window).unwrap();
        let want = evaluate_directly(&op, &[&x]).remove(0);
        let mut y_shape = shape.clone();
        y_shape[1] = 1;
        for form in [OpForm::Custom, OpForm::Standard] {
            let mut g = Graph::new("soft_argmin_ranks");
            let xv = g.input("x", DType::F32, &dims).unwrap();
            let y = phasor_ops_onnx::soft_argmin(&mut g, xv, 2.0, window, form).unwrap();
            g.output(y, "y").unwrap();
            let name = format!("sa_rank{}_w{window}_{}", shape.len(), form.name());
            let path = save_temp(&g, &name);
            for (b, outs) in run_all(&path, form, &x) {
                assert_eq!(outs[0].shape(), &y_shape[..], "{name} {b}");
                // the range step * (D - 1) = 22
                let err = max_abs_diff(&outs[0], &want) / 22.0;
                assert!(err < TOL, "{name} {b}: error {err:e} of the range");
            }
        }
    }
}

#[test]
fn upsample_volume_custom_and_standard_agree_in_every_runtime() {
    // O(1) values through an interleaving and a bilinear resize: float32 rounds to about 1e-7
    // of the scale, so TOL leaves room and a wrong border, tap or hypothesis does not fit in it
    let custom = save_temp(
        &upsample_volume_graph(OpForm::Custom, 24).unwrap(),
        "uv_custom",
    );
    let standard = save_temp(
        &upsample_volume_graph(OpForm::Standard, 24).unwrap(),
        "uv_standard",
    );
    let mut rng = Rng::new(41);
    for shape in [[1usize, 24, 48, 156], [2, 24, 5, 7], [1, 24, 1, 1]] {
        let x = rng.array(&shape, 1.0);
        let want = evaluate_directly(&UpsampleVolume, &[&x]).remove(0);
        for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
            for (b, outs) in run_all(path, form, &x) {
                let err = scaled_diff(&outs[0], &want);
                assert!(err < TOL, "{} {shape:?} {b}: error {err:e}", form.name());
            }
        }
    }
}

#[test]
fn upsample_volume_of_an_empty_input_is_refused_by_both_runtimes() {
    let path = save_temp(
        &upsample_volume_graph(OpForm::Custom, 24).unwrap(),
        "uv_bad",
    );
    let x = ArrayD::<f32>::zeros(vec![1, 24, 0, 3]);
    for b in [Backend::Tract, Backend::Ort] {
        let e = run_err(&path, b, std::slice::from_ref(&x));
        assert!(
            e.contains("ai.phasornet.UpsampleVolume: input X of shape [1, 24, 0, 3] is empty"),
            "{b}: {e}"
        );
    }
}

#[test]
fn dynamic_conv_custom_and_standard_agree_in_every_runtime() {
    // sums of 288 products of U(-1, 1) values (a few units): float32 rounds them to about 1e-6
    // of the scale in any order of summation; a tap, a border or another item's weight moves
    // outputs by a tenth of it
    let custom = save_temp(
        &dynamic_conv_graph(OpForm::Custom, 32, 24).unwrap(),
        "dc_custom",
    );
    let standard = save_temp(
        &dynamic_conv_graph(OpForm::Standard, 32, 24).unwrap(),
        "dc_standard",
    );
    let mut rng = Rng::new(43);
    for [n, h, w] in [[1usize, 48, 156], [2, 5, 7], [1, 1, 1], [3, 2, 300]] {
        let x = rng.array(&[n, 32, h, w], 1.0);
        let wt = rng.array(&[n, 24, 32, 3, 3], 1.0);
        let want = evaluate_directly(&DynamicConv3x3, &[&x, &wt]).remove(0);
        assert_eq!(want.shape(), &[n, 24, h, w]);
        let inputs = [x, wt];
        for (path, form) in [(&custom, OpForm::Custom), (&standard, OpForm::Standard)] {
            for (b, outs) in run_all_on(path, form, &inputs) {
                let err = scaled_diff(&outs[0], &want);
                assert!(err < TOL, "{} {n}x{h}x{w} {b}: error {err:e}", form.name());
            }
        }
    }
}

#[test]
fn dynamic_conv_with_a_weight_of_another_batch_is_refused_by_each_runtime() {
    let path = save_temp(
        &dynamic_conv_graph(OpForm::Custom, 32, 24).unwrap(),
        "dc_bad",
    );
    let inputs = [
        ArrayD::<f32>::zeros(vec![2, 32, 4, 4]),
        ArrayD::<f32>::zeros(vec![1, 24, 32, 3, 3]),
    ];
    // phasor-runtime's tract session checks the inputs' shared symbol N before running;
    // onnxruntime does not, and the kernel refuses the weight
    let e = run_err(&path, Backend::Tract, &inputs);
    assert!(
        e.contains("input `w`: dimension N is 1 here but 2 in an earlier input"),
        "{e}"
    );
    let e = run_err(&path, Backend::Ort, &inputs);
    assert!(
        e.contains(
            "ai.phasornet.DynamicConv3x3: input W has shape [1, 24, 32, 3, 3]; [2, Cout, 32, 3, 3]"
        ),
        "{e}"
    );
}

fn load_err(path: &std::path::Path, b: Backend) -> String {
    Session::load(path, b, &Options::default())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default()
}

fn run_err(path: &std::path::Path, b: Backend, inputs: &[ArrayD<f32>]) -> String {
    let mut s = Session::load(path, b, &Options::default()).unwrap();
    let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
    s.run(&views)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_else(|| "no error".into())
}

#[test]
fn an_unknown_wavelet_is_refused_by_both_runtimes() {
    let path = save_temp(&dwt_with_attr("sym9").unwrap(), "bad_wavelet");
    for b in [Backend::Tract, Backend::Ort] {
        let e = load_err(&path, b);
        assert!(
            e.contains("ai.phasornet.Dwt2: unknown wavelet `sym9`"),
            "{b}: {e}"
        );
    }
}

#[test]
fn attributes_of_another_type_are_refused_by_both_runtimes() {
    use phasor_graph::{attr_float, attr_int, attr_string};
    let cases = [
        (
            "PhaseOnly",
            attr_int("epsilon", 1000),
            "attribute `epsilon`: has type INT; FLOAT is expected",
        ),
        (
            "PhaseOnly",
            attr_string("epsilon", "1"),
            "attribute `epsilon`: has type STRING; FLOAT is expected",
        ),
        (
            "Dwt2",
            attr_int("wavelet", 3),
            "attribute `wavelet`: has type INT; STRING is expected",
        ),
        (
            "Dwt2",
            attr_float("mode", 0.0),
            "attribute `mode`: has type FLOAT; STRING is expected",
        ),
        (
            "Dwt2",
            attr_string("wavelet", "haar\0junk"),
            "attribute `wavelet` contains a NUL byte",
        ),
        (
            "SoftArgmin",
            attr_float("window", 8.0),
            "attribute `window`: has type FLOAT; INT is expected",
        ),
        (
            "SoftArgmin",
            attr_int("window", -3),
            "attribute `window` must be from 0 to 2^31 - 1, got -3",
        ),
    ];
    for (op, attr, message) in cases {
        let path = save_temp(&raw_op(op, vec![attr], Some(1)).unwrap(), "raw_attr");
        for b in [Backend::Tract, Backend::Ort] {
            let e = load_err(&path, b);
            assert!(
                e.contains(&format!("ai.phasornet.{op}: {message}")),
                "{b}: {e}"
            );
        }
    }
    // absent: the defaults
    let path = save_temp(
        &raw_op("PhaseOnly", vec![], Some(1)).unwrap(),
        "raw_default",
    );
    for b in [Backend::Tract, Backend::Ort] {
        assert_eq!(load_err(&path, b), "", "{b}");
    }
}

#[test]
fn models_that_import_another_domain_version_or_none_are_refused() {
    for (version, message) in [
        (
            Some(2),
            "the model imports ai.phasornet version 2; these kernels implement version 1 only",
        ),
        (Some(100), "the model imports ai.phasornet version 100"),
        (None, "the model does not import the ai.phasornet domain"),
    ] {
        let g = raw_op("PhaseOnly", vec![], Some(version.unwrap_or(1))).unwrap();
        let path = save_temp(&g, "raw_version");
        if version.is_none() {
            // the builder refuses a node of an unimported domain, so the import is cut afterwards
            use prost::Message;
            let mut model = g.to_model().unwrap();
            model
                .opset_import
                .retain(|o| o.domain.as_deref() != Some("ai.phasornet"));
            std::fs::write(&path, model.encode_to_vec()).unwrap();
        }
        for b in [Backend::Tract, Backend::Ort] {
            let e = load_err(&path, b);
            assert!(e.contains(message), "{b} {version:?}: {e}");
        }
    }
}

#[test]
fn mismatched_subbands_and_empty_inputs_are_errors_not_crashes() {
    let idwt = save_temp(&idwt_only_graph().unwrap(), "idwt_only");
    let po = save_temp(&phase_only_graph(OpForm::Custom).unwrap(), "po_err");
    let z = |s: &[usize]| ArrayD::<f32>::zeros(s.to_vec());
    for b in [Backend::Tract, Backend::Ort] {
        let e = run_err(
            &idwt,
            b,
            &[
                z(&[1, 2, 8, 8]),
                z(&[1, 2, 8, 8]),
                z(&[1, 2, 8, 9]),
                z(&[1, 2, 8, 8]),
            ],
        );
        assert!(
            e.contains("subband HL has shape [1, 2, 8, 9], LL has [1, 2, 8, 8]"),
            "{b}: {e}"
        );
        let e = run_err(&po, b, &[z(&[1, 1, 0, 8])]);
        assert!(
            e.contains("ai.phasornet.PhaseOnly") && e.contains("empty"),
            "{b}: {e}"
        );
    }
}

#[test]
fn a_standard_op_named_like_a_custom_op_is_not_hijacked() {
    // tract's register ignores domains: a PhaseOnly node outside ai.phasornet must be refused.
    let mut g = phasor_graph::Graph::new("wrong_domain");
    let x = nchw(&mut g, "x", 1).unwrap();
    let ctx = g.begin("PhaseOnly");
    let y = g
        .emit(
            &ctx,
            "",
            &[Some(x)],
            vec![],
            vec![(phasor_graph::DType::F32, g.shape(x).to_vec())],
        )
        .unwrap()[0];
    g.output(y, "y").unwrap();
    let path = save_temp(&g, "wrong_domain");
    let e = load_err(&path, Backend::Tract);
    assert!(
        e.contains("op `PhaseOnly` of domain `ai.onnx` is not supported"),
        "{e}"
    );
}

#[test]
fn sessions_load_concurrently() {
    // onnxruntime keeps custom domains in a process-wide map: sessions of different graphs made at
    // once, each given the ai.phasornet domain, must not collide ("domain is already exist")
    let paths = [
        save_temp(&phase_only_graph(OpForm::Custom).unwrap(), "po_concurrent"),
        save_temp(&conv_stack().unwrap(), "cs_concurrent"),
        save_temp(&channel_attention().unwrap(), "ca_concurrent"),
    ];
    for _round in 0..5 {
        let threads: Vec<_> = (0..12)
            .map(|i| {
                let p = paths[i % 3].to_path_buf();
                std::thread::spawn(move || {
                    Session::load(&p, Backend::Ort, &Options::default())
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap().unwrap();
        }
    }
}
