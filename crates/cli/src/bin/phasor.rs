//! `phasor`: evaluate disparities as the stereo benchmarks do, and make synthetic pairs.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Parser, Subcommand, ValueEnum};
use phasor_cli::limits;
use phasor_eval::{datasets, formats, metrics, Metrics};
use phasor_runtime::Backend;

#[derive(Parser)]
#[command(
    version,
    about = "PhasorNet tools: inference on image pairs, cross-runtime checks, benchmarks of speed and memory, evaluation, synthetic stereo data",
    after_help = limits::help()
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    /// tract, pure Rust
    Tract,
    /// onnxruntime (the library from the onnxruntime wheel, or ORT_DYLIB_PATH)
    Ort,
    /// OpenVINO on the CPU at f32 (the openvino wheel's library, or OPENVINO_DYLIB_PATH); runs
    /// `phasor-export --ops standard` models
    Openvino,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Backend {
        match b {
            BackendArg::Tract => Backend::Tract,
            BackendArg::Ort => Backend::Ort,
            BackendArg::Openvino => Backend::OpenVino,
        }
    }
}

#[derive(clap::Args)]
struct ColorArgs {
    /// A disparity: .pfm (inf for unknown), KITTI .png (0 for unknown) or .npy
    disparity: PathBuf,
    /// The PNG to write (atomically)
    out: PathBuf,
    /// The disparities the colours span, blue to red (default: the file's finite range)
    #[arg(long, value_name = "LO:HI", value_parser = phasor_cli::parse_colour_range)]
    range: Option<(f32, f32)>,
}

#[derive(Subcommand)]
enum Command {
    /// Run an exported model on an image pair (or many) and write the disparity.
    ///
    /// The output format follows the extension: .pfm (float, Middlebury/ETH3D), .png (16-bit,
    /// KITTI: disparity*256) or .npy. Images: PNG or JPEG, 8 or 16 bit, gray, RGB or RGBA.
    #[command(after_help = limits::help())]
    Infer(InferArgs),
    /// Certify that tract and onnxruntime (and a standard-op export) agree on a model.
    #[command(after_help = limits::help())]
    Check(CheckArgs),
    /// Score disparities: one prediction against its ground truth, or a model over a dataset.
    ///
    /// Metrics over valid ground-truth pixels: EPE (AvgErr), RMS, Bad 0.5/1/2/3/4 (% with error
    /// > t px), D1 (% with error > 3 px and > 5% of the truth), and D1 within 3 px of
    /// ground-truth disparity edges (jumps > 1 px between 4-neighbours).
    #[command(after_help = limits::help())]
    Eval(EvalArgs),
    /// Write synthetic stereo pairs with exact ground truth in the Middlebury layout.
    #[command(after_help = limits::help())]
    Synth(SynthArgs),
    /// Colour a disparity file (a prediction or a ground truth) with `infer --color`'s turbo map.
    Color(ColorArgs),
    /// Measure latency, peak memory and the time per op kind, per backend.
    ///
    /// Each backend runs in its own process, so that its peak RSS is its own. After the timed
    /// runs, one more run is profiled per node (onnxruntime's profiler, tract's per-node timer)
    /// and summed by op kind and by the paper's modules.
    #[command(after_help = limits::help())]
    Bench(BenchArgs),
}

#[derive(clap::Args)]
struct ThreadArgs {
    /// Intra-op threads (0: the backend's default, one per core); at most 4 per core unless
    /// --force-threads
    #[arg(long = "threads", value_name = "T", default_value_t = 0)]
    count: usize,
    /// Allow --threads beyond 4 per core
    #[arg(long)]
    force_threads: bool,
}

impl ThreadArgs {
    /// The thread count, once it is within the limit.
    fn checked(&self) -> anyhow::Result<usize> {
        limits::check_threads(self.count, self.force_threads)?;
        Ok(self.count)
    }
}

