//! `phasor check`: tract and onnxruntime (and a standard-op export) compute one model's function,
//! and each custom node its standard form. What is certified, and why the peak choice of d_init's
//! window is reported apart: [`crate::certificate`].

use std::collections::HashSet;
use std::path::PathBuf;

use anyhow::{bail, Context};
use ndarray::{ArrayD, ArrayViewD};
use phasor_onnx_proto::prost::Message as _;

use crate::certificate::{self as cert, Diff, PeakChoice};
use crate::limits;
use phasor_runtime::{Backend, Options, Session};

#[derive(clap::Args)]
pub struct CheckArgs {
    /// The model to certify (a `phasor-export` file, custom or standard ops)
    #[arg(long)]
    model: PathBuf,
    /// Run on these images instead of the built-in pair: the first of `phasor synth`'s scenes
    /// for seed 2026 at --size (a textured background and 2 to 4 objects at other disparities,
    /// RGB, with occlusions), whose hypotheses have clear peaks
    #[arg(long, num_args = 2, value_names = ["LEFT", "RIGHT"])]
    images: Option<Vec<PathBuf>>,
    /// Also compare a standard-op export of the same model
    #[arg(long, value_name = "STANDARD.onnx")]
    against: Option<PathBuf>,
    /// The largest max |difference| / max |reference| accepted per tensor (finite, >= 0). It
    /// also sets the ambiguous positions: those whose volume's top two hypotheses are within
    /// 2 x this x the volume's max |value|
    #[arg(long, default_value_t = 1e-5, value_parser = limits::parse_tolerance)]
    tolerance: f64,
    /// Size of the built-in pair, HxW
    #[arg(long, default_value = "96x160", value_parser = limits::parse_size)]
    size: (usize, usize),
    /// Also run OpenVINO (f32) on every standard-op model: --against, and MODEL where it has no
    /// custom ops
    #[arg(long)]
    openvino: bool,
}

/// The built-in pair: `phasor synth`'s first scene for seed 2026, as [1, 3, H, W] RGB 0..255.
pub fn builtin_pair(h: usize, w: usize) -> (ArrayD<f32>, ArrayD<f32>) {
    let scene = phasor_eval::synth::scene(h, w, 0.25 * w as f64, 2026);
    let planar = |rgb: &[u8]| {
        ndarray::Array4::from_shape_fn((1, 3, h, w), |(_, c, y, x)| rgb[3 * (y * w + x) + c] as f32)
            .into_dyn()
    };
    (planar(&scene.left), planar(&scene.right))
}

/// One model file under check.
struct Form {
    label: &'static str,
    path: PathBuf,
    proto: phasor_onnx_proto::ModelProto,
    outputs: Vec<String>,
    downstream: HashSet<String>,
}

