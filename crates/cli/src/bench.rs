//! `phasor bench`: latency, peak memory and the time per op kind of a PhasorNet export.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use ndarray::ArrayD;
use phasor_runtime::{Backend, NodeTime, Options, Session};
use phasornet::padded_size as pad;
use serde::{Deserialize, Serialize};

/// What one backend measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Report {
    /// The machine it ran on: figures from different hosts are never compared.
    #[serde(default)]
    pub host: Option<crate::host::Host>,
    pub backend: String,
    /// The threads asked for (0: the backend's default).
    pub threads: usize,
    pub height: usize,
    pub width: usize,
    pub load_seconds: f64,
    /// The first run, untimed otherwise: it includes tract's plan optimisation for the shape
    /// and onnxruntime's arena growth. `None` without warm-up.
    pub first_run_ms: Option<f64>,
    pub warmup: usize,
    /// Latency of each timed run, in milliseconds.
    pub runs_ms: Vec<f64>,
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
    /// The process's peak resident memory over loading, warm-up and the timed runs (Linux
    /// VmHWM, reset before loading); `None` where the platform cannot say.
    pub peak_rss_bytes: Option<u64>,
    /// The model's counted GFLOPs at this size (from its `phasornet.flops_per_pixel`).
    pub gflops: Option<f64>,
    /// Time per op kind (see [`phasornet::naming::op_kind`]) and per paper module (see [`module`]) in one profiled
    /// run, in milliseconds, largest first.
    pub by_kind: Vec<(String, f64)>,
    pub by_module: Vec<(String, f64)>,
    /// The same run in the paper's efficiency breakdown (see [`phasornet::naming::paper_component`]).
    #[serde(default)]
    pub by_component: Vec<(String, f64)>,
    /// The same run by the backend's own op types (after its fusions), the 15 largest.
    pub by_op: Vec<(String, f64)>,
    /// The profiled run's slowest nodes: (node, op, ms).
    pub slowest: Vec<(String, String, f64)>,
    /// The host's STREAM rates with the run's threads, measured before any session (see
    /// [`crate::bandwidth`]); empty without an onnxruntime profile.
    #[serde(default)]
    pub bandwidth: Vec<crate::bandwidth::Rate>,
    /// The profiled run's largest memory-bound passes (see [`MEMORY_BOUND`]), slowest first.
    #[serde(default)]
    pub memory_bound: Vec<Pass>,
    /// The plain conv stack measured in the same process right after the model; `None` with
    /// `--no-reference`.
    #[serde(default)]
    pub reference: Option<Reference>,
}

/// The yardstick of the throughput target (docs/performance.md): a plain stack of [`REFERENCE_LAYERS`] 3x3
/// convs, [`REFERENCE_CHANNELS`] -> [`REFERENCE_CHANNELS`] with bias, on a quarter of the padded
/// input size (1x64x96x312 for 384x1248). Measured in the same
/// sitting as the model, because this VM's speed drifts by 2x between sittings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Reference {
    /// The stack's input and output, NCHW.
    pub shape: [usize; 4],
    pub gflops: f64,
    pub median_ms: f64,
}

/// One node of the profiled run with the bytes it reads and writes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Pass {
    pub node: String,
    pub op: String,
    pub ms: f64,
    /// Its inputs and outputs, each counted once, in MB (1e6).
    pub mb: f64,
    /// `mb` over `ms`: the bandwidth the pass reached, in GB/s.
    pub gb_per_s: f64,
}

/// A node is memory-bound when moving its bytes once at the host's STREAM copy rate takes at
/// least this share of its time: its arithmetic, whatever it is, is not what it waits on.
pub const MEMORY_BOUND: f64 = 0.5;

/// The STREAM arrays: 2^25 f32 (128 MiB each, three of them), far beyond any cache.
const STREAM_ELEMENTS: usize = 1 << 25;

/// The nodes of `times` that are memory-bound at `copy_gb_per_s`, slowest first, at most `top`.
pub fn memory_bound(times: &[NodeTime], copy_gb_per_s: f64, top: usize) -> Vec<Pass> {
    let mut passes: Vec<Pass> = times
        .iter()
        .filter_map(|t| {
            let bytes = t.bytes?;
            let seconds = t.micros / 1e6;
            let at_bandwidth = bytes / (copy_gb_per_s * 1e9);
            (seconds > 0.0 && at_bandwidth >= MEMORY_BOUND * seconds).then(|| Pass {
                node: t.node.clone(),
                op: t.op.clone(),
                ms: t.micros / 1e3,
                mb: bytes / 1e6,
                gb_per_s: bytes / seconds / 1e9,
            })
        })
        .collect();
    passes.sort_by(|a, b| b.ms.total_cmp(&a.ms));
    passes.truncate(top);
    passes
}