#[derive(clap::Args)]
struct InferArgs {
    #[arg(long)]
    model: PathBuf,
    #[arg(long, value_enum, default_value = "ort")]
    backend: BackendArg,
    #[command(flatten)]
    threads: ThreadArgs,
    /// The left image (with RIGHT and -o)
    #[arg(requires_all = ["right", "output"], conflicts_with_all = ["left_dir", "list"])]
    left: Option<PathBuf>,
    right: Option<PathBuf>,
    /// Output file, or the output folder in batch mode
    #[arg(short = 'o', long = "output")]
    output: Option<PathBuf>,
    /// Also write a turbo-coloured PNG of the disparity (its range is printed)
    #[arg(long, value_name = "FILE.png")]
    color: Option<PathBuf>,
    /// The disparities --color spans, blue to red, instead of the map's own range (to compare
    /// maps, or a map with its ground truth through `phasor color`)
    #[arg(long, value_name = "LO:HI", requires = "color", value_parser = phasor_cli::parse_colour_range)]
    color_range: Option<(f32, f32)>,
    /// Batch: left images; the right image of the same name is read from --right-dir
    #[arg(long, requires_all = ["right_dir", "output"])]
    left_dir: Option<PathBuf>,
    #[arg(long)]
    right_dir: Option<PathBuf>,
    /// Batch: a file of lines `LEFT RIGHT OUT`
    #[arg(long, conflicts_with = "left_dir")]
    list: Option<PathBuf>,
    /// Batch: the extension of the outputs
    #[arg(long, default_value = "pfm", value_parser = ["pfm", "png", "npy"])]
    format: String,
}

#[derive(clap::Args)]
struct CheckArgs {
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

#[derive(clap::Args)]
struct EvalArgs {
    /// A predicted disparity (.pfm, KITTI .png or .npy)
    #[arg(long, requires = "gt", conflicts_with_all = ["model", "dataset"])]
    pred: Option<PathBuf>,
    /// The ground truth (.pfm with inf for unknown, KITTI .png with 0 for unknown, or .npy)
    #[arg(long, requires = "pred")]
    gt: Option<PathBuf>,
    /// Only score pixels where this 8-bit mask is 255 (Middlebury/ETH3D mask0nocc.png)
    #[arg(long, requires = "gt")]
    mask: Option<PathBuf>,
    /// An exported PhasorNet to run over a dataset
    #[arg(long, requires_all = ["dataset", "root"], conflicts_with = "pred_dir")]
    model: Option<PathBuf>,
    /// Score another method's predictions over a dataset instead of running a model:
    /// DIR/<sample>.pfm (or .png, .npy), <sample> as the table names it
    #[arg(long, value_name = "DIR", requires_all = ["dataset", "root"])]
    pred_dir: Option<PathBuf>,
    /// The dataset layout
    #[arg(long, value_parser = ["kitti2015", "kitti2012", "middlebury", "eth3d", "sceneflow"])]
    dataset: Option<String>,
    /// The dataset's root folder
    #[arg(long)]
    root: Option<PathBuf>,
    /// all or noc (KITTI, Middlebury, ETH3D); finalpass or cleanpass (Scene Flow)
    #[arg(long)]
    split: Option<String>,
    #[arg(long, value_enum, default_value = "ort")]
    backend: BackendArg,
    #[command(flatten)]
    threads: ThreadArgs,
    /// Single files: print JSON instead of a table. Datasets: also write JSON to this file
    #[arg(long, num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Datasets: also write per-image metrics as CSV to this file
    #[arg(long)]
    csv: Option<PathBuf>,
}

#[derive(clap::Args)]
struct BenchArgs {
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
    /// Timed runs (the median, min and max are reported)
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..))]
    runs: u32,
    /// Untimed runs first
    #[arg(long, default_value_t = 1)]
    warmup: u32,
    /// Skip the per-node profile
    #[arg(long)]
    no_profile: bool,
    /// Skip the reference conv stack (the yardstick of the throughput target)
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

