//! `cargo bench -p phasor-cli --bench convs`: plain conv stacks in onnxruntime and tract, at the
//! throughput target's reference shape and at the widths PhasorNet runs at full resolution for
//! 384x1248. Prints a markdown table. Threads: `PHASOR_BENCH_THREADS` (default 2), both backends.

use phasor_cli::bench::{conv_stack, time_stack};
use phasor_runtime::{Backend, Options};

fn main() -> anyhow::Result<()> {
    let threads: usize = std::env::var("PHASOR_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let opts = Options {
        threads,
        ..Default::default()
    };
    println!("10 convs C -> C with bias per stack; {threads} threads in both backends; median of 5 runs\n");
    println!("| stack | input | GFLOPs | onnxruntime ms | GFLOP/s | tract ms | GFLOP/s | tract/onnxruntime |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    let stacks = [
        ("reference: 3x3, 64 ch, 1/4 res", [1, 64, 96, 312], 3),
        ("3x3, 64 ch, 1/2 res", [1, 64, 192, 624], 3),
        ("3x3, 32 ch, full res", [1, 32, 384, 1248], 3),
        ("3x3, 16 ch, full res (Stream-1)", [1, 16, 384, 1248], 3),
        ("1x1, 32 ch, full res (projections)", [1, 32, 384, 1248], 1),
    ];
    for (name, shape, k) in stacks {
        let g = conv_stack(shape, k, 10)?;
        let (gflops, ort) = time_stack(&g, shape, Backend::Ort, &opts, 5)?;
        let (_, tract) = time_stack(&g, shape, Backend::Tract, &opts, 5)?;
        let [n, c, h, w] = shape;
        println!(
            "| {name} | {n}x{c}x{h}x{w} | {gflops:.1} | {ort:.1} | {:.0} | {tract:.1} | {:.0} | {:.2}x |",
            gflops / ort * 1e3,
            gflops / tract * 1e3,
            tract / ort
        );
    }
    Ok(())
}
