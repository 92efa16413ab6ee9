//! `--confidence` and `--min-confidence` in infer, depth and eval: the map, what it makes
//! unknown in every output, and the sparsification curve.

use std::path::Path;

use super::phasor::{
    eval_dataset, eval_pred_dir, exported, phasor, scratch, shifted_pair, text, two_scenes,
};

fn npy(path: &Path) -> Vec<f32> {
    phasor_eval::formats::read_npy(path).unwrap().data
}

/// The vertex count a binary PLY's header declares.
fn ply_vertices(path: &Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(10).position(|w| w == b"end_header").unwrap();
    let header = String::from_utf8_lossy(&bytes[..end]);
    let line = header
        .lines()
        .find(|l| l.starts_with("element vertex"))
        .unwrap();
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

#[test]
fn infer_writes_a_confidence_and_makes_every_output_unknown_below_the_threshold() {
    let tmp = scratch();
    let dir = tmp.path();
    // the shipped weights: an untrained network's volume has no peak to speak of
    let model = exported(dir, "peak.onnx", &["--peak"]);
    // a texture moved 6 px: disparity 6 everywhere, and the left 6 columns outside the right view
    let (w, h) = (128usize, 96usize);
    let (l, r) = shifted_pair(w as u32, h as u32, 6, 3);
    let (lp, rp) = (dir.join("l.png"), dir.join("r.png"));
    l.save(&lp).unwrap();
    r.save(&rp).unwrap();
    let m = model.to_str().unwrap();
    let (ls, rs) = (lp.to_str().unwrap(), rp.to_str().unwrap());
    // `phasor infer --model M L R -o` plus `args`
    let infer =
        |args: &[&str]| phasor(&[&["infer", "--model", m, ls, rs, "-o"][..], args].concat());
    let c = dir.join("c.npy");
    let d = dir.join("d.pfm");
    let o = infer(&[d.to_str().unwrap(), "--confidence", c.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o).1);
    let conf = npy(&c);
    assert_eq!(conf.len(), w * h);
    assert!(conf.iter().all(|v| (0.0..=1.0).contains(v)), "outside 0..1");
    // the left-right check reads the right view at x - d: x < 4 has no partner there (d is
    // near 6); the right border has one
    for y in 0..h {
        assert!(conf[y * w..y * w + 4].iter().all(|&v| v == 0.0), "row {y}");
    }
    let right_border: Vec<f32> = (0..h).map(|y| conf[y * w + w - 2]).collect();
    assert!(
        right_border.iter().any(|&v| v > 0.0),
        "the right border is refused"
    );
    // where the views agree the check passes and the peak is what is left: the mirrored pair
    // run unswapped (or not flipped back) would disagree by the whole 6 px shift, past the 3 px
    // refusal, and give 0. The bound is on behaviour, not rounding: a passing check leaves the
    // peak, which is at least 1/D and whose 50% point on the held-out photo scenes is 0.28
    // (docs/training.md's curve); 0.1 is about a third of that, and runtimes differ by ~1e-6
    let mut inner: Vec<f32> = (0..h)
        .flat_map(|y| conf[y * w + 16..y * w + w - 16].to_vec())
        .collect();
    inner.sort_by(f32::total_cmp);
    let median = inner[inner.len() / 2];
    assert!(
        median > 0.1,
        "median confidence {median} where the views agree"
    );
    let plain = phasor_eval::read_disparity(&d).unwrap();
    assert!(
        plain.data.iter().all(|v| v.is_finite()),
        "without a threshold all is known"
    );

    // a threshold at the median: those below are unknown in the PFM, the KITTI PNG, the depth
    // and the cloud, and the rest keep the values of the run without a threshold
    let t = format!("{median}");
    let (d2, k, z, ply) = (
        dir.join("d2.pfm"),
        dir.join("k.png"),
        dir.join("z.pfm"),
        dir.join("cloud.ply"),
    );
    // a camera for depth and the cloud, the same for infer and depth
    let camera = ["--focal", "100", "--baseline", "0.1"];
    let outputs = [
        "--depth",
        z.to_str().unwrap(),
        "--ply",
        ply.to_str().unwrap(),
        "--json",
    ];
    let o = infer(
        &[
            &[d2.to_str().unwrap(), "--min-confidence", &t][..],
            &camera,
            &outputs,
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", text(&o).1);
    let below: Vec<bool> = conf.iter().map(|&v| v < median).collect();
    let masked = phasor_eval::read_disparity(&d2).unwrap();
    for (i, (&m, &p)) in masked.data.iter().zip(&plain.data).enumerate() {
        if below[i] {
            assert!(!m.is_finite(), "pixel {i} below the threshold is {m}");
        } else {
            assert_eq!(m, p, "pixel {i} above the threshold changed");
        }
    }
    let report: serde_json::Value = serde_json::from_str(text(&o).0.trim()).unwrap();
    let n_below = below.iter().filter(|&&b| b).count();
    assert_eq!(report["confidence"]["unknown_below"], n_below);
    let depth = phasor_eval::read_disparity(&z).unwrap();
    let known_depth = depth.data.iter().filter(|v| v.is_finite()).count();
    assert!(depth
        .data
        .iter()
        .zip(&below)
        .all(|(v, &b)| !b || !v.is_finite()));
    assert_eq!(ply_vertices(&ply), known_depth);
    assert!(known_depth > 0 && known_depth <= w * h - n_below);
    // --fill: the refused pixels take values from the kept ones where the fill reaches them and
    // keep the network's own elsewhere, the kept ones do not move, and the count is reported.
    // The random blocks put a colour edge between most neighbours, which stops the fill, so
    // only some are reached
    let filled_path = dir.join("filled.pfm");
    let o = infer(&[
        filled_path.to_str().unwrap(),
        "--min-confidence",
        &t,
        "--fill",
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let report: serde_json::Value = serde_json::from_str(text(&o).0.trim()).unwrap();
    let filled = phasor_eval::read_disparity(&filled_path).unwrap();
    assert!(filled.data.iter().all(|v| v.is_finite()), "--fill is dense");
    let kept = plain
        .data
        .iter()
        .zip(&below)
        .filter(|(_, &b)| !b)
        .map(|(&v, _)| v);
    let (lo, hi) = kept.fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let mut n_filled = 0;
    for (i, ((&f, &p), &b)) in filled.data.iter().zip(&plain.data).zip(&below).enumerate() {
        if !b {
            assert_eq!(f, p, "kept pixel {i} moved");
        } else if f != p {
            // a weighted mean of kept values: within their range
            assert!(
                (lo..=hi).contains(&f),
                "filled pixel {i}: {f} outside {lo}..{hi}"
            );
            n_filled += 1;
        }
    }
    assert_eq!(report["confidence"]["filled"], n_filled);
    assert!(
        n_filled > 0 && n_filled < n_below,
        "{n_filled} of {n_below} filled"
    );
    let o = infer(&[k.to_str().unwrap(), "--fill"]);
    assert_eq!(o.status.code(), Some(2), "--fill needs --min-confidence");
    let o = infer(&[k.to_str().unwrap(), "--min-confidence", &t]);
    assert!(o.status.success(), "{}", text(&o).1);
    let kitti = image::open(&k).unwrap().to_luma16();
    for (i, p) in kitti.pixels().enumerate() {
        assert_eq!(p.0[0] == 0, below[i], "KITTI pixel {i}");
    }

    // `phasor depth` applies the same map to the disparity file
    let z2 = dir.join("z2.npy");
    let o = phasor(
        &[
            &[
                "depth",
                d.to_str().unwrap(),
                "--confidence",
                c.to_str().unwrap(),
            ][..],
            &["--min-confidence", &t],
            &camera,
            &["--depth", z2.to_str().unwrap()],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", text(&o).1);
    let z2 = npy(&z2);
    assert_eq!(
        z2.iter().map(|v| v.is_finite()).collect::<Vec<_>>(),
        depth.data.iter().map(|v| v.is_finite()).collect::<Vec<_>>()
    );

    // a 16-bit PNG holds the same map to 1/65535
    let cp = dir.join("c.png");
    let o = infer(&[d.to_str().unwrap(), "--confidence", cp.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o).1);
    let png = image::open(&cp).unwrap().to_luma16();
    for (p, &v) in png.pixels().zip(&conf) {
        assert_eq!(p.0[0], (v * 65535.0).round() as u16);
    }
}

#[test]
fn confidence_errors_name_the_model_or_the_argument() {
    let tmp = scratch();
    let dir = tmp.path();
    let model = exported(dir, "plain.onnx", &["--max-disp", "32"]);
    let (l, r) = shifted_pair(64, 64, 4, 1);
    let (lp, rp) = (dir.join("l.png"), dir.join("r.png"));
    l.save(&lp).unwrap();
    r.save(&rp).unwrap();
    let out = dir.join("d.pfm");
    let base = [
        "infer",
        "--model",
        model.to_str().unwrap(),
        lp.to_str().unwrap(),
        rp.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ];
    let c = dir.join("c.npy");
    for extra in [
        vec!["--confidence", c.to_str().unwrap()],
        vec!["--min-confidence", "0.5"],
    ] {
        let o = phasor(&[&base[..], &extra[..]].concat());
        let (_, err) = text(&o);
        assert!(!o.status.success());
        assert!(err.contains("plain.onnx: has no `peak` output"), "{err}");
        assert!(err.contains("phasor export --peak"), "{err}");
        assert!(!out.exists() && !c.exists(), "a refused run wrote a file");
    }
    for (extra, says) in [
        (
            vec!["--min-confidence", "1.5"],
            "a confidence is from 0 to 1, got 1.5",
        ),
        (
            vec!["--min-confidence", "high"],
            "expected a number from 0 to 1",
        ),
        (
            vec!["--confidence", "c.jpg"],
            "--confidence c.jpg: a confidence map is written as",
        ),
    ] {
        let o = phasor(&[&base[..], &extra[..]].concat());
        let (_, err) = text(&o);
        assert!(!o.status.success());
        assert!(err.contains(says), "{extra:?}: {err}");
    }
    let o = phasor(&[
        "depth",
        "d.pfm",
        "--confidence",
        "c.npy",
        "--focal",
        "1",
        "--baseline",
        "1",
        "--depth",
        "z.npy",
    ]);
    assert!(!o.status.success());
    assert!(text(&o).1.contains("--min-confidence"), "{}", text(&o).1);
}

#[test]
fn the_sparsification_curve_drops_the_least_confident_pixels_first() {
    let tmp = scratch();
    let root = two_scenes(tmp.path());
    let (preds, confs) = (tmp.path().join("preds"), tmp.path().join("confs"));
    std::fs::create_dir_all(&preds).unwrap();
    std::fs::create_dir_all(&confs).unwrap();
    // scene_000: every 4th known pixel 10 px off (a D1 outlier), with confidence 0.2, the rest
    // exact at 0.9; scene_001: exact at 0.5
    let (mut known, mut outliers) = (0usize, 0usize);
    for (scene, off) in [("scene_000", true), ("scene_001", false)] {
        let gt = phasor_eval::formats::read_pfm(&root.join(scene).join("disp0GT.pfm")).unwrap();
        let (mut pred, mut conf) = (gt.clone(), gt.clone());
        for (i, g) in gt.data.iter().enumerate() {
            let bad = off && i % 4 == 0;
            pred.data[i] = if bad { g + 10.0 } else { *g };
            conf.data[i] = if bad {
                0.2
            } else if off {
                0.9
            } else {
                0.5
            };
            if g.is_finite() {
                known += 1;
                outliers += bad as usize;
            }
        }
        phasor_eval::formats::write_pfm(&preds.join(format!("{scene}.pfm")), &pred).unwrap();
        phasor_eval::formats::write_npy(&confs.join(format!("{scene}.npy")), &conf).unwrap();
    }
    let json = tmp.path().join("s.json");
    let with_confidence = [
        "--sparsification",
        "--confidence-dir",
        confs.to_str().unwrap(),
    ];
    let o = eval_pred_dir(
        &preds,
        &root,
        &[
            &with_confidence[..],
            &["--min-confidence", "0.5", "--json", json.to_str().unwrap()],
        ]
        .concat(),
    );
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("sparsification"), "{out}");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let curve = doc["sparsification"].as_array().unwrap();
    assert_eq!(curve.len(), 20);
    let all = 100.0 * outliers as f64 / known as f64;
    assert!(
        (curve[0]["d1"].as_f64().unwrap() - all).abs() < 1e-9,
        "{}",
        curve[0]
    );
    assert!((doc["total"]["d1"].as_f64().unwrap() - all).abs() < 1e-9);
    // every share up to the outliers' complement keeps only exact pixels
    let clean = 1.0 - outliers as f64 / known as f64;
    for p in curve {
        if p["kept"].as_f64().unwrap() <= clean {
            assert_eq!(p["d1"].as_f64().unwrap(), 0.0, "{p}");
        }
    }
    let at = &doc["min_confidence"]["kept"];
    assert_eq!(at["d1"].as_f64().unwrap(), 0.0);
    assert!((at["kept"].as_f64().unwrap() - clean).abs() < 1e-9, "{at}");
    // a prediction without its confidence is named
    std::fs::remove_file(confs.join("scene_001.npy")).unwrap();
    let o = eval_pred_dir(&preds, &root, &with_confidence);
    assert!(!o.status.success());
    assert!(
        text(&o).1.contains("no confidence for sample scene_001"),
        "{}",
        text(&o).1
    );
}

#[test]
fn eval_runs_the_check_for_a_model_with_a_peak_and_refuses_one_without() {
    let tmp = scratch();
    let root = two_scenes(tmp.path());
    let model = exported(tmp.path(), "m.onnx", &["--max-disp", "32", "--peak"]);
    let json = tmp.path().join("e.json");
    let o = eval_dataset(
        &model,
        "middlebury",
        &root,
        &["--sparsification", "--json", json.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o).1);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let curve = doc["sparsification"].as_array().unwrap();
    assert_eq!(curve.len(), 20);
    for pair in curve.windows(2) {
        assert!(pair[0]["kept"].as_f64() > pair[1]["kept"].as_f64());
        assert!(pair[0]["threshold"].as_f64() <= pair[1]["threshold"].as_f64());
    }
    let plain = exported(tmp.path(), "plain.onnx", &["--max-disp", "32"]);
    let o = eval_dataset(&plain, "middlebury", &root, &["--sparsification"]);
    assert!(!o.status.success());
    assert!(
        text(&o).1.contains("has no `peak` output"),
        "{}",
        text(&o).1
    );
}
