//! `phasor`: evaluate disparities as the stereo benchmarks do, and make synthetic pairs.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Parser, Subcommand, ValueEnum};
use phasor_eval::{datasets, formats, metrics, Metrics};
use phasor_runtime::Backend;

#[derive(Parser)]
#[command(
    version,
    about = "PhasorNet tools: benchmark evaluation and synthetic stereo data"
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
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Backend {
        match b {
            BackendArg::Tract => Backend::Tract,
            BackendArg::Ort => Backend::Ort,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Score disparities: one prediction against its ground truth, or a model over a dataset.
    ///
    /// Metrics over valid ground-truth pixels: EPE (AvgErr), RMS, Bad 0.5/1/2/3/4 (% with error
    /// > t px), D1 (% with error > 3 px and > 5% of the truth), and D1 within 3 px of
    /// ground-truth disparity edges (jumps > 1 px between 4-neighbours).
    Eval(EvalArgs),
    /// Write synthetic stereo pairs with exact ground truth in the Middlebury layout.
    Synth(SynthArgs),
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
    #[arg(long, requires_all = ["dataset", "root"])]
    model: Option<PathBuf>,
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
    /// Intra-op threads for onnxruntime (0: its default)
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Single files: print JSON instead of a table. Datasets: also write JSON to this file
    #[arg(long, num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Datasets: also write per-image metrics as CSV to this file
    #[arg(long)]
    csv: Option<PathBuf>,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Output folder (scene_000, scene_001, ... are created in it)
    out: PathBuf,
    #[arg(long, default_value_t = 4)]
    count: usize,
    /// Image size as HxW
    #[arg(long, default_value = "128x192", value_parser = parse_size)]
    size: (usize, usize),
    /// The largest disparity of a foreground object
    #[arg(long, default_value_t = 48.0)]
    max_disp: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}` is not HxW"))?;
    let parse = |v: &str| v.parse::<usize>().map_err(|_| format!("`{s}` is not HxW"));
    let (h, w) = (parse(h)?, parse(w)?);
    if h == 0 || w == 0 {
        return Err(format!("`{s}`: sizes must be positive"));
    }
    Ok((h, w))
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

fn eval(a: EvalArgs) -> anyhow::Result<()> {
    if let (Some(pred), Some(gt)) = (&a.pred, &a.gt) {
        let p = formats::read_disparity(pred)?;
        let g = formats::read_disparity(gt)?;
        let mask = a
            .mask
            .as_ref()
            .map(|m| mask_of(m, g.width, g.height))
            .transpose()?;
        let m = metrics::evaluate(&p, &g, mask.as_deref())
            .with_context(|| format!("scoring {} against {}", pred.display(), gt.display()))?;
        let name = pred.display().to_string();
        if a.json.is_some() {
            println!("{}", serde_json::to_string_pretty(&json_of(&name, &m))?);
        } else {
            print_table(&[row(&name, &m)]);
        }
        return Ok(());
    }
    let (Some(model), Some(ds), Some(root)) = (&a.model, &a.dataset, &a.root) else {
        bail!("give --pred and --gt, or --model with --dataset and --root");
    };
    let dataset = datasets::Dataset::parse(ds).expect("clap checked the name");
    let samples = datasets::samples(dataset, root, a.split.as_deref())?;
    let mut stereo = phasor_cli::Stereo::load(model, a.backend.into(), a.threads)?;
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
        let pred = stereo
            .run_files(&s.left, &s.right)
            .with_context(|| format!("sample {}", s.name))?;
        let gt = formats::read_disparity(&s.gt)?;
        let mask = s
            .mask
            .as_ref()
            .map(|m| mask_of(m, gt.width, gt.height))
            .transpose()?;
        let m = metrics::evaluate(&pred, &gt, mask.as_deref())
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
            "model": model, "images": results.iter().map(|(n, m)| json_of(n, m)).collect::<Vec<_>>(), "total": json_of("total", &total),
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Eval(a) => eval(a),
        Command::Synth(s) => {
            phasor_eval::synth::generate(&s.out, s.count, s.size.0, s.size.1, s.max_disp, s.seed)
                .map(|()| eprintln!("wrote {} scenes to {}", s.count, s.out.display()))
                .map_err(anyhow::Error::from)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasor: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
