//! `phasor depth`: a disparity file turned into depth in metres and a coloured point cloud,
//! through the camera of [`crate::camera`].

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::camera::{rgb_bytes, write_all, CameraArgs};

#[derive(clap::Args)]
pub struct DepthArgs {
    /// A disparity: .pfm (inf for unknown), KITTI .png (0 for unknown) or .npy, in pixels of the
    /// left image
    disparity: PathBuf,
    /// The left image, for the point cloud's colours (its size must be the disparity's)
    #[arg(long, value_name = "IMAGE")]
    left: Option<PathBuf>,
    /// A confidence map of the disparity (`phasor infer --confidence`: 16-bit .png, .npy or
    /// .pfm), with --min-confidence
    #[arg(long, value_name = "FILE", requires = "min_confidence")]
    confidence: Option<PathBuf>,
    /// Pixels whose confidence is below T (0 to 1) get no depth and no point
    #[arg(long, value_name = "T", requires = "confidence",
          value_parser = crate::commands::infer::parse_threshold)]
    min_confidence: Option<f32>,
    #[command(flatten)]
    camera: CameraArgs,
}

pub fn run(a: DepthArgs) -> anyhow::Result<()> {
    a.camera.check(false)?;
    if !a.camera.wanted() {
        bail!("give --depth FILE or --ply FILE.ply to write, with --calib or --focal/--baseline");
    }
    if a.camera.wants_colours() && a.left.is_none() {
        bail!("--ply needs --left IMAGE for the points' colours");
    }
    let mut inputs: Vec<&Path> = vec![&a.disparity];
    inputs.extend(a.left.as_deref());
    inputs.extend(a.confidence.as_deref());
    inputs.extend(a.camera.inputs());
    let targets = a.camera.targets(None);
    crate::refuse_overwriting(&inputs, &targets.paths().collect::<Vec<_>>())?;
    let camera = a.camera.load()?;
    let mut d = phasor_eval::formats::read_disparity(&a.disparity)?;
    if let (Some(path), Some(t)) = (&a.confidence, a.min_confidence) {
        let c = phasor_eval::confidence::read(path)?;
        if (c.width, c.height) != (d.width, d.height) {
            bail!(
                "--confidence {} is {}x{} but the disparity {} is {}x{}",
                path.display(),
                c.width,
                c.height,
                a.disparity.display(),
                d.width,
                d.height
            );
        }
        phasor_eval::confidence::mask_below(&mut d, &c.data, t);
    }
    let rgb = match (&a.left, a.camera.wants_colours()) {
        (Some(left), true) => {
            let image = crate::read_colours(left)?;
            let (h, w) = (image.shape()[2], image.shape()[3]);
            if (w, h) != (d.width, d.height) {
                bail!(
                    "{} is {w}x{h} but the disparity {} is {}x{}",
                    left.display(),
                    a.disparity.display(),
                    d.width,
                    d.height
                );
            }
            Some(rgb_bytes(&image))
        }
        _ => None,
    };
    let encoded = camera
        .encode(&d, rgb.as_deref(), &targets)
        .with_context(|| format!("depth of {}", a.disparity.display()))?;
    write_all(&encoded)
}
