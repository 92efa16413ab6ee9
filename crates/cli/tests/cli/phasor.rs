//! `phasor eval`, `synth`, `infer`, `check` and `bench` as a user runs them.

use std::path::PathBuf;
use std::process::{Command, Output};

pub(crate) fn phasor(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasor"))
        .args(args)
        .output()
        .unwrap()
}

/// A folder for one test's files, removed when the test ends.
pub(crate) fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("phasor-cli-tests-")
        .tempdir()
        .unwrap()
}

/// `phasor eval --pred-dir P --dataset middlebury --root R` plus `extra`.
pub(crate) fn eval_pred_dir(
    preds: &std::path::Path,
    root: &std::path::Path,
    extra: &[&str],
) -> Output {
    let mut args = vec![
        "eval",
        "--pred-dir",
        preds.to_str().unwrap(),
        "--dataset",
        "middlebury",
        "--root",
        root.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    phasor(&args)
}

/// `phasor eval --model M --dataset D --root R` plus `extra`.
pub(crate) fn eval_dataset(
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

pub(crate) fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn single_files_print_a_table_or_json() {
    let tmp = scratch();
    let gt = phasor_eval::Disparity::new(10, 10, vec![20.0; 100]);
    let mut pred = gt.clone();
    for i in 0..13 {
        pred.data[i * 7] = 30.0; // 13% off by 10 px
    }
    let (pp, gp) = (tmp.path().join("pred.npy"), tmp.path().join("gt.pfm"));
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

/// Two 64x96 synthetic scenes (foreground disparities up to 24 px) in `dir/synth`.
pub(crate) fn two_scenes(dir: &std::path::Path) -> PathBuf {
    let root = dir.join("synth");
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
    root
}

#[test]
fn a_model_is_scored_over_a_synthetic_middlebury_dataset() {
    let tmp = scratch();
    let root = two_scenes(tmp.path());
    let model = tmp.path().join("m.onnx");
    let e = Command::new(env!("CARGO_BIN_EXE_phasor-export"))
        .args([model.to_str().unwrap(), "--max-disp", "32"])
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", text(&e).1);
    let (json, csv) = (tmp.path().join("r.json"), tmp.path().join("r.csv"));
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
fn another_methods_predictions_are_scored_over_a_dataset() {
    let dir = scratch();
    let root = two_scenes(dir.path());
    // predictions: the ground truth plus 1 px in scene_000, exact in scene_001 (as .npy)
    let preds = dir.path().join("preds");
    std::fs::create_dir(&preds).unwrap();
    let gt0 = phasor_eval::formats::read_pfm(&root.join("scene_000/disp0GT.pfm")).unwrap();
    let shifted: Vec<f32> = gt0.data.iter().map(|v| v + 1.0).collect();
    let d = phasor_eval::Disparity::new(gt0.width, gt0.height, shifted);
    phasor_eval::formats::write_pfm(&preds.join("scene_000.pfm"), &d).unwrap();
    let gt1 = phasor_eval::formats::read_pfm(&root.join("scene_001/disp0GT.pfm")).unwrap();
    phasor_eval::formats::write_npy(&preds.join("scene_001.npy"), &gt1).unwrap();
    let json = dir.path().join("m.json");
    let o = eval_pred_dir(&preds, &root, &["--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o).1);
    // no terminal here, so no bar was drawn into the output
    assert!(!text(&o).1.contains("2/2"), "{}", text(&o).1);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let images = doc["images"].as_array().unwrap();
    assert_eq!(images[0]["epe"].as_f64().unwrap(), 1.0);
    assert_eq!(images[1]["epe"].as_f64().unwrap(), 0.0);
    // pixel-weighted: both scenes have the same valid pixels, so the total is the mean
    assert!((doc["total"]["epe"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    // on a terminal (util-linux's `script` gives the run one) the bar counts the samples, and
    // --quiet leaves it out
    let line = format!(
        "{} eval --pred-dir {} --dataset middlebury --root {}",
        env!("CARGO_BIN_EXE_phasor"),
        preds.display(),
        root.display()
    );
    for (quiet, drawn) in [("", true), (" --quiet", false)] {
        let o = Command::new("script")
            .args(["-qec", &format!("{line}{quiet}"), "/dev/null"])
            .output()
            .unwrap();
        let screen = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{screen}");
        assert_eq!(screen.contains("2/2"), drawn, "{quiet:?}: {screen}");
    }
    std::fs::remove_file(preds.join("scene_001.npy")).unwrap();
    let o = eval_pred_dir(&preds, &root, &[]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains("no prediction for sample scene_001"), "{err}");
    assert!(err.contains("scene_001.pfm"), "{err}");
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

pub(crate) fn exported(dir: &std::path::Path, name: &str, extra: &[&str]) -> PathBuf {
    let model = dir.join(name);
    let mut args = vec![model.to_str().unwrap()];
    args.extend_from_slice(extra);
    let e = Command::new(env!("CARGO_BIN_EXE_phasor-export"))
        .args(&args)
        .output()
        .unwrap();
    assert!(e.status.success(), "{}", text(&e).1);
    model
}

#[test]
fn infer_writes_every_format_for_any_image_kind() {
    let tmp = scratch();
    let model = exported(tmp.path(), "infer.onnx", &["--max-disp", "32"]);
    let dir = tmp.path().join("infer");
    std::fs::create_dir_all(&dir).unwrap();
    // an odd size, and gray / RGBA / 16-bit inputs
    let (w, h) = (67u32, 65u32);
    let rgb = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 3) as u8, (y * 5) as u8, ((x + y) * 2) as u8])
    });
    let (l, r) = (dir.join("l.png"), dir.join("r.jpg"));
    rgb.save(&l).unwrap();
    rgb.save(&r).unwrap();
    let gray = dir.join("g.png");
    image::DynamicImage::ImageRgb8(rgb.clone())
        .to_luma16()
        .save(&gray)
        .unwrap();
    let rgba = dir.join("a.png");
    image::DynamicImage::ImageRgb8(rgb.clone())
        .to_rgba8()
        .save(&rgba)
        .unwrap();
    for (left, right, out) in [
        (&l, &r, "d.pfm"),
        (&gray, &rgba, "d.png"),
        (&rgba, &l, "d.npy"),
    ] {
        let out = dir.join(out);
        let colour = dir.join("c.png");
        let o = phasor(&[
            "infer",
            "--model",
            model.to_str().unwrap(),
            "--backend",
            "ort",
            left.to_str().unwrap(),
            right.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--color",
            colour.to_str().unwrap(),
        ]);
        let (_, err) = text(&o);
        assert!(o.status.success(), "{err}");
        assert!(err.contains("turbo colours span"), "{err}");
        let d = phasor_eval::read_disparity(&out).unwrap();
        assert_eq!((d.width, d.height), (w as usize, h as usize));
        // the map, then its colour bar below it
        let (cw, ch) = image::open(&colour).unwrap().to_rgb8().dimensions();
        assert!(cw == w && ch > h + 10, "{cw}x{ch} for a {w}x{h} map");
    }
}

/// A textured left view and its right view with the texture moved `shift` px to the left, each
/// frame of a sequence its own pair (so a frame read from the wrong folder or the wrong index
/// gives another disparity).
pub(crate) fn shifted_pair(
    w: u32,
    h: u32,
    shift: u32,
    seed: u32,
) -> (image::RgbImage, image::RgbImage) {
    // random 3x3 blocks: features at every scale the network matches at, none periodic
    let texture = |x: u32, y: u32| {
        let (bx, by) = (x / 3, y / 3);
        let v = bx.wrapping_mul(2654435761) ^ by.wrapping_mul(40503) ^ seed.wrapping_mul(97);
        let v = v ^ (v >> 13);
        image::Rgb([v as u8, (v >> 8) as u8, (v >> 16) as u8])
    };
    let left = image::RgbImage::from_fn(w, h, texture);
    let right = image::RgbImage::from_fn(w, h, |x, y| texture(x + shift, y));
    (left, right)
}

#[test]
fn a_batch_stops_at_its_first_bad_pair_and_keeps_the_pairs_before_it() {
    // decoding, the model and writing overlap (three stages, one pair in each): a pair that
    // cannot be read, or whose disparity cannot be written, stops the batch with its own error,
    // the pairs before it are written whole and none after it is
    let tmp = scratch();
    let dir = tmp.path();
    let model = exported(dir, "batch.onnx", &["--max-disp", "32"]);
    let pairs: Vec<_> = (0..4)
        .map(|i| {
            let (l, r) = shifted_pair(64, 64, 2 + i, i);
            let (lp, rp) = (dir.join(format!("l{i}.png")), dir.join(format!("r{i}.png")));
            l.save(&lp).unwrap();
            r.save(&rp).unwrap();
            (lp, rp)
        })
        .collect();
    let run = |lines: &[(String, String, PathBuf)]| {
        let list = dir.join("pairs.txt");
        let body: String = lines
            .iter()
            .map(|(l, r, o)| format!("{l} {r} {}\n", o.display()))
            .collect();
        std::fs::write(&list, body).unwrap();
        phasor(&[
            "infer",
            "--model",
            model.to_str().unwrap(),
            "--list",
            list.to_str().unwrap(),
        ])
    };
    let line = |i: usize, out: PathBuf| {
        let (l, r) = &pairs[i];
        (l.display().to_string(), r.display().to_string(), out)
    };
    // the third pair's right image is missing
    let outs: Vec<PathBuf> = (0..4).map(|i| dir.join(format!("read{i}.pfm"))).collect();
    let mut lines: Vec<_> = (0..4).map(|i| line(i, outs[i].clone())).collect();
    lines[2].1 = dir.join("gone.png").display().to_string();
    let o = run(&lines);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("gone.png: no such image file"), "{err}");
    assert!(outs[0].exists() && outs[1].exists(), "{err}");
    assert!(!outs[2].exists() && !outs[3].exists(), "{err}");
    for (i, out) in outs.iter().take(2).enumerate() {
        let d = phasor_eval::read_disparity(out).unwrap();
        assert_eq!((d.width, d.height), (64, 64), "pair {i}");
    }
    // the second pair's output folder does not exist: the writer's error, and nothing after it
    let outs: Vec<PathBuf> = (0..4)
        .map(|i| match i {
            1 => dir.join("no-such-folder").join("w1.pfm"),
            _ => dir.join(format!("write{i}.pfm")),
        })
        .collect();
    let lines: Vec<_> = (0..4).map(|i| line(i, outs[i].clone())).collect();
    let o = run(&lines);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot write") && err.contains("w1.pfm"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(outs[0].exists(), "{err}");
    assert!(!outs[2].exists() && !outs[3].exists(), "{err}");
}

#[test]
fn a_sequence_gives_each_frame_what_the_pair_alone_gives() {
    let tmp = scratch();
    // the shipped weights: an untrained network gives one disparity whatever the shift
    let model = exported(tmp.path(), "seq.onnx", &[]);
    let m = model.to_str().unwrap();
    let dir = tmp.path();
    let (ld, rd) = (dir.join("left"), dir.join("right"));
    std::fs::create_dir_all(&ld).unwrap();
    std::fs::create_dir_all(&rd).unwrap();
    let calib = dir.join("calib.txt");
    std::fs::write(
        &calib,
        "cam0=[100 0 30.5; 0 90 20.25; 0 0 1]\nbaseline=50\ndoffs=1.5\n",
    )
    .unwrap();
    let frames = [("a", 4, 1), ("b", 9, 2), ("c", 14, 3)];
    for (stem, shift, seed) in frames {
        let (l, r) = shifted_pair(80, 64, shift, seed);
        l.save(ld.join(format!("{stem}.png"))).unwrap();
        r.save(rd.join(format!("{stem}.png"))).unwrap();
    }
    let camera = [
        "--calib",
        calib.to_str().unwrap(),
        "--depth-format",
        "png",
        "--max-jump",
        "2",
    ];
    let seq = dir.join("seq");
    let mut args = vec![
        "infer",
        "--model",
        m,
        "--backend",
        "tract",
        "--left-dir",
        ld.to_str().unwrap(),
        "--right-dir",
        rd.to_str().unwrap(),
        "-o",
    ];
    let (seq_disp, seq_depth, seq_ply) = (seq.join("d"), seq.join("z"), seq.join("p"));
    args.extend([seq_disp.to_str().unwrap(), "--format", "npy"]);
    args.extend(camera);
    args.extend([
        "--depth",
        seq_depth.to_str().unwrap(),
        "--ply",
        seq_ply.to_str().unwrap(),
    ]);
    let o = phasor(&args);
    let (_, err) = text(&o);
    assert!(o.status.success(), "{err}");
    // the camera said once, and the rate of the sequence
    assert_eq!(err.matches("camera: fx").count(), 1, "{err}");
    assert!(
        err.contains("wrote 3 disparities in") && err.contains("frames per second"),
        "{err}"
    );
    let mut disparities = Vec::new();
    for (stem, shift, _) in frames {
        // the pair alone, with the same flags
        let one = dir.join(format!("one-{stem}"));
        std::fs::create_dir_all(&one).unwrap();
        let (l, r) = (
            ld.join(format!("{stem}.png")),
            rd.join(format!("{stem}.png")),
        );
        let (d, z, p) = (one.join("d.npy"), one.join("z.png"), one.join("p.ply"));
        let mut args = vec![
            "infer",
            "--model",
            m,
            "--backend",
            "tract",
            l.to_str().unwrap(),
            r.to_str().unwrap(),
            "-o",
            d.to_str().unwrap(),
        ];
        args.extend(camera);
        args.extend(["--depth", z.to_str().unwrap(), "--ply", p.to_str().unwrap()]);
        let o = phasor(&args);
        assert!(o.status.success(), "{}", text(&o).1);
        // one session and one thread count: the same arithmetic, so the same bits
        let read = |p: &std::path::Path| std::fs::read(p).unwrap();
        let name = |d: &std::path::Path, ext: &str| d.join(format!("{stem}.{ext}"));
        assert_eq!(read(&name(&seq_disp, "npy")), read(&d), "{stem}: disparity");
        assert_eq!(read(&name(&seq_depth, "png")), read(&z), "{stem}: depth");
        let mm = image::open(name(&seq_depth, "png")).unwrap();
        assert_eq!(
            mm.color(),
            image::ColorType::L16,
            "{stem}: 16-bit millimetres"
        );
        assert_eq!(read(&name(&seq_ply, "ply")), read(&p), "{stem}: cloud");
        let disp = phasor_eval::read_disparity(&d).unwrap();
        // the frame's own shift: the median over the interior within 2 px of it, under half the
        // 5 px between the frames' shifts, so a frame given another's pair fails
        let mut inner: Vec<f32> = (8..56)
            .flat_map(|y| (16..64).map(move |x| (x, y)))
            .map(|(x, y)| disp.data[y * 80 + x])
            .collect();
        inner.sort_by(f32::total_cmp);
        let median = inner[inner.len() / 2];
        assert!(
            (median - shift as f32).abs() < 2.0,
            "{stem}: median {median} for a shift of {shift}"
        );
        disparities.push(disp.data);
    }
    assert!(disparities[0] != disparities[1] && disparities[1] != disparities[2]);
    // a list in another order: each line's output is its own pair's
    let list = dir.join("list.txt");
    let lines: String = std::iter::once("# left right out\n".to_string())
        .chain(["c", "a", "b"].iter().map(|stem| {
            format!(
                "{} {} {}\n",
                ld.join(format!("{stem}.png")).display(),
                rd.join(format!("{stem}.png")).display(),
                dir.join(format!("listed-{stem}.npy")).display()
            )
        }))
        .collect();
    std::fs::write(&list, lines).unwrap();
    let o = phasor(&[
        "infer",
        "--model",
        m,
        "--backend",
        "tract",
        "--list",
        list.to_str().unwrap(),
        "--json",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    for (stem, _, _) in frames {
        assert_eq!(
            std::fs::read(dir.join(format!("listed-{stem}.npy"))).unwrap(),
            std::fs::read(dir.join(format!("one-{stem}/d.npy"))).unwrap(),
            "{stem}: listed"
        );
    }
    // --json: a line per pair in the list's order, its figures those of the file it wrote, then
    // the summary; stdout holds nothing else
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{out}");
    for (line, stem) in lines.iter().zip(["c", "a", "b"]) {
        let written = dir.join(format!("listed-{stem}.npy"));
        assert_eq!(line["kind"], "pair");
        assert_eq!(line["written"], serde_json::json!([written]));
        assert_eq!(
            (line["width"].as_u64(), line["height"].as_u64()),
            (Some(80), Some(64))
        );
        let mut d = phasor_eval::read_disparity(&written).unwrap().data;
        d.sort_by(f32::total_cmp);
        let figures = &line["disparity"];
        assert_eq!(figures["known"], 1.0, "{stem}");
        assert_eq!(figures["min"].as_f64(), Some(d[0] as f64), "{stem}");
        assert_eq!(
            figures["max"].as_f64(),
            Some(d[d.len() - 1] as f64),
            "{stem}"
        );
        let median = d[((d.len() - 1) as f64 * 0.5).round() as usize];
        assert_eq!(figures["median"].as_f64(), Some(median as f64), "{stem}");
        let model = line["seconds"]["model"].as_f64().unwrap();
        assert!(model > 0.0 && model <= line["seconds"]["total"].as_f64().unwrap());
    }
    assert_eq!(lines[3]["kind"], "summary");
    assert_eq!(lines[3]["frames"], 3);
}

#[test]
fn infer_errors_are_clear_and_exit_non_zero() {
    let tmp = scratch();
    let model = exported(tmp.path(), "errors.onnx", &["--max-disp", "32"]);
    let dir = tmp.path().join("errs");
    std::fs::create_dir_all(&dir).unwrap();
    let a = dir.join("a.png");
    image::RgbImage::new(64, 64).save(&a).unwrap();
    let b = dir.join("b.png");
    image::RgbImage::new(64, 72).save(&b).unwrap();
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not an image").unwrap();
    let zoo = dir.join("zoo");
    let z = Command::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../target/release/phasor-test-graphs"
    ))
    .arg(&zoo)
    .output()
    .expect("target/release/phasor-test-graphs is missing: build the workspace (scripts/test.sh)");
    assert!(z.status.success(), "phasor-test-graphs failed: {z:?}");
    let m = model.to_str().unwrap();
    let out = dir.join("o.pfm");
    let o = out.to_str().unwrap();
    let (a, b, junk) = (
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        junk.to_str().unwrap(),
    );
    let infer = |model, left, right, out| vec!["infer", "--model", model, left, right, "-o", out];
    let mut cases: Vec<(Vec<&str>, String)> = vec![
        (
            infer(m, "/no/l.png", a, o),
            "/no/l.png: no such image file".into(),
        ),
        (
            infer(m, junk, a, o),
            format!("{junk}: not a readable PNG, JPEG, BMP, TIFF or WebP image"),
        ),
        (infer(m, a, b, o), "is 64x64 but right".into()),
        (
            infer(m, a, a, "/no/dir/o.pfm"),
            "cannot write /no/dir/o.pfm".into(),
        ),
        (
            infer("/no/model.onnx", a, a, o),
            "cannot read model /no/model.onnx: no such file".into(),
        ),
    ];
    let conv = zoo.join("conv_stack.onnx");
    cases.push((
        infer(conv.to_str().unwrap(), a, a, o),
        "is not a PhasorNet export: its inputs are [x]".into(),
    ));
    for (args, want) in &cases {
        let r = phasor(args);
        let (_, err) = text(&r);
        assert_eq!(r.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(want.as_str()) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    assert!(!out.exists(), "a failed run left an output");
    // a custom-op model when the onnxruntime library cannot be found
    let r = Command::new(env!("CARGO_BIN_EXE_phasor"))
        .args(infer(m, a, a, o))
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert!(
        text(&r).1.contains(
            "ORT_DYLIB_PATH is set to `/nonexistent/libonnxruntime.so`, but no file is there"
        ),
        "{}",
        text(&r).1
    );
}

#[test]
fn check_certifies_agreement_and_fails_beyond_the_tolerance() {
    let tmp = scratch();
    let model = exported(tmp.path(), "check.onnx", &["--max-disp", "32"]);
    let m = model.to_str().unwrap();
    let o = phasor(&["check", "--model", m, "--size", "64x64"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        out.contains("model (tract)")
            && out.contains("disparity_quarter")
            && out.contains("certified"),
        "{out}"
    );
    // the default's d_init window: its volume, the model on one volume, and every custom node
    assert!(
        out.contains("peak choice `c2f/SoftArgmin")
            && out.contains("positions ambiguous")
            && out.contains("one volume")
            && out.contains("end to end")
            && out.contains("ChannelLayerNorm")
            && out.contains("every custom node agrees with its standard form"),
        "{out}"
    );
    // the paper's full soft-argmin makes no peak choice: nothing to split at
    let paper = exported(
        tmp.path(),
        "paper.onnx",
        &["--variant", "half-refine", "--max-disp", "32"],
    );
    let o = phasor(&[
        "check",
        "--model",
        paper.to_str().unwrap(),
        "--size",
        "64x64",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        !out.contains("peak choice") && !out.contains("one volume") && out.contains("certified"),
        "{out}"
    );
    // tract and onnxruntime round differently, so a zero tolerance must fail
    let o = phasor(&["check", "--model", m, "--size", "64x64", "--tolerance", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).0.contains("FAIL") && text(&o).1.contains("disagree beyond the tolerance"));
}

#[test]
fn bench_reports_latency_memory_and_the_op_breakdown_per_backend() {
    let tmp = scratch();
    let model = exported(tmp.path(), "bench.onnx", &[]);
    let json = tmp.path().join("bench.json");
    let o = phasor(&[
        "bench",
        "--model",
        model.to_str().unwrap(),
        "--size",
        "64x96",
        "--runs",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("tract/onnxruntime median latency"), "{out}");
    let reports: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let backends: Vec<&str> = reports
        .iter()
        .map(|r| r["backend"].as_str().unwrap())
        .collect();
    assert_eq!(backends, ["onnxruntime", "tract"]);
    for r in &reports {
        // onnxruntime's profile has shapes, so its passes are judged against STREAM's rates;
        // tract's has none, and its report leaves both out
        let rates = r["bandwidth"].as_array().unwrap();
        let passes = r["memory_bound"].as_array().unwrap();
        if r["backend"] == "onnxruntime" {
            let kernels: Vec<&str> = rates
                .iter()
                .map(|k| k["kernel"].as_str().unwrap())
                .collect();
            assert_eq!(kernels, ["copy", "scale", "add", "triad"]);
            let copy = rates[0]["gb_per_s"].as_f64().unwrap();
            assert!(passes.len() <= 5);
            for p in passes {
                let (ms, mb) = (p["ms"].as_f64().unwrap(), p["mb"].as_f64().unwrap());
                // its bytes at the copy rate take at least half its time
                assert!(
                    mb / 1e3 / copy >= 0.5 * ms / 1e3 * (1.0 - 1e-9),
                    "{p} at {copy} GB/s"
                );
            }
        } else {
            assert!(rates.is_empty() && passes.is_empty(), "{r}");
        }
        let runs: Vec<f64> = r["runs_ms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(runs.len(), 2);
        let (min, median, max) = (
            r["min_ms"].as_f64().unwrap(),
            r["median_ms"].as_f64().unwrap(),
            r["max_ms"].as_f64().unwrap(),
        );
        assert!(min > 0.0 && min <= median && median <= max, "{r}");
        // serde_json's default float parser may miss the last bit of a printed value
        let mean = (runs[0] + runs[1]) / 2.0;
        assert!(
            (median - mean).abs() <= 1e-12 * mean,
            "median {median} of {runs:?}"
        );
        // a 5.3M-parameter model in f32 is 21 MB: the peak is at least that, and far from GBs
        let rss = r["peak_rss_bytes"].as_f64().unwrap();
        assert!((21e6..2e9).contains(&rss), "peak RSS {rss}");
        // the counted FLOPs scale with the padded pixels (64x96 is already a multiple of 32):
        // scaled to 384x1248 they are the 570.96 of `phasor-export --summary` (576.07 before
        // UpsampleVolume and SoftArgmin replaced C2FCVR's interpolation and sums convs), which
        // prints two decimals: 0.01 is that rounding (0.005) with room for the JSON's float
        // formatting
        let gflops = r["gflops"].as_f64().unwrap();
        assert!(
            (gflops * 384.0 * 1248.0 / (64.0 * 96.0) - 570.96).abs() < 0.01,
            "{gflops}"
        );
        let kinds: std::collections::HashMap<String, f64> = r["by_kind"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p[0].as_str().unwrap().to_string(), p[1].as_f64().unwrap()))
            .collect();
        for kind in ["PhaseOnly (FFT)", "Dwt2/Idwt2 (wavelets)", "CDC3", "convs"] {
            assert!(
                kinds.get(kind).is_some_and(|t| *t > 0.0),
                "{kind} missing in {kinds:?}"
            );
        }
        let total = |key: &str| -> f64 {
            r[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p[1].as_f64().unwrap())
                .sum()
        };
        // both views split the same profiled run
        assert!((total("by_kind") - total("by_module")).abs() < 1e-6 * total("by_kind"));
        assert!((total("by_kind") - total("by_component")).abs() < 1e-6 * total("by_kind"));
        let mut parts: Vec<&str> = r["by_component"]
            .as_array()
            .unwrap()
            .iter()
            .map(|row| row[0].as_str().unwrap())
            .collect();
        parts.sort();
        assert_eq!(
            parts,
            ["CDGA", "PAT (FFT/IFFT)", "WQA (DWT/IDWT)", "backbone"]
        );
        // the reference: 10 Conv3x3 64->64 on a quarter of 64x96, 2 FLOPs per multiply-add
        let re = &r["reference"];
        let shape: Vec<u64> = re["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap())
            .collect();
        assert_eq!(shape, [1, 64, 16, 24]);
        let want = 2.0 * 10.0 * (64.0 * 64.0 * 9.0) * (16.0 * 24.0) / 1e9;
        assert!(
            (re["gflops"].as_f64().unwrap() - want).abs() < 1e-9 * want,
            "{re}"
        );
        assert!(re["median_ms"].as_f64().unwrap() > 0.0, "{re}");
        // the host rides along, so that no figure is read against another machine's
        let host = &r["host"];
        assert_eq!(
            host["arch"].as_str(),
            Some(std::env::consts::ARCH),
            "{host}"
        );
        assert!(host["logical_cpus"].as_u64().unwrap() >= 1, "{host}");
        let cpu = host["cpu"].as_str().unwrap();
        assert!(!cpu.is_empty(), "{host}");
        assert!(out.contains(&format!("  host: {cpu}")), "{out}");
    }
    assert!(out.contains("(the reference conv stack: "), "{out}");
    // progress goes to stderr as each run ends, so the JSON on the children's stdout stays clean
    for line in [
        "onnxruntime: run 2/2: ",
        "tract: run 2/2: ",
        "tract: timing the reference",
    ] {
        assert!(err.contains(line), "{line} not in {err}");
    }
    assert!(out.contains("of the reference's"), "{out}");
}

#[test]
fn bench_skips_the_profile_and_the_reference_when_asked() {
    let tmp = scratch();
    let model = exported(tmp.path(), "bench-lean.onnx", &[]);
    let json = tmp.path().join("lean.json");
    let o = phasor(&[
        "bench",
        "--model",
        model.to_str().unwrap(),
        "--size",
        "64x64",
        "--backend",
        "ort",
        "--runs",
        "1",
        "--no-profile",
        "--no-reference",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        !out.contains("reference") && !out.contains("profiled run"),
        "{out}"
    );
    let reports: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(reports.len(), 1);
    assert!(reports[0]["reference"].is_null(), "{}", reports[0]);
    assert!(reports[0]["by_kind"].as_array().unwrap().is_empty());
}

#[test]
fn bench_errors_are_clear() {
    let tmp = scratch();
    let o = phasor(&[
        "bench",
        "--model",
        tmp.path().join("absent.onnx").to_str().unwrap(),
    ]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(err.contains("absent.onnx: no such model file"), "{err}");
    let model = exported(tmp.path(), "bench-err.onnx", &[]);
    let o = phasor(&["bench", "--model", model.to_str().unwrap(), "--runs", "0"]);
    let (_, err) = text(&o);
    assert!(!o.status.success() && err.contains("--runs"), "{err}");
    let o = phasor(&["bench", "--model", model.to_str().unwrap(), "--size", "64"]);
    let (_, err) = text(&o);
    assert!(!o.status.success() && err.contains("is not HxW"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn color_maps_a_disparity_file_over_a_given_range() {
    let tmp = scratch();
    let dir = tmp.path();
    // a 64x64 ramp 0..63 px with one unknown pixel
    let mut data: Vec<f32> = (0..64 * 64).map(|i| (i % 64) as f32).collect();
    data[64 * 10 + 5] = f32::INFINITY;
    let gt = dir.join("gt.pfm");
    phasor_eval::formats::write_pfm(&gt, &phasor_eval::formats::Disparity::new(64, 64, data))
        .unwrap();
    let png = dir.join("gt.png");
    let o = phasor(&[
        "color",
        gt.to_str().unwrap(),
        png.to_str().unwrap(),
        "--range",
        "0:31",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(text(&o).1.contains("0.00 px (blue) to 31.00 px (red)"));
    let img = image::open(&png).unwrap().to_rgb8();
    let at = |x: u32, y: u32| img.get_pixel(x, y).0;
    assert_eq!(at(0, 0), phasor_cli::turbo(0.0));
    assert_eq!(at(31, 0), phasor_cli::turbo(1.0));
    assert_eq!(
        at(63, 0),
        phasor_cli::turbo(1.0),
        "above the range: the end colour"
    );
    assert_eq!(at(16, 3), phasor_cli::turbo(16.0 / 31.0));
    assert_eq!(at(5, 10), [0, 0, 0], "unknown pixels are black");
    // the colour bar: the map's own rows, then the bar, from blue to red across the width
    assert_eq!(img.width(), 64);
    assert!(img.height() > 64 + 10, "{}", img.height());
    let bar_row = 64 + 4;
    assert_eq!(at(6, bar_row), phasor_cli::turbo(0.0));
    assert_eq!(at(57, bar_row), phasor_cli::turbo(1.0));
    let o = phasor(&[
        "color",
        gt.to_str().unwrap(),
        png.to_str().unwrap(),
        "--no-legend",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let bare = image::open(&png).unwrap().to_rgb8();
    assert_eq!(bare.dimensions(), (64, 64));
    // without a range, the file's own 0.5% to 99.5% quantiles: a ramp keeps its ends, and one
    // speck far above it does not stretch the colours
    let o = phasor(&["color", gt.to_str().unwrap(), png.to_str().unwrap()]);
    assert!(
        text(&o).1.contains("0.00 px (blue) to 63.00 px (red)"),
        "{}",
        text(&o).1
    );
    let mut specked: Vec<f32> = (0..64 * 64).map(|i| (i % 64) as f32).collect();
    specked[100] = 900.0;
    let sp = dir.join("speck.pfm");
    phasor_eval::formats::write_pfm(&sp, &phasor_eval::formats::Disparity::new(64, 64, specked))
        .unwrap();
    let o = phasor(&["color", sp.to_str().unwrap(), png.to_str().unwrap()]);
    let err = text(&o).1;
    assert!(
        err.contains("0.00 px (blue) to 63.00 px (red)") && err.contains("1 pixels beyond"),
        "{err}"
    );

    for (range, message) in [
        ("9:3", "LO below HI"),
        ("3", "expected LO:HI"),
        ("a:b", "a:b"),
    ] {
        let o = phasor(&[
            "color",
            gt.to_str().unwrap(),
            png.to_str().unwrap(),
            "--range",
            range,
        ]);
        assert!(!o.status.success());
        assert!(text(&o).1.contains(message), "{range}: {}", text(&o).1);
    }
    let o = phasor(&[
        "color",
        dir.join("none.pfm").to_str().unwrap(),
        png.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).1.contains("none.pfm"),
        "{}",
        text(&o).1
    );
}

#[test]
fn openvino_runs_the_standard_export_and_refuses_the_custom_one() {
    let tmp = scratch();
    let dir = tmp.path();
    let standard = exported(
        dir,
        "standard.onnx",
        &["--max-disp", "32", "--ops", "standard"],
    );
    let custom = exported(dir, "custom.onnx", &["--max-disp", "32"]);
    let rgb = image::RgbImage::from_fn(70, 64, |x, y| {
        image::Rgb([(x * 7 % 256) as u8, (y * 5) as u8, ((x * y) % 251) as u8])
    });
    let (l, r) = (dir.join("l.png"), dir.join("r.png"));
    rgb.save(&l).unwrap();
    rgb.save(&r).unwrap();
    let infer = |model: &std::path::Path, backend: &str, out: &str| {
        phasor(&[
            "infer",
            "--model",
            model.to_str().unwrap(),
            "--backend",
            backend,
            l.to_str().unwrap(),
            r.to_str().unwrap(),
            "-o",
            dir.join(out).to_str().unwrap(),
        ])
    };
    let o = infer(&standard, "openvino", "ov.pfm");
    assert!(o.status.success(), "{}", text(&o).1);
    assert!(infer(&standard, "ort", "ort.pfm").status.success());
    let (a, b) = (
        phasor_eval::read_disparity(&dir.join("ov.pfm")).unwrap(),
        phasor_eval::read_disparity(&dir.join("ort.pfm")).unwrap(),
    );
    // float32 in both: the Rust cross-runtime tolerance, 1e-5 of the disparity's scale
    let scale = b.data.iter().fold(0f32, |m, v| m.max(v.abs()));
    let worst = a.data.iter().zip(&b.data).fold(0f32, |m, (x, y)| {
        // a NaN is an infinite error, not one that max() skips
        let d = (x - y).abs();
        if d.is_nan() {
            f32::INFINITY
        } else {
            m.max(d)
        }
    });
    assert!(
        worst <= 1e-5 * scale,
        "openvino vs onnxruntime: {worst} px of {scale}"
    );

    let o = infer(&custom, "openvino", "bad.pfm");
    assert!(!o.status.success());
    let err = text(&o).1;
    assert!(
        err.contains("custom.onnx") && err.contains("--ops standard"),
        "{err}"
    );
    assert!(!dir.join("bad.pfm").exists());

    let o = phasor(&[
        "check",
        "--model",
        custom.to_str().unwrap(),
        "--against",
        standard.to_str().unwrap(),
        "--size",
        "64x64",
        "--openvino",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(
        out.contains("standard (openvino)") && !out.contains("model (openvino)"),
        "{out}"
    );
}

#[test]
fn completions_complete_subcommands_and_flags_in_bash() {
    let o = phasor(&["completions", "bash"]);
    assert!(o.status.success(), "{}", text(&o).1);
    let dir = scratch();
    let script = dir.path().join("phasor.bash");
    std::fs::write(&script, &o.stdout).unwrap();
    // bash's completion protocol: the words so far, the index of the one being completed, then
    // the function the script registers for `phasor`
    let complete = |words: &str| {
        let n = words.split(' ').count() - 1;
        let line = format!(
            "source {}; COMP_WORDS=({words}); COMP_CWORD={n}; COMP_LINE='{words}'; \
             COMP_POINT=${{#COMP_LINE}}; _phasor phasor \"${{COMP_WORDS[$COMP_CWORD]}}\" \
             \"${{COMP_WORDS[$COMP_CWORD-1]}}\"; echo \"${{COMPREPLY[@]}}\"",
            script.display()
        );
        let o = Command::new("bash").arg("-c").arg(line).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    };
    assert_eq!(complete("phasor inf"), "infer");
    assert_eq!(complete("phasor infer --calib-u"), "--calib-unit");
    assert_eq!(complete("phasor models --j"), "--json");
    for shell in ["zsh", "fish", "powershell", "elvish"] {
        let o = phasor(&["completions", shell]);
        assert!(o.status.success() && o.stdout.len() > 1000, "{shell}");
    }
    let o = phasor(&["completions", "tcsh"]);
    assert!(!o.status.success() && text(&o).1.contains("possible values: bash"));
}

#[test]
fn every_flag_has_help_and_each_subcommand_its_own_limits() {
    let subcommands = [
        "export",
        "infer",
        "check",
        "eval",
        "synth",
        "color",
        "models",
        "depth",
        "rectify",
        "bench",
        "completions",
    ];
    for sub in subcommands {
        let o = phasor(&[sub, "-h"]);
        let (out, _) = text(&o);
        assert!(o.status.success(), "{sub}");
        // in the short help, an option or argument without a description stands alone on its line
        for line in out.lines() {
            let t = line.trim();
            let bare = (t.starts_with('-') || t.starts_with('<') || t.starts_with('['))
                && !t.contains("  ")
                && !t.starts_with("-h, --help");
            assert!(!bare, "{sub}: {line:?} has no help text");
        }
    }
    // the limits a subcommand checks, and not the others'
    let limits = |sub: &str| {
        let (out, _) = text(&phasor(&[sub, "--help"]));
        out.lines()
            .find(|l| l.starts_with("Limits"))
            .unwrap_or("")
            .to_string()
    };
    let depth = limits("depth");
    assert!(
        depth.contains("disparity files") && !depth.contains("--threads"),
        "{depth}"
    );
    let check = limits("check");
    assert!(
        check.contains("--tolerance") && !check.contains("synthetic"),
        "{check}"
    );
    let infer = limits("infer");
    assert!(
        infer.contains("MemAvailable") && !infer.contains("--tolerance"),
        "{infer}"
    );
    assert!(limits("synth").contains("synthetic scenes at most"));
}
