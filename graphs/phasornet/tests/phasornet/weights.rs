//! Checkpoints as PyTorch users have them: a DataParallel prefix, float64 tensors, pickles, and
//! layouts that do not fit, whose error names the likely cause before the lists.

use std::collections::BTreeMap;
use std::path::Path;

use phasornet::{build, Config, Error, ExportOptions, Weights};

fn options() -> ExportOptions {
    ExportOptions {
        config: Config::default(),
        ops: phasor_ops_onnx::OpForm::Custom,
        size: None,
        probes: false,
        peak: false,
    }
}

/// Parameters by name: shape and float32 values.
type Params = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// What loading gives: the parameters used or the error, and the notes.
type Loaded = (
    Result<Vec<(String, phasor_graph::Tensor)>, Error>,
    Vec<String>,
);

/// The seeded parameters by name: shape and float32 values (built once, copied per use).
fn seeded() -> Params {
    static SEEDED: std::sync::OnceLock<Params> = std::sync::OnceLock::new();
    SEEDED
        .get_or_init(|| {
            let mut w = Weights::seeded(3);
            build(&options(), &mut w).unwrap();
            w.finish()
                .unwrap()
                .into_iter()
                .map(|(n, t)| (n, (t.shape.clone(), t.as_f32().unwrap().to_vec())))
                .collect()
        })
        .clone()
}

fn write(path: &Path, tensors: &Params, f64s: bool) {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(n, (s, v))| {
            let b = if f64s {
                v.iter().flat_map(|x| (*x as f64).to_le_bytes()).collect()
            } else {
                v.iter().flat_map(|x| x.to_le_bytes()).collect()
            };
            (n.clone(), b, s.clone())
        })
        .collect();
    let dtype = if f64s {
        safetensors::Dtype::F64
    } else {
        safetensors::Dtype::F32
    };
    let views: Vec<_> = bytes
        .iter()
        .map(|(n, b, s)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(dtype, s.clone(), b).unwrap(),
            )
        })
        .collect();
    std::fs::write(path, safetensors::tensor::serialize(views, None).unwrap()).unwrap();
}

/// Loads `path` into the network: the parameters used, or the error.
fn load(path: &Path) -> Loaded {
    let mut w = Weights::from_file(path).unwrap();
    build(&options(), &mut w).unwrap();
    let notes = w.notes().to_vec();
    (w.finish(), notes)
}

/// Writes `tensors` as float32 safetensors in a scratch folder and loads them into the network.
fn load_tensors(tensors: &Params) -> Loaded {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    write(&path, tensors, false);
    load(&path)
}

fn renamed(f: impl Fn(&str) -> Option<String>) -> Params {
    seeded()
        .into_iter()
        .filter_map(|(n, v)| f(&n).map(|m| (m, v)))
        .collect()
}

#[test]
fn a_data_parallel_prefix_is_stripped_and_said() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ddp.safetensors");
    write(&path, &renamed(|n| Some(format!("module.{n}"))), false);
    let (used, notes) = load(&path);
    let used = used.unwrap();
    let want = seeded();
    assert_eq!(used.len(), want.len());
    for (n, t) in used {
        assert_eq!(t.as_f32().unwrap(), want[&n].1.as_slice(), "{n}");
    }
    assert_eq!(notes.len(), 1);
    assert!(
        notes[0].contains("`module.`") && notes[0].contains("stripped"),
        "{notes:?}"
    );
}

#[test]
fn float64_tensors_are_cast_and_said() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f64.safetensors");
    let want = seeded();
    write(&path, &want, true);
    let (used, notes) = load(&path);
    // float32 -> float64 -> float32 is exact
    for (n, t) in used.unwrap() {
        assert_eq!(t.as_f32().unwrap(), want[&n].1.as_slice(), "{n}");
    }
    assert_eq!(
        notes,
        [format!("cast {} float64 tensors to float32", want.len())]
    );
}

