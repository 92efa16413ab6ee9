//! The limits every command checks its inputs against before it allocates anything for them.
//!
//! - Images and `--size`: at least [`phasornet::MIN_SIZE`] on each side, at most [`MAX_SIDE`],
//!   and at most [`model_pixel_limit`] pixels, the model's measured peak memory per pixel
//!   scaled to the memory this machine has available. `PHASOR_MAX_PIXELS` overrides it.
//! - `--threads`: at most [`THREADS_PER_CORE`] per available core, unless `--force-threads`.
//! - Tolerances: finite and >= 0.

use anyhow::bail;

/// The longest side of an image or `--size`, the file readers' own (tract and onnxruntime plan
/// and pad each axis; a 1x100000 input hung tract for minutes).
pub const MAX_SIDE: usize = phasor_eval::formats::MAX_SIDE;

/// The model's peak resident memory per padded input pixel: 2.10 GB at 384x1248 (479,232 pixels)
/// for tract, 1.97 GB for onnxruntime, measured with `phasor bench` (docs/performance.md),
/// rounded up.
pub const MODEL_BYTES_PER_PIXEL: u64 = 4500;

/// `--threads` above this many per core is refused unless forced: more threads than that only
/// adds memory (onnxruntime crashed at 100000, tract hung).
pub const THREADS_PER_CORE: usize = 4;

pub const MAX_PIXELS_VAR: &str = "PHASOR_MAX_PIXELS";

/// The limits, for `--help`, from the constants that enforce them.
pub fn help() -> String {
    help_for(&[
        Limit::Images,
        Limit::Threads,
        Limit::Tolerance,
        Limit::DisparityFiles,
        Limit::Synth,
    ])
}

/// The limits one subcommand checks, for its `--help`.
#[derive(Clone, Copy)]
pub enum Limit {
    /// The model's inputs (images and --size).
    Images,
    Threads,
    Tolerance,
    DisparityFiles,
    Synth,
}

/// [`help`] with only `limits`' clauses.
pub fn help_for(limits: &[Limit]) -> String {
    let clause = |l: &Limit| match l {
        Limit::Images => format!(
            "images and --size at least {} and at most {MAX_SIDE} on each side, and at most \
             MemAvailable / {MODEL_BYTES_PER_PIXEL} bytes pixels (the model's peak per pixel; \
             {MAX_PIXELS_VAR}=N sets the limit)",
            phasornet::MIN_SIZE
        ),
        Limit::Threads => {
            format!("--threads at most {THREADS_PER_CORE} per core unless --force-threads")
        }
        Limit::Tolerance => "--tolerance finite and >= 0".to_string(),
        Limit::DisparityFiles => format!(
            "disparity files (PFM, npy, KITTI PNG) at most {} pixels, and images at most \
             {MAX_SIDE} on each side",
            phasor_eval::formats::MAX_PIXELS
        ),
        Limit::Synth => format!("synthetic scenes at most {SYNTH_MAX_PIXELS} pixels"),
    };
    let clauses: Vec<String> = limits.iter().map(clause).collect();
    format!(
        "Limits (checked before anything is allocated): {}.",
        clauses.join("; ")
    )
}

/// The most pixels of one `phasor synth` scene: 8192 x 8192, about 1.7 GB while it is drawn.
pub const SYNTH_MAX_PIXELS: u64 = 1 << 26;

/// `MemAvailable` from /proc/meminfo, in bytes, if it can be read.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The most input pixels (per image, batch 1) the model is run on, and where the figure comes from.
pub fn model_pixel_limit() -> anyhow::Result<(usize, String)> {
    if let Ok(v) = std::env::var(MAX_PIXELS_VAR) {
        let n: usize = v.trim().parse().map_err(|_| {
            anyhow::anyhow!("{MAX_PIXELS_VAR}={v:?} is not a whole number of pixels")
        })?;
        if n == 0 {
            bail!("{MAX_PIXELS_VAR}=0: the limit must be positive");
        }
        return Ok((n, format!("set by {MAX_PIXELS_VAR}")));
    }
    match available_memory() {
        Some(bytes) => Ok((
            (bytes / MODEL_BYTES_PER_PIXEL) as usize,
            format!(
                "{:.1} GB available / {MODEL_BYTES_PER_PIXEL} bytes per pixel",
                bytes as f64 / 1e9
            ),
        )),
        // no /proc: a 16 GB machine's figure
        None => Ok((
            (16u64 << 30) as usize / MODEL_BYTES_PER_PIXEL as usize,
            "no MemAvailable; a 16 GB machine assumed".into(),
        )),
    }
}

