//! The PhasorNet graph: parameter count, output shapes, custom and standard op forms in tract and
//! onnxruntime, weights by name, and every weight-loading error.
//!
//! Tolerance: 1e-5 of the disparity's scale (max |d|, about 96 px with seeded weights, so about
//! 1e-3 px). The graph is float32 throughout; the two forms and two runtimes differ only in
//! summation order, which tests/python/test_twin.py bounds by 8x the float32 twin's own rounding
//! (measured here: 4.6e-5 px between the forms in onnxruntime, 5e-7 of the scale). These graphs
//! are `Config::default()`, the paper's full soft-argmin: continuous, so the bound holds at every
//! pixel. The windowed default's peak choice is certified apart (`phasor check`, docs/ops.md).

use std::collections::BTreeMap;

use ndarray::ArrayD;
use phasor_ops_onnx::OpForm;
use phasor_runtime::{Backend, Options, Session};
use phasor_tests::{relative_to_scale, save_temp, Rng};
use phasornet::{Config, ExportOptions, Weights};

const TOL: f64 = 1e-5;

fn build(form: OpForm, weights: &mut Weights) -> phasor_graph::Graph {
    phasornet::build(
        &ExportOptions {
            config: Config::default(),
            ops: form,
            size: None,
            probes: false,
            peak: false,
        },
        weights,
    )
    .unwrap()
}

fn pair(shape: &[usize], seed: u64) -> (ArrayD<f32>, ArrayD<f32>) {
    let mut rng = Rng::new(seed);
    let l = rng.array(shape, 127.5).mapv(|v| v + 127.5);
    // the right view: the left shifted by 3 columns
    let mut r = l.clone();
    let w = shape[3];
    for (i, v) in r.iter_mut().enumerate() {
        let col = i % w;
        *v = l.as_slice().unwrap()[i - col + (col + 3).min(w - 1)];
    }
    (l, r)
}

#[test]
fn the_default_model_has_5_3m_parameters() {
    let mut w = Weights::seeded(0);
    let g = build(OpForm::Custom, &mut w);
    let used = w.finish().unwrap();
    let n: usize = used.iter().map(|(_, t)| t.len()).sum();
    assert!(
        (5_035_000..=5_565_000).contains(&n),
        "{n} parameters, outside 5.3M +-5%"
    );
    // initializers are the parameters (BatchNorm folded: its four vectors become one bias)
    let bn_buffers = used
        .iter()
        .filter(|(k, _)| k.contains(".bn.") && !k.ends_with(".bn.bias"))
        .map(|(_, t)| t.len())
        .sum::<usize>();
    assert_eq!(g.num_parameters(), n - bn_buffers);
}

#[test]
fn custom_and_standard_forms_agree_in_tract_and_onnxruntime() {
    let custom = save_temp(
        &build(OpForm::Custom, &mut Weights::seeded(0)),
        "phasornet_custom",
    );
    let standard = save_temp(
        &build(OpForm::Standard, &mut Weights::seeded(0)),
        "phasornet_standard",
    );
    for (shape, seed) in [
        ([1usize, 3, 64, 128], 1u64),
        ([2, 3, 96, 160], 2),
        ([1, 3, 67, 131], 3),
    ] {
        let (l, r) = pair(&shape, seed);
        let mut results = Vec::new();
        for (path, standard_form) in [(&custom, false), (&standard, true)] {
            // OpenVINO runs the standard form only
            let backends: &[Backend] = if standard_form {
                &[Backend::Ort, Backend::Tract, Backend::OpenVino]
            } else {
                &[Backend::Ort, Backend::Tract]
            };
            for &b in backends {
                let mut s = Session::load(path, b, &Options::default())
                    .unwrap_or_else(|e| panic!("{b}: {e}"));
                let out = s
                    .run(&[l.view(), r.view()])
                    .unwrap_or_else(|e| panic!("{b} {shape:?}: {e}"));
                let names: Vec<&str> = out.iter().map(|(n, _)| n.as_str()).collect();
                assert_eq!(
                    names,
                    [
                        "disparity",
                        "disparity_init",
                        "disparity_half",
                        "disparity_quarter"
                    ]
                );
                let (n, h, w) = (shape[0], shape[2], shape[3]);
                for ((_, a), s) in out.iter().zip([1usize, 1, 2, 4]) {
                    assert_eq!(
                        a.shape(),
                        &[n, 1, h.div_ceil(s), w.div_ceil(s)],
                        "{b} {shape:?}"
                    );
                }
                results.push((
                    format!("{} {b}", path.file_stem().unwrap().to_string_lossy()),
                    out,
                ));
            }
        }
        let (ref_name, reference) = &results[0];
        for (name, out) in &results[1..] {
            for ((o, a), (_, b)) in out.iter().zip(reference) {
                let err = relative_to_scale(a, b);
                eprintln!("{shape:?} {o}: {name} vs {ref_name}: {err:e}");
                assert!(err < TOL, "{shape:?} {o}: {name} vs {ref_name}: {err:e}");
            }
        }
    }
    let e = Session::load(&custom, Backend::OpenVino, &Options::default())
        .err()
        .expect("OpenVINO cannot run custom ops")
        .to_string();
    assert!(
        e.contains("phasornet_custom") && e.contains("--ops standard"),
        "{e}"
    );
}

