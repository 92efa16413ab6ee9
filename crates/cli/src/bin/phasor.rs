//! `phasor`: export, inference on image pairs, cross-runtime checks, benchmarks, evaluation, synthetic pairs
//! and colour views; one file per subcommand in `phasor_cli::commands`.

use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};
use phasor_cli::commands::{
    bench, check, color, depth, eval, export, infer, models, rectify, synth,
};
use phasor_cli::limits::{self, Limit};

#[derive(Parser)]
#[command(
    name = "phasor",
    version = phasor_cli::version::short(),
    long_version = phasor_cli::version::long(),
    about = "PhasorNet tools: export to ONNX, inference on image pairs, depth and point clouds, rectification, cross-runtime checks, benchmarks of speed and memory, evaluation, synthetic stereo data",
    after_help = limits::help()
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    #[command(about = export::ABOUT, long_about = export::LONG_ABOUT)]
    Export(export::ExportArgs),
    /// Run an exported model on an image pair (or many) and write the disparity.
    ///
    /// The output format follows the extension: .pfm (float, Middlebury/ETH3D), .png (16-bit,
    /// KITTI: disparity*256) or .npy. Images: PNG, JPEG, BMP, TIFF or WebP, 8 or 16 bit, gray, RGB or RGBA.
    #[command(after_help = limits::help_for(&[Limit::Images, Limit::Threads]))]
    // boxed: the largest arguments by far, and the enum is as large as its largest variant
    Infer(Box<infer::InferArgs>),
    /// Certify that tract and onnxruntime (and a standard-op export) agree on a model.
    #[command(after_help = limits::help_for(&[Limit::Images, Limit::Threads, Limit::Tolerance]))]
    Check(check::CheckArgs),
    /// Score disparities: one prediction against its ground truth, or a model over a dataset.
    ///
    /// Metrics over valid ground-truth pixels: EPE (AvgErr), RMS, Bad 0.5/1/2/3/4 (% with
    /// error > t px), D1 (% with error > 3 px and > 5% of the truth), and D1 within 3 px of
    /// ground-truth disparity edges (jumps > 1 px between 4-neighbours).
    #[command(after_help = limits::help_for(&[Limit::Images, Limit::Threads, Limit::DisparityFiles]))]
    Eval(eval::EvalArgs),
    /// Write synthetic stereo pairs with exact ground truth in the Middlebury layout.
    #[command(after_help = limits::help_for(&[Limit::Images, Limit::Synth]))]
    Synth(synth::SynthArgs),
    /// Colour a disparity file (a prediction or a ground truth) with `infer --color`'s turbo map.
    Color(color::ColorArgs),
    /// List the trained checkpoints an export can embed: name, variant, size and how each was
    /// trained.
    Models(models::ModelsArgs),
    /// Turn a disparity file into depth in metres and a coloured point cloud (as `infer --calib
    /// ... --depth/--ply` does for the pair it runs on).
    #[command(after_help = limits::help_for(&[Limit::DisparityFiles]))]
    Depth(depth::DepthArgs),
    /// Rectify a pair from a calibrated rig (OpenCV's stereoCalibrate output): undistortion and
    /// Bouguet's rectification, as OpenCV's stereoRectify and remap, so that rows match.
    Rectify(rectify::RectifyArgs),
    /// Measure latency, peak memory and the time per op kind, per backend.
    ///
    /// Each backend runs in its own process, so that its peak RSS is its own. After the timed
    /// runs, one more run is profiled per node (onnxruntime's profiler, tract's per-node timer)
    /// and summed by op kind and by the paper's modules.
    #[command(after_help = limits::help_for(&[Limit::Images, Limit::Threads]))]
    Bench(bench::BenchArgs),
    /// Print a shell's completion script for phasor, to source or to install, e.g.
    /// `phasor completions bash > ~/.local/share/bash-completion/completions/phasor`
    Completions {
        /// The shell the script is for
        shell: clap_complete::Shell,
    },
}

/// Writes to stdout; a reader that has gone (`| head`) ends the output quietly.
fn write_stdout(bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(anyhow::Error::new(e).context("cannot write to stdout"))
        }
        _ => Ok(()),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Export(a) => export::run(a, "phasor export"),
        Command::Eval(a) => eval::run(a),
        Command::Infer(a) => infer::run(*a),
        Command::Check(a) => check::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Synth(s) => synth::run(s),
        Command::Color(a) => color::run(a),
        Command::Models(a) => models::run(a),
        Command::Depth(a) => depth::run(a),
        Command::Rectify(a) => rectify::run(a),
        Command::Completions { shell } => {
            // into memory first: clap_complete panics on a failed write, such as a closed pipe
            let mut script = Vec::new();
            clap_complete::generate(shell, &mut Cli::command(), "phasor", &mut script);
            write_stdout(&script)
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