fn mismatch(tensors: &Params) -> String {
    let e = load_tensors(tensors).0.unwrap_err();
    let short = e.to_string();
    let full = format!("{e:#}");
    assert!(
        short.lines().count() < 80,
        "the short form lists at most 10 names per list"
    );
    // the full form lists every name: each file name that is not the model's appears in it
    let model = seeded();
    let listed: std::collections::BTreeSet<&str> = full.lines().map(str::trim).collect();
    for name in tensors.keys().filter(|n| !model.contains_key(*n)) {
        assert!(
            listed.contains(name.as_str()),
            "{name} is not listed in full"
        );
    }
    short
}

fn cause(err: &str) -> &str {
    let after = err
        .split("likely cause:\n")
        .nth(1)
        .unwrap_or_else(|| panic!("no cause in:\n{err}"));
    after.lines().next().unwrap().trim()
}

#[test]
fn a_foreign_prefix_is_named() {
    let e = mismatch(&renamed(|n| Some(format!("model.{n}"))));
    assert!(
        cause(&e).starts_with("the file's names carry the prefix `model.`"),
        "{e}"
    );
    assert!(cause(&e).contains("385 of 385"), "{e}");
    assert!(
        e.contains("model.c2f.cvr1.0.bias -> c2f.cvr1.0.bias"),
        "{e}"
    );
    assert!(e.contains("--list-mismatches"), "{e}");
    assert!(
        e.contains("    ... and 375 more"),
        "10 of the 385 names are shown: {e}"
    );
}

/// How many of the model's names start with `prefix`.
fn count(prefix: &str) -> usize {
    seeded().keys().filter(|n| n.starts_with(prefix)).count()
}

#[test]
fn a_renamed_block_is_named() {
    let e = mismatch(&renamed(|n| {
        Some(n.replace("refine.encoder.", "refine.enc."))
    }));
    assert!(
        cause(&e).starts_with("a renamed block: `enc` in the file is `encoder` in the model"),
        "{e}"
    );
    let n = count("refine.encoder.");
    assert!(
        cause(&e).ends_with(&format!("({n} of {n} unexpected names)")),
        "{e}"
    );
}

#[test]
fn two_renamed_blocks_are_each_named() {
    // Each file name is matched to the model name it differs from in one component only: a
    // name of the other renamed block, which sorts first, differs in several.
    let e = mismatch(&renamed(|n| {
        Some(
            n.replace("feature.down.", "feature.downsample.")
                .replace("c2f.cvr4.", "c2f.cvr_quarter."),
        )
    }));
    let (down, cvr4) = (count("feature.down."), count("c2f.cvr4."));
    let total = down + cvr4;
    for want in [
        format!("a renamed block: `downsample` in the file is `down` in the model ({down} of {total} unexpected names)"),
        format!("a renamed block: `cvr_quarter` in the file is `cvr4` in the model ({cvr4} of {total} unexpected names)"),
    ] {
        assert!(e.contains(&want), "no `{want}` in:\n{e}");
    }
}

#[test]
fn a_nesting_difference_is_named() {
    let e = mismatch(&renamed(|n| Some(n.replace("feature.", "feature.body."))));
    assert!(
        cause(&e).starts_with("a nesting difference: `body` is a level the model does not have"),
        "{e}"
    );
    let n = count("feature.");
    assert!(
        cause(&e).ends_with(&format!("({n} of {n} unexpected names)")),
        "{e}"
    );
    // a level dropped in the middle of the names
    let e = mismatch(&renamed(|n| Some(n.replace("refine.encoder.", "refine."))));
    let n = count("refine.encoder.");
    assert_eq!(
        cause(&e),
        format!("a nesting difference: the model has a level `encoder` the file lacks ({n} of {n} unexpected names)"),
        "{e}"
    );
    let e = mismatch(&renamed(|n| Some(n.replace("c2f.cvr4.", "cvr4."))));
    assert!(
        cause(&e).contains("the model has a level `c2f`")
            || cause(&e).contains("lack the prefix `c2f.`"),
        "{e}"
    );
}

