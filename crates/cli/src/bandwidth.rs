//! The host's memory bandwidth, measured as STREAM measures it (McCalpin's four kernels over
//! arrays far larger than the caches): what a pass that streams its tensors once can reach, and
//! so the yardstick for `phasor bench`'s memory-bound passes.

use std::time::Instant;

/// One kernel's best rate over the repetitions.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rate {
    pub kernel: String,
    /// Bytes read and written per second, STREAM's count (copy and scale 8 bytes an f32
    /// element, add and triad 12), in GB/s (1e9).
    pub gb_per_s: f64,
}

/// STREAM's copy, scale, add and triad on f32 arrays of `elements`, split over `threads`
/// threads, each timed `reps` times; the best of each (STREAM's rule: the others were
/// disturbed). The first repetition also touches the pages.
pub fn stream(threads: usize, elements: usize, reps: usize) -> Vec<Rate> {
    let threads = threads.max(1);
    let mut a = vec![1.0f32; elements];
    let mut b = vec![2.0f32; elements];
    let mut c = vec![0.0f32; elements];
    let chunk = elements.div_ceil(threads).max(1);
    let mut best = [f64::INFINITY; 4];
    for _ in 0..reps.max(1) {
        // the arrays' roles follow STREAM: c = a, b = 3c, c = a + b, a = b + 3c
        let t = |f: &mut dyn FnMut()| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        };
        best[0] = best[0].min(t(&mut || {
            each(&mut c, &[&a], chunk, |o, i| o.copy_from_slice(i[0]))
        }));
        best[1] = best[1].min(t(&mut || {
            each(&mut b, &[&c], chunk, |o, i| {
                o.iter_mut().zip(i[0]).for_each(|(o, &x)| *o = 3.0 * x)
            })
        }));
        best[2] = best[2].min(t(&mut || {
            each(&mut c, &[&a, &b], chunk, |o, i| {
                o.iter_mut()
                    .zip(i[0].iter().zip(i[1]))
                    .for_each(|(o, (&x, &y))| *o = x + y)
            })
        }));
        best[3] = best[3].min(t(&mut || {
            each(&mut a, &[&b, &c], chunk, |o, i| {
                o.iter_mut()
                    .zip(i[0].iter().zip(i[1]))
                    .for_each(|(o, (&x, &y))| *o = x + 3.0 * y)
            })
        }));
    }
    // the values are kept: a compiler may not drop the loops
    std::hint::black_box((&a, &b, &c));
    let bytes = |arrays: usize| (arrays * elements * std::mem::size_of::<f32>()) as f64;
    [("copy", 2), ("scale", 2), ("add", 3), ("triad", 3)]
        .iter()
        .zip(best)
        .map(|(&(kernel, arrays), s)| Rate {
            kernel: kernel.into(),
            gb_per_s: bytes(arrays) / s / 1e9,
        })
        .collect()
}

/// Runs `f(out_chunk, [input chunks])` over matching chunks of `out` and `inputs`, one scoped
/// thread per chunk.
fn each(
    out: &mut [f32],
    inputs: &[&[f32]],
    chunk: usize,
    f: impl Fn(&mut [f32], &[&[f32]]) + Sync,
) {
    std::thread::scope(|s| {
        for (k, o) in out.chunks_mut(chunk).enumerate() {
            let ins: Vec<&[f32]> = inputs
                .iter()
                .map(|x| &x[k * chunk..k * chunk + o.len()])
                .collect();
            let f = &f;
            s.spawn(move || f(o, &ins));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_four_kernels_each_report_a_positive_rate() {
        let rates = stream(2, 1 << 16, 2);
        let names: Vec<&str> = rates.iter().map(|r| r.kernel.as_str()).collect();
        assert_eq!(names, ["copy", "scale", "add", "triad"]);
        assert!(rates
            .iter()
            .all(|r| r.gb_per_s.is_finite() && r.gb_per_s > 0.0));
    }

    #[test]
    fn chunks_cover_every_element_once() {
        // 7 elements over 3 threads: chunks of 3, 3 and 1
        let mut out = vec![0.0f32; 7];
        let a: Vec<f32> = (0..7).map(|i| i as f32).collect();
        let b = vec![10.0f32; 7];
        each(&mut out, &[&a, &b], 3, |o, i| {
            o.iter_mut()
                .zip(i[0].iter().zip(i[1]))
                .for_each(|(o, (&x, &y))| *o += x + y)
        });
        assert_eq!(out, [10., 11., 12., 13., 14., 15., 16.]);
    }
}
