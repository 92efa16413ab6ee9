//! `phasor check`: tract and onnxruntime (and a standard-op export) agree on a model.

use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::limits;
use phasor_runtime::Backend;

#[derive(clap::Args)]
pub struct CheckArgs {
    #[arg(long)]
    model: PathBuf,
    /// Run on these images instead of a deterministic synthetic pair
    #[arg(long, num_args = 2, value_names = ["LEFT", "RIGHT"])]
    images: Option<Vec<PathBuf>>,
    /// Also compare a standard-op export of the same model
    #[arg(long, value_name = "STANDARD.onnx")]
    against: Option<PathBuf>,
    /// The largest max |difference| / max |reference| accepted per output (finite, >= 0)
    #[arg(long, default_value_t = 1e-5, value_parser = limits::parse_tolerance)]
    tolerance: f64,
    /// Size of the synthetic pair, HxW
    #[arg(long, default_value = "96x160", value_parser = limits::parse_size)]
    size: (usize, usize),
    /// Also run OpenVINO (f32) on every standard-op model: --against, and MODEL where it has no
    /// custom ops
    #[arg(long)]
    openvino: bool,
}

pub fn run(a: CheckArgs) -> anyhow::Result<()> {
    let (l, r) = match &a.images {
        Some(p) => {
            let (l, r) = (crate::read_rgb(&p[0])?, crate::read_rgb(&p[1])?);
            if l.shape() != r.shape() {
                bail!("{} and {} differ in size", p[0].display(), p[1].display());
            }
            (l.into_dyn(), r.into_dyn())
        }
        None => {
            limits::check_model_input("--size", a.size.0, a.size.1)?;
            crate::bench::synthetic_pair(a.size.0, a.size.1)
        }
    };
    // per model: its label and its named outputs
    let mut runs: Vec<(String, phasor_runtime::Outputs)> = Vec::new();
    let mut models = vec![("model", a.model.clone())];
    if let Some(s) = &a.against {
        models.push(("standard", s.clone()));
    }
    for (label, path) in &models {
        let mut backends = vec![Backend::Ort, Backend::Tract];
        if a.openvino && !phasor_runtime::openvino_backend::uses_custom_ops(path)? {
            backends.push(Backend::OpenVino);
        }
        for backend in backends {
            let mut s =
                phasor_runtime::Session::load(path, backend, &phasor_runtime::Options::default())
                    .with_context(|| format!("loading {} with {backend}", path.display()))?;
            let disparity = crate::Stereo::disparity_output(&s, path)?;
            let out = s
                .run(&[l.view(), r.view()])
                .with_context(|| format!("running {} with {backend}", path.display()))?;
            crate::Stereo::check_disparity_shape(path, l.shape(), out[disparity].1.shape())?;
            runs.push((format!("{label} ({backend})"), out));
        }
    }
    let (ref_name, reference) = &runs[0];
    println!(
        "reference: {ref_name}; tolerance {:e} of each output's max |value|",
        a.tolerance
    );
    println!(
        "{:<24} {:<18} {:>12} {:>12} {:>12}  worst pixel (n, c, y, x)",
        "run", "output", "max |diff|", "mean |diff|", "relative"
    );
    let mut failed = false;
    for (name, out) in &runs[1..] {
        if out.len() != reference.len() {
            bail!(
                "{name} has {} outputs, {ref_name} {}",
                out.len(),
                reference.len()
            );
        }
        for ((o, a_), (_, b)) in out.iter().zip(reference) {
            if a_.shape() != b.shape() {
                bail!(
                    "{name} output {o} has shape {:?}, {ref_name} {:?}",
                    a_.shape(),
                    b.shape()
                );
            }
            let (mut worst, mut at, mut sum) = (0f64, 0usize, 0f64);
            for (i, (x, y)) in a_.iter().zip(b.iter()).enumerate() {
                let d = (*x as f64 - *y as f64).abs();
                let d = if d.is_nan() { f64::INFINITY } else { d };
                sum += d;
                if d > worst || i == 0 {
                    worst = d;
                    at = i;
                }
            }
            let scale = b
                .iter()
                .fold(0f64, |m, v| m.max(v.abs() as f64))
                .max(f64::MIN_POSITIVE);
            let rel = worst / scale;
            let idx = unravel(at, b.shape());
            let mark = if rel > a.tolerance { "  FAIL" } else { "" };
            failed |= rel > a.tolerance;
            println!(
                "{name:<24} {o:<18} {worst:>12.3e} {:>12.3e} {rel:>12.3e}  {idx:?}{mark}",
                sum / b.len().max(1) as f64
            );
        }
    }
    if failed {
        bail!(
            "the runtimes disagree beyond the tolerance {:e}",
            a.tolerance
        );
    }
    println!(
        "certified: every run agrees with {ref_name} within {:e}",
        a.tolerance
    );
    Ok(())
}

/// The multi-index of flat position `at` in a row-major `shape`.
fn unravel(mut at: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (i, &d) in shape.iter().enumerate().rev() {
        if d > 0 {
            idx[i] = at % d;
            at /= d;
        }
    }
    idx
}
