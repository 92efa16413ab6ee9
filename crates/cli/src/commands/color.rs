//! `phasor color`: a disparity file as a turbo-coloured PNG with a colour bar.

use std::path::PathBuf;

use anyhow::{bail, Context};

#[derive(clap::Args)]
pub struct ColorArgs {
    /// A disparity: .pfm (inf for unknown), KITTI .png (0 for unknown) or .npy
    disparity: PathBuf,
    /// The PNG to write (atomically); its name must end in .png
    out: PathBuf,
    /// The disparities the colours span, blue to red (default: the file's 0.5% to 99.5%
    /// quantiles, so that a few wrong pixels do not squeeze the rest into a few colours)
    #[arg(long, value_name = "LO:HI", allow_hyphen_values = true,
          value_parser = crate::colour::parse_colour_range)]
    range: Option<(f32, f32)>,
    /// No colour bar under the map: the PNG is then exactly the disparity's size
    #[arg(long)]
    no_legend: bool,
}

pub fn run(a: ColorArgs) -> anyhow::Result<()> {
    let png_name = a.out.extension().and_then(|e| e.to_str());
    if !png_name.is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        bail!(
            "{}: the colour view is a PNG; give an output name ending in .png",
            a.out.display()
        );
    }
    crate::refuse_overwriting(&[&a.disparity], &[&a.out])?;
    let d = phasor_eval::formats::read_disparity(&a.disparity)?;
    let view = crate::colour::encode_colour(&d, a.range, !a.no_legend)
        .with_context(|| format!("colouring {}", a.disparity.display()))?;
    phasor_io::write_atomic(&a.out, &view.png)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    eprintln!("{}", view.describe(&a.out));
    Ok(())
}
