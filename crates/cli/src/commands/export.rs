//! `phasor export OUT.onnx` (also the `phasor-export` binary): writes PhasorNet as an ONNX model.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::ValueEnum;
use phasor_ops_onnx::OpForm;
use phasornet::{choose, ExportOptions, Weights};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Ops {
    /// ai.phasornet custom ops (needs the plugin or an in-process registration; fastest)
    Custom,
    /// standard ONNX ops only (MatMul, Conv, ConvTranspose), for runtimes without the plugin
    Standard,
}

/// The one-line help of the export, for `phasor export` and `phasor-export` alike.
pub const ABOUT: &str = "Export PhasorNet, the phase-augmented stereo network, as an ONNX model";

/// The long help of the export.
pub const LONG_ABOUT: &str = "Export PhasorNet, the phase-augmented stereo network, as an ONNX \
model.

Inputs `left` and `right`: float32 [N, 3, H, W], RGB in 0..255. Output `disparity`: float32 [N, 1, \
H, W] in pixels, then the per-scale estimates `disparity_init`, `disparity_half`, \
`disparity_quarter`. N, H and W are symbolic unless --height and --width fix them.";

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// Where to write the model (written atomically)
    out: PathBuf,
    /// Load parameters from a safetensors file with PyTorch names and layouts (f32, f16, bf16 or
    /// f64); the architecture it records (phasor-train's files do) is exported unless --config or
    /// --variant is given. Without it (and without --seed) the default and `lite` architectures
    /// get their shipped checkpoints, trained on photo-made and procedural scenes (see
    /// docs/training.md)
    #[arg(long, value_name = "FILE")]
    weights: Option<PathBuf>,
    /// Operator form for the FFT and wavelet ops
    #[arg(long, value_enum, default_value = "custom")]
    ops: Ops,
    /// Maximum disparity D in pixels, a multiple of 4 from 4 to 1024 (overrides the configuration)
    #[arg(long, value_name = "D")]
    max_disp: Option<usize>,
    /// A JSON configuration of the architecture's open choices (see docs/architecture.md); its
    /// fields override the variant's, or, where neither it nor --variant names one, the field
    /// defaults (the paper's model: d_init_window 0), as in every weights.json
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// A named configuration: default (the paper's model with a d_init window of 8, the shipped
    /// checkpoint's), no-pac, no-wqa, no-cdga, symmetric-wqa (the paper's ablations of it), lite
    /// (a light model for CPUs) or half-refine (GCFRM at 1/2, convex upsampling)
    #[arg(long, value_name = "NAME")]
    variant: Option<String>,
    /// Fix the input height (with --width) instead of a symbolic H; 64 to 16384
    #[arg(long, value_name = "H", requires = "width")]
    height: Option<usize>,
    /// Fix the input width (with --height) instead of a symbolic W; 64 to 16384
    #[arg(long, value_name = "W", requires = "height")]
    width: Option<usize>,
    /// Default-domain ONNX opset, 20 to 22 (20 needs onnxruntime 1.17 or newer)
    #[arg(long, value_name = "N", default_value_t = phasor_graph::DEFAULT_OPSET)]
    opset: i64,
    /// Use deterministic untrained weights from this seed instead of a shipped checkpoint
    #[arg(long, value_name = "S", conflicts_with = "weights")]
    seed: Option<u64>,
    /// Also write the parameters used, as safetensors (names and shapes to convert a checkpoint to)
    #[arg(long, value_name = "FILE")]
    save_weights: Option<PathBuf>,
    /// When --weights does not fit, list every missing, unexpected and mis-shaped name
    #[arg(long)]
    list_mismatches: bool,
    /// Print parameters and GFLOPs per module (at --height x --width, or 384x1248, batch 1)
    #[arg(long)]
    summary: bool,
    /// Also output 24 internal tensors (features, volumes, both GCFRM streams) as `probe.*`, at
    /// the padded size, to compare with the PyTorch twin (see docs/training.md)
    #[arg(long)]
    probes: bool,
    /// Also output `peak`: the finest cost volume's largest softmax weight per pixel (1/D to 1),
    /// which `phasor infer --confidence` needs; it costs two more reads of that volume
    #[arg(long)]
    peak: bool,
}

fn print_summary(
    g: &phasor_graph::Graph,
    used: &[(String, phasor_graph::Tensor)],
    size: (usize, usize),
) {
    use std::collections::BTreeMap;
    let (h, w) = size;
    let sym = |s: &str| match s {
        "N" => Some(1),
        "H" => Some(h as i64),
        "W" => Some(w as i64),
        _ => None,
    };
    let mut rows: BTreeMap<String, (usize, f64)> = BTreeMap::new();
    for (n, t) in used {
        rows.entry(phasornet::naming::scope(n)).or_default().0 += t.len();
    }
    for (node, _, f) in g.node_flops(&sym) {
        rows.entry(phasornet::naming::scope(&node)).or_default().1 += f;
    }
    let (tp, tf) = rows
        .values()
        .fold((0, 0.0), |(p, f), (a, b)| (p + a, f + b));
    println!("| module | parameters | GFLOPs at 1x3x{h}x{w} |");
    println!("|---|---:|---:|");
    for (m, (p, f)) in &rows {
        println!("| {m} | {p} | {:.2} |", f / 1e9);
    }
    println!("| total | {tp} | {:.2} |", tf / 1e9);
}

