//! `phasor-export OUT.onnx`: writes PhasorNet as an ONNX model.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{Parser, ValueEnum};
use phasor_ops_onnx::OpForm;
use phasornet::{Config, ExportOptions, Weights};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Ops {
    /// ai.phasornet custom ops (needs the plugin or an in-process registration; fastest)
    Custom,
    /// standard ONNX ops only (DFT, Conv, ConvTranspose), for runtimes without the plugin
    Standard,
}

/// Export PhasorNet, the phase-augmented stereo network, as an ONNX model.
///
/// Inputs `left` and `right`: float32 [N, 3, H, W], RGB in 0..255. Output `disparity`: float32
/// [N, 1, H, W] in pixels, then the per-scale estimates `disparity_init`, `disparity_half`,
/// `disparity_quarter`. N, H and W are symbolic unless --height and --width fix them.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Args {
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
}

/// The module a parameter or node belongs to: its first two dotted name parts.
fn module_of(name: &str) -> String {
    let scope = name.split('/').next().unwrap_or(name);
    scope.split('.').take(2).collect::<Vec<_>>().join(".")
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
        rows.entry(module_of(n)).or_default().0 += t.len();
    }
    for (node, _, f) in g.node_flops(&sym) {
        rows.entry(module_of(&node)).or_default().1 += f;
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

/// --weights (already read), then --seed, then the shipped checkpoint where it fits the
/// architecture, else seed 0 with a warning. Returns the weights and the metadata entry naming
/// them.
fn choose_weights(
    args: &Args,
    file: Option<Weights>,
    config: &Config,
) -> anyhow::Result<(Weights, String)> {
    if let (Some(w), Some(p)) = (file, &args.weights) {
        return Ok((w, format!("file:{}", p.display())));
    }
    if let Some(seed) = args.seed {
        return Ok((Weights::seeded(seed), format!("seeded:{seed}")));
    }
    if let Some(shipped) = phasornet::shipped::for_config(config).map_err(anyhow::Error::msg)? {
        let summary = shipped.summary().map_err(anyhow::Error::msg)?;
        let source = format!("shipped:{} ({summary})", shipped.name);
        return Ok((shipped.weights()?, source));
    }
    let names: Vec<&str> = phasornet::shipped::CHECKPOINTS
        .iter()
        .map(|s| s.name)
        .collect();
    eprintln!(
        "phasor-export: warning: no shipped checkpoint ({}) was trained for this architecture; \
         using untrained weights (seed 0). Give --weights, or --seed to silence this",
        names.join(", ")
    );
    Ok((Weights::seeded(0), "seeded:0".into()))
}

/// The architecture: --config (over --variant), else --variant, else the one the --weights file
/// records (`phasornet.config` metadata), else the `default` variant; then --max-disp. What
/// the user should know about the choice goes to stderr.
fn choose_config(args: &Args, file: Option<&Weights>) -> anyhow::Result<Config> {
    let trained = match file.and_then(Weights::trained_config) {
        Some(c) => Some(c?),
        None => None,
    };
    let weights_name = || {
        args.weights
            .as_ref()
            .map_or(String::new(), |p| p.display().to_string())
    };
    let mut config = match (&args.config, &args.variant, &trained) {
        (Some(p), _, _) => {
            // a configuration is a few hundred bytes; 1 MiB leaves room for any formatting
            let text = phasor_io::read_input_text(p, 1 << 20)
                .with_context(|| format!("cannot read configuration {}", p.display()))?;
            Config::from_json(&text, args.variant.as_deref())
                .map_err(|e| anyhow::anyhow!("configuration {}: {e}", p.display()))?
        }
        (None, Some(v), _) => Config::variant(v).map_err(|e| anyhow::anyhow!("--variant: {e}"))?,
        (None, None, Some(t)) => {
            eprintln!(
                "phasor-export: weights {}: exporting the architecture they record (phasornet.config)",
                weights_name()
            );
            t.clone()
        }
        (None, None, None) => Config::variant("default").map_err(anyhow::Error::msg)?,
    };
    if let Some(d) = args.max_disp {
        config.max_disp = d;
    }
    match (&trained, &args.weights) {
        (Some(t), _) => {
            let differ = config.differences(t);
            if !differ.is_empty() {
                eprintln!(
                    "phasor-export: warning: weights {} record another architecture than the one \
                     exported ({}; this export vs their phasornet.config); leave out --config and \
                     --variant to export theirs",
                    weights_name(),
                    differ.join(", ")
                );
            }
        }
        (None, Some(_)) if args.config.is_none() && config.d_init_window != 0 => eprintln!(
            "phasor-export: note: weights {} record no architecture (phasornet.config), so they \
             get the `{}` variant's, whose d_init_window is {}; weights trained with 0 (the \
             paper's soft-argmin: phasor-train's default before it moved to 8, and the twin's \
             plain Config()) need --config with their weights.json",
            weights_name(),
            args.variant.as_deref().unwrap_or("default"),
            config.d_init_window
        ),
        _ => {}
    }
    Ok(config)
}

fn run(args: Args) -> anyhow::Result<()> {
    let file = match &args.weights {
        Some(p) => Some(Weights::from_file(p)?),
        None => None,
    };
    let config = choose_config(&args, file.as_ref())?;
    config
        .validate()
        .map_err(|e| match (&args.config, args.max_disp) {
            (_, Some(d)) if e.to_string().starts_with("max_disp") => {
                anyhow::anyhow!("--max-disp {d}: {e}")
            }
            (Some(p), _) => anyhow::anyhow!("configuration {}: {e}", p.display()),
            (None, _) => anyhow::anyhow!("configuration: {e}"),
        })?;
    if !(20..=22).contains(&args.opset) {
        bail!(
            "--opset {}: supported opsets are 20 to 22 (DFT with an axis input and Gelu need 20)",
            args.opset
        );
    }
    let size = match (args.height, args.width) {
        (Some(h), Some(w)) => {
            let max = phasor_cli::limits::MAX_SIDE;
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
    let (mut weights, source) = choose_weights(&args, file, &config)?;
    if let Some(p) = &args.weights {
        for note in weights.notes() {
            eprintln!("phasor-export: weights {}: {note}", p.display());
        }
    }
    let opts = ExportOptions {
        config: config.clone(),
        ops: form,
        size,
        probes: args.probes,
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
    phasor_cli::save_model(&g, &args.out)?;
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

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasor-export: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
