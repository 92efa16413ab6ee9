//! `phasor bench`: latency, peak memory and the time per op kind, per backend.

use std::path::PathBuf;

use anyhow::{bail, Context};

use clap::ValueEnum;
use phasor_runtime::Backend;

use super::{BackendArg, ThreadArgs};
use crate::limits;

/// The most runs of either kind: a thousand runs of the default model at 384x1248 take hours on a
/// laptop CPU, so a larger count is a typo, not a benchmark.
const MAX_RUNS: i64 = 1000;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// The model to measure: a `phasor export` file
    #[arg(long)]
    model: PathBuf,
    /// Input size, HxW
    #[arg(long, default_value = "384x1248", value_parser = limits::parse_size)]
    size: (usize, usize),
    /// Backends to measure, comma-separated
    #[arg(long, value_enum, value_delimiter = ',', default_value = "ort,tract")]
    backend: Vec<BackendArg>,
    #[command(flatten)]
    threads: ThreadArgs,
    /// Timed runs, 1 to 1000 (the median, min and max are reported)
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=MAX_RUNS))]
    runs: u32,
    /// Untimed runs first, 0 to 1000
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(0..=MAX_RUNS))]
    warmup: u32,
    /// Skip the per-node profile: one more run after the timed ones, with every node timed and so
    /// slower than a plain run. With a small --runs it is most of the time bench takes
    #[arg(long)]
    no_profile: bool,
    /// Skip the reference conv stack (the yardstick of the throughput target), which is timed
    /// in the same process right after the model
    #[arg(long)]
    no_reference: bool,
    /// List this many of the profiled run's slowest nodes
    #[arg(long, default_value_t = 12)]
    top: usize,
    /// Also write the reports as JSON (atomically)
    #[arg(long)]
    json: Option<PathBuf>,
    /// Measure the one backend in this process and print its report as JSON
    #[arg(long, hide = true)]
    child: bool,
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    use crate::bench;
    let (h, w) = a.size;
    if a.model.is_dir() {
        bail!("{}: is a directory, not a model file", a.model.display());
    }
    if !a.model.is_file() {
        bail!("{}: no such model file", a.model.display());
    }
    limits::check_model_input("--size", h, w)?;
    let threads = a.threads.checked()?;
    for (i, b) in a.backend.iter().enumerate() {
        if a.backend[..i].iter().any(|x| x == b) {
            let name = b
                .to_possible_value()
                .map(|v| v.get_name().to_string())
                .unwrap_or_default();
            bail!("--backend {name} is given twice; each backend is measured once");
        }
    }
    let mut reports = Vec::new();
    if a.child || a.backend.len() == 1 {
        let plan = bench::Plan {
            model: &a.model,
            backend: a.backend[0].into(),
            threads,
            size: a.size,
            warmup: a.warmup as usize,
            runs: a.runs as usize,
            profile: !a.no_profile,
            top: a.top,
            reference: !a.no_reference,
            progress: true,
        };
        let report = bench::measure(&plan)?;
        if a.child {
            println!("{}", serde_json::to_string(&report)?);
            return Ok(());
        }
        reports.push(report);
    } else {
        let exe = std::env::current_exe().context("cannot find the phasor executable")?;
        for b in &a.backend {
            let name = Backend::from(*b).name();
            eprintln!("measuring {name} in its own process ...");
            let mut cmd = std::process::Command::new(&exe);
            cmd.arg("bench")
                .arg("--model")
                .arg(&a.model)
                .args(["--size", &format!("{h}x{w}")])
                .args([
                    "--backend",
                    b.to_possible_value().expect("named").get_name(),
                ])
                .args(["--threads", &threads.to_string()])
                .args(["--runs", &a.runs.to_string()])
                .args(["--warmup", &a.warmup.to_string()])
                .args(["--top", &a.top.to_string()])
                .arg("--child")
                .stderr(std::process::Stdio::inherit());
            if a.no_profile {
                cmd.arg("--no-profile");
            }
            if a.threads.force_threads {
                cmd.arg("--force-threads");
            }
            if a.no_reference {
                cmd.arg("--no-reference");
            }
            let out = cmd
                .output()
                .with_context(|| format!("cannot run {}", exe.display()))?;
            if !out.status.success() {
                bail!("measuring {name} failed ({})", out.status);
            }
            let report: bench::Report = serde_json::from_slice(&out.stdout)
                .with_context(|| format!("the {name} measurement printed no report"))?;
            reports.push(report);
        }
    }
    for r in &reports {
        print!("{}", bench::render(r));
    }
    let of = |b: Backend| reports.iter().find(|r| r.backend == b.name());
    if let (Some(ort), Some(tract)) = (of(Backend::Ort), of(Backend::Tract)) {
        let mut line = format!(
            "tract/onnxruntime median latency: {:.2}x",
            tract.median_ms / ort.median_ms
        );
        if let (Some(a), Some(b)) = (&ort.reference, &tract.reference) {
            line += &format!(
                " (the reference conv stack: {:.2}x)",
                b.median_ms / a.median_ms
            );
        }
        println!("{line}");
    }
    if let Some(p) = &a.json {
        phasor_io::write_atomic(p, serde_json::to_string_pretty(&reports)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