/// Runs the export; `prog` prefixes what it tells the user (`phasor export` or `phasor-export`).
pub fn run(args: ExportArgs, prog: &str) -> anyhow::Result<()> {
    let file = match &args.weights {
        Some(p) => Some(Weights::from_file(p)?),
        None => None,
    };
    let text = match &args.config {
        // a configuration is a few hundred bytes; 1 MiB leaves room for any formatting
        Some(p) => Some(
            phasor_io::read_input_text(p, 1 << 20)
                .with_context(|| format!("cannot read configuration {}", p.display()))?,
        ),
        None => None,
    };
    let named = choose::Named {
        config: text.as_deref().zip(args.config.as_deref()),
        variant: args.variant.as_deref(),
        weights: file.as_ref().zip(args.weights.as_deref()),
        max_disp: args.max_disp,
    };
    let chosen = choose::architecture(&named).map_err(anyhow::Error::msg)?;
    for note in &chosen.notes {
        eprintln!("{prog}: {note}");
    }
    let config = chosen.value;
    if !(20..=22).contains(&args.opset) {
        bail!(
            "--opset {}: supported opsets are 20 to 22 (DFT with an axis input and Gelu need 20)",
            args.opset
        );
    }
    let size = match (args.height, args.width) {
        (Some(h), Some(w)) => {
            let max = crate::limits::MAX_SIDE;
            if h < phasornet::MIN_SIZE || w < phasornet::MIN_SIZE || h > max || w > max {
                bail!(
                    "--height {h} --width {w}: both must be from {} to {max}",
                    phasornet::MIN_SIZE
                );
            }
            Some((h, w))
        }
        _ => None,
    };
    let form = match args.ops {
        Ops::Custom => OpForm::Custom,
        Ops::Standard => OpForm::Standard,
    };
    let chosen = choose::weights(file.zip(args.weights.as_deref()), args.seed, &config)
        .map_err(anyhow::Error::msg)?;
    for note in &chosen.notes {
        eprintln!("{prog}: {note}");
    }
    let (mut weights, source) = chosen.value;
    let opts = ExportOptions {
        config: config.clone(),
        ops: form,
        size,
        probes: args.probes,
        peak: args.peak,
    };
    let mut g = phasornet::build(&opts, &mut weights).map_err(anyhow::Error::msg)?;
    let used = weights.finish().map_err(|e| match args.list_mismatches {
        true => anyhow::anyhow!("{e:#}"),
        false => anyhow::anyhow!("{e}"),
    })?;
    g.set_opset("", args.opset);
    g.producer_name = "phasor-export".into();
    g.producer_version = env!("CARGO_PKG_VERSION").into();
    g.doc_string = "PhasorNet stereo matching. Inputs left/right: float32 [N,3,H,W] RGB 0..255. \
                    Output disparity: float32 [N,1,H,W] in pixels; then disparity_init, disparity_half, disparity_quarter."
        .into();
    let params: usize = used.iter().map(|(_, t)| t.len()).sum();
    g.metadata = vec![
        ("phasornet.config".into(), serde_json::to_string(&config)?),
        ("phasornet.ops".into(), form.name().into()),
        ("phasornet.parameters".into(), params.to_string()),
        ("phasornet.weights".into(), source),
        (
            "phasornet.outputs".into(),
            "disparity,disparity_init,disparity_half,disparity_quarter".into(),
        ),
        (
            "ai.phasornet.version".into(),
            phasor_ops::DOMAIN_VERSION.to_string(),
        ),
    ];
    // Every counted FLOP scales with the padded pixels (convs, and attention transposed to
    // channels), so one figure per pixel gives `phasor bench` the GFLOPs at any size.
    let (fh, fw) = size.unwrap_or((384, 1248));
    let pad = phasornet::padded_size;
    let sym = |s: &str| match s {
        "N" => Some(1),
        "H" => Some(fh as i64),
        "W" => Some(fw as i64),
        _ => None,
    };
    let flops: f64 = g.node_flops(&sym).iter().map(|(_, _, f)| f).sum();
    g.metadata.push((
        "phasornet.flops_per_pixel".into(),
        format!("{}", flops / (pad(fh) * pad(fw)) as f64),
    ));
    if form == OpForm::Custom {
        g.metadata
            .push(("ai.phasornet.plugin".into(), "libphasornet_ops.so".into()));
    }
    if let Some(p) = &args.save_weights {
        phasornet::weights::save_safetensors(p, &used, Some(&config))
            .map_err(anyhow::Error::msg)?;
    }
    crate::save_model(&g, &args.out)?;
    if args.summary {
        print_summary(&g, &used, size.unwrap_or((384, 1248)));
    }
    eprintln!(
        "wrote {} ({} parameters, {} nodes, {} ops)",
        args.out.display(),
        params,
        g.num_nodes(),
        form.name()
    );
    Ok(())
}