pub const REFERENCE_LAYERS: usize = 10;
pub const REFERENCE_CHANNELS: usize = 64;

impl Reference {
    pub fn gflops_per_second(&self) -> f64 {
        self.gflops / (self.median_ms / 1e3)
    }
}

/// The reference conv stack for a model input of `h` x `w`, padded as the model pads it.
pub fn reference_stack(h: usize, w: usize) -> anyhow::Result<(phasor_graph::Graph, [usize; 4])> {
    let c = REFERENCE_CHANNELS;
    let shape = [1, c, pad(h) / 4, pad(w) / 4];
    Ok((conv_stack(shape, 3, REFERENCE_LAYERS)?, shape))
}

/// `layers` convs `k` x `k`, C -> C with bias and same padding, on an input of `shape` (NCHW),
/// with fixed weights that keep the activations' scale (standard deviation 1/sqrt(fan-in)).
pub fn conv_stack(
    shape: [usize; 4],
    k: usize,
    layers: usize,
) -> anyhow::Result<phasor_graph::Graph> {
    use phasor_graph::{ConvOpts, DType, Dim, Graph, Tensor};
    let c = shape[1];
    let mut g = Graph::new("conv_stack");
    let dims: Vec<Dim> = shape.iter().map(|&d| Dim::from(d as i64)).collect();
    let mut y = g.input("x", DType::F32, &dims)?;
    let fan_in = c * k * k;
    let amplitude = (2.0 / fan_in as f32).sqrt();
    for layer in 0..layers {
        let weights = (0..c * fan_in)
            .map(|i| amplitude * (0.7 * i as f32 + layer as f32).sin())
            .collect();
        let wt = g.initializer(
            &format!("conv{layer}.weight"),
            Tensor::f32(&[c, c, k, k], weights),
        )?;
        let bias = (0..c).map(|i| 0.01 * (i as f32).cos()).collect();
        let b = g.initializer(&format!("conv{layer}.bias"), Tensor::f32(&[c], bias))?;
        y = g.conv(y, wt, Some(b), &ConvOpts::same(k as i64))?;
    }
    g.output(y, "y")?;
    Ok(g)
}

/// Times the reference stack with the model's backend and options.
fn measure_reference(p: &Plan, opts: &Options) -> anyhow::Result<Reference> {
    let (g, shape) = reference_stack(p.size.0, p.size.1)?;
    let (gflops, median_ms) = time_stack(&g, shape, p.backend, opts, p.runs)
        .context("timing the reference conv stack")?;
    Ok(Reference {
        shape,
        gflops,
        median_ms,
    })
}