/// Checks that an `h` x `w` image (named by `what`) is within [`MAX_SIDE`] on each side: the
/// bound of every image a tool reads, model input or not.
pub fn check_sides(what: &str, h: usize, w: usize) -> anyhow::Result<()> {
    if h > MAX_SIDE || w > MAX_SIDE {
        bail!("{what} is {h}x{w} (HxW); the longest side the tools accept is {MAX_SIDE}");
    }
    Ok(())
}

/// Checks that an `h` x `w` input (named by `what`) can be run by the model here.
pub fn check_model_input(what: &str, h: usize, w: usize) -> anyhow::Result<()> {
    let min = phasornet::MIN_SIZE;
    if h < min || w < min {
        bail!(
            "{what} is {h}x{w} (HxW); the model needs at least {min} on each side: pad or upscale it first"
        );
    }
    check_sides(what, h, w)?;
    let (limit, why) = model_pixel_limit()?;
    let pixels = h as u128 * w as u128;
    if pixels > limit as u128 {
        bail!(
            "{what} is {h}x{w} (HxW), {pixels} pixels; the limit here is {limit} pixels ({why}), \
             since the model needs about {MODEL_BYTES_PER_PIXEL} bytes per pixel. Downscale the \
             input, or raise the limit with {MAX_PIXELS_VAR}=N"
        );
    }
    Ok(())
}

/// The cores this process may use.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Checks `--threads` (0: the backend's default).
pub fn check_threads(threads: usize, force: bool) -> anyhow::Result<()> {
    let max = THREADS_PER_CORE * cores();
    if threads > max && !force {
        bail!(
            "--threads {threads}: this machine has {} cores, and more than {max} threads is refused \
             (it only costs memory); pass --force-threads to run anyway",
            cores()
        );
    }
    Ok(())
}

/// A clap parser for tolerances: finite and >= 0.
pub fn parse_tolerance(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if !v.is_finite() || v < 0.0 {
        return Err(format!("`{s}`: a tolerance must be finite and >= 0"));
    }
    Ok(v)
}

/// A clap parser for `HxW` sizes, within 1..=[`MAX_SIDE`] per side (the model's own bounds are
/// checked where the size is used). Returns (H, W).
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    parse_sides(s, "HxW")
}

/// A clap parser for `WxH` sizes, as calibration files record them, with [`parse_size`]'s
/// bounds. Returns (W, H).
pub fn parse_size_wh(s: &str) -> Result<(usize, usize), String> {
    parse_sides(s, "WxH")
}

/// Two sides `AxB` (or `AXB`), each a whole number from 1 to [`MAX_SIDE`], in the order written.
fn parse_sides(s: &str, form: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not {form}"))?;
    let parse = |v: &str| {
        v.parse::<usize>()
            .map_err(|_| format!("`{s}` is not {form}"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a == 0 || b == 0 {
        return Err(format!("`{s}`: sizes must be positive"));
    }
    if a > MAX_SIDE || b > MAX_SIDE {
        return Err(format!("`{s}`: each side must be at most {MAX_SIDE}"));
    }
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_tolerances_and_threads_are_bounded() {
        assert_eq!(parse_size("64x96"), Ok((64, 96)));
        assert!(parse_size("100000x100000")
            .unwrap_err()
            .contains("at most 16384"));
        assert!(parse_size("0x5").is_err());
        assert!(parse_size("18446744073709551616x5").is_err());
        // the calibration size is written as calibration files write it, width first
        assert_eq!(parse_size_wh("640X480"), Ok((640, 480)));
        assert_eq!(parse_size("16384x1"), Ok((16384, 1)));
        assert!(parse_size_wh("16385x1")
            .unwrap_err()
            .contains("at most 16384"));
        assert!(parse_size_wh("640x").unwrap_err().contains("is not WxH"));
        assert_eq!(parse_tolerance("1e-5"), Ok(1e-5));
        for bad in ["nan", "inf", "-1", "x"] {
            assert!(parse_tolerance(bad).is_err(), "{bad}");
        }
        assert!(check_threads(cores() * THREADS_PER_CORE, false).is_ok());
        assert!(check_threads(cores() * THREADS_PER_CORE + 1, false).is_err());
        assert!(check_threads(100_000, true).is_ok());
        let e = check_model_input("image a.png", 1, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("1x1") && e.contains("at least 64"), "{e}");
        let e = check_model_input("image a.png", 12000, 12000)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("144000000 pixels") && e.contains(MAX_PIXELS_VAR),
            "{e}"
        );
        assert!(check_model_input("image a.png", 384, 1248).is_ok());
        // the side limit holds on each axis alone: a strip 16385 long is refused either way
        for (h, w) in [(64, 16385), (16385, 64)] {
            let e = check_model_input("image a.png", h, w)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("the longest side the tools accept is 16384"),
                "{e}"
            );
        }
        assert!(check_model_input("image a.png", 64, 16384).is_ok());
    }
}