/// The shipped `lite` checkpoint with its probes (and `peak`, if asked), saved as `name`.
fn shipped_lite(peak: bool, name: &str) -> tempfile::TempPath {
    let shipped = &phasornet::shipped::CHECKPOINTS[1];
    let opts = ExportOptions {
        config: shipped.config().unwrap(),
        ops: OpForm::Custom,
        size: None,
        probes: true,
        peak,
    };
    let g = phasornet::build(&opts, &mut shipped.weights().unwrap()).unwrap();
    save_temp(&g, name)
}

#[test]
fn an_odd_sized_pair_gives_the_crop_of_its_edge_padded_run() {
    // The graph pads 35x69 to 64x96 at the bottom and right by repeating the last row and
    // column. The pair padded so outside must give the same maps, cropped to ceil(size/scale).
    // The trained lite checkpoint, not seeded weights: its output follows the input, so a pad on
    // the wrong side or a crop of the wrong size moves it.
    let path = shipped_lite(false, "phasornet_lite");
    let (h, w) = (35, 69);
    let (l, r) = pair(&[1, 3, h, w], 4);
    let edge_padded = |a: &ArrayD<f32>| {
        ArrayD::from_shape_fn(vec![1, 3, 64, 96], |i| {
            a[[0, i[1], i[2].min(h - 1), i[3].min(w - 1)]]
        })
    };
    let (lp, rp) = (edge_padded(&l), edge_padded(&r));
    let mut s = Session::load(&path, Backend::Ort, &Options::default()).unwrap();
    let odd = s.run(&[l.view(), r.view()]).unwrap();
    let padded = s.run(&[lp.view(), rp.view()]).unwrap();
    for (((name, a), (_, b)), scale) in odd.iter().zip(&padded).zip([1usize, 1, 2, 4]) {
        let (hs, ws) = (h.div_ceil(scale), w.div_ceil(scale));
        assert_eq!(a.shape(), &[1, 1, hs, ws], "{name}");
        let crop = b
            .slice(ndarray::s![.., .., ..hs, ..ws])
            .to_owned()
            .into_dyn();
        let err = relative_to_scale(a, &crop);
        assert!(
            err < TOL,
            "{name}: the odd run is {err:e} off the padded run's crop"
        );
    }
    // the probes follow, each of PROBES once, at the padded size over 1, 2, 4 or 8; inside the
    // graph both runs see the same padded pair
    let mut probes: Vec<&str> = odd[4..].iter().map(|(n, _)| n.as_str()).collect();
    let mut want: Vec<String> = phasornet::PROBES
        .iter()
        .map(|p| format!("probe.{p}"))
        .collect();
    probes.sort();
    want.sort();
    assert_eq!(probes, want);
    for ((name, a), (_, b)) in odd[4..].iter().zip(&padded[4..]) {
        let s = a.shape();
        assert!(
            (0..4).any(|l| s[2] == 64 >> l && s[3] == 96 >> l),
            "{name}: {s:?} is not 64x96 over 1, 2, 4 or 8"
        );
        let err = relative_to_scale(a, b);
        assert!(
            err < TOL,
            "{name}: {err:e} between the odd and the padded run"
        );
    }
    // The right view is the left one moved 3 px: a stereo model finds about 3 px where both
    // views see the same texture (away from the borders and the 3-column band on the right).
    let d = &odd[0].1;
    let mut inner: Vec<f32> = (4..h - 4)
        .flat_map(|i| (8..w - 8).map(move |j| (i, j)))
        .map(|(i, j)| d[[0, 0, i, j]])
        .collect();
    inner.sort_by(f32::total_cmp);
    let median = inner[inner.len() / 2];
    let within_1px =
        inner.iter().filter(|v| (*v - 3.0).abs() < 1.0).count() as f64 / inner.len() as f64;
    // measured (2026-12-15): median 3.02 px, 96.8% of 1431 pixels within 1 px. The bounds are
    // loose enough for another checkpoint that matches, and fail a flat or shifted map.
    assert!(
        (median - 3.0).abs() < 0.25 && within_1px > 0.9,
        "median {median} px, {within_1px:.3} within 1 px of the 3 px shift"
    );
}

