//! What the command-line tools share: reading image pairs and running a PhasorNet export on them.

use std::path::Path;

use anyhow::{bail, Context};
use ndarray::{Array4, ArrayD};
use phasor_eval::Disparity;
use phasor_runtime::{Backend, Options, Session};

/// An image as float32 [1, 3, H, W] RGB in 0..255. PNG or JPEG, 8 or 16 bit, gray, RGB or RGBA
/// (gray is replicated, alpha dropped, 16-bit scaled to 0..255).
pub fn read_rgb(path: &Path) -> anyhow::Result<Array4<f32>> {
    if !path.is_file() {
        bail!("{}: no such image file", path.display());
    }
    let img = image::ImageReader::open(path)
        .with_context(|| format!("cannot open {}", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("cannot read {}", path.display()))?
        .decode()
        .with_context(|| format!("{}: not a readable PNG or JPEG image", path.display()))?;
    let rgb = img.to_rgb32f();
    let (w, h) = rgb.dimensions();
    let (w, h) = (w as usize, h as usize);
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

/// A PhasorNet export loaded in one runtime, run on image pairs.
pub struct Stereo {
    session: Session,
    output: usize,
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
        if session.input_names() != ["left", "right"] {
            bail!(
                "{} is not a PhasorNet export: its inputs are [{}], expected [left, right]",
                model.display(),
                session.input_names().join(", ")
            );
        }
        let Some(output) = session.output_names().iter().position(|n| n == "disparity") else {
            bail!(
                "{} is not a PhasorNet export: it has no `disparity` output",
                model.display()
            );
        };
        Ok(Stereo { session, output })
    }

    /// The full-resolution disparity of a pair of images.
    pub fn run_files(&mut self, left: &Path, right: &Path) -> anyhow::Result<Disparity> {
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
        self.run(&l.into_dyn(), &r.into_dyn())
    }

    pub fn run(&mut self, left: &ArrayD<f32>, right: &ArrayD<f32>) -> anyhow::Result<Disparity> {
        let mut out = self.session.run(&[left.view(), right.view()])?;
        let d = out.swap_remove(self.output).1;
        let (h, w) = (d.shape()[2], d.shape()[3]);
        Ok(Disparity::new(w, h, d.iter().copied().collect()))
    }
}
