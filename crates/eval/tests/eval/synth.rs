//! Synthetic pairs: the ground truth maps each non-occluded left pixel onto the right image.

use phasor_eval::formats::{read_mask, read_pfm};

fn rgb(p: &std::path::Path) -> (usize, Vec<f32>) {
    let img = image::open(p).unwrap().to_rgb8();
    (
        img.width() as usize,
        img.into_raw().into_iter().map(|v| v as f32).collect(),
    )
}

/// Mean |L(x, y) - R(x - d - offset, y)| over non-occluded pixels, R linearly interpolated.
fn photometric_error(dir: &std::path::Path, offset: f32) -> (f64, usize) {
    let (w, l) = rgb(&dir.join("im0.png"));
    let (_, r) = rgb(&dir.join("im1.png"));
    let d = read_pfm(&dir.join("disp0GT.pfm")).unwrap();
    let (_, _, nocc) = read_mask(&dir.join("mask0nocc.png"), |v| v == 255).unwrap();
    let (mut sum, mut n) = (0f64, 0usize);
    for y in 0..d.height {
        for x in 0..w {
            let i = y * w + x;
            let xr = x as f32 - d.data[i] - offset;
            if !nocc[i] || xr < 0.0 || xr >= (w - 1) as f32 {
                continue;
            }
            let (x0, f) = (xr.floor() as usize, xr - xr.floor());
            for c in 0..3 {
                let rv = r[(y * w + x0) * 3 + c] * (1.0 - f) + r[(y * w + x0 + 1) * 3 + c] * f;
                sum += (l[i * 3 + c] - rv).abs() as f64;
            }
            n += 3;
        }
    }
    (sum / n as f64, n / 3)
}

#[test]
fn ground_truth_aligns_the_views() {
    let scratch = tempfile::tempdir().unwrap();
    let out = scratch.path().join("a");
    phasor_eval::synth::generate(&out, 3, 96, 160, 40.0, 1).unwrap();
    for s in 0..3 {
        let dir = out.join(format!("scene_{s:03}"));
        let (exact, n) = photometric_error(&dir, 0.0);
        let (off, _) = photometric_error(&dir, 2.0);
        println!("scene {s}: {n} non-occluded pixels, error {exact:.2} at the truth, {off:.2} two pixels off");
        assert!(n > 96 * 160 / 2, "most pixels are visible in both views");
        // 8-bit rounding of both views (0.5 each) and linear interpolation of textures smooth over
        // >= 3-px cells; measured 0.4-0.6, and 17-31 two pixels off
        assert!(exact < 1.5, "scene {s}: {exact}");
        assert!(
            off > 4.0 * exact,
            "scene {s}: a wrong disparity must match worse ({off} vs {exact})"
        );
    }
    // the same seed, the same files
    let again = scratch.path().join("b");
    phasor_eval::synth::generate(&again, 1, 96, 160, 40.0, 1).unwrap();
    for f in ["im0.png", "im1.png", "disp0GT.pfm", "mask0nocc.png"] {
        assert_eq!(
            std::fs::read(out.join("scene_000").join(f)).unwrap(),
            std::fs::read(again.join("scene_000").join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn scenes_differ_by_seed_and_index_and_keep_their_disparity_range() {
    let scratch = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        scratch.path().join("a"),
        scratch.path().join("b"),
        scratch.path().join("c"),
    );
    let max_disp = 64.0;
    // seeds 0, 1 and 2: a seed mix that dropped a low bit, or or-ed the seed into a constant
    // whose low bits are set, would repeat scenes
    phasor_eval::synth::generate(&a, 3, 48, 80, max_disp, 0).unwrap();
    phasor_eval::synth::generate(&b, 1, 48, 80, max_disp, 1).unwrap();
    phasor_eval::synth::generate(&c, 1, 48, 80, max_disp, 2).unwrap();
    let read = |dir: &std::path::Path, s: usize| {
        let d = dir.join(format!("scene_{s:03}"));
        (
            std::fs::read(d.join("im0.png")).unwrap(),
            read_pfm(&d.join("disp0GT.pfm")).unwrap(),
        )
    };
    let scenes: Vec<_> = (0..3)
        .map(|s| read(&a, s))
        .chain([read(&b, 0), read(&c, 0)])
        .collect();
    for i in 0..scenes.len() {
        for j in i + 1..scenes.len() {
            assert_ne!(
                scenes[i].0, scenes[j].0,
                "scenes {i} and {j} share their left view"
            );
        }
        // the background lies in [2, max/4), objects in (background + 2, 0.9 max)
        let d = &scenes[i].1.data;
        let (lo, hi) = d
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(
            lo >= 2.0 && lo < max_disp as f32 / 4.0,
            "scene {i}: background at {lo}"
        );
        assert!(
            hi > lo + 2.0 && hi < 0.9 * max_disp as f32,
            "scene {i}: nearest at {hi}"
        );
    }
}

#[test]
fn pixels_whose_match_falls_off_the_right_view_are_occluded() {
    let scratch = tempfile::tempdir().unwrap();
    phasor_eval::synth::generate(scratch.path(), 2, 40, 72, 48.0, 3).unwrap();
    for s in 0..2 {
        let dir = scratch.path().join(format!("scene_{s:03}"));
        let d = read_pfm(&dir.join("disp0GT.pfm")).unwrap();
        let mask = image::open(dir.join("mask0nocc.png"))
            .unwrap()
            .to_luma8()
            .into_raw();
        let (mut off, mut visible) = (0, 0);
        for (i, &m) in mask.iter().enumerate() {
            assert!(m == 255 || m == 128, "scene {s}: mask value {m}");
            if ((i % d.width) as f32) < d.data[i] {
                assert_eq!(
                    m, 128,
                    "scene {s}: pixel {i} matches x < 0 in the right view"
                );
                off += 1;
            }
            visible += (m == 255) as usize;
        }
        assert!(
            off >= 2 * d.height,
            "scene {s}: the background's left band is {off} px"
        );
        assert!(visible > d.data.len() / 2, "scene {s}: {visible} visible");
    }
}

#[test]
fn a_failed_run_leaves_the_output_folder_as_it_found_it() {
    let scratch = tempfile::tempdir().unwrap();
    // zero rows cannot be encoded: the run fails after it made its staging folder
    let fresh = scratch.path().join("fresh");
    assert!(phasor_eval::synth::generate(&fresh, 1, 0, 16, 8.0, 1).is_err());
    assert!(!fresh.exists(), "a folder the run made is removed");
    let kept = scratch.path().join("kept");
    std::fs::create_dir(&kept).unwrap();
    assert!(phasor_eval::synth::generate(&kept, 1, 0, 16, 8.0, 1).is_err());
    assert!(kept.is_dir(), "a folder that was there stays");
    assert_eq!(
        std::fs::read_dir(&kept).unwrap().count(),
        0,
        "and holds nothing new"
    );
    // no scenes asked: the folder is made, empty
    let none = scratch.path().join("none");
    phasor_eval::synth::generate(&none, 0, 16, 16, 8.0, 1).unwrap();
    assert!(none.is_dir());
}