#[test]
fn the_peak_is_the_finest_volumes_largest_softmax_weight() {
    // `--peak`'s output after the four disparities, against exp(max - logsumexp) of the finest
    // volume (the `c2f.cvr1` probe, at the padded size) in f64, cropped to the odd input.
    // Tolerance: ReduceLogSumExp in float32 rounds the exponent by about
    // (|max| + |lse|) * 2^-24 and sums D = 192 terms with about D * 2^-24 relative error: some
    // 2e-5 of the value for exponents up to 100; 1e-4 leaves 5x. A wrong axis, crop or sign
    // moves it by far more.
    let path = shipped_lite(true, "phasornet_peak");
    let shipped = &phasornet::shipped::CHECKPOINTS[1];
    let (h, w) = (35, 69);
    let (l, r) = pair(&[1, 3, h, w], 5);
    let mut s = Session::load(&path, Backend::Ort, &Options::default()).unwrap();
    let out = s.run(&[l.view(), r.view()]).unwrap();
    assert_eq!(out[4].0, "peak");
    assert!(out[5..].iter().all(|(n, _)| n.starts_with("probe.")));
    let peak = &out[4].1;
    assert_eq!(peak.shape(), &[1, 1, h, w]);
    let volume = &out.iter().find(|(n, _)| n == "probe.c2f.cvr1").unwrap().1;
    let d = volume.shape()[1];
    assert_eq!(d, shipped.config().unwrap().max_disp);
    let mut worst = 0f64;
    for y in 0..h {
        for x in 0..w {
            let v: Vec<f64> = (0..d).map(|k| volume[[0, k, y, x]] as f64).collect();
            let m = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let want = 1.0 / v.iter().map(|x| (x - m).exp()).sum::<f64>();
            let got = peak[[0, 0, y, x]] as f64;
            worst = worst.max((got - want).abs() / want);
        }
    }
    assert!(
        worst < 1e-4,
        "peak off exp(max - logsumexp) by {worst:e} of its value"
    );
    let values: Vec<f32> = peak.iter().copied().collect();
    let spread =
        values.iter().cloned().fold(0f32, f32::max) - values.iter().cloned().fold(1f32, f32::min);
    assert!(
        spread > 0.05,
        "a peak that does not vary ({spread}) says nothing"
    );
}

fn write_safetensors(
    path: &std::path::Path,
    tensors: &BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)>,
) {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, (d, s, b))| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    std::fs::write(path, safetensors::tensor::serialize(views, None).unwrap()).unwrap();
}

fn saved_weights(seed: u64) -> BTreeMap<String, (safetensors::Dtype, Vec<usize>, Vec<u8>)> {
    let mut w = Weights::seeded(seed);
    build(OpForm::Custom, &mut w);
    w.finish()
        .unwrap()
        .into_iter()
        .map(|(n, t)| {
            let bytes = t
                .as_f32()
                .unwrap()
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            (n, (safetensors::Dtype::F32, t.shape.clone(), bytes))
        })
        .collect()
}

