//! `phasor eval` and `phasor synth` as a user runs them.

use std::path::PathBuf;
use std::process::{Command, Output};

fn phasor(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasor"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("phasor-cli-tests-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// `phasor eval --model M --dataset D --root R` plus `extra`.
fn eval_dataset(
    model: &std::path::Path,
    dataset: &str,
    root: &std::path::Path,
    extra: &[&str],
) -> Output {
    let mut args = vec![
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--dataset",
        dataset,
        "--root",
        root.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    phasor(&args)
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn single_files_print_a_table_or_json() {
    let gt = phasor_eval::Disparity::new(10, 10, vec![20.0; 100]);
    let mut pred = gt.clone();
    for i in 0..13 {
        pred.data[i * 7] = 30.0; // 13% off by 10 px
    }
    let (pp, gp) = (tmp("pred.npy"), tmp("gt.pfm"));
    phasor_eval::write_disparity(&pp, &pred).unwrap();
    phasor_eval::write_disparity(&gp, &gt).unwrap();
    let o = phasor(&[
        "eval",
        "--pred",
        pp.to_str().unwrap(),
        "--gt",
        gp.to_str().unwrap(),
        "--json",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["pixels"], 100);
    assert_eq!(v["d1"], 13.0);
    assert_eq!(v["bad"]["3"], 13.0);
    assert_eq!(v["epe"], 1.3);
    let o = phasor(&[
        "eval",
        "--pred",
        pp.to_str().unwrap(),
        "--gt",
        gp.to_str().unwrap(),
    ]);
    let (out, _) = text(&o);
    assert!(
        out.lines().next().unwrap().contains("EPE") && out.contains("13.00"),
        "{out}"
    );
}

#[test]
fn a_model_is_scored_over_a_synthetic_middlebury_dataset() {
    let root = tmp("synth");
    let o = phasor(&[
        "synth",
        root.to_str().unwrap(),
        "--count",
        "2",
        "--size",
        "64x96",
        "--max-disp",
        "24",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let model = tmp("m.onnx");
    let e = Command::new(env!("CARGO_BIN_EXE_phasor-export"))
        .args([model.to_str().unwrap(), "--max-disp", "32"])
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", text(&e).1);
    let (json, csv) = (tmp("r.json"), tmp("r.csv"));
    let mut totals = Vec::new();
    for split in ["all", "noc"] {
        let o = eval_dataset(
            &model,
            "middlebury",
            &root,
            &[
                "--split",
                split,
                "--backend",
                "tract",
                "--json",
                json.to_str().unwrap(),
                "--csv",
                csv.to_str().unwrap(),
            ],
        );
        let (out, err) = text(&o);
        assert!(o.status.success(), "{err}");
        assert!(
            out.contains("scene_000") && out.contains("scene_001") && out.contains("total"),
            "{out}"
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["images"].as_array().unwrap().len(), 2);
        let px: u64 = v["images"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["pixels"].as_u64().unwrap())
            .sum();
        assert_eq!(v["total"]["pixels"].as_u64().unwrap(), px);
        totals.push(px);
        let c = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(c.lines().count(), 4, "header, two images, total");
    }
    assert_eq!(totals[0], 2 * 64 * 96, "all: every pixel has ground truth");
    assert!(totals[1] < totals[0], "noc leaves occluded pixels out");
    // layout errors name what is missing
    let (_, err) = text(&eval_dataset(&model, "kitti2015", &root, &[]));
    assert!(
        err.contains("not a kitti2015 layout: training is missing"),
        "{err}"
    );
    std::fs::remove_file(root.join("scene_001/disp0GT.pfm")).unwrap();
    let o = eval_dataset(&model, "middlebury", &root, &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).1.contains("scene_001/disp0GT.pfm"),
        "{}",
        text(&o).1
    );
    let (_, err) = text(&eval_dataset(
        &model,
        "middlebury",
        &root,
        &["--split", "clean"],
    ));
    assert!(
        err.contains("unknown split `clean` for middlebury; choose one of: all, noc"),
        "{err}"
    );
}

#[test]
fn missing_inputs_are_clear_errors() {
    let o = phasor(&["eval", "--pred", "/no/pred.pfm", "--gt", "/no/gt.pfm"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).1.contains("cannot read /no/pred.pfm"));
    let o = phasor(&["synth", "/proc/forbidden/x"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!text(&o).1.contains("panicked"));
}
