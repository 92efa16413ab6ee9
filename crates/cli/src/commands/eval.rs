//! `phasor eval`: score one prediction, a folder of predictions or a model over a dataset.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasor_eval::{datasets, formats, metrics, Metrics};

use super::{BackendArg, ThreadArgs};

#[derive(clap::Args)]
pub struct EvalArgs {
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
    /// Datasets: no progress bar (it is drawn only where stderr is a terminal)
    #[arg(long)]
    quiet: bool,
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
    metrics::evaluate(pred, &g, mask.as_deref())
        .with_context(|| format!("against {}", gt.display()))
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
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
        (Some(model), _) => Some(crate::Stereo::load(model, a.backend.into(), threads)?),
        (None, Some(dir)) if !dir.is_dir() => bail!("--pred-dir {}: not a folder", dir.display()),
        (None, Some(_)) => None,
        (None, None) => bail!("give --model or --pred-dir with --dataset and --root"),
    };
    let bar = crate::progress(samples.len(), a.quiet);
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
        phasor_io::write_atomic(p, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.csv {
        let mut text = HEADER.join(",") + "\n";
        for r in &rows {
            text += &(r.join(",") + "\n");
        }
        phasor_io::write_atomic(p, text.as_bytes())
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
