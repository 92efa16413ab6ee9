//! Synthetic stereo pairs with exact ground truth, in the Middlebury layout:
//! `OUT/scene_NNN/{im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt}`.
//!
//! A scene is a textured background plane at disparity `d_bg` and a few fronto-parallel
//! rectangles and discs at larger disparities (closer). Each object carries a continuous texture
//! (smooth value noise over stripes). For a maximum disparity D, `d_bg` is uniform in [2, D/4);
//! 2 to 4 objects follow, rectangle and disc in turn, each at a disparity uniform in
//! [d_bg + 2, 0.9 D). A rectangle's corner lies in the top-left 70% of the image and its sides are
//! 15-40% of the width and height; a disc's centre lies anywhere, its radius 10-30% of the height.
//! A texture has lattice cells of 3-9 px, a colour of 0.4-1 per channel and stripes of 0.2-0.9
//! rad/px. The left image samples it at (x, y). The right image, at
//! pixel (x', y), shows the closest object that covers (x' + d, y) in the left view, sampled
//! there. The left disparity is exact at every pixel. A left pixel is non-occluded (255 in the
//! mask) when the right view at x - d shows the same object, and occluded (128) otherwise,
//! including when x - d falls outside the image.

use std::path::Path;

use phasor_io::XorShift;

use crate::formats::{write_pfm, Disparity, FormatError};

struct Rng(XorShift);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0.unit_f64()
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

enum Shape {
    Rect { x0: f64, y0: f64, x1: f64, y1: f64 },
    Disc { cx: f64, cy: f64, r: f64 },
    Everywhere,
}

struct Object {
    shape: Shape,
    disparity: f64,
    texture: Texture,
}

/// Value noise on a lattice with bilinear interpolation, plus stripes: continuous in (u, v).
struct Texture {
    seed: u64,
    cell: f64,
    colour: [f64; 3],
    stripe: f64,
}

