//! Synthetic stereo pairs with exact ground truth, in the Middlebury layout:
//! `OUT/scene_NNN/{im0.png, im1.png, disp0GT.pfm, mask0nocc.png, calib.txt}`.
//!
//! A scene is a textured background plane at disparity `d_bg` and a few fronto-parallel
//! rectangles and discs at larger disparities (closer). Each object carries a continuous texture
//! (smooth value noise over stripes). The left image samples it at (x, y). The right image, at
//! pixel (x', y), shows the closest object that covers (x' + d, y) in the left view, sampled
//! there. The left disparity is exact at every pixel. A left pixel is non-occluded (255 in the
//! mask) when the right view at x - d shows the same object, and occluded (128) otherwise,
//! including when x - d falls outside the image.

use std::path::Path;

use crate::formats::{write_pfm, Disparity, FormatError};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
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

fn draw_scenes(
    out: &Path,
    count: usize,
    height: usize,
    width: usize,
    max_disp: f64,
    seed: u64,
) -> Result<(), FormatError> {
    let mut rng = Rng((seed ^ 0x5EED_CAFE).wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    for s in 0..count {
        let dir = out.join(format!("scene_{s:03}"));
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let scene = Scene::random(&mut rng, width as f64, height as f64, max_disp);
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
            phasor_graph::write_atomic(&p, &bytes).map_err(|e| io(&p, e))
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
        phasor_graph::write_atomic(&p, calib.as_bytes()).map_err(|e| io(&p, e))?;
    }
    Ok(())
}