#[test]
fn a_submodule_state_dict_is_named() {
    let e = mismatch(&renamed(|n| n.strip_prefix("refine.").map(String::from)));
    assert!(
        cause(&e).starts_with("the file's names lack the prefix `refine.`"),
        "{e}"
    );
    let n = count("refine.");
    assert!(
        cause(&e).ends_with(&format!("{n} of {n} unexpected names fit with it)")),
        "{e}"
    );
    assert!(
        !e.contains("refine.stream1.`"),
        "the shortest prefix explains `input.weight`: {e}"
    );
}

#[test]
fn pytorch_pickles_are_refused_with_the_conversion() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("zip.pt", b"PK\x03\x04archive/data.pkl".to_vec()),
        ("legacy.bin", vec![0x80, 0x02, b'c', b'o', b's']),
        ("odd.pth", b"anything".to_vec()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let e = Weights::from_file(&path).err().unwrap().to_string();
        assert!(e.contains("a PyTorch pickle"), "{name}: {e}");
        assert!(
            e.contains("safetensors.torch.save_file(model.state_dict(), path)"),
            "{e}"
        );
    }
}

#[test]
fn a_short_report_lists_each_non_empty_list_whole_and_ignores_pytorch_buffers() {
    let mut t = seeded();
    let names: Vec<String> = t.keys().cloned().collect();
    // exactly SHOWN (10) missing: listed whole, with no pointer to the full listing
    for n in &names[..10] {
        t.remove(n);
    }
    for n in &names[20..22] {
        let (s, v) = t.get_mut(n).unwrap();
        s.push(1);
        let _ = v;
    }
    t.insert(
        "feature.stem.bn.num_batches_tracked".into(),
        (vec![], vec![7.0]),
    );
    let e = load_tensors(&t).0.unwrap_err().to_string();
    assert!(e.contains("  missing (10):"), "{e}");
    for n in &names[..10] {
        assert!(e.contains(&format!("    {n} ")), "{n}: {e}");
    }
    assert!(e.contains("  wrong shape (2):"), "{e}");
    assert!(e.contains(&format!("    {}: expected ", names[20])), "{e}");
    for absent in [
        "... and",
        "--list-mismatches",
        "unsupported dtype",
        "unexpected",
        "num_batches_tracked",
    ] {
        assert!(!e.contains(absent), "`{absent}` in:\n{e}");
    }
}

