//! `phasor-export OUT.onnx`: `phasor export` under its older name, so that nothing documented
//! breaks. The two write byte-identical files.

use std::process::ExitCode;

use clap::Parser;
use phasor_cli::commands::export;

#[derive(Parser)]
#[command(
    name = "phasor-export",
    version = phasor_cli::version::short(),
    long_version = phasor_cli::version::long(),
    about = export::ABOUT,
    long_about = export::LONG_ABOUT
)]
struct Alias {
    #[command(flatten)]
    args: export::ExportArgs,
}

fn main() -> ExitCode {
    match export::run(Alias::parse().args, "phasor-export") {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasor-export: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