/// One runtime's run of one form: its outputs end to end, its volumes, and its outputs on the
/// reference's volumes.
struct Run {
    name: String,
    form: usize,
    backend: Backend,
    outputs: Vec<(String, ArrayD<f32>)>,
    volumes: Vec<ArrayD<f32>>,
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
            builtin_pair(a.size.0, a.size.1)
        }
    };
    let tol = a.tolerance;
    let dir = tempfile::tempdir().context("creating a temporary folder")?;
    let opts = Options::default();
    let mut paths = vec![("model", a.model.clone())];
    if let Some(s) = &a.against {
        paths.push(("standard", s.clone()));
    }
    let mut forms: Vec<Form> = Vec::new();
    let mut choices: Vec<PeakChoice> = Vec::new();
    for (label, path) in paths {
        let proto = cert::read_model(&path)?;
        let found = cert::peak_choices(&proto).with_context(|| path.display().to_string())?;
        if forms.is_empty() {
            choices = found.clone();
        } else if found.len() != choices.len() {
            bail!(
                "{} makes {} peak choices, {} makes {}: they are not one model",
                path.display(),
                found.len(),
                forms[0].path.display(),
                choices.len()
            );
        }
        let volumes: Vec<String> = found.iter().map(|c| c.volume.clone()).collect();
        let outputs = proto
            .graph
            .iter()
            .flat_map(|g| &g.output)
            .filter_map(|o| o.name.clone())
            .collect();
        let downstream = cert::downstream_outputs(&proto, &volumes);
        let probed = cert::with_outputs(&proto, &volumes);
        phasor_io::write_atomic(
            &dir.path().join(format!("{label}.probed.onnx")),
            &probed.encode_to_vec(),
        )?;
        forms.push(Form {
            label,
            path,
            proto,
            outputs,
            downstream,
        });
    }

    // 1, end to end: every runtime on every form, with its volumes
    let mut runs: Vec<Run> = Vec::new();
    for (k, f) in forms.iter().enumerate() {
        let mut backends = vec![Backend::Ort, Backend::Tract];
        if a.openvino && !phasor_runtime::openvino_backend::uses_custom_ops(&f.path)? {
            backends.push(Backend::OpenVino);
        }
        for backend in backends {
            let probed = dir.path().join(format!("{}.probed.onnx", f.label));
            let mut s = Session::load(&probed, backend, &opts)
                .with_context(|| format!("loading {} with {backend}", f.path.display()))?;
            let disparity = crate::Stereo::disparity_output(&s, &f.path)?;
            let mut out = s
                .run(&[l.view(), r.view()])
                .with_context(|| format!("running {} with {backend}", f.path.display()))?;
            crate::Stereo::check_disparity_shape(&f.path, l.shape(), out[disparity].1.shape())?;
            let volumes = out
                .split_off(f.outputs.len())
                .into_iter()
                .map(|(_, v)| v)
                .collect();
            runs.push(Run {
                name: format!("{} ({backend})", f.label),
                form: k,
                backend,
                outputs: out,
                volumes,
            });
        }
    }
    let reference = &runs[0];
    println!(
        "reference: {}; tolerance {tol:e} of each tensor's max |value|",
        reference.name
    );

    // 3: the ambiguous positions of the reference's volumes
    let mut ambiguous: Vec<Vec<bool>> = Vec::new();
    for (c, v) in choices.iter().zip(&reference.volumes) {
        let (_, gaps) = cert::peaks_and_gaps(&v.view());
        let scale = cert::scale_of(v);
        let margin = 2.0 * tol * scale;
        let mask: Vec<bool> = gaps.iter().map(|&g| (g as f64) <= margin).collect();
        let count = mask.iter().filter(|&&m| m).count();
        println!(
            "peak choice `{}` over `{}` {:?}: {count} of {} positions ambiguous ({:.3}%): top two within 2 x {tol:e} x {scale:.4} = {margin:.3e}",
            c.node,
            c.volume,
            v.shape(),
            mask.len(),
            100.0 * count as f64 / mask.len().max(1) as f64
        );
        ambiguous.push(mask);
    }

    // 2: every form in every runtime on the reference's volumes
    let shapes = vec![l.shape().to_vec(), r.shape().to_vec()];
    let mut shared: Vec<Vec<(String, ArrayD<f32>)>> = Vec::new();
    if !choices.is_empty() {
        for (k, f) in forms.iter().enumerate() {
            let volumes: Vec<(String, Vec<usize>)> = cert::peak_choices(&f.proto)?
                .into_iter()
                .zip(&reference.volumes)
                .map(|(c, v)| (c.volume, v.shape().to_vec()))
                .collect();
            let cut = cert::cut_at(&f.proto, &volumes, &shapes)
                .with_context(|| format!("cutting {} at its volumes", f.path.display()))?;
            let path = dir.path().join(format!("{}.cut.onnx", f.label));
            phasor_io::write_atomic(&path, &cut.encode_to_vec())?;
            for run in runs.iter().filter(|run| run.form == k) {
                let mut feeds: Vec<ArrayViewD<f32>> = vec![l.view(), r.view()];
                feeds.extend(reference.volumes.iter().map(|v| v.view()));
                let out = Session::load(&path, run.backend, &opts)
                    .and_then(|mut s| s.run(&feeds))
                    .with_context(|| {
                        format!(
                            "running {} cut at its volumes with {}",
                            f.path.display(),
                            run.backend
                        )
                    })?;
                shared.push(out);
            }
        }
    }

    println!(
        "{:<22} {:<34} {:<11} {:>11} {:>11} {:>11}  worst (n, c, y, x)",
        "run", "tensor", "", "max |diff|", "mean |diff|", "relative"
    );
    let row = |run: &str, tensor: &str, stage: &str, d: &Diff, fail: bool| {
        println!(
            "{run:<22} {tensor:<34} {stage:<11} {:>11.3e} {:>11.3e} {:>11.3e}  {:?}{}",
            d.max,
            d.mean,
            d.relative,
            d.at,
            if fail { "  FAIL" } else { "" }
        );
    };
    let mut failed = false;
    let mut notes: Vec<String> = Vec::new();
    for (i, run) in runs.iter().enumerate().skip(1) {
        if run.outputs.len() != reference.outputs.len() {
            bail!(
                "{} has {} outputs, {} {}",
                run.name,
                run.outputs.len(),
                reference.name,
                reference.outputs.len()
            );
        }
        // 1: the volumes, then 3: the peaks
        let mut flips: Vec<(usize, Vec<usize>)> = Vec::new(); // (choice, positions)
        for (c, (v, rv)) in run.volumes.iter().zip(&reference.volumes).enumerate() {
            let d = cert::diff(v, rv)
                .with_context(|| format!("{} volume {}", run.name, choices[c].volume))?;
            failed |= d.relative > tol;
            row(
                &run.name,
                &choices[c].volume,
                "volume",
                &d,
                d.relative > tol,
            );
            let (mine, _) = cert::peaks_and_gaps(&v.view());
            let (theirs, _) = cert::peaks_and_gaps(&rv.view());
            let flipped: Vec<usize> = (0..mine.len()).filter(|&p| mine[p] != theirs[p]).collect();
            let wrong = flipped.iter().filter(|&&p| !ambiguous[c][p]).count();
            if wrong > 0 {
                failed = true;
                notes.push(format!(
                    "{}: FAIL: the peak over `{}` differs from {}'s at {wrong} unambiguous positions",
                    run.name, choices[c].volume, reference.name
                ));
            }
            flips.push((c, flipped));
        }
        let any_flip = flips.iter().any(|(_, f)| !f.is_empty());
        // 2: on one volume, every output
        if let (Some(mine), Some(theirs)) = (shared.get(i), shared.first()) {
            for ((o, a_), (_, b)) in mine.iter().zip(theirs) {
                let d = cert::diff(a_, b).with_context(|| format!("{} output {o}", run.name))?;
                failed |= d.relative > tol;
                row(&run.name, o, "one volume", &d, d.relative > tol);
            }
        }
        // 4: end to end
        let downstream = &forms[run.form].downstream;
        for ((o, a_), (_, b)) in run.outputs.iter().zip(&reference.outputs) {
            let d = cert::diff(a_, b).with_context(|| format!("{} output {o}", run.name))?;
            let excused = any_flip && downstream.contains(o);
            let fail = d.relative > tol && !excused;
            failed |= fail;
            row(&run.name, o, "end to end", &d, fail);
            if excused && d.relative > tol {
                notes.push(flip_note(
                    &run.name,
                    o,
                    a_,
                    b,
                    tol,
                    &flips,
                    &reference.volumes,
                ));
            }
        }
        for (c, f) in &flips {
            if !f.is_empty() {
                let shape = reference.volumes[*c].shape();
                let at: Vec<Vec<usize>> = f.iter().take(5).map(|&p| position(p, shape)).collect();
                notes.insert(
                    0,
                    format!(
                        "{}: the peak over `{}` flipped at {} of the {} ambiguous positions, (n, y, x) {:?}{}",
                        run.name,
                        choices[*c].volume,
                        f.len(),
                        ambiguous[*c].iter().filter(|&&m| m).count(),
                        at,
                        if f.len() > 5 { " ..." } else { "" }
                    ),
                );
            }
        }
    }
    for n in &notes {
        println!("{n}");
    }

    // 5: each custom node against its standard form
    let checks = cert::check_nodes(
        &forms[0].proto,
        &[l.view(), r.view()],
        tol,
        &opts,
        dir.path(),
    )
    .context("holding the custom nodes to their standard forms")?;
    if !checks.is_empty() {
        println!(
            "custom nodes of {} against their standard forms (onnxruntime), each within the largest of {tol:e} of its max |value|, 8x the standard form's spread under 1-ulp input noise and 8 sqrt(terms summed) ulps: {}",
            forms[0].path.display(),
            checks.len()
        );
        let mut ops: Vec<&str> = checks.iter().map(|c| c.op_type.as_str()).collect();
        ops.sort();
        ops.dedup();
        let share = |c: &cert::NodeCheck| c.diff.max / c.bound.max(f64::MIN_POSITIVE);
        for op in ops {
            let of: Vec<&cert::NodeCheck> = checks.iter().filter(|c| c.op_type == op).collect();
            let worst = of
                .iter()
                .max_by(|x, y| share(x).total_cmp(&share(y)))
                .expect("at least one");
            let fail = of
                .iter()
                .filter(|c| c.diff.max > c.bound || c.diff.max.is_nan())
                .count();
            failed |= fail > 0;
            println!(
                "  {op:<18} {:>3} nodes, worst |diff| {:.3e} against its bound {:.3e} (relative {:.3e}) at `{}`{}",
                of.len(),
                worst.diff.max,
                worst.bound,
                worst.diff.relative,
                worst.node,
                if fail > 0 {
                    format!("  FAIL at {fail} nodes")
                } else {
                    String::new()
                }
            );
        }
    }
    if failed {
        bail!("the runtimes disagree beyond the tolerance {tol:e}");
    }
    let flipped = notes.iter().any(|n| n.contains("flipped"));
    println!(
        "certified: every run agrees with {} within {tol:e}{}{}",
        reference.name,
        if choices.is_empty() {
            String::new()
        } else if flipped {
            " on its volumes, on every output given one volume, and end to end but where a peak flipped at an ambiguous position (above)".to_string()
        } else {
            " on its volumes, on every output given one volume, and end to end (no peak flipped)"
                .to_string()
        },
        if checks.is_empty() {
            ""
        } else {
            "; every custom node agrees with its standard form"
        }
    );
    Ok(())
}