#[test]
fn a_broken_safetensors_file_is_not_taken_for_a_pickle() {
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in [
        ("cut.safetensors", b"\x10\0\0\0\0\0\0\0{\"a\":".to_vec()),
        // 0x80 then a byte that is no pickle protocol (2 to 5)
        ("noise.bin", vec![0x80, 0x09, 1, 2, 3]),
        ("empty.safetensors", Vec::new()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let e = Weights::from_file(&path).err().unwrap().to_string();
        assert!(!e.contains("pickle"), "{name}: {e}");
        assert!(e.contains(name), "{name}: {e}");
    }
}

#[test]
fn one_wrong_shape_alone_is_an_error_and_a_partial_module_prefix_is_kept() {
    let mut t = seeded();
    let name = t.keys().nth(5).unwrap().clone();
    t.get_mut(&name).unwrap().0.push(1);
    let e = load_tensors(&t).0.unwrap_err().to_string();
    assert!(
        e.contains("  wrong shape (1):") && !e.contains("missing ("),
        "{e}"
    );

    // `module.` on some names only is not a DataParallel file: nothing is stripped
    let mut t = seeded();
    let (s, v) = t.remove(&name).unwrap();
    t.insert(format!("module.{name}"), (s, v));
    let (used, notes) = load_tensors(&t);
    let e = used.unwrap_err().to_string();
    assert!(notes.is_empty(), "{notes:?}");
    assert!(
        e.contains("  missing (1):") && e.contains(&format!("module.{name}")),
        "{e}"
    );
}

#[test]
fn seeded_weights_take_pytorchs_default_bound_from_each_layers_shape() {
    // nn.Conv2d and nn.ConvTranspose2d draw weight and bias from U(+-1/sqrt(fan_in)), with
    // fan_in = shape[1] * kh * kw of the weight. ODConv's bank [K, Cout, Cin, 3, 3] takes Cin * 9.
    let all = seeded();
    let mut filled = 0;
    for (name, (shape, values)) in &all {
        let Some(stem) = name.strip_suffix(".weight") else {
            continue;
        };
        let fan_in: usize = match shape.len() {
            4 => shape[1..].iter().product(),
            5 => shape[2..].iter().product(),
            _ => continue,
        };
        let bound = 1.0 / (fan_in as f32).sqrt();
        let mut tensors = vec![(name.clone(), values)];
        if let Some((_, bias)) = all.get(&format!("{stem}.bias")) {
            tensors.push((format!("{stem}.bias"), bias));
        }
        for (n, v) in tensors {
            let top = v.iter().fold(0f32, |m, x| m.max(x.abs()));
            assert!(top <= bound, "{n}: {top} above 1/sqrt({fan_in})");
            // n draws all under 0.8 of the bound: probability 0.8^n, below 1e-9 from n = 93
            if v.len() >= 93 {
                assert!(top >= 0.8 * bound, "{n}: {top} far under 1/sqrt({fan_in})");
                filled += 1;
            }
        }
    }
    assert!(filled > 100, "only {filled} tensors checked");
}

#[test]
fn non_finite_weights_are_refused_and_huge_ones_warned_of_naming_each_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    let mut p = seeded();
    p.get_mut("feature.stem.weight").unwrap().1[5] = f32::NAN;
    let v = &mut p.get_mut("refine.output.weight").unwrap().1;
    v[0] = f32::INFINITY;
    v[2] = -f32::INFINITY;
    write(&path, &p, false);
    let e = Weights::from_file(&path)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.starts_with(&format!(
            "cannot read weights {}: 2 tensors hold NaN or infinite values",
            path.display()
        )),
        "{e}"
    );
    assert!(
        e.contains(
            "`feature.stem.weight`: 1 of 864 values NaN or infinite (the first at index 5: NaN)"
        ),
        "{e}"
    );
    assert!(
        e.contains(
            "`refine.output.weight`: 2 of 48 values NaN or infinite (the first at index 0: inf)"
        ),
        "{e}"
    );
    // finite but beyond 1e15: loaded, with a warning naming the tensor; the bound itself is quiet
    let mut p = seeded();
    p.get_mut("c2f.cvr1.0.bias").unwrap().1[1] = 3.0e38;
    p.get_mut("feature.stem.bias").unwrap().1[0] = 1e15;
    write(&path, &p, false);
    let w = Weights::from_file(&path).unwrap();
    assert_eq!(w.notes().len(), 1, "{:?}", w.notes());
    assert!(
        w.notes()[0].starts_with(
            "warning: `c2f.cvr1.0.bias`: 1 of 32 values beyond ±1e15 (the first at index 1: "
        ),
        "{:?}",
        w.notes()
    );
}

/// Each message of an error's source chain, outermost first, as anyhow's `{:#}` joins them.
fn chain(e: &dyn std::error::Error) -> Vec<String> {
    std::iter::successors(Some(e), |e| e.source())
        .map(ToString::to_string)
        .collect()
}

#[test]
fn a_builder_error_reads_as_the_builder_wrote_it_once() {
    let refused = phasor_graph::GraphError {
        node: "c2f/cvr1/0/Conv".into(),
        op: "Conv".into(),
        message: "weight has 3 input channels, the input 4".into(),
    };
    let e = Error::from(refused.clone());
    // the network adds nothing to the builder's message, and a chain report shows it once
    assert_eq!(chain(&e), [refused.to_string()]);
}

#[test]
fn a_weights_error_is_the_whole_message_with_no_source() {
    let mut tensors = seeded();
    tensors
        .remove("c2f.cvr1.0.bias")
        .expect("the default has c2f.cvr1.0.bias");
    let e = load_tensors(&tensors).0.unwrap_err();
    assert!(matches!(e, Error::WeightsMismatch(_)), "{e:?}");
    let report = chain(&e);
    assert_eq!(report.len(), 1, "{report:?}");
    assert!(report[0].contains("missing") && report[0].contains("c2f.cvr1.0.bias"));
}