#[test]
fn weights_round_trip_by_name() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    let path = dir.join("w.safetensors");
    let mut w = Weights::seeded(7);
    let g1 = build(OpForm::Custom, &mut w);
    phasornet::weights::save_safetensors(&path, &w.finish().unwrap(), None).unwrap();
    let mut loaded = Weights::from_file(&path).unwrap();
    let g2 = build(OpForm::Custom, &mut loaded);
    loaded.finish().unwrap();
    assert_eq!(
        g1.to_model().unwrap(),
        g2.to_model().unwrap(),
        "the same weights must give the same model"
    );
    let other = build(OpForm::Custom, &mut Weights::seeded(8));
    assert_ne!(
        g1.to_model().unwrap(),
        other.to_model().unwrap(),
        "another seed must give other weights"
    );
    // and the same outputs
    let (l, r) = pair(&[1, 3, 64, 96], 4);
    let p1 = save_temp(&g1, "rt1");
    let p2 = save_temp(&g2, "rt2");
    let a = Session::load(&p1, Backend::Ort, &Options::default())
        .unwrap()
        .run(&[l.view(), r.view()])
        .unwrap();
    let b = Session::load(&p2, Backend::Ort, &Options::default())
        .unwrap()
        .run(&[l.view(), r.view()])
        .unwrap();
    assert_eq!(a[0].1, b[0].1);
}

#[test]
fn half_precision_weights_convert() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    let f32s = saved_weights(3);
    for (dtype, conv) in [
        (
            safetensors::Dtype::F16,
            (|v: f32| half::f16::from_f32(v).to_le_bytes()) as fn(f32) -> [u8; 2],
        ),
        (safetensors::Dtype::BF16, |v: f32| {
            half::bf16::from_f32(v).to_le_bytes()
        }),
    ] {
        let converted: BTreeMap<_, _> = f32s
            .iter()
            .map(|(n, (_, s, b))| {
                let bytes = b
                    .chunks_exact(4)
                    .flat_map(|c| conv(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                    .collect();
                (n.clone(), (dtype, s.clone(), bytes))
            })
            .collect();
        let path = dir.join(format!("{dtype:?}.safetensors"));
        write_safetensors(&path, &converted);
        let mut w = Weights::from_file(&path).unwrap();
        build(OpForm::Custom, &mut w);
        let got = w.finish().unwrap();
        let name = "feature.stem.weight";
        let want = &f32s[name];
        let want: Vec<f32> = want
            .2
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let have = got
            .iter()
            .find(|(n, _)| n == name)
            .unwrap()
            .1
            .as_f32()
            .unwrap()
            .to_vec();
        // f16 keeps 11 significant bits, bf16 8: relative error 2^-11 and 2^-8
        let rel = if dtype == safetensors::Dtype::F16 {
            1.0 / 2048.0
        } else {
            1.0 / 256.0
        };
        for (a, b) in have.iter().zip(&want) {
            assert!(
                (a - b).abs() <= b.abs() * rel + 1e-7,
                "{dtype:?}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn every_weight_problem_is_listed() {
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path();
    let mut t = saved_weights(0);
    t.remove("feature.stem.bias");
    let (d, s, _) = t["c2f.cvr4.0.bias"].clone();
    t.insert(
        "c2f.cvr4.0.bias".into(),
        (d, vec![s[0] + 1], vec![0; (s[0] + 1) * 4]),
    );
    let (_, s, _) = t["refine.output.weight"].clone();
    t.insert(
        "refine.output.weight".into(),
        (
            safetensors::Dtype::I32,
            s.clone(),
            vec![0; s.iter().product::<usize>() * 4],
        ),
    );
    t.insert(
        "head.extra.weight".into(),
        (safetensors::Dtype::F32, vec![2], vec![0; 8]),
    );
    t.insert(
        "refine.decoder.0.cdga.odconv.bn.num_batches_tracked".into(),
        (safetensors::Dtype::I64, vec![], vec![0; 8]),
    );
    let path = dir.join("bad.safetensors");
    write_safetensors(&path, &t);
    let mut w = Weights::from_file(&path).unwrap();
    build(OpForm::Custom, &mut w);
    let err = w.finish().unwrap_err().to_string();
    assert!(
        err.contains(&format!("weights {} do not fit this model", path.display())),
        "{err}"
    );
    assert!(
        err.contains("missing (1):\n    feature.stem.bias [32]"),
        "{err}"
    );
    assert!(
        err.contains("c2f.cvr4.0.bias: expected [88], file has [89]"),
        "{err}"
    );
    assert!(err.contains("refine.output.weight: I32"), "{err}");
    assert!(
        err.contains("unexpected (1):\n    head.extra.weight"),
        "{err}"
    );
    assert!(!err.contains("num_batches_tracked"), "{err}");

    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file").unwrap();
    let e = Weights::from_file(&junk).err().unwrap().to_string();
    assert!(
        e.starts_with(&format!(
            "cannot read weights {}: not a safetensors file",
            junk.display()
        )),
        "{e}"
    );
}