/// (n, y, x) of flat position `p` of a volume's positions (its shape with the hypotheses axis
/// dropped).
fn position(p: usize, volume: &[usize]) -> Vec<usize> {
    let mut shape = volume.to_vec();
    shape.remove(1);
    cert::unravel(p, &shape)
}

/// How an output that a flip excused differs: its pixels beyond the tolerance, and how far the
/// farthest lies from a flipped position (where the output is at the volume's resolution).
fn flip_note(
    run: &str,
    output: &str,
    a: &ArrayD<f32>,
    b: &ArrayD<f32>,
    tol: f64,
    flips: &[(usize, Vec<usize>)],
    volumes: &[ArrayD<f32>],
) -> String {
    let limit = tol * cert::scale_of(b);
    let beyond: Vec<usize> = a
        .iter()
        .zip(b.iter())
        .enumerate()
        .filter(|(_, (x, y))| ((**x as f64) - (**y as f64)).abs() > limit)
        .map(|(i, _)| i)
        .collect();
    let largest = a
        .iter()
        .zip(b.iter())
        .fold(0f64, |m, (x, y)| m.max(((*x as f64) - (*y as f64)).abs()));
    let mut text = format!(
        "{run}: {output} end to end differs beyond the tolerance at {} of {} values ({:.3}%), by up to {largest:.3e}",
        beyond.len(),
        a.len(),
        100.0 * beyond.len() as f64 / a.len().max(1) as f64
    );
    // the distance to the nearest flip, for maps [N, 1, h, w] at the volume's resolution
    let flipped: Vec<Vec<usize>> = flips
        .iter()
        .flat_map(|(c, f)| f.iter().map(|&p| position(p, volumes[*c].shape())))
        .collect();
    let same_grid = a.ndim() == 4
        && volumes.iter().all(|v| {
            v.ndim() == 4
                && a.shape()[2] <= v.shape()[2]
                && a.shape()[3] <= v.shape()[3]
                && 2 * a.shape()[2] > v.shape()[2]
        });
    if same_grid && !flipped.is_empty() && flipped.len() * beyond.len() <= 1 << 26 {
        let far = beyond
            .iter()
            .map(|&i| {
                let at = cert::unravel(i, a.shape());
                flipped
                    .iter()
                    .filter(|f| f[0] == at[0])
                    .map(|f| f[1].abs_diff(at[2]).max(f[2].abs_diff(at[3])))
                    .min()
                    .unwrap_or(usize::MAX)
            })
            .max()
            .unwrap_or(0);
        text.push_str(&format!(", all within {far} px of a flipped position"));
    }
    text
}
