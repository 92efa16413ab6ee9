//! What the command-line tools share: reading image pairs and running a PhasorNet export on them.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use ndarray::{Array4, ArrayD};
use phasor_eval::Disparity;
use phasor_runtime::{Backend, Options, Session};

pub mod bandwidth;
pub mod bench;
pub mod camera;
pub mod certificate;
pub mod colour;
pub mod commands;
pub mod host;
pub mod limits;
pub mod pairs;
pub mod version;

pub use colour::turbo;

/// The image files the tools read, by extension (for folders of frames).
pub const IMAGE_EXTENSIONS: [&str; 7] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff", "webp"];

/// An image as float32 [1, 3, H, W] RGB in 0..255. PNG, JPEG, BMP, TIFF or WebP, 8 or 16 bit,
/// gray, RGB or RGBA
/// (gray is replicated, alpha dropped, 16-bit scaled to 0..255). Its size is checked against
/// [`limits::check_model_input`] before it is decoded.
pub fn read_rgb(path: &Path) -> anyhow::Result<Array4<f32>> {
    read_rgb_within(path, limits::check_model_input)
}

/// [`read_rgb`] for an image no model runs on (`phasor depth --left`, the point cloud's
/// colours): any size up to [`limits::MAX_SIDE`] a side, converted as the model's inputs are, so
/// that a cloud gets the colours `infer --ply` gives it.
pub fn read_colours(path: &Path) -> anyhow::Result<Array4<f32>> {
    read_rgb_within(path, limits::check_sides)
}

/// A bar over `len` items on stderr (where stderr is a terminal; indicatif draws nothing
/// otherwise), or none with `quiet`.
pub fn progress(len: usize, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} {msg} [{elapsed_precise}, {eta} left]",
        )
        .expect("template"),
    );
    bar
}

/// An image file's size (width, height) from its header alone, where it is a regular file whose
/// format the image crate knows; None otherwise, and reading it later gives the error.
pub fn image_size(path: &Path) -> Option<(usize, usize)> {
    if !path.metadata().ok()?.is_file() {
        return None;
    }
    let reader = image::ImageReader::open(path)
        .ok()?
        .with_guessed_format()
        .ok()?;
    let (w, h) = reader.into_dimensions().ok()?;
    Some((w as usize, h as usize))
}

/// Reads the header, lets `check` refuse the size, and only then decodes.
fn read_rgb_within(
    path: &Path,
    check: impl Fn(&str, usize, usize) -> anyhow::Result<()>,
) -> anyhow::Result<Array4<f32>> {
    let bytes = match phasor_io::read_input(path, phasor_eval::formats::MAX_FILE_BYTES) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("{}: no such image file", path.display())
        }
        Err(e) if path.is_dir() => bail!("{}: {e}, not an image file", path.display()),
        Err(e) => bail!("cannot read image {}: {e}", path.display()),
    };
    let open = || -> anyhow::Result<image::ImageReader<std::io::Cursor<&[u8]>>> {
        image::ImageReader::new(std::io::Cursor::new(&bytes[..]))
            .with_guessed_format()
            .with_context(|| format!("cannot read {}", path.display()))
    };
    let (w, h) = open()?.into_dimensions().with_context(|| {
        format!(
            "{}: not a readable PNG, JPEG, BMP, TIFF or WebP image",
            path.display()
        )
    })?;
    let (w, h) = (w as usize, h as usize);
    check(&format!("image {}", path.display()), h, w)?;
    let img = open()?.decode().with_context(|| {
        format!(
            "{}: not a readable PNG, JPEG, BMP, TIFF or WebP image",
            path.display()
        )
    })?;
    let rgb = img.to_rgb32f();
    let raw = rgb.into_raw();
    let mut out = Array4::<f32>::zeros((1, 3, h, w));
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                out[[0, c, y, x]] = raw[(y * w + x) * 3 + c] * 255.0;
            }
        }
    }
    Ok(out)
}

/// Writes every file atomically or none of them, with an error naming the file that failed.
pub fn write_all_or_nothing(files: &[(&Path, &[u8])]) -> anyhow::Result<()> {
    phasor_io::write_atomic_all(files).map_err(|(p, e)| {
        let none = if files.len() > 1 {
            " (nothing was written)"
        } else {
            ""
        };
        anyhow::anyhow!("cannot write {}: {e}{none}", p.display())
    })
}

