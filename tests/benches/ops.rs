//! `cargo bench -p phasor-tests --bench ops`: the custom ops against their standard-op lowering in
//! onnxruntime, tract and OpenVINO (f32), and PhaseOnly against numpy's rfft2 path. Each op
//! alone, without a runtime: `cargo bench -p phasor-ops --bench kernels`. Prints a
//! markdown table.
//!
//! The runtimes run with `PHASOR_BENCH_THREADS` intra-op threads (default 2); the custom kernels
//! use rayon's pool (all cores) inside either runtime.

use std::time::Instant;

use phasor_ops_onnx::OpForm;
use phasor_runtime::{Backend, Options, Session};
use phasor_tests::{
    channel_layer_norm_graph, phase_only_graph, save_temp, soft_argmin_graph,
    upsample_volume_graph, wavelet_graph, Rng,
};

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[t.len() / 2]
}

fn time_graph(
    g: &phasor_graph::Graph,
    backend: Backend,
    threads: usize,
    x: &ndarray::ArrayD<f32>,
    runs: usize,
) -> f64 {
    time_graph_on(g, backend, threads, std::slice::from_ref(x), runs)
}

fn time_graph_on(
    g: &phasor_graph::Graph,
    backend: Backend,
    threads: usize,
    inputs: &[ndarray::ArrayD<f32>],
    runs: usize,
) -> f64 {
    let path = save_temp(g, "bench");
    let mut s = Session::load(
        &path,
        backend,
        &Options {
            threads,
            ..Default::default()
        },
    )
    .unwrap();
    let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
    median_ms(|| drop(s.run(&views).unwrap()), runs)
}

fn numpy_rfft2_ms(shape: &[usize]) -> Option<f64> {
    let py = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let code = format!(
        "import numpy as np, timeit\nx=np.random.default_rng(0).uniform(-1,1,{shape:?}).astype(np.float32)\n\
         f=lambda: np.fft.irfft2((lambda F: F/(np.abs(F)+1e-5))(np.fft.rfft2(x)), s=x.shape[-2:])\nf()\n\
         t=sorted(timeit.repeat(f, number=1, repeat=7))\nprint(t[3]*1e3)"
    );
    let out = std::process::Command::new(py)
        .args(["-c", &code])
        .output()
        .ok()?;
    String::from_utf8(out.stdout).ok()?.trim().parse().ok()
}

fn main() {
    let threads: usize = std::env::var("PHASOR_BENCH_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    println!(
        "onnxruntime and tract threads: {threads}; custom kernels: rayon, {} threads\n",
        rayon_threads()
    );
    println!("| op | shape | runner | ms (median) |");
    println!("|---|---|---|---|");
    let mut rng = Rng::new(3);
    for shape in [[1usize, 32, 96, 312], [1, 8, 384, 1248]] {
        let x = rng.array(&shape, 1.0);
        let s = format!("{}x{}x{}x{}", shape[0], shape[1], shape[2], shape[3]);
        let big = shape[2] > 100;
        let custom = phase_only_graph(OpForm::Custom).unwrap();
        let standard = phase_only_graph(OpForm::Standard).unwrap();
        let rows = [
            (
                "custom, onnxruntime",
                time_graph(&custom, Backend::Ort, threads, &x, 15),
            ),
            (
                "custom, tract",
                time_graph(&custom, Backend::Tract, threads, &x, 15),
            ),
            (
                "DFT-matrix lowering, onnxruntime",
                time_graph(
                    &standard,
                    Backend::Ort,
                    threads,
                    &x,
                    if big { 5 } else { 15 },
                ),
            ),
            (
                "DFT-matrix lowering, tract",
                time_graph(
                    &standard,
                    Backend::Tract,
                    threads,
                    &x,
                    if big { 5 } else { 15 },
                ),
            ),
            (
                "DFT-matrix lowering, OpenVINO",
                time_graph(
                    &standard,
                    Backend::OpenVino,
                    threads,
                    &x,
                    if big { 5 } else { 15 },
                ),
            ),
        ];
        for (name, ms) in rows {
            println!("| PhaseOnly | {s} | {name} | {ms:.1} |");
        }
        if let Some(ms) = numpy_rfft2_ms(&shape) {
            println!("| PhaseOnly | {s} | numpy rfft2 path | {ms:.1} |");
        }
        let c = shape[1];
        let custom = wavelet_graph("db3", c, OpForm::Custom).unwrap();
        let standard = wavelet_graph("db3", c, OpForm::Standard).unwrap();
        for (name, g, b) in [
            ("custom, onnxruntime", &custom, Backend::Ort),
            ("custom, tract", &custom, Backend::Tract),
            (
                "Conv/ConvTranspose lowering, onnxruntime",
                &standard,
                Backend::Ort,
            ),
            (
                "Conv/ConvTranspose lowering, tract",
                &standard,
                Backend::Tract,
            ),
            (
                "Conv/ConvTranspose lowering, OpenVINO",
                &standard,
                Backend::OpenVino,
            ),
        ] {
            println!(
                "| Dwt2+Idwt2 (db3) | {s} | {name} | {:.1} |",
                time_graph(g, b, threads, &x, 15)
            );
        }
        let eps = phasor_ops::channel_layer_norm::DEFAULT_EPSILON;
        let custom = channel_layer_norm_graph(OpForm::Custom, eps).unwrap();
        let standard = channel_layer_norm_graph(OpForm::Standard, eps).unwrap();
        let inputs = [x.clone(), rng.array(&[c], 1.0), rng.array(&[c], 1.0)];
        for (name, g, b) in [
            ("custom, onnxruntime", &custom, Backend::Ort),
            ("custom, tract", &custom, Backend::Tract),
            ("decomposition, onnxruntime", &standard, Backend::Ort),
            ("decomposition, tract", &standard, Backend::Tract),
            ("decomposition, OpenVINO", &standard, Backend::OpenVino),
        ] {
            println!(
                "| ChannelLayerNorm | {s} | {name} | {:.1} |",
                time_graph_on(g, b, threads, &inputs, 15)
            );
        }
    }
    // the model's two volume ops at their largest shapes at 384x1248: few runs, the tract
    // standard forms take seconds
    let x = rng.array(&[1, 96, 192, 624], 1.0);
    let custom = upsample_volume_graph(OpForm::Custom, 96).unwrap();
    let standard = upsample_volume_graph(OpForm::Standard, 96).unwrap();
    let v = rng.array(&[1, 192, 384, 1248], 4.0);
    let sa_custom = soft_argmin_graph(OpForm::Custom, 192, 1.0, 0).unwrap();
    let sa_standard = soft_argmin_graph(OpForm::Standard, 192, 1.0, 0).unwrap();
    for (op, x, forms) in [
        ("UpsampleVolume", &x, [&custom, &standard]),
        ("SoftArgmin", &v, [&sa_custom, &sa_standard]),
    ] {
        for (name, g, b) in [
            ("custom, onnxruntime", forms[0], Backend::Ort),
            ("custom, tract", forms[0], Backend::Tract),
            ("standard, onnxruntime", forms[1], Backend::Ort),
            ("standard, tract", forms[1], Backend::Tract),
            ("standard, OpenVINO", forms[1], Backend::OpenVino),
        ] {
            println!(
                "| {op} | {:?} | {name} | {:.1} |",
                x.shape(),
                time_graph(g, b, threads, x, 5)
            );
        }
    }
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}
