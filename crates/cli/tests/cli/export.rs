//! `phasor-export` as a user runs it: the files it writes, its metadata, and its errors.

use std::path::Path;
use std::process::{Command, Output};

use prost::Message;

fn export(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasor-export"))
        .args(args)
        .output()
        .unwrap()
}

/// A folder for one test's files, removed when the test ends.
fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("phasor-export-tests-")
        .tempdir()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn load(p: &Path) -> phasor_onnx_proto::ModelProto {
    phasor_onnx_proto::ModelProto::decode(std::fs::read(p).unwrap().as_slice()).unwrap()
}

fn dims(v: &phasor_onnx_proto::ValueInfoProto) -> Vec<String> {
    use phasor_onnx_proto::{tensor_shape_proto::dimension::Value as D, type_proto::Value as T};
    let Some(T::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.clone()) else {
        panic!("not a tensor")
    };
    t.shape
        .unwrap()
        .dim
        .iter()
        .map(|d| match &d.value {
            Some(D::DimValue(v)) => v.to_string(),
            Some(D::DimParam(p)) => p.clone(),
            None => "?".into(),
        })
        .collect()
}

#[test]
fn the_default_export_is_symbolic_and_carries_its_metadata() {
    let tmp = scratch();
    let out = tmp.path().join("default.onnx");
    let o = export(&[out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = load(&out);
    let g = m.graph.as_ref().unwrap();
    let inputs: Vec<_> = g
        .input
        .iter()
        .map(|v| (v.name.clone().unwrap(), dims(v)))
        .collect();
    assert_eq!(
        inputs[0],
        (
            "left".to_string(),
            vec!["N".into(), "3".into(), "H".into(), "W".into()]
        )
    );
    assert_eq!(inputs[1].0, "right");
    let outputs: Vec<_> = g.output.iter().map(|v| v.name.clone().unwrap()).collect();
    assert_eq!(
        outputs,
        [
            "disparity",
            "disparity_init",
            "disparity_half",
            "disparity_quarter"
        ]
    );
    assert_eq!(dims(&g.output[0]), ["N", "1", "H", "W"]);
    assert_eq!(m.producer_name.as_deref(), Some("phasor-export"));
    assert_eq!(m.metadata("phasornet.ops"), Some("custom"));
    assert_eq!(
        m.metadata("ai.phasornet.plugin"),
        Some("libphasornet_ops.so")
    );
    assert_eq!(m.metadata("ai.phasornet.version"), Some("1"));
    let weights = m.metadata("phasornet.weights").unwrap();
    assert!(
        weights.starts_with("shipped:phasornet-real-v6 (trained by phasor-train"),
        "{weights}"
    );
    // the per-pixel FLOPs that `phasor bench` reads, at 384x1248, equal the --summary total
    let per_pixel: f64 = m
        .metadata("phasornet.flops_per_pixel")
        .unwrap()
        .parse()
        .unwrap();
    let summary = export(&[
        tmp.path().join("summary.onnx").to_str().unwrap(),
        "--summary",
    ]);
    let text = String::from_utf8_lossy(&summary.stdout);
    let total: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("| total |"))
        .and_then(|r| r.split('|').nth(1))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("no total row in\n{text}"));
    let gflops = per_pixel * 384.0 * 1248.0 / 1e9;
    // the summary prints two decimals
    assert!((gflops - total).abs() < 0.006, "{gflops} vs {total}");
    assert!(m
        .metadata("phasornet.config")
        .unwrap()
        .contains("\"max_disp\":192"));
    assert_eq!(m.opset_version(""), Some(20));
    assert_eq!(m.opset_version("ai.phasornet"), Some(1));
    // the same seed gives the same bytes
    let again = tmp.path().join("default2.onnx");
    assert!(export(&[again.to_str().unwrap()]).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn standard_fixed_size_and_options() {
    let tmp = scratch();
    let out = tmp.path().join("fixed.onnx");
    let o = export(&[
        out.to_str().unwrap(),
        "--ops",
        "standard",
        "--height",
        "96",
        "--width",
        "160",
        "--max-disp",
        "96",
        "--opset",
        "21",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = load(&out);
    let g = m.graph.as_ref().unwrap();
    assert_eq!(dims(&g.input[0]), ["N", "3", "96", "160"]);
    assert_eq!(dims(&g.output[3]), ["N", "1", "24", "40"]);
    assert!(
        g.node
            .iter()
            .all(|n| n.domain.as_deref().unwrap_or("").is_empty()),
        "standard export has a custom node"
    );
    assert_eq!(m.opset_version("ai.phasornet"), None);
    assert_eq!(m.opset_version(""), Some(21));
    assert_eq!(m.metadata("ai.phasornet.plugin"), None);
    assert!(m
        .metadata("phasornet.config")
        .unwrap()
        .contains("\"max_disp\":96"));
}

#[test]
fn saved_weights_load_back_and_name_every_parameter() {
    let tmp = scratch();
    let (out, w) = (tmp.path().join("a.onnx"), tmp.path().join("a.safetensors"));
    assert!(export(&[
        out.to_str().unwrap(),
        "--seed",
        "5",
        "--save-weights",
        w.to_str().unwrap()
    ])
    .status
    .success());
    let back = tmp.path().join("b.onnx");
    let o = export(&[back.to_str().unwrap(), "--weights", w.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (load(&out), load(&back));
    assert_eq!(
        a.graph, b.graph,
        "loading the saved weights must give the same graph"
    );
    assert_eq!(
        b.metadata("phasornet.weights"),
        Some(format!("file:{}", w.display()).as_str())
    );
    assert_eq!(
        a.metadata("phasornet.config"),
        b.metadata("phasornet.config")
    );
}

/// The `phasornet.config` safetensors metadata of `path`.
fn recorded_config(path: &Path) -> Option<String> {
    let bytes = std::fs::read(path).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    meta.metadata().as_ref()?.get("phasornet.config").cloned()
}

#[test]
fn weights_carry_their_architecture_and_a_mismatch_is_said() {
    let tmp = scratch();
    let path = |n: &str| tmp.path().join(n).to_str().unwrap().to_string();
    let lite = path("lite.safetensors");
    let o = export(&[
        &path("a.onnx"),
        "--variant",
        "lite",
        "--seed",
        "3",
        "--save-weights",
        &lite,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let recorded =
        recorded_config(Path::new(&lite)).expect("--save-weights records the architecture");
    assert_eq!(
        Some(recorded.as_str()),
        load(Path::new(&path("a.onnx"))).metadata("phasornet.config")
    );

    // with no --config or --variant, the file's own architecture is exported: lite's, not default's
    let o = export(&[&path("b.onnx"), "--weights", &lite]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the architecture they record"),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    let (a, b) = (
        load(Path::new(&path("a.onnx"))),
        load(Path::new(&path("b.onnx"))),
    );
    assert_eq!(a.graph, b.graph);
    // a variant that is not theirs: the warning names the fields, then the shapes do not fit
    let o = export(&[&path("d.onnx"), "--weights", &lite, "--variant", "default"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(&format!(
            "warning: weights {lite} record another architecture"
        )) && e.contains("feature_channels: 32 vs 16")
            && !e.contains("d_init_window"),
        "{e}"
    );
    assert!(!Path::new(&path("d.onnx")).exists());

    // a window is not a parameter: the same weights with another window export, with the warning
    let window = path("window.json");
    std::fs::write(&window, r#"{"variant": "lite", "d_init_window": 4}"#).unwrap();
    let o = export(&[&path("e.onnx"), "--weights", &lite, "--config", &window]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("(d_init_window: 4 vs 8;"),
        "{}",
        stderr(&o)
    );

    // a file that records nothing (another tool's, or one from before the key) gets the default
    // variant, and the note says how to give weights trained with the paper's soft-argmin theirs
    let plain = path("plain.safetensors");
    let bytes = std::fs::read(&lite).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    std::fs::write(
        &plain,
        safetensors::tensor::serialize(st.tensors(), None).unwrap(),
    )
    .unwrap();
    assert_eq!(recorded_config(Path::new(&plain)), None);
    let quiet = |o: &Output| {
        o.status.success() && !stderr(o).contains("note") && !stderr(o).contains("warning")
    };
    let o = export(&[&path("f.onnx"), "--weights", &plain, "--variant", "lite"]);
    assert!(
        o.status.success()
            && stderr(&o).contains("so they get the `lite` variant's, whose d_init_window is 8"),
        "{}",
        stderr(&o)
    );
    let lite_paper = path("lite-paper.json");
    std::fs::write(&lite_paper, r#"{"variant": "lite", "d_init_window": 0}"#).unwrap();
    let o = export(&[
        &path("f.onnx"),
        "--weights",
        &plain,
        "--config",
        &lite_paper,
    ]);
    assert!(quiet(&o), "{}", stderr(&o));
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../graphs/phasornet/weights/phasornet-real-v2.safetensors"
    );
    let o = export(&[&path("g.onnx"), "--weights", shipped]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("record no architecture (phasornet.config), so they get the `default` variant's, whose d_init_window is 8")
            && stderr(&o).contains("need --config with their weights.json"),
        "{}",
        stderr(&o)
    );
    let paper = path("paper.json");
    std::fs::write(&paper, "{}").unwrap();
    let o = export(&[&path("h.onnx"), "--weights", shipped, "--config", &paper]);
    assert!(quiet(&o), "{}", stderr(&o));
    let config = load(Path::new(&path("h.onnx")))
        .metadata("phasornet.config")
        .unwrap()
        .to_string();
    assert!(config.contains("\"d_init_window\":0"), "{config}");

    // a record that is not a configuration is refused, naming the file
    let broken = path("broken.safetensors");
    let meta = [(
        "phasornet.config".to_string(),
        r#"{"colour": 1}"#.to_string(),
    )]
    .into();
    std::fs::write(
        &broken,
        safetensors::tensor::serialize(st.tensors(), Some(meta)).unwrap(),
    )
    .unwrap();
    let o = export(&[&path("i.onnx"), "--weights", &broken]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(&broken) && e.contains("phasornet.config") && e.contains("colour"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}

/// Values by name, f16 and f32 read as f32.
fn tensors(bytes: &[u8]) -> std::collections::BTreeMap<String, Vec<f32>> {
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    st.tensors()
        .into_iter()
        .filter(|(n, _)| !n.ends_with("num_batches_tracked"))
        .map(|(n, v)| {
            let values = match v.dtype() {
                safetensors::Dtype::F16 => v
                    .data()
                    .chunks_exact(2)
                    .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                    .collect(),
                safetensors::Dtype::F32 => v
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                d => panic!("{n}: {d:?}"),
            };
            (n, values)
        })
        .collect()
}

/// Exports `args` with `--save-weights` and asserts that the weights used are exactly `shipped`'s.
fn assert_exports_shipped(
    dir: &std::path::Path,
    args: &[&str],
    shipped: &phasornet::shipped::Shipped,
) {
    let (out, saved) = (dir.join("s.onnx"), dir.join("s.safetensors"));
    let mut full = vec![
        out.to_str().unwrap(),
        "--save-weights",
        saved.to_str().unwrap(),
    ];
    full.extend_from_slice(args);
    let o = export(&full);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    let source = load(&out)
        .metadata("phasornet.weights")
        .unwrap_or_default()
        .to_string();
    assert!(
        source.starts_with(&format!("shipped:{} (", shipped.name)),
        "{args:?}: {source}"
    );
    let used = tensors(&std::fs::read(&saved).unwrap());
    let want = tensors(shipped.safetensors);
    assert_eq!(
        used.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (name, values) in &want {
        assert!(
            used[name] == *values,
            "{args:?}: {name} differs from {}",
            shipped.name
        );
    }
}

#[test]
fn the_default_weights_are_the_shipped_checkpoints_and_seed_or_variant_opt_out() {
    let tmp = scratch();
    let [default, lite_ckpt] = &phasornet::shipped::CHECKPOINTS;
    assert_exports_shipped(tmp.path(), &[], default);
    assert_exports_shipped(tmp.path(), &["--variant", "lite"], lite_ckpt);
    assert_ne!(default.safetensors, lite_ckpt.safetensors);

    let out = tmp.path().join("d.onnx");
    assert!(export(&[out.to_str().unwrap()]).status.success());
    let seeded = tmp.path().join("s.onnx");
    let o = export(&[seeded.to_str().unwrap(), "--seed", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        load(&seeded).metadata("phasornet.weights"),
        Some("seeded:0")
    );
    assert_ne!(load(&seeded).graph, load(&out).graph);

    // an architecture no checkpoint was trained for gets seeded weights, said so
    let other = tmp.path().join("o.onnx");
    let o = export(&[other.to_str().unwrap(), "--variant", "no-pac"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(
        "warning: no shipped checkpoint (phasornet-real-v6, phasornet-lite-real-v2) was trained for this architecture"
    ), "{}", stderr(&o));
    assert_eq!(load(&other).metadata("phasornet.weights"), Some("seeded:0"));
    let o = export(&[
        other.to_str().unwrap(),
        "--variant",
        "no-pac",
        "--seed",
        "0",
    ]);
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));

    let saved = tmp.path().join("s.safetensors"); // written by assert_exports_shipped
    let o = export(&[
        other.to_str().unwrap(),
        "--seed",
        "1",
        "--weights",
        saved.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--seed"), "{}", stderr(&o));
}

#[test]
fn bad_arguments_fail_clearly_and_write_nothing() {
    let tmp = scratch();
    let out = tmp.path().join("never.onnx");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--weights", "/no/such/weights.safetensors"],
            "cannot read weights /no/such/weights.safetensors",
        ),
        (
            vec!["--max-disp", "190"],
            "--max-disp 190: max_disp must be a multiple of 4 from 4 to 1024, got 190",
        ),
        (
            vec!["--opset", "17"],
            "--opset 17: supported opsets are 20 to 22",
        ),
        (
            vec!["--height", "32", "--width", "64"],
            "both must be from 64 to 16384",
        ),
        (
            vec!["--config", "/no/such/config.json"],
            "cannot read configuration /no/such/config.json",
        ),
        (
            vec!["--variant", "tiny"],
            "--variant: unknown variant `tiny`; the variants are default, no-pac",
        ),
    ];
    for (args, msg) in cases {
        let mut full = vec![out.to_str().unwrap()];
        full.extend(args.iter().copied());
        let o = export(&full);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let e = stderr(&o);
        assert!(
            e.starts_with("phasor-export: error: ") && e.contains(msg),
            "{args:?}: {e}"
        );
        assert!(!e.contains("panicked"), "{e}");
        assert!(!out.exists(), "{args:?} left a file");
    }
    let cfg = tmp.path().join("bad.json");
    std::fs::write(&cfg, r#"{"feature_chanels": 8}"#).unwrap();
    let e = stderr(&export(&[
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]));
    assert!(
        e.contains(&format!("configuration {}", cfg.display()))
            && e.contains("unknown field `feature_chanels`"),
        "{e}"
    );
    let o = export(&[out.to_str().unwrap(), "--height", "96"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "clap refuses --height without --width"
    );
    let e = stderr(&export(&["/no/such/dir/model.onnx"]));
    assert!(e.contains("cannot write /no/such/dir/model.onnx"), "{e}");
    assert!(!out.exists());
}

#[test]
fn help_explains_every_flag() {
    let o = export(&["--help"]);
    let text = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--weights",
        "--ops",
        "--max-disp",
        "--config",
        "--height",
        "--width",
        "--opset",
        "--seed",
        "--save-weights",
        "--summary",
        "--variant",
        "--probes",
        "--list-mismatches",
    ] {
        assert!(text.contains(flag), "--help does not mention {flag}");
    }
}

#[test]
fn phasor_export_and_the_alias_write_the_same_bytes_and_say_their_version() {
    let tmp = scratch();
    let (a, b) = (tmp.path().join("sub.onnx"), tmp.path().join("alias.onnx"));
    let args = [
        "--variant",
        "lite",
        "--ops",
        "standard",
        "--height",
        "64",
        "--width",
        "96",
    ];
    let sub = Command::new(env!("CARGO_BIN_EXE_phasor"))
        .arg("export")
        .arg(&a)
        .args(args)
        .output()
        .unwrap();
    assert!(sub.status.success(), "{}", stderr(&sub));
    let o = export(&[&[b.to_str().unwrap()], &args[..]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(
        x.len() > 100_000 && x == y,
        "{} vs {} bytes",
        x.len(),
        y.len()
    );

    for bin in [
        env!("CARGO_BIN_EXE_phasor"),
        env!("CARGO_BIN_EXE_phasor-export"),
    ] {
        let v = Command::new(bin).arg("--version").output().unwrap();
        let text = String::from_utf8_lossy(&v.stdout).into_owned();
        let name = Path::new(bin).file_name().unwrap().to_str().unwrap();
        let first = format!("{name} {} (commit ", env!("CARGO_PKG_VERSION"));
        assert!(v.status.success() && text.starts_with(&first), "{text}");
        for part in [
            "ONNX opset 20",
            "ai.phasornet version 1",
            "phasornet-real-v6 (the `default`",
        ] {
            assert!(text.contains(part), "{name}: {part:?} in {text}");
        }
    }
}

fn models(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasor"))
        .arg("models")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn models_lists_each_checkpoint_with_its_variant_size_and_label() {
    let o = models(&["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let [default, lite] = &listed[..] else {
        panic!("{listed:?}")
    };
    for (l, c, variant) in [
        (default, &phasornet::shipped::CHECKPOINTS[0], "default"),
        (lite, &phasornet::shipped::CHECKPOINTS[1], "lite"),
    ] {
        assert_eq!(l["name"], c.name);
        assert_eq!(l["variant"], variant);
        assert_eq!(l["default"], true);
        assert_eq!(l["source"], "built in");
        assert_eq!(l["bytes"], c.safetensors.len());
        let numbers: usize = tensors(c.safetensors).values().map(Vec::len).sum();
        assert_eq!(l["parameters"], numbers, "{}", c.name);
        assert!(
            l["summary"].as_str().unwrap().starts_with("trained by"),
            "{l}"
        );
    }
    // the export says the same count
    let dir = scratch();
    let out = dir.path().join("m.onnx");
    let e = export(&[out.to_str().unwrap()]);
    assert!(
        stderr(&e).contains(&format!("({} parameters", default["parameters"])),
        "{}",
        stderr(&e)
    );

    // a folder: its checkpoints after the built-in ones, each named by its file, and a built-in
    // one's own file listed once
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../graphs/phasornet/weights");
    let o = models(&["--json", "--dir", weights.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let all: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let files = std::fs::read_dir(&weights)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().unwrap() == "safetensors")
        .count();
    assert_eq!(all.len(), files, "{all:?}");
    assert!(all[2..]
        .iter()
        .all(|l| l["default"] == false && l["source"].as_str().unwrap().ends_with(".safetensors")));

    // a file without its label, and a folder that is not there, are named
    let mine = dir.path().join("mine.safetensors");
    std::fs::write(&mine, phasornet::shipped::CHECKPOINTS[1].safetensors).unwrap();
    let o = models(&["--dir", dir.path().to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("mine.safetensors: its label"),
        "{}",
        stderr(&o)
    );
    std::fs::write(
        dir.path().join("mine.json"),
        phasornet::shipped::CHECKPOINTS[1].label,
    )
    .unwrap();
    let o = models(&["--dir", dir.path().to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("mine") && table.contains("lite  "),
        "{table}"
    );
    let o = models(&["--dir", "/no/such/folder"]);
    assert!(!o.status.success() && stderr(&o).contains("--dir /no/such/folder"));
}