#[derive(clap::Args)]
struct SynthArgs {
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

const HEADER: [&str; 11] = [
    "image", "pixels", "EPE", "RMS", "Bad0.5", "Bad1", "Bad2", "Bad3", "Bad4", "D1", "D1-edge",
];

fn row(name: &str, m: &Metrics) -> Vec<String> {
    let mut r = vec![
        name.to_string(),
        m.pixels.to_string(),
        format!("{:.3}", m.epe),
        format!("{:.3}", m.rms),
    ];
    r.extend(m.bad.iter().map(|(_, v)| format!("{v:.2}")));
    r.push(format!("{:.2}", m.d1));
    r.push(if m.d1_edge.is_nan() {
        "-".into()
    } else {
        format!("{:.2}", m.d1_edge)
    });
    r
}

fn print_table(rows: &[Vec<String>]) {
    let widths: Vec<usize> = (0..HEADER.len())
        .map(|i| {
            rows.iter()
                .map(|r| r[i].len())
                .chain([HEADER[i].len()])
                .max()
                .unwrap()
        })
        .collect();
    let line = |cells: Vec<&str>| {
        cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:>w$}"))
            .collect::<Vec<_>>()
            .join("  ")
    };
    println!("{}", line(HEADER.to_vec()));
    for r in rows {
        println!("{}", line(r.iter().map(|s| s.as_str()).collect()));
    }
}

fn json_of(name: &str, m: &Metrics) -> serde_json::Value {
    let mut v = serde_json::to_value(m).expect("metrics serialise");
    v["image"] = name.into();
    v["bad"] = m
        .bad
        .iter()
        .map(|(t, p)| (format!("{t}"), serde_json::Value::from(*p)))
        .collect::<serde_json::Map<_, _>>()
        .into();
    if m.d1_edge.is_nan() {
        v["d1_edge"] = serde_json::Value::Null;
    }
    v
}

fn mask_of(path: &Path, w: usize, h: usize) -> anyhow::Result<Vec<bool>> {
    let (mw, mh, m) = formats::read_mask(path, |v| v == 255)?;
    if (mw, mh) != (w, h) {
        bail!(
            "mask {} is {mw}x{mh}, the ground truth {w}x{h}",
            path.display()
        );
    }
    Ok(m)
}

/// Scores `pred` against the ground-truth file, restricted to a mask file's 255 pixels if given.
fn score(pred: &phasor_eval::Disparity, gt: &Path, mask: Option<&Path>) -> anyhow::Result<Metrics> {
    let g = formats::read_disparity(gt)?;
    let mask = mask.map(|m| mask_of(m, g.width, g.height)).transpose()?;
    Ok(metrics::evaluate(pred, &g, mask.as_deref())
        .with_context(|| format!("against {}", gt.display()))?)
}

