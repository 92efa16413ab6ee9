//! `cargo bench -p phasor-ops --bench kernels`: each kernel alone, at the largest shape the
//! default model gives it at 384x1248, on the kernels' own thread pool (all cores). Prints the
//! median of 7 runs after one warm-up, and the bytes each run reads and writes per millisecond.
//! The outputs are allocated once; no runtime, no copies: this is the kernel's own speed.

use std::time::Instant;

use phasor_ops::pointwise_conv::pointwise_conv;
use phasor_ops::{
    wavelet::Wavelet, ChannelLayerNorm, Dwt2, DynamicConv3x3, Idwt2, Kernel, PhaseOnly, SoftArgmin,
    TensorView, UpsampleVolume,
};

fn median_ms(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..7)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[3]
}

/// Deterministic values in [-1, 1), from the project's seeded stream.
fn values(n: usize) -> Vec<f32> {
    let mut s = phasor_io::XorShift::new(1);
    (0..n).map(|_| s.signed_f32()).collect()
}

fn bench<K: Kernel>(label: &str, k: &K, shapes: &[Vec<usize>]) {
    let data: Vec<Vec<f32>> = shapes.iter().map(|s| values(s.iter().product())).collect();
    let views: Vec<TensorView> = shapes
        .iter()
        .zip(&data)
        .map(|(s, d)| TensorView { shape: s, data: d })
        .collect();
    // outputs allocated once, as a runtime's arena does: the pages are touched before timing
    let shape_refs: Vec<&[usize]> = shapes.iter().map(|s| s.as_slice()).collect();
    let mut outs: Vec<Vec<f32>> = k
        .output_shapes(&shape_refs)
        .expect("valid shapes")
        .iter()
        .map(|s| vec![0.0; s.iter().product()])
        .collect();
    let out_elems: usize = outs.iter().map(|o| o.len()).sum();
    let ms = median_ms(|| {
        let mut bufs: Vec<&mut [f32]> = outs.iter_mut().map(|o| o.as_mut_slice()).collect();
        k.compute(&views, &mut bufs).expect("the kernel runs");
    });
    let in_elems: usize = data.iter().map(|d| d.len()).sum();
    let mb = (in_elems + out_elems) as f64 * 4.0 / 1e6;
    println!("| {label} | {shapes:?} | {ms:.1} | {:.1} |", mb / ms);
}

/// The 1x1 conv the tract adapter runs standard convs through (not a `Kernel`: it takes its
/// weight and bias as arguments), with a bias.
fn bench_pointwise(label: &str, x_shape: [usize; 4], cout: usize) {
    let x = values(x_shape.iter().product());
    let (weight, bias) = (values(cout * x_shape[1]), values(cout));
    let mut y = vec![std::mem::MaybeUninit::new(0f32); x_shape[0] * cout * x_shape[2] * x_shape[3]];
    let view = TensorView {
        shape: &x_shape,
        data: &x,
    };
    let ms = median_ms(|| {
        pointwise_conv(view, &weight, cout, Some(&bias), &mut y).expect("the kernel runs")
    });
    let mb = (x.len() + y.len()) as f64 * 4.0 / 1e6;
    println!(
        "| {label}, to {cout} | {x_shape:?} | {ms:.1} | {:.1} |",
        mb / ms
    );
}

fn main() {
    println!("| kernel | inputs | ms | GB/s moved |\n|---|---|---:|---:|");
    let full = vec![1usize, 32, 384, 1248];
    bench(
        "ChannelLayerNorm, GCFRM level 0",
        &ChannelLayerNorm::default(),
        &[full.clone(), vec![32], vec![32]],
    );
    let db3 = Wavelet::db3();
    bench(
        "Dwt2 db3, GCFRM level 0",
        &Dwt2 {
            wavelet: db3.clone(),
        },
        std::slice::from_ref(&full),
    );
    let band = vec![1usize, 32, 194, 626];
    bench(
        "Idwt2 db3, GCFRM level 0",
        &Idwt2 { wavelet: db3 },
        &vec![band; 4],
    );
    bench(
        "DynamicConv3x3, GCFRM level 0 (8.8 GFLOPs)",
        &DynamicConv3x3,
        &[full.clone(), vec![1, 32, 32, 3, 3]],
    );
    bench(
        "DynamicConv3x3, GCFRM level 2 (8.8 GFLOPs)",
        &DynamicConv3x3,
        &[vec![1, 128, 96, 312], vec![1, 128, 128, 3, 3]],
    );
    bench_pointwise(
        "1x1 conv (tract's), GCFRM fusion (2.6 GFLOPs)",
        [1, 85, 384, 1248],
        32,
    );
    bench_pointwise(
        "1x1 conv (tract's), PAT level 0 (1.0 GFLOPs)",
        [1, 32, 384, 1248],
        32,
    );
    bench_pointwise(
        "1x1 conv (tract's), 1/4 size (2.6 GFLOPs)",
        [1, 340, 96, 312],
        128,
    );
    bench("PhaseOnly, PAT level 0", &PhaseOnly::default(), &[full]);
    bench(
        "UpsampleVolume, 1/2 to full size",
        &UpsampleVolume,
        &[vec![1, 96, 192, 624]],
    );
    bench(
        "SoftArgmin, full size",
        &SoftArgmin::default(),
        &[vec![1, 192, 384, 1248]],
    );
    bench(
        "SoftArgmin, full size, window 8 (d_init_window)",
        &SoftArgmin::new(1.0, 8).expect("a finite step"),
        &[vec![1, 192, 384, 1248]],
    );
}
