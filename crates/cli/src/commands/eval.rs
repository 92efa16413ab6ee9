//! `phasor eval`: score one prediction, a folder of predictions or a model over a dataset.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasor_eval::{confidence, datasets, formats, metrics, Metrics};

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
    /// Datasets: also the sparsification curve, D1 over the most confident 100%, 95%, ... 5%
    /// of the pixels. With --model each pair runs twice (the mirrored pair's left-right check)
    /// and the model needs its `peak` output; with --pred-dir the maps come from
    /// --confidence-dir
    #[arg(long, requires = "dataset")]
    sparsification: bool,
    /// With --sparsification: also D1 and the share kept over the pixels whose confidence is at
    /// least T (0 to 1)
    #[arg(long, value_name = "T", requires = "sparsification",
          value_parser = crate::commands::infer::parse_threshold)]
    min_confidence: Option<f32>,
    /// With --pred-dir and --sparsification: DIR/<sample>.png (16-bit), .npy or .pfm, each
    /// prediction's confidence
    #[arg(long, value_name = "DIR", requires_all = ["pred_dir", "sparsification"])]
    confidence_dir: Option<PathBuf>,
}

/// The shares of the sparsification curve: 100% to 5% in steps of 5%.
const KEPT: [f64; 20] = [
    1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2,
    0.15, 0.1, 0.05,
];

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

/// The ground-truth file, and a mask file's 255 pixels if given, read once for every measure.
fn truth(
    gt: &Path,
    mask: Option<&Path>,
) -> anyhow::Result<(phasor_eval::Disparity, Option<Vec<bool>>)> {
    let g = formats::read_disparity(gt)?;
    let mask = mask.map(|m| mask_of(m, g.width, g.height)).transpose()?;
    Ok((g, mask))
}

/// Scores `pred` against the truth of `gt` (read by [`truth`]).
fn score(
    pred: &phasor_eval::Disparity,
    (g, mask): &(phasor_eval::Disparity, Option<Vec<bool>>),
    gt: &Path,
) -> anyhow::Result<Metrics> {
    metrics::evaluate(pred, g, mask.as_deref()).with_context(|| format!("against {}", gt.display()))
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    if let (Some(pred), Some(gt)) = (&a.pred, &a.gt) {
        let p = formats::read_disparity(pred)?;
        let m = truth(gt, a.mask.as_deref())
            .and_then(|t| score(&p, &t, gt))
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
    if a.sparsification {
        match &stereo {
            Some(st) if !st.has_peak() => bail!("--sparsification: {}", st.no_peak()),
            None if a.confidence_dir.is_none() => {
                bail!("--sparsification with --pred-dir needs --confidence-dir")
            }
            _ => {}
        }
    }
    let bar = crate::progress(samples.len(), a.quiet);
    let mut results = Vec::new();
    let mut scored = Vec::new();
    for s in &samples {
        bar.set_message(s.name.clone());
        let (pred, confidence) = match (&mut stereo, &a.pred_dir) {
            (Some(stereo), _) => {
                let ran = stereo
                    .run_files_keeping_left(&s.left, &s.right, a.sparsification)
                    .with_context(|| format!("sample {}", s.name))?;
                (ran.disparity, ran.confidence)
            }
            (None, Some(dir)) => {
                let pred = read_prediction(dir, &s.name)?;
                let c = match &a.confidence_dir {
                    Some(cd) => Some(read_confidence(cd, &s.name, &pred)?),
                    None => None,
                };
                (pred, c)
            }
            (None, None) => unreachable!("checked above"),
        };
        let t = truth(&s.gt, s.mask.as_deref()).with_context(|| format!("scoring {}", s.name))?;
        let m = score(&pred, &t, &s.gt).with_context(|| format!("scoring {}", s.name))?;
        if let Some(c) = &confidence {
            scored.extend(confidence::scored_pixels(&pred, &t.0, t.1.as_deref(), c));
        }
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
    let curve = a
        .sparsification
        .then(|| confidence::sparsification(&scored, &KEPT));
    let at_threshold = a.min_confidence.map(|t| confidence::above(&scored, t));
    if let Some(curve) = &curve {
        println!("sparsification (the most confident pixels kept):");
        println!("{:>6}  {:>10}  {:>6}", "kept", "confidence", "D1");
        for p in curve {
            println!(
                "{:>5.1}%  {:>10.4}  {:>5.2}%",
                100.0 * p.kept,
                p.threshold,
                p.d1
            );
        }
    }
    match (a.min_confidence, &at_threshold) {
        (Some(t), Some(Some(p))) => println!(
            "confidence at least {t}: {:.2}% of the pixels kept, D1 {:.2}% over them",
            100.0 * p.kept,
            p.d1
        ),
        (Some(t), Some(None)) => println!("confidence at least {t}: no pixel kept"),
        _ => {}
    }
    if let Some(p) = a.json.as_ref().filter(|p| p.as_os_str() != "-") {
        let doc = serde_json::json!({
            "dataset": ds, "root": root, "split": a.split.clone().unwrap_or_else(|| dataset.splits()[0].to_string()),
            "model": a.model, "predictions": a.pred_dir, "images": results.iter().map(|(n, m)| json_of(n, m)).collect::<Vec<_>>(), "total": json_of("total", &total),
            "sparsification": curve,
            "min_confidence": at_threshold.map(|p| serde_json::json!({"threshold": a.min_confidence, "kept": p})),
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

/// The first of `dir/name.EXT` for `exts` that exists, or an error naming `flag` and every path
/// tried.
fn first_of(
    dir: &Path,
    name: &str,
    exts: &[&str],
    flag: &str,
    what: &str,
) -> anyhow::Result<PathBuf> {
    let tried: Vec<PathBuf> = exts
        .iter()
        .map(|e| dir.join(format!("{name}.{e}")))
        .collect();
    match tried.iter().find(|p| p.is_file()) {
        Some(p) => Ok(p.clone()),
        None => bail!(
            "{flag}: no {what} for sample {name} (looked for {})",
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The prediction for sample `name` in `dir`: the first of `name`.pfm, .png and .npy.
fn read_prediction(dir: &Path, name: &str) -> anyhow::Result<phasor_eval::Disparity> {
    let p = first_of(
        dir,
        name,
        &["pfm", "png", "npy"],
        "--pred-dir",
        "prediction",
    )?;
    Ok(formats::read_disparity(&p)?)
}

/// The confidence of sample `name`'s prediction in `dir`: the first of `name`.png, .npy and .pfm,
/// at the prediction's size.
fn read_confidence(
    dir: &Path,
    name: &str,
    pred: &phasor_eval::Disparity,
) -> anyhow::Result<Vec<f32>> {
    let p = &first_of(
        dir,
        name,
        &["png", "npy", "pfm"],
        "--confidence-dir",
        "confidence",
    )?;
    let c = confidence::read(p)?;
    if (c.width, c.height) != (pred.width, pred.height) {
        bail!(
            "{} is {}x{} but its prediction is {}x{}",
            p.display(),
            c.width,
            c.height,
            pred.width,
            pred.height
        );
    }
    Ok(c.data)
}
