//! `cargo bench -p phasor-cli --bench bandwidth`: the host's memory bandwidth by STREAM's four
//! kernels (`phasor_cli::bandwidth`) at 1 and 2 threads, as a markdown table: the yardstick of
//! `phasor bench`'s memory-bound passes. Three f32 arrays of 2^25 elements (384 MiB in all), the
//! best of 10 repetitions each.

fn main() {
    let host = phasor_cli::host::Host::this();
    println!(
        "{} ({}), {} logical CPUs",
        host.cpu,
        host.model_id.as_deref().unwrap_or("-"),
        host.logical_cpus
    );
    println!("| threads | copy GB/s | scale GB/s | add GB/s | triad GB/s |");
    println!("|---:|---:|---:|---:|---:|");
    for threads in [1, 2] {
        let rates = phasor_cli::bandwidth::stream(threads, 1 << 25, 10);
        let cells: Vec<String> = rates.iter().map(|r| format!("{:.1}", r.gb_per_s)).collect();
        println!("| {threads} | {} |", cells.join(" | "));
    }
}
