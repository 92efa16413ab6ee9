//! `phasor models`: the checkpoints an export can get, each with how it was trained.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasornet::shipped::{Checkpoint, CHECKPOINTS};

#[derive(clap::Args)]
pub struct ModelsArgs {
    /// Also list the checkpoints in this folder (NAME.safetensors beside its label NAME.json, as
    /// graphs/phasornet/weights holds them); give one to `phasor export --weights`
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// Print JSON (one object per checkpoint) instead of a table
    #[arg(long)]
    json: bool,
}

#[derive(serde::Serialize)]
struct Listed {
    name: String,
    /// "built in", or the safetensors file to give `phasor export --weights`
    source: String,
    /// The named variant whose architecture it was trained for, if one is
    variant: Option<&'static str>,
    /// Whether `phasor export` embeds it for that variant by default
    default: bool,
    parameters: usize,
    bytes: usize,
    summary: String,
}

fn listed(c: &Checkpoint, source: String, default: bool) -> anyhow::Result<Listed> {
    Ok(Listed {
        name: Path::new(c.name)
            .file_name()
            .map_or(c.name.to_string(), |n| n.to_string_lossy().into_owned()),
        source,
        variant: c.variant()?,
        default,
        parameters: c.parameters()?,
        bytes: c.safetensors.len(),
        summary: c.summary()?,
    })
}

/// The checkpoints of `dir`, by name: each `.safetensors` with a `.json` label beside it.
fn from_folder(dir: &Path) -> anyhow::Result<Vec<Listed>> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("--dir {}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("--dir {}: no .safetensors files", dir.display());
    }
    let limit = phasornet::weights::MAX_WEIGHTS_BYTES;
    let mut out = Vec::new();
    for file in files {
        let label_path = file.with_extension("json");
        let label = phasor_io::read_input_text(&label_path, 1 << 20).with_context(|| {
            format!(
                "{}: its label {} cannot be read",
                file.display(),
                label_path.display()
            )
        })?;
        let bytes = phasor_io::read_input(&file, limit)
            .with_context(|| format!("cannot read {}", file.display()))?;
        let stem = file.with_extension("");
        let name = stem.to_string_lossy();
        let c = Checkpoint {
            name: &name,
            safetensors: &bytes,
            label: &label,
        };
        out.push(listed(&c, file.display().to_string(), false)?);
    }
    Ok(out)
}

pub fn run(a: ModelsArgs) -> anyhow::Result<()> {
    let mut all = CHECKPOINTS
        .iter()
        .map(|c| listed(c, "built in".into(), true))
        .collect::<anyhow::Result<Vec<_>>>()?;
    if let Some(dir) = &a.dir {
        // a built-in checkpoint's own file in the folder is listed once, as built in
        let files = from_folder(dir)?;
        all.extend(files.into_iter().filter(|f| {
            !CHECKPOINTS
                .iter()
                .any(|c| c.name == f.name && c.safetensors.len() == f.bytes)
        }));
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
        return Ok(());
    }
    let width = all.iter().map(|l| l.name.len()).max().unwrap_or(4);
    println!(
        "{:width$}  {:>7}  {:>10}  {:>8}  source",
        "name", "variant", "parameters", "MB"
    );
    for l in &all {
        let variant = l.variant.unwrap_or("-");
        let variant = if l.default {
            format!("{variant}*")
        } else {
            variant.to_string()
        };
        println!(
            "{:width$}  {variant:>7}  {:>10}  {:>8.1}  {}",
            l.name,
            l.parameters,
            l.bytes as f64 / 1e6,
            l.source
        );
        println!("{:width$}  {}", "", l.summary);
    }
    println!("* the variant's default: `phasor export [--variant V]` embeds it");
    if all.iter().any(|l| l.variant.is_none()) {
        println!("- not a named variant: the file records its architecture for `--weights`");
    }
    if a.dir.is_none() {
        println!(
            "earlier checkpoints: `phasor models --dir graphs/phasornet/weights` in the checkout"
        );
    }
    Ok(())
}
