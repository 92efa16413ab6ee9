//! `phasor color`: a disparity file as a turbo-coloured PNG.

use std::path::PathBuf;

use anyhow::Context;

use super::say_colour_range;

#[derive(clap::Args)]
pub struct ColorArgs {
    /// A disparity: .pfm (inf for unknown), KITTI .png (0 for unknown) or .npy
    disparity: PathBuf,
    /// The PNG to write (atomically)
    out: PathBuf,
    /// The disparities the colours span, blue to red (default: the file's finite range)
    #[arg(long, value_name = "LO:HI", value_parser = crate::parse_colour_range)]
    range: Option<(f32, f32)>,
}

pub fn run(a: ColorArgs) -> anyhow::Result<()> {
    let d = phasor_eval::formats::read_disparity(&a.disparity)?;
    let (png, lo, hi) = crate::encode_colour(&d, a.range)?;
    phasor_graph::write_atomic(&a.out, &png)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    say_colour_range(&a.out, lo, hi);
    Ok(())
}
