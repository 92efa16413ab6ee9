//! `phasor synth`: synthetic stereo pairs with exact ground truth.

use std::path::PathBuf;

use anyhow::bail;

use crate::limits;

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Output folder (scene_000, scene_001, ... are created in it)
    out: PathBuf,
    /// Scenes to write, 1 to 10000
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=10000))]
    count: u64,
    /// Image size as HxW
    #[arg(long, default_value = "128x192", value_parser = limits::parse_size)]
    size: (usize, usize),
    /// The largest disparity of a foreground object: positive, finite, below the width
    #[arg(long, default_value_t = 48.0)]
    max_disp: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

pub fn run(s: SynthArgs) -> anyhow::Result<()> {
    let (h, w) = s.size;
    if (h * w) as u64 > limits::SYNTH_MAX_PIXELS {
        bail!(
            "--size {h}x{w}: a synthetic scene may have at most {} pixels",
            limits::SYNTH_MAX_PIXELS
        );
    }
    if !(s.max_disp.is_finite() && s.max_disp > 0.0 && s.max_disp < w as f64) {
        bail!(
            "--max-disp {}: it must be positive, finite and below the width {w}",
            s.max_disp
        );
    }
    phasor_eval::synth::generate(&s.out, s.count as usize, h, w, s.max_disp, s.seed)?;
    eprintln!("wrote {} scenes to {}", s.count, s.out.display());
    Ok(())
}
