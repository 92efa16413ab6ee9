//! `phasor rectify`: an unrectified pair from a calibrated rig, made rectified (rows matched) so
//! that `phasor infer` can run on it, with the rectified cameras for `--calib`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasor_geometry::calib;

use crate::camera::CalibrationFiles;
use phasor_geometry::rectify::{self, Rectification};

#[derive(clap::Args)]
pub struct RectifyArgs {
    /// The rig as OpenCV's stereoCalibrate gives it, FileStorage YAML or XML: M1, D1, M2, D2
    /// (intrinsics.yml) and R, T (extrinsics.yml); give both files as two --calib
    #[arg(long, value_name = "FILE", required = true)]
    calib: Vec<PathBuf>,
    /// The left image (PNG, JPEG, BMP, TIFF or WebP), at the size the rig was calibrated at
    left: PathBuf,
    /// The right image
    right: PathBuf,
    /// The rectified left and right images (PNG)
    #[arg(short = 'o', long = "output", num_args = 2, value_names = ["LEFT.png", "RIGHT.png"], required = true)]
    output: Vec<PathBuf>,
    /// OpenCV's free scaling: -1 its default scale, 0 only pixels both cameras see (no black
    /// border), 1 every source pixel kept
    #[arg(long, default_value_t = -1.0, allow_hyphen_values = true)]
    alpha: f64,
    /// Also write the rectified cameras (R1, R2, P1, P2, Q, as stereoRectify returns them) as
    /// OpenCV YAML, for `phasor infer --calib FILE --calib-unit U`
    #[arg(long, value_name = "FILE.yml")]
    rectified_calib: Option<PathBuf>,
}

fn read_rgb8(path: &Path) -> anyhow::Result<image::RgbImage> {
    let image = phasor_eval::formats::open_image(path)?;
    Ok(image.to_rgb8())
}

fn matrix_yaml(
    name: &str,
    rows: usize,
    cols: usize,
    data: impl IntoIterator<Item = f64>,
) -> String {
    let values: Vec<String> = data.into_iter().map(|v| format!("{v:?}")).collect();
    format!(
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        values.join(", ")
    )
}

/// The rectification as OpenCV's FileStorage writes YAML, which cv2.FileStorage and
/// `phasor infer --calib` read.
pub fn rectification_yaml(r: &Rectification, size: (usize, usize)) -> String {
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\n",
        size.0, size.1
    );
    out += &matrix_yaml("R1", 3, 3, r.r1.iter().flatten().copied());
    out += &matrix_yaml("R2", 3, 3, r.r2.iter().flatten().copied());
    out += &matrix_yaml("P1", 3, 4, r.p1.iter().flatten().copied());
    out += &matrix_yaml("P2", 3, 4, r.p2.iter().flatten().copied());
    out += &matrix_yaml("Q", 4, 4, r.q.iter().flatten().copied());
    out
}

pub fn run(a: RectifyArgs) -> anyhow::Result<()> {
    if !(-1.0..=1.0).contains(&a.alpha) || (a.alpha < 0.0 && a.alpha != -1.0) {
        bail!(
            "--alpha must be -1 (OpenCV's default scale) or from 0 to 1, got {}",
            a.alpha
        );
    }
    let outputs: Vec<&Path> = a
        .output
        .iter()
        .map(PathBuf::as_path)
        .chain(a.rectified_calib.as_deref())
        .collect();
    for o in &a.output {
        if !o.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
            bail!(
                "{}: the rectified images are PNGs; give names ending in .png",
                o.display()
            );
        }
    }
    if a.output[0] == a.output[1] {
        bail!("-o names {} twice", a.output[0].display());
    }
    let mut inputs: Vec<&Path> = vec![&a.left, &a.right];
    inputs.extend(a.calib.iter().map(PathBuf::as_path));
    crate::refuse_overwriting(&inputs, &outputs)?;

    let files = CalibrationFiles::read(&a.calib)?;
    let sources = files.sources();
    for s in &sources {
        if calib::detect(s.text) != calib::Detected::Format(calib::Format::OpenCv) {
            bail!(
                "{}: rectification reads OpenCV FileStorage YAML or XML (M1, D1, M2, D2, R, T)",
                s.name
            );
        }
    }
    let rig = calib::stereo_rig(&sources)?;

    let (left, right) = (read_rgb8(&a.left)?, read_rgb8(&a.right)?);
    if left.dimensions() != right.dimensions() {
        bail!(
            "left {} is {}x{} but right {} is {}x{}",
            a.left.display(),
            left.width(),
            left.height(),
            a.right.display(),
            right.width(),
            right.height()
        );
    }
    let size = (left.width() as usize, left.height() as usize);
    // intrinsics hold for the image size they were calibrated at, and rectification does not
    // rescale them: another size would be rectified wrongly without a word
    if let Some((w, h)) = calib::recorded_size(&sources)? {
        if (w, h) != size {
            bail!(
                "{}: the calibration is for {w}x{h} images, but the pair is {}x{}; rectify the \
                 pair at the size it was calibrated at",
                sources
                    .iter()
                    .map(|s| s.name)
                    .collect::<Vec<_>>()
                    .join(" + "),
                size.0,
                size.1
            );
        }
    }
    let rect = rectify::stereo_rectify(&rig, size, a.alpha)?;
    let mut encoded = Vec::new();
    for (image, cam, r, p) in [
        (&left, &rig.left, &rect.r1, &rect.p1),
        (&right, &rig.right, &rect.r2, &rect.p2),
    ] {
        let (mx, my) = rectify::rectify_map(cam, r, p, size)?;
        let pixels = rectify::remap(image.as_raw(), size, 3, (&mx, &my));
        let out = image::RgbImage::from_raw(size.0 as u32, size.1 as u32, pixels)
            .expect("the map covers the image");
        let mut png = Vec::new();
        out.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .context("encoding the rectified image")?;
        encoded.push(png);
    }
    let yaml = rectification_yaml(&rect, size);
    let mut files: Vec<(&Path, &[u8])> =
        vec![(&a.output[0], &encoded[0]), (&a.output[1], &encoded[1])];
    if let Some(c) = &a.rectified_calib {
        files.push((c, yaml.as_bytes()));
    }
    crate::write_all_or_nothing(&files)?;
    let baseline = -rect.p2[0][3] / rect.p2[0][0];
    eprintln!(
        "rectified {}x{}: f {:.3} px, principal point ({:.2}, {:.2}), baseline {baseline:.6} (the calibration's unit)",
        size.0, size.1, rect.p1[0][0], rect.p1[0][2], rect.p1[1][2]
    );
    Ok(())
}