/// Encodes `g` and writes it atomically to `path`, first removing what killed writers left there.
pub fn save_model(g: &phasor_graph::Graph, path: &Path) -> anyhow::Result<()> {
    let bytes = g.to_bytes()?;
    phasor_io::remove_stale_temporaries(path);
    phasor_io::write_atomic(path, &bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// A pair read from its files and checked, ready for [`Stereo::run_pair`].
pub struct Pair {
    pub left: Array4<f32>,
    pub right: Array4<f32>,
    /// Whether the views look swapped ([`pairs::looks_swapped`]).
    pub swapped: bool,
}

/// Reads two images as the model's inputs and checks that they are one size.
pub fn read_pair(left: &Path, right: &Path) -> anyhow::Result<Pair> {
    let (l, r) = (read_rgb(left)?, read_rgb(right)?);
    if l.shape() != r.shape() {
        bail!(
            "left {} is {}x{} but right {} is {}x{}",
            left.display(),
            l.shape()[3],
            l.shape()[2],
            right.display(),
            r.shape()[3],
            r.shape()[2]
        );
    }
    let swapped = pairs::looks_swapped(&l, &r).0;
    Ok(Pair {
        left: l,
        right: r,
        swapped,
    })
}

/// What [`Stereo::run_files_keeping_left`] gives back.
pub struct Ran {
    pub disparity: Disparity,
    /// The left image as the model read it.
    pub left: Array4<f32>,
    /// Whether the views look swapped.
    pub swapped: bool,
    /// Each pixel's confidence, 0 to 1, where asked for.
    pub confidence: Option<Vec<f32>>,
}

/// A PhasorNet export loaded in one runtime, run on image pairs.
pub struct Stereo {
    session: Session,
    model: PathBuf,
    output: usize,
    /// The `peak` output's index, in an export made with `--peak`.
    peak: Option<usize>,
    /// Seconds spent in the runtime so far, decoding and writing excluded.
    pub model_seconds: f64,
}

impl Stereo {
    pub fn load(model: &Path, backend: Backend, threads: usize) -> anyhow::Result<Stereo> {
        let session = Session::load(
            model,
            backend,
            &Options {
                threads,
                ..Default::default()
            },
        )
        .with_context(|| format!("loading {} with {backend}", model.display()))?;
        let output = Self::disparity_output(&session, model)?;
        let peak = session.output_names().iter().position(|n| n == "peak");
        Ok(Stereo {
            session,
            model: model.to_path_buf(),
            output,
            peak,
            model_seconds: 0.0,
        })
    }

    /// The index of the `disparity` output, or why `session` is not a PhasorNet export.
    pub fn disparity_output(session: &Session, model: &Path) -> anyhow::Result<usize> {
        if session.input_names() != ["left", "right"] {
            bail!(
                "{} is not a PhasorNet export: its inputs are [{}], expected [left, right]",
                model.display(),
                session.input_names().join(", ")
            );
        }
        session
            .output_names()
            .iter()
            .position(|n| n == "disparity")
            .with_context(|| {
                format!(
                    "{} is not a PhasorNet export: it has no `disparity` output",
                    model.display()
                )
            })
    }

    /// Checks that a run's `disparity` is [N, 1, H, W] for inputs [N, 3, H, W].
    pub fn check_disparity_shape(
        model: &Path,
        input: &[usize],
        out: &[usize],
    ) -> anyhow::Result<()> {
        let expected = [input[0], 1, input[2], input[3]];
        if out != expected {
            bail!(
                "{} is not a PhasorNet export: its `disparity` output has shape {out:?} for inputs \
                 {input:?}; [N, 1, H, W] = {expected:?} is expected",
                model.display()
            );
        }
        Ok(())
    }

    /// The full-resolution disparity of a pair of images.
    pub fn run_files(&mut self, left: &Path, right: &Path) -> anyhow::Result<Disparity> {
        Ok(self.run_files_keeping_left(left, right, false)?.disparity)
    }

    /// [`Stereo::run_files`], also giving back the left image as the model read it, whether
    /// the views look swapped ([`pairs::looks_swapped`]), and with `confidence` each pixel's
    /// confidence (a second, mirrored run; the model needs its `peak` output).
    pub fn run_files_keeping_left(
        &mut self,
        left: &Path,
        right: &Path,
        confidence: bool,
    ) -> anyhow::Result<Ran> {
        self.run_pair(read_pair(left, right)?, confidence)
    }

    /// [`Stereo::run_files_keeping_left`] on a pair already read: a batch decodes the next pair
    /// while the model runs this one.
    pub fn run_pair(&mut self, pair: Pair, confidence: bool) -> anyhow::Result<Ran> {
        let Pair {
            left: l,
            right: r,
            swapped,
        } = pair;
        let (l, r) = (l.into_dyn(), r.into_dyn());
        let (disparity, peak) = self.run_with_peak(&l, &r)?;
        let confidence = match (confidence, peak) {
            (false, _) => None,
            (true, Some(peak)) => Some(self.confidence(&l, &r, &disparity, &peak)?),
            (true, None) => bail!("{}", self.no_peak()),
        };
        Ok(Ran {
            disparity,
            left: l.into_dimensionality().expect("read_rgb gives a 4-D array"),
            swapped,
            confidence,
        })
    }

    /// Why a model without the `peak` output gives no confidence.
    pub fn no_peak(&self) -> String {
        format!(
            "{}: has no `peak` output, which a confidence needs; export the model again with \
             `phasor export --peak`",
            self.model.display()
        )
    }

    /// The disparity of one pair given as [1, 3, H, W] arrays.
    pub fn run(&mut self, left: &ArrayD<f32>, right: &ArrayD<f32>) -> anyhow::Result<Disparity> {
        Ok(self.run_outputs(left, right)?.0)
    }

    /// Whether the model has the `peak` output that [`Stereo::confidence`] needs.
    pub fn has_peak(&self) -> bool {
        self.peak.is_some()
    }

    /// Each pixel's confidence in `left_disparity`, the disparity of `left` and `right` (see
    /// [`phasor_eval::confidence`]): runs the mirrored pair (both views flipped and swapped)
    /// for the right view's disparity, and takes the peak from the pair's own run, `peak`.
    pub fn confidence(
        &mut self,
        left: &ArrayD<f32>,
        right: &ArrayD<f32>,
        left_disparity: &Disparity,
        peak: &[f32],
    ) -> anyhow::Result<Vec<f32>> {
        // one copy each, into row-major order (a reversed view's own copy would keep its
        // negative stride, and the runtimes would copy it again)
        let flip = |a: &ArrayD<f32>| {
            a.slice(ndarray::s![.., .., .., ..;-1])
                .as_standard_layout()
                .into_owned()
                .into_dyn()
        };
        let mut right_disparity = self
            .run(&flip(right), &flip(left))
            .context("the mirrored pair, for the left-right check")?;
        phasor_eval::confidence::mirror(&mut right_disparity);
        let diff = phasor_eval::confidence::left_right_difference(left_disparity, &right_disparity);
        Ok(phasor_eval::confidence::confidence(Some(peak), &diff))
    }

    /// [`Stereo::run`], also giving back the `peak` output at the disparity's size where the
    /// model has one.
    pub fn run_with_peak(
        &mut self,
        left: &ArrayD<f32>,
        right: &ArrayD<f32>,
    ) -> anyhow::Result<(Disparity, Option<Vec<f32>>)> {
        let (d, out) = self.run_outputs(left, right)?;
        let peak = match self.peak {
            Some(i) => Some(self.peak_at(&out[i].1, d.width, d.height)?),
            None => None,
        };
        Ok((d, peak))
    }

    /// One run: the disparity, checked, and every output as the runtime gave it.
    fn run_outputs(
        &mut self,
        left: &ArrayD<f32>,
        right: &ArrayD<f32>,
    ) -> anyhow::Result<(Disparity, phasor_runtime::Outputs)> {
        let shape = left.shape().to_vec();
        if shape.len() != 4 || shape[0] != 1 || shape[1] != 3 || right.shape() != shape {
            bail!(
                "the pair must be two [1, 3, H, W] arrays, got {shape:?} and {:?}",
                right.shape()
            );
        }
        limits::check_model_input("the input", shape[2], shape[3])?;
        let started = std::time::Instant::now();
        let out = self.session.run(&[left.view(), right.view()]);
        self.model_seconds += started.elapsed().as_secs_f64();
        let out = out.with_context(|| {
            format!(
                "running {} with {}",
                self.model.display(),
                self.session.backend()
            )
        })?;
        let d = &out[self.output].1;
        Self::check_disparity_shape(&self.model, &shape, d.shape())?;
        let (h, w) = (d.shape()[2], d.shape()[3]);
        let d = Disparity::new(w, h, d.iter().copied().collect());
        Ok((d, out))
    }

    /// The `peak` output as one value per disparity pixel: GCFRM at 1/2 (`refine_scale` 2) gives
    /// it at half size, and each value then covers its 2x2 pixels.
    fn peak_at(&self, p: &ArrayD<f32>, w: usize, h: usize) -> anyhow::Result<Vec<f32>> {
        let s = p.shape();
        let scale = (s.len() == 4 && s[0] == 1 && s[1] == 1 && s[3] > 0)
            .then(|| w.div_ceil(s[3]))
            .filter(|&k| k > 0 && h.div_ceil(k) == s[2] && w.div_ceil(k) == s[3]);
        let Some(k) = scale else {
            bail!(
                "{}: its `peak` output has shape {s:?} for a {w}x{h} disparity; [1, 1, H, W] at \
                 the disparity's size or a fraction of it is expected",
                self.model.display()
            );
        };
        let p = p.as_standard_layout();
        let p = p.as_slice().expect("standard layout");
        let pw = s[3];
        Ok((0..h * w)
            .map(|i| p[(i / w / k) * pw + (i % w) / k])
            .collect())
    }
}

/// Refuses a run whose outputs would replace one of its inputs, or name one file twice, before
/// anything is read or written: the tools never destroy a user's file. Existing files are
/// compared by device and inode, so `a.png`, `./a.png`, an absolute path and a symlink to it are
/// one file.
pub fn refuse_overwriting(inputs: &[&Path], outputs: &[&Path]) -> anyhow::Result<()> {
    use std::os::unix::fs::MetadataExt;
    let id = |p: &Path| std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
    let inputs: Vec<((u64, u64), &Path)> = inputs
        .iter()
        .filter_map(|p| id(p).map(|i| (i, *p)))
        .collect();
    let mut seen: Vec<(String, &Path)> = Vec::new();
    for out in outputs {
        let key = match id(out) {
            Some(i) => {
                if let Some((_, input)) = inputs.iter().find(|(j, _)| *j == i) {
                    bail!(
                        "output {} is the input {}: refusing to overwrite an input",
                        out.display(),
                        input.display()
                    );
                }
                format!("{i:?}")
            }
            None => std::path::absolute(out)
                .unwrap_or_else(|_| out.to_path_buf())
                .display()
                .to_string(),
        };
        if let Some((_, first)) = seen.iter().find(|(k, _)| *k == key) {
            bail!(
                "outputs {} and {} are one file: each output must be written once",
                first.display(),
                out.display()
            );
        }
        seen.push((key, out));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_decode_by_value_whatever_their_pixel_type() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (70u32, 64u32);
        let rgb = |x: u32, y: u32| [(x * 3) as u8, (y * 4) as u8, ((x + 2 * y) % 256) as u8];
        let luma = |x: u32, y: u32| ((x * 3 + y) % 256) as u8;
        let save = |name: &str, img: image::DynamicImage| {
            let p = dir.path().join(name);
            img.save(&p).unwrap();
            read_rgb(&p).unwrap()
        };
        let rgb8 = save(
            "rgb8.png",
            image::RgbImage::from_fn(w, h, |x, y| image::Rgb(rgb(x, y))).into(),
        );
        let rgba8 = save(
            "rgba8.png",
            image::RgbaImage::from_fn(w, h, |x, y| {
                let [r, g, b] = rgb(x, y);
                image::Rgba([r, g, b, (x * 7 % 256) as u8])
            })
            .into(),
        );
        let luma8 = save(
            "luma8.png",
            image::GrayImage::from_fn(w, h, |x, y| image::Luma([luma(x, y)])).into(),
        );
        let luma16 = save(
            "luma16.png",
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
                image::Luma([luma(x, y) as u16 * 256 + (x % 2) as u16 * 100])
            })
            .into(),
        );
        // 8-bit values come back as themselves, 16-bit v as v * 255 / 65535; through float32
        // division and product the error is a few 1e-5 at 255, so 1e-4
        for y in 0..h {
            for x in 0..w {
                let (i, j) = (y as usize, x as usize);
                for c in 0..3 {
                    let want = rgb(x, y)[c] as f32;
                    assert!((rgb8[[0, c, i, j]] - want).abs() < 1e-4, "rgb8 {x},{y},{c}");
                    // alpha is dropped, never multiplied in
                    assert!(
                        (rgba8[[0, c, i, j]] - want).abs() < 1e-4,
                        "rgba8 {x},{y},{c}"
                    );
                    let g = luma(x, y) as f32;
                    assert!((luma8[[0, c, i, j]] - g).abs() < 1e-4, "luma8 {x},{y},{c}");
                    let v16 = luma(x, y) as f32 * 256.0 + (x % 2) as f32 * 100.0;
                    let want16 = v16 * 255.0 / 65535.0;
                    assert!(
                        (luma16[[0, c, i, j]] - want16).abs() < 1e-4,
                        "luma16 {x},{y},{c}"
                    );
                }
            }
        }
        assert_eq!(rgb8.shape(), &[1, 3, 64, 70]);
    }
}