fn hash(seed: u64, i: i64, j: i64) -> f64 {
    let mut h = seed
        ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

impl Texture {
    fn sample(&self, u: f64, v: f64) -> [f64; 3] {
        let (gu, gv) = (u / self.cell, v / self.cell);
        let (i, j) = (gu.floor() as i64, gv.floor() as i64);
        let (fu, fv) = (gu - i as f64, gv - j as f64);
        let n = hash(self.seed, i, j) * (1.0 - fu) * (1.0 - fv)
            + hash(self.seed, i + 1, j) * fu * (1.0 - fv)
            + hash(self.seed, i, j + 1) * (1.0 - fu) * fv
            + hash(self.seed, i + 1, j + 1) * fu * fv;
        let s = 0.5 + 0.5 * (u * self.stripe + v * 0.37 * self.stripe).sin();
        let t = 0.65 * n + 0.35 * s;
        [
            self.colour[0] * t * 255.0,
            self.colour[1] * t * 255.0,
            self.colour[2] * t * 255.0,
        ]
    }
}

impl Object {
    fn covers(&self, x: f64, y: f64) -> bool {
        match self.shape {
            Shape::Rect { x0, y0, x1, y1 } => x >= x0 && x < x1 && y >= y0 && y < y1,
            Shape::Disc { cx, cy, r } => (x - cx).powi(2) + (y - cy).powi(2) < r * r,
            Shape::Everywhere => true,
        }
    }
}

struct Scene {
    objects: Vec<Object>,
}

impl Scene {
    fn random(rng: &mut Rng, w: f64, h: f64, max_disp: f64) -> Scene {
        let texture = |rng: &mut Rng| Texture {
            seed: (rng.next() * 1e15) as u64,
            cell: rng.range(3.0, 9.0),
            colour: [
                rng.range(0.4, 1.0),
                rng.range(0.4, 1.0),
                rng.range(0.4, 1.0),
            ],
            stripe: rng.range(0.2, 0.9),
        };
        let bg = rng.range(2.0, max_disp * 0.25);
        let mut objects = vec![Object {
            shape: Shape::Everywhere,
            disparity: bg,
            texture: texture(rng),
        }];
        let count = 2 + (rng.next() * 3.0) as usize;
        for k in 0..count {
            let d = rng.range(bg + 2.0, max_disp * 0.9);
            let shape = if k % 2 == 0 {
                let (x0, y0) = (rng.range(0.0, w * 0.7), rng.range(0.0, h * 0.7));
                Shape::Rect {
                    x0,
                    y0,
                    x1: x0 + rng.range(w * 0.15, w * 0.4),
                    y1: y0 + rng.range(h * 0.15, h * 0.4),
                }
            } else {
                Shape::Disc {
                    cx: rng.range(0.0, w),
                    cy: rng.range(0.0, h),
                    r: rng.range(h * 0.1, h * 0.3),
                }
            };
            objects.push(Object {
                shape,
                disparity: d,
                texture: texture(rng),
            });
        }
        Scene { objects }
    }

    /// The closest object covering left-view point (x, y).
    fn front_left(&self, x: f64, y: f64) -> usize {
        let mut best = 0;
        for (i, o) in self.objects.iter().enumerate() {
            if o.covers(x, y) && o.disparity > self.objects[best].disparity {
                best = i;
            }
        }
        best
    }

    /// The closest object seen at right-view point (x', y): it covers (x' + d, y) in the left view.
    fn front_right(&self, xr: f64, y: f64) -> usize {
        let mut best = 0;
        for (i, o) in self.objects.iter().enumerate() {
            if o.covers(xr + o.disparity, y) && o.disparity > self.objects[best].disparity {
                best = i;
            }
        }
        best
    }
}

fn io(path: &Path, error: std::io::Error) -> FormatError {
    FormatError::Write {
        path: path.to_path_buf(),
        error,
    }
}

/// Writes `count` scenes of `height` x `width` under `out`, deterministic in `seed`, all or
/// nothing: the scenes are drawn into a staging folder inside `out` and moved into place (over
/// scenes of the same names) only once every one is written.
pub fn generate(
    out: &Path,
    count: usize,
    height: usize,
    width: usize,
    max_disp: f64,
    seed: u64,
) -> Result<(), FormatError> {
    let created = !out.exists();
    let staging = out.join(format!(".synth-staging-{}", std::process::id()));
    std::fs::create_dir_all(&staging).map_err(|e| io(&staging, e))?;
    let result = draw_scenes(&staging, count, height, width, max_disp, seed).and_then(|()| {
        for s in 0..count {
            let name = format!("scene_{s:03}");
            let dest = out.join(&name);
            if dest.is_dir() {
                std::fs::remove_dir_all(&dest).map_err(|e| io(&dest, e))?;
            }
            std::fs::rename(staging.join(&name), &dest).map_err(|e| io(&dest, e))?;
        }
        Ok(())
    });
    let _ = std::fs::remove_dir_all(&staging);
    if result.is_err() && created {
        let _ = std::fs::remove_dir(out);
    }
    result
}

/// One scene drawn: the left and right views as interleaved RGB bytes, the left disparity and
/// its non-occlusion mask (255 seen in both views, 128 occluded), row-major.
pub struct Rendered {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub disparity: Vec<f32>,
    pub mask: Vec<u8>,
}

/// The first scene that [`generate`] writes for `seed` (its `scene_000`), in memory.
pub fn scene(height: usize, width: usize, max_disp: f64, seed: u64) -> Rendered {
    let scene = Scene::random(
        &mut scene_stream(seed),
        width as f64,
        height as f64,
        max_disp,
    );
    render(&scene, height, width)
}

fn scene_stream(seed: u64) -> Rng {
    Rng(XorShift::new(
        (seed ^ 0x5EED_CAFE).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    ))
}

fn render(scene: &Scene, height: usize, width: usize) -> Rendered {
    let (mut im0, mut im1) = (vec![0u8; width * height * 3], vec![0u8; width * height * 3]);
    let mut disp = vec![0f32; width * height];
    let mut mask = vec![0u8; width * height];
    for y in 0..height {
        for x in 0..width {
            let (fx, fy) = (x as f64, y as f64);
            let o = scene.front_left(fx, fy);
            let obj = &scene.objects[o];
            let c = obj.texture.sample(fx, fy);
            let i = y * width + x;
            for k in 0..3 {
                im0[3 * i + k] = c[k].round().clamp(0.0, 255.0) as u8;
            }
            disp[i] = obj.disparity as f32;
            let xr = fx - obj.disparity;
            mask[i] = if xr >= 0.0 && scene.front_right(xr, fy) == o {
                255
            } else {
                128
            };
            let r = scene.front_right(fx, fy);
            let ro = &scene.objects[r];
            let c = ro.texture.sample(fx + ro.disparity, fy);
            for k in 0..3 {
                im1[3 * i + k] = c[k].round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Rendered {
        left: im0,
        right: im1,
        disparity: disp,
        mask,
    }
}

fn draw_scenes(
    out: &Path,
    count: usize,
    height: usize,
    width: usize,
    max_disp: f64,
    seed: u64,
) -> Result<(), FormatError> {
    let mut rng = scene_stream(seed);
    for s in 0..count {
        let dir = out.join(format!("scene_{s:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let scene = Scene::random(&mut rng, width as f64, height as f64, max_disp);
        let Rendered {
            left: im0,
            right: im1,
            disparity: disp,
            mask,
        } = render(&scene, height, width);
        let save_png = |name: &str,
                        data: Vec<u8>,
                        colour: image::ExtendedColorType|
         -> Result<(), FormatError> {
            let p = dir.join(name);
            let mut bytes = Vec::new();
            image::codecs::png::PngEncoder::new(&mut bytes)
                .write_image(&data, width as u32, height as u32, colour)
                .map_err(|e| FormatError::Invalid {
                    path: p.clone(),
                    message: e.to_string(),
                })?;
            phasor_io::write_atomic(&p, &bytes).map_err(|e| io(&p, e))
        };
        use image::ImageEncoder;
        save_png("im0.png", im0, image::ExtendedColorType::Rgb8)?;
        save_png("im1.png", im1, image::ExtendedColorType::Rgb8)?;
        save_png("mask0nocc.png", mask, image::ExtendedColorType::L8)?;
        write_pfm(
            &dir.join("disp0GT.pfm"),
            &Disparity::new(width, height, disp),
        )?;
        let calib = format!(
            "cam0=[1000 0 {cx} ; 0 1000 {cy} ; 0 0 1]\ncam1=[1000 0 {cx} ; 0 1000 {cy} ; 0 0 1]\ndoffs=0\nbaseline=100\nwidth={width}\nheight={height}\nndisp={}\n",
            max_disp.ceil() as usize,
            cx = width as f64 / 2.0,
            cy = height as f64 / 2.0
        );
        let p = dir.join("calib.txt");
        phasor_io::write_atomic(&p, calib.as_bytes()).map_err(|e| io(&p, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mean, variance, the largest deviation of 16 equal buckets from 1/16, and the lag-1
    /// correlation of `xs`, which should be uniform on [0, 1).
    fn uniformity(xs: &[f64]) -> (f64, f64, f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let mut buckets = [0usize; 16];
        for x in xs {
            assert!((0.0..1.0).contains(x), "{x} is outside [0, 1)");
            buckets[(x * 16.0) as usize] += 1;
        }
        let worst = buckets
            .iter()
            .map(|&b| (b as f64 / n - 1.0 / 16.0).abs())
            .fold(0.0, f64::max);
        let lag1 = xs
            .windows(2)
            .map(|p| (p[0] - mean) * (p[1] - mean))
            .sum::<f64>()
            / (n - 1.0)
            / var;
        (mean, var, worst, lag1)
    }

    // For 40,000 uniform draws the standard errors are 0.0014 (mean), 0.0004 (variance), 0.0012
    // (a bucket's share) and 0.005 (correlation): each bound is about four of them.
    fn assert_uniform(what: &str, xs: &[f64]) {
        let (mean, var, worst, lag1) = uniformity(xs);
        assert!((mean - 0.5).abs() < 0.006, "{what}: mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.0017, "{what}: variance {var}");
        assert!(worst < 0.005, "{what}: a bucket is {worst} off 1/16");
        assert!(lag1.abs() < 0.02, "{what}: neighbours correlate by {lag1}");
    }

    #[test]
    fn the_generator_is_uniform_and_uncorrelated() {
        for seed in [1u64, 0x5EED_CAFE, u64::MAX] {
            let mut rng = Rng(XorShift::new(seed));
            let xs: Vec<f64> = (0..40_000).map(|_| rng.next()).collect();
            assert_uniform(&format!("seed {seed}"), &xs);
            let ys: Vec<f64> = (0..40_000)
                .map(|_| (rng.range(3.0, 9.0) - 3.0) / 6.0)
                .collect();
            assert_uniform(&format!("range, seed {seed}"), &ys);
        }
    }

    #[test]
    fn the_lattice_hash_is_uniform_uncorrelated_and_seeded() {
        for seed in [0u64, 42] {
            // row by row, so the lag-1 correlation is that of horizontal neighbours
            let xs: Vec<f64> = (-100..100)
                .flat_map(|j| (-100..100).map(move |i| hash(seed, i, j)))
                .collect();
            assert_uniform(&format!("seed {seed}"), &xs);
            let cols: Vec<f64> = (-100..100)
                .flat_map(|i| (-100..100).map(move |j| hash(seed, i, j)))
                .collect();
            assert_uniform(&format!("columns, seed {seed}"), &cols);
        }
        let same = (0..1000)
            .filter(|&i| hash(1, i, 3) == hash(2, i, 3))
            .count();
        assert!(same < 5, "{same} of 1000 values equal under two seeds");
    }

    #[test]
    fn shapes_cover_half_open_rectangles_and_open_discs() {
        let rect = Shape::Rect {
            x0: 2.0,
            y0: 3.0,
            x1: 5.0,
            y1: 7.0,
        };
        let disc = Shape::Disc {
            cx: 10.0,
            cy: 4.0,
            r: 3.0,
        };
        let object = |shape| Object {
            shape,
            disparity: 1.0,
            texture: texture(),
        };
        let (rect, disc) = (object(rect), object(disc));
        for (x, y, inside) in [
            (2.0, 3.0, true),
            (4.999, 6.999, true),
            (5.0, 5.0, false),
            (3.0, 7.0, false),
            (1.999, 5.0, false),
            (3.0, 2.999, false),
        ] {
            assert_eq!(rect.covers(x, y), inside, "rect at ({x}, {y})");
        }
        for (x, y, inside) in [
            (10.0, 4.0, true),
            (12.999, 4.0, true),
            (10.0, 1.001, true),
            (13.0, 4.0, false),
            (10.0, 7.0, false),
            (12.2, 6.2, false), // inside the bounding square, outside the disc
            (7.5, 2.5, true),
        ] {
            assert_eq!(disc.covers(x, y), inside, "disc at ({x}, {y})");
        }
        assert!(object(Shape::Everywhere).covers(-1e9, 1e9));
    }

    #[test]
    fn the_nearest_covering_object_is_seen_in_each_view() {
        let object = |shape, disparity| Object {
            shape,
            disparity,
            texture: texture(),
        };
        // background at 2 px; a far box at 5 px over x in [10, 20); a near one at 9 px over [15, 30)
        let scene = Scene {
            objects: vec![
                object(Shape::Everywhere, 2.0),
                object(
                    Shape::Rect {
                        x0: 10.0,
                        y0: 0.0,
                        x1: 20.0,
                        y1: 9.0,
                    },
                    5.0,
                ),
                object(
                    Shape::Rect {
                        x0: 15.0,
                        y0: 0.0,
                        x1: 30.0,
                        y1: 9.0,
                    },
                    9.0,
                ),
            ],
        };
        let left: Vec<usize> = [5.0, 12.0, 17.0, 25.0, 35.0]
            .map(|x| scene.front_left(x, 1.0))
            .to_vec();
        assert_eq!(left, [0, 1, 2, 2, 0]);
        assert_eq!(scene.front_left(12.0, 10.0), 0, "below both boxes");
        // the right view sees an object at x' when it covers x' + d in the left view
        let right: Vec<usize> = [3.0, 5.5, 8.0, 16.0, 21.0, 29.0]
            .map(|x| scene.front_right(x, 1.0))
            .to_vec();
        assert_eq!(right, [0, 1, 2, 2, 0, 0]);
    }

    fn texture() -> Texture {
        Texture {
            seed: 77,
            cell: 4.3,
            colour: [0.9, 0.5, 0.7],
            stripe: 0.6,
        }
    }

    #[test]
    fn textures_are_continuous_across_cells_and_one_colour_scaled() {
        let t = texture();
        // across every lattice line, value noise and stripes both join: the ground truth is exact
        // to sub-pixel shifts only if the texture has no jumps
        for k in -6..6 {
            for v in [0.3, 7.9, 13.0] {
                let u = k as f64 * t.cell;
                let (a, b) = (t.sample(u - 1e-9, v), t.sample(u + 1e-9, v));
                let (c, d) = (t.sample(v, u - 1e-9), t.sample(v, u + 1e-9));
                for ch in 0..3 {
                    assert!((a[ch] - b[ch]).abs() < 1e-5, "u = {u}: {a:?} vs {b:?}");
                    assert!((c[ch] - d[ch]).abs() < 1e-5, "v = {u}: {c:?} vs {d:?}");
                }
            }
        }
        // one brightness in [0, 1] scales the colour; it uses its range
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for i in 0..4000 {
            let (u, v) = (i as f64 * 0.731 % 97.0, i as f64 * 0.377 % 53.0);
            let c = t.sample(u, v);
            let b = c[0] / (t.colour[0] * 255.0);
            assert!((0.0..=1.0).contains(&b), "brightness {b}");
            for ch in 1..3 {
                assert!((c[ch] / (t.colour[ch] * 255.0) - b).abs() < 1e-12, "{c:?}");
            }
            (lo, hi) = (lo.min(b), hi.max(b));
        }
        assert!(lo < 0.25 && hi > 0.75, "brightness spans only {lo}..{hi}");
    }

    #[test]
    fn the_texture_is_lattice_noise_of_its_cell_over_its_stripes() {
        // brightness 0.65 n + 0.35 s: n the bilinear lattice noise, equal to the hash at the
        // lattice points (u, v) = (i, j) * cell; s = 0.5 + 0.5 sin(stripe * (u + 0.37 v))
        let t = texture();
        let flat = Texture {
            stripe: 0.0,
            ..texture()
        };
        for i in -5..5 {
            for j in -5..5 {
                let (u, v) = (i as f64 * t.cell, j as f64 * t.cell);
                let n = flat.sample(u, v)[0] / (t.colour[0] * 255.0);
                let want = 0.65 * hash(t.seed, i, j) + 0.35 * 0.5;
                assert!((n - want).abs() < 1e-12, "({i}, {j}): {n} != {want}");
                let b = t.sample(u, v)[0] / (t.colour[0] * 255.0);
                let s = 0.5 + 0.5 * (t.stripe * (u + 0.37 * v)).sin();
                assert!((b - (0.65 * hash(t.seed, i, j) + 0.35 * s)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn scenes_draw_every_parameter_across_its_documented_range() {
        // the module's description: a background in [2, D/4), 2-4 objects alternating
        // rectangle and disc, each in [background + 2, 0.9 D); rectangles from the top-left
        // 70% with sides of 15-40%, discs anywhere with radii of 10-30% of the height; textures
        // of cells 3-9 px, colours 0.4-1 and stripes of 0.2-0.9 rad/px
        let (w, h, max_disp) = (320.0, 200.0, 128.0);
        let mut rng = Rng(XorShift::new(0x5CE7E5));
        let mut seen: std::collections::BTreeMap<&str, (f64, f64, Vec<f64>)> = Default::default();
        let mut note = |name: &'static str, lo: f64, hi: f64, v: f64| {
            seen.entry(name).or_insert((lo, hi, Vec::new())).2.push(v)
        };
        let mut counts = [0usize; 6];
        let (mut seeds, mut textures) = (std::collections::BTreeSet::new(), 0);
        for _ in 0..3000 {
            let scene = Scene::random(&mut rng, w, h, max_disp);
            assert!(matches!(scene.objects[0].shape, Shape::Everywhere));
            let bg = scene.objects[0].disparity;
            note("background disparity", 2.0, max_disp / 4.0, bg);
            counts[(scene.objects.len() - 1).min(5)] += 1;
            for (k, o) in scene.objects.iter().enumerate().skip(1) {
                let span = 0.9 * max_disp - bg - 2.0;
                note(
                    "object disparity over its range",
                    0.0,
                    1.0,
                    (o.disparity - bg - 2.0) / span,
                );
                match (&o.shape, k % 2) {
                    (Shape::Rect { x0, y0, x1, y1 }, 1) => {
                        note("rectangle x0 / w", 0.0, 0.7, x0 / w);
                        note("rectangle y0 / h", 0.0, 0.7, y0 / h);
                        note("rectangle width / w", 0.15, 0.4, (x1 - x0) / w);
                        note("rectangle height / h", 0.15, 0.4, (y1 - y0) / h);
                    }
                    (Shape::Disc { cx, cy, r }, 0) => {
                        note("disc cx / w", 0.0, 1.0, cx / w);
                        note("disc cy / h", 0.0, 1.0, cy / h);
                        note("disc r / h", 0.1, 0.3, r / h);
                    }
                    _ => panic!("object {k} is not a {}", ["disc", "rectangle"][k % 2]),
                }
            }
            for o in &scene.objects {
                let t = &o.texture;
                seeds.insert(t.seed);
                textures += 1;
                note("texture cell", 3.0, 9.0, t.cell);
                note("texture stripe", 0.2, 0.9, t.stripe);
                for c in t.colour {
                    note("texture colour", 0.4, 1.0, c);
                }
            }
        }
        // 3000 scenes: each count about 1000 times; each range's ends within 2% of it (missed
        // with probability 0.98^n for n >= 3000 draws, below 1e-26), and the mean of a uniform
        // draw within 3% of the range of its middle (5.7 standard deviations at n = 3000)
        assert_eq!(counts[0] + counts[1] + counts[5], 0, "{counts:?}");
        assert!(counts[2..5].iter().all(|&c| c > 850), "{counts:?}");
        for (name, (lo, hi, vs)) in &seen {
            let (min, max) = vs
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            let mean = vs.iter().sum::<f64>() / vs.len() as f64;
            let margin = 0.02 * (hi - lo);
            assert!(
                min >= *lo && max < *hi && min < lo + margin && max > hi - margin,
                "{name}: drawn in {min}..{max}, documented {lo}..{hi}"
            );
            assert!(
                (mean - (lo + hi) / 2.0).abs() < 0.03 * (hi - lo),
                "{name}: mean {mean} of a uniform draw in {lo}..{hi}"
            );
        }
        // every texture its own noise
        assert!(
            seeds.len() > textures * 99 / 100,
            "{} seeds for {textures} textures",
            seeds.len()
        );
    }
}