/// Counted GFLOPs and the median of `runs` timed runs after one warm-up of a one-input graph.
pub fn time_stack(
    g: &phasor_graph::Graph,
    shape: [usize; 4],
    backend: Backend,
    opts: &Options,
    runs: usize,
) -> anyhow::Result<(f64, f64)> {
    anyhow::ensure!(runs > 0, "timing needs at least one run");
    let gflops = g.node_flops(&|_| None).iter().map(|n| n.2).sum::<f64>() / 1e9;
    let file = tempfile::Builder::new()
        .prefix("phasor-conv-stack-")
        .suffix(".onnx")
        .tempfile()
        .context("cannot create a temporary model file")?
        .into_temp_path();
    crate::save_model(g, &file)?;
    let mut s = Session::load(&file, backend, opts)?;
    let x = ArrayD::from_shape_fn(&shape[..], |i| {
        ((i[1] * 7 + i[2] * 3 + i[3]) % 17) as f32 / 8.5 - 1.0
    });
    let mut times = Vec::with_capacity(runs);
    for i in 0..=runs {
        let t = Instant::now();
        s.run(&[x.view()])?;
        if i > 0 {
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok((gflops, median(&mut times)))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

impl Report {
    pub fn gflops_per_second(&self) -> Option<f64> {
        self.gflops.map(|g| g / (self.median_ms / 1e3))
    }
}

fn totals<'a>(times: &'a [NodeTime], key: impl Fn(&'a NodeTime) -> &'a str) -> Vec<(String, f64)> {
    let mut m: std::collections::HashMap<&str, f64> = Default::default();
    for t in times {
        *m.entry(key(t)).or_default() += t.micros / 1e3;
    }
    let mut v: Vec<(String, f64)> = m.into_iter().map(|(k, t)| (k.to_string(), t)).collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    v
}

/// The process's peak resident memory since the last [`reset_peak_rss`], in bytes.
pub fn peak_rss() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Resets the peak to the current resident size (Linux `clear_refs` 5); false if it cannot.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The model's `phasornet.flops_per_pixel` metadata, if it has one.
pub fn flops_per_pixel(model: &Path) -> anyhow::Result<Option<f64>> {
    use prost::Message;
    let bytes = std::fs::read(model).with_context(|| format!("cannot read {}", model.display()))?;
    let m = phasor_onnx_proto::ModelProto::decode(bytes.as_slice())
        .with_context(|| format!("{} is not an ONNX model", model.display()))?;
    Ok(m.metadata("phasornet.flops_per_pixel")
        .and_then(|v| v.parse().ok()))
}

/// A deterministic pair, a textured left view and its shift by 4 px.
pub fn synthetic_pair(h: usize, w: usize) -> (ArrayD<f32>, ArrayD<f32>) {
    let f = |c: usize, y: usize, x: usize| {
        let (fx, fy) = (x as f32, y as f32);
        127.5
            + 60.0 * (0.37 * fx + 0.11 * fy + c as f32).sin()
            + 50.0 * (0.05 * fx * fy.sqrt() + 0.7 * c as f32).cos()
    };
    let l = ndarray::Array4::from_shape_fn((1, 3, h, w), |(_, c, y, x)| f(c, y, x)).into_dyn();
    let r = ndarray::Array4::from_shape_fn((1, 3, h, w), |(_, c, y, x)| f(c, y, x + 4)).into_dyn();
    (l, r)
}

pub struct Plan<'a> {
    pub model: &'a Path,
    pub backend: Backend,
    pub threads: usize,
    pub size: (usize, usize),
    pub warmup: usize,
    pub runs: usize,
    /// Also profile one run per node (onnxruntime: in a second session, after the timed runs).
    pub profile: bool,
    /// How many of the slowest nodes to list.
    pub top: usize,
    /// Also time the reference conv stack (see [`Reference`]).
    pub reference: bool,
    /// Print a line to stderr as each stage and run ends: a full-size run can take a minute.
    pub progress: bool,
}

/// Loads the model, warms up, times the runs, then profiles one run.
pub fn measure(p: &Plan) -> anyhow::Result<Report> {
    anyhow::ensure!(p.runs > 0, "timing needs at least one run");
    // before any session: a runtime's idle worker threads spin for a while and would halve it
    let bandwidth = if p.profile && p.backend == phasor_runtime::Backend::Ort {
        if p.progress {
            eprintln!("  measuring the memory bandwidth (STREAM)");
        }
        let threads = match p.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        };
        crate::bandwidth::stream(threads, STREAM_ELEMENTS, 5)
    } else {
        Vec::new()
    };
    let (h, w) = p.size;
    let (l, r) = synthetic_pair(h, w);
    let opts = Options {
        threads: p.threads,
        ..Default::default()
    };
    // read before loading: a file without the metadata fails nothing, an unreadable one fails
    // before any measuring
    let flops = flops_per_pixel(p.model)?;
    let reset = reset_peak_rss();
    let start = Instant::now();
    let mut session = Session::load(p.model, p.backend, &opts)
        .with_context(|| format!("loading {} with {}", p.model.display(), p.backend))?;
    crate::Stereo::disparity_output(&session, p.model)?;
    let load_seconds = start.elapsed().as_secs_f64();
    let name = p.backend.name();
    let say = |what: String| {
        if p.progress {
            eprintln!("  {name}: {what}");
        }
    };
    say(format!("loaded in {load_seconds:.2} s"));
    let run = |s: &mut Session| -> anyhow::Result<f64> {
        let t = Instant::now();
        s.run(&[l.view(), r.view()])
            .with_context(|| format!("running {} with {}", p.model.display(), p.backend))?;
        Ok(t.elapsed().as_secs_f64() * 1e3)
    };
    let mut first_run_ms = None;
    for i in 0..p.warmup {
        let t = run(&mut session)?;
        say(format!("warm-up {}/{}: {t:.1} ms", i + 1, p.warmup));
        first_run_ms.get_or_insert(t);
    }
    let mut runs_ms = Vec::with_capacity(p.runs);
    for i in 0..p.runs {
        let t = run(&mut session)?;
        say(format!("run {}/{}: {t:.1} ms", i + 1, p.runs));
        runs_ms.push(t);
    }
    let peak_rss_bytes = if reset { peak_rss() } else { None };
    // the profiled session and the reference get the memory to themselves
    drop(session);
    let mut sorted = runs_ms.clone();
    let median_ms = median(&mut sorted);
    let (mut by_kind, mut by_module, mut by_component, mut by_op, mut slowest) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut memory_bound_passes = Vec::new();
    if p.profile && p.backend == phasor_runtime::Backend::OpenVino {
        say("no per-node profile for OpenVINO (the openvino crate does not expose it)".into());
    } else if p.profile {
        say("profiling one more run".into());
        let mut prof = Session::load(
            p.model,
            p.backend,
            &Options {
                profile: true,
                ..opts.clone()
            },
        )?;
        // the profile keeps the last run; the first pays for the session's allocations
        run(&mut prof)?;
        run(&mut prof)?;
        let times = prof.take_profile()?;
        by_kind = totals(&times, |t| phasornet::naming::op_kind(&t.node, &t.op));
        by_module = totals(&times, |t| phasornet::naming::module(&t.node));
        by_component = totals(&times, |t| phasornet::naming::paper_component(&t.node));
        by_op = totals(&times, |t| t.op.as_str());
        by_op.truncate(15);
        let mut nodes: Vec<&NodeTime> = times.iter().collect();
        nodes.sort_by(|a, b| b.micros.total_cmp(&a.micros));
        slowest = nodes
            .iter()
            .take(p.top)
            .map(|t| (t.node.clone(), t.op.clone(), t.micros / 1e3))
            .collect();
        if let Some(copy) = bandwidth.first() {
            memory_bound_passes = memory_bound(&times, copy.gb_per_s, 5);
        }
    }
    let reference = if p.reference {
        say("timing the reference conv stack".into());
        Some(measure_reference(p, &opts)?)
    } else {
        None
    };
    let gflops = flops.map(|f| f * (pad(h) * pad(w)) as f64 / 1e9);
    Ok(Report {
        host: Some(crate::host::Host::this()),
        backend: p.backend.name().into(),
        threads: p.threads,
        height: h,
        width: w,
        load_seconds,
        first_run_ms,
        warmup: p.warmup,
        bandwidth,
        memory_bound: memory_bound_passes,
        median_ms,
        min_ms: sorted[0],
        max_ms: sorted[sorted.len() - 1],
        runs_ms,
        peak_rss_bytes,
        gflops,
        by_kind,
        by_module,
        by_component,
        by_op,
        slowest,
        reference,
    })
}

/// The report as the terminal shows it.
pub fn render(r: &Report) -> String {
    let mut s = String::new();
    let threads = if r.threads == 0 {
        "default threads".to_string()
    } else {
        format!("{} threads", r.threads)
    };
    s += &format!(
        "{} ({threads}) at {}x{}: load {:.2} s, {} warm-up, {} timed runs\n",
        r.backend,
        r.height,
        r.width,
        r.load_seconds,
        r.warmup,
        r.runs_ms.len()
    );
    match &r.host {
        Some(h) => s += &format!("  host: {}\n", h.line()),
        None => s += "  host: not recorded\n",
    }
    if let Some(f) = r.first_run_ms {
        s += &format!("  first run (plan, allocations): {f:.1} ms\n");
    }
    s += &format!(
        "  latency: median {:.1} ms, min {:.1} ms, max {:.1} ms\n",
        r.median_ms, r.min_ms, r.max_ms
    );
    if let (Some(g), Some(rate)) = (r.gflops, r.gflops_per_second()) {
        s += &format!("  compute: {g:.1} GFLOPs counted, {rate:.1} GFLOP/s\n");
    }
    if let Some(re) = &r.reference {
        let [_, c, h, w] = re.shape;
        s += &format!(
            "  reference: {REFERENCE_LAYERS} Conv3x3 {c}->{c} on 1x{c}x{h}x{w}, {:.1} GFLOPs: median {:.1} ms, {:.1} GFLOP/s\n",
            re.gflops,
            re.median_ms,
            re.gflops_per_second()
        );
        if let Some(rate) = r.gflops_per_second() {
            s += &format!(
                "  the model's throughput is {:.1}% of the reference's\n",
                100.0 * rate / re.gflops_per_second()
            );
        }
    }
    match r.peak_rss_bytes {
        Some(b) => s += &format!("  peak RSS: {:.2} GB\n", b as f64 / 1e9),
        None => s += "  peak RSS: not available on this platform\n",
    }
    let total: f64 = r.by_kind.iter().map(|(_, t)| t).sum();
    for (title, rows) in [
        ("op kind", &r.by_kind),
        ("module", &r.by_module),
        ("the paper's component", &r.by_component),
        ("backend op (largest 15)", &r.by_op),
    ] {
        if rows.is_empty() {
            continue;
        }
        s += &format!("  profiled run by {title} (total {total:.0} ms):\n");
        for (k, t) in rows.iter() {
            s += &format!("    {k:<36} {t:>9.1} ms {:>5.1}%\n", 100.0 * t / total);
        }
    }
    if let Some(copy) = r.bandwidth.first() {
        let rates: Vec<String> = r
            .bandwidth
            .iter()
            .map(|b| format!("{} {:.1}", b.kernel, b.gb_per_s))
            .collect();
        s += &format!(
            "  memory bandwidth (STREAM, {} threads): {} GB/s\n",
            r.threads,
            rates.join(", ")
        );
        s += &format!(
            "  largest memory-bound passes (moving their bytes once at the copy rate takes at \
             least {:.0}% of their time):\n",
            100.0 * MEMORY_BOUND
        );
        for m in &r.memory_bound {
            s += &format!(
                "    {:>8.1} ms  {:>8.1} MB  {:>5.1} GB/s ({:>3.0}% of copy)  {:<14} {}\n",
                m.ms,
                m.mb,
                m.gb_per_s,
                100.0 * m.gb_per_s / copy.gb_per_s,
                m.op,
                m.node
            );
        }
    }
    if !r.slowest.is_empty() {
        s += "  slowest nodes:\n";
        for (n, op, t) in &r.slowest {
            s += &format!("    {t:>8.1} ms  {op:<14} {n}\n");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_is_the_notes_conv_stack_at_a_quarter_of_the_padded_size() {
        let (g, shape) = reference_stack(384, 1248).unwrap();
        assert_eq!(shape, [1, 64, 96, 312]);
        let flops: Vec<f64> = g.node_flops(&|_| None).iter().map(|n| n.2).collect();
        assert_eq!(flops.len(), REFERENCE_LAYERS);
        // 2 * 64 * 64 * 9 multiply-adds per output pixel and layer: 22.08 GFLOPs in all
        let want = 2.0 * 64.0 * 64.0 * 9.0 * 96.0 * 312.0;
        assert!(flops.iter().all(|f| *f == want), "{flops:?}");
        // odd sizes are padded as the model pads them: 67x131 runs at 96x160
        assert_eq!(reference_stack(67, 131).unwrap().1, [1, 64, 24, 40]);
    }

    #[test]
    fn a_pass_is_memory_bound_when_its_bytes_at_the_copy_rate_take_half_its_time() {
        let t = |node: &str, micros: f64, bytes: Option<f64>| NodeTime {
            node: node.into(),
            op: "Add".into(),
            micros,
            bytes,
        };
        // at 10 GB/s, 10 MB take 1 ms
        let times = [
            t("exactly-half", 2000.0, Some(10e6)),
            t("below-half", 2100.0, Some(10e6)),
            t("at-the-rate", 1000.0, Some(10e6)),
            t("no-shapes", 5000.0, None),
            t("faster-than-the-rate", 500.0, Some(10e6)),
        ];
        let passes = memory_bound(&times, 10.0, 5);
        let names: Vec<&str> = passes.iter().map(|p| p.node.as_str()).collect();
        // slowest first; the pass that took 2.1 ms for 1 ms of traffic waits on something else
        assert_eq!(
            names,
            ["exactly-half", "at-the-rate", "faster-than-the-rate"]
        );
        assert_eq!(
            (passes[0].ms, passes[0].mb, passes[0].gb_per_s),
            (2.0, 10.0, 5.0)
        );
        assert_eq!(memory_bound(&times, 10.0, 1).len(), 1);
    }

    #[test]
    fn totals_sum_per_key_largest_first() {
        let t = |node: &str, op: &str, micros: f64| NodeTime {
            node: node.into(),
            op: op.into(),
            micros,
            bytes: None,
        };
        let times = [
            t("a.attn/PhaseOnly", "PhaseOnly", 1000.0),
            t("b/Conv", "Conv", 3000.0),
            t("c/Conv_2", "Conv", 500.0),
        ];
        let v = totals(&times, |t| phasornet::naming::op_kind(&t.node, &t.op));
        assert_eq!(
            v,
            [
                ("convs".to_string(), 3.5),
                ("PhaseOnly (FFT)".to_string(), 1.0)
            ]
        );
    }
}
