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