fn eval(a: EvalArgs) -> anyhow::Result<()> {
    if let (Some(pred), Some(gt)) = (&a.pred, &a.gt) {
        let p = formats::read_disparity(pred)?;
        let m = score(&p, gt, a.mask.as_deref())
            .with_context(|| format!("scoring {}", pred.display()))?;
        let name = pred.display().to_string();
        if a.json.is_some() {
            println!("{}", serde_json::to_string_pretty(&json_of(&name, &m))?);
        } else {
            print_table(&[row(&name, &m)]);
        }
        return Ok(());
    }
    let (Some(ds), Some(root)) = (&a.dataset, &a.root) else {
        bail!("give --pred and --gt, or --model (or --pred-dir) with --dataset and --root");
    };
    let threads = a.threads.checked()?;
    let dataset = datasets::Dataset::parse(ds).expect("clap checked the name");
    let samples = datasets::samples(dataset, root, a.split.as_deref())?;
    let mut stereo = match (&a.model, &a.pred_dir) {
        (Some(model), _) => Some(phasor_cli::Stereo::load(model, a.backend.into(), threads)?),
        (None, Some(dir)) if !dir.is_dir() => bail!("--pred-dir {}: not a folder", dir.display()),
        (None, Some(_)) => None,
        (None, None) => bail!("give --model or --pred-dir with --dataset and --root"),
    };
    let bar = indicatif::ProgressBar::new(samples.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} {msg} [{elapsed_precise}, {eta} left]",
        )
        .expect("template"),
    );
    let mut results = Vec::new();
    for s in &samples {
        bar.set_message(s.name.clone());
        let pred = match (&mut stereo, &a.pred_dir) {
            (Some(stereo), _) => stereo
                .run_files(&s.left, &s.right)
                .with_context(|| format!("sample {}", s.name))?,
            (None, Some(dir)) => read_prediction(dir, &s.name)?,
            (None, None) => unreachable!("checked above"),
        };
        let m = score(&pred, &s.gt, s.mask.as_deref())
            .with_context(|| format!("scoring {}", s.name))?;
        results.push((s.name.clone(), m));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let all: Vec<Metrics> = results.iter().map(|(_, m)| m.clone()).collect();
    let total = metrics::combine(&all).expect("at least one sample");
    let mut rows: Vec<Vec<String>> = results.iter().map(|(n, m)| row(n, m)).collect();
    rows.push(row("total", &total));
    print_table(&rows);
    println!(
        "{} on {} ({} images); headline metric: {}",
        ds,
        root.display(),
        results.len(),
        dataset.headline()
    );
    if let Some(p) = a.json.as_ref().filter(|p| p.as_os_str() != "-") {
        let doc = serde_json::json!({
            "dataset": ds, "root": root, "split": a.split.clone().unwrap_or_else(|| dataset.splits()[0].to_string()),
            "model": a.model, "predictions": a.pred_dir, "images": results.iter().map(|(n, m)| json_of(n, m)).collect::<Vec<_>>(), "total": json_of("total", &total),
        });
        phasor_graph::write_atomic(p, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.csv {
        let mut text = HEADER.join(",") + "\n";
        for r in &rows {
            text += &(r.join(",") + "\n");
        }
        phasor_graph::write_atomic(p, text.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

/// The prediction for sample `name` in `dir`: the first of `name`.pfm, .png and .npy.
fn read_prediction(dir: &Path, name: &str) -> anyhow::Result<phasor_eval::Disparity> {
    let tried: Vec<PathBuf> = ["pfm", "png", "npy"]
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .collect();
    match tried.iter().find(|p| p.is_file()) {
        Some(p) => Ok(formats::read_disparity(p)?),
        None => bail!(
            "--pred-dir: no prediction for sample {name} (looked for {})",
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Writes the disparity, and its colour view if asked, all or nothing.
fn write_output(
    stereo: &mut phasor_cli::Stereo,
    left: &Path,
    right: &Path,
    out: &Path,
    colour: Option<&Path>,
    colour_range: Option<(f32, f32)>,
) -> anyhow::Result<()> {
    let d = stereo.run_files(left, right)?;
    let bytes = phasor_eval::formats::encode_disparity(out, &d)?;
    let mut files: Vec<(&Path, &[u8])> = vec![(out, &bytes)];
    let view = colour
        .map(|_| phasor_cli::encode_colour(&d, colour_range))
        .transpose()?;
    if let (Some(c), Some((png, _, _))) = (colour, &view) {
        files.push((c, png));
    }
    phasor_graph::write_atomic_all(&files).map_err(|(p, e)| {
        anyhow::anyhow!(
            "cannot write {}: {e}{}",
            p.display(),
            if files.len() > 1 {
                " (nothing was written)"
            } else {
                ""
            }
        )
    })?;
    if let (Some(c), Some((_, lo, hi))) = (colour, view) {
        say_colour_range(c, lo, hi);
    }
    Ok(())
}

fn infer(a: InferArgs) -> anyhow::Result<()> {
    let threads = a.threads.checked()?;
    let mut jobs: Vec<(PathBuf, PathBuf, PathBuf)> = Vec::new();
    if let (Some(l), Some(r), Some(o)) = (&a.left, &a.right, &a.output) {
        jobs.push((l.clone(), r.clone(), o.clone()));
    } else if let (Some(ld), Some(rd), Some(out)) = (&a.left_dir, &a.right_dir, &a.output) {
        let mut lefts: Vec<PathBuf> = std::fs::read_dir(ld)
            .with_context(|| format!("cannot list {}", ld.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str())
                })
            })
            .collect();
        lefts.sort();
        if lefts.is_empty() {
            bail!("{}: no PNG or JPEG images", ld.display());
        }
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        for l in lefts {
            let name = l.file_name().unwrap();
            let stem = l.file_stem().unwrap().to_string_lossy().to_string();
            jobs.push((
                l.clone(),
                rd.join(name),
                out.join(format!("{stem}.{}", a.format)),
            ));
        }
    } else if let Some(list) = &a.list {
        let text = std::fs::read_to_string(list)
            .with_context(|| format!("cannot read {}", list.display()))?;
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'))
        {
            let parts: Vec<&str> = line.split_whitespace().collect();
            let [l, r, o] = parts.as_slice() else {
                bail!(
                    "{}:{}: expected `LEFT RIGHT OUT`, got `{line}`",
                    list.display(),
                    i + 1
                );
            };
            jobs.push((l.into(), r.into(), o.into()));
        }
    } else {
        bail!("give LEFT RIGHT -o OUT, or --left-dir/--right-dir with -o DIR, or --list FILE");
    }
    let mut stereo = phasor_cli::Stereo::load(&a.model, a.backend.into(), threads)?;
    if jobs.len() == 1 {
        let (l, r, o) = &jobs[0];
        return write_output(&mut stereo, l, r, o, a.color.as_deref(), a.color_range);
    }
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    for (l, r, o) in &jobs {
        bar.set_message(l.display().to_string());
        write_output(&mut stereo, l, r, o, None, None)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    eprintln!("wrote {} disparities", jobs.len());
    Ok(())
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    let (l, r) = match &a.images {
        Some(p) => {
            let (l, r) = (phasor_cli::read_rgb(&p[0])?, phasor_cli::read_rgb(&p[1])?);
            if l.shape() != r.shape() {
                bail!("{} and {} differ in size", p[0].display(), p[1].display());
            }
            (l.into_dyn(), r.into_dyn())
        }
        None => {
            limits::check_model_input("--size", a.size.0, a.size.1)?;
            phasor_cli::bench::synthetic_pair(a.size.0, a.size.1)
        }
    };
    let mut runs: Vec<(String, Vec<(String, ndarray::ArrayD<f32>)>)> = Vec::new();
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
            let disparity = phasor_cli::Stereo::disparity_output(&s, path)?;
            let out = s
                .run(&[l.view(), r.view()])
                .with_context(|| format!("running {} with {backend}", path.display()))?;
            phasor_cli::Stereo::check_disparity_shape(path, l.shape(), out[disparity].1.shape())?;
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

fn bench(a: BenchArgs) -> anyhow::Result<()> {
    use phasor_cli::bench;
    let (h, w) = a.size;
    if a.model.is_dir() {
        bail!("{}: is a directory, not a model file", a.model.display());
    }
    if !a.model.is_file() {
        bail!("{}: no such model file", a.model.display());
    }
    limits::check_model_input("--size", h, w)?;
    let threads = a.threads.checked()?;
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
        phasor_graph::write_atomic(p, serde_json::to_string_pretty(&reports)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}

fn synth(s: SynthArgs) -> anyhow::Result<()> {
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

fn color(a: ColorArgs) -> anyhow::Result<()> {
    let d = phasor_eval::formats::read_disparity(&a.disparity)?;
    let (png, lo, hi) = phasor_cli::encode_colour(&d, a.range)?;
    phasor_graph::write_atomic(&a.out, &png)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    say_colour_range(&a.out, lo, hi);
    Ok(())
}

fn say_colour_range(png: &Path, lo: f32, hi: f32) {
    eprintln!(
        "{}: turbo colours span {lo:.2} px (blue) to {hi:.2} px (red)",
        png.display()
    );
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Eval(a) => eval(a),
        Command::Infer(a) => infer(a),
        Command::Check(a) => check(a),
        Command::Bench(a) => bench(a),
        Command::Synth(s) => synth(s),
        Command::Color(a) => color(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasor: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
