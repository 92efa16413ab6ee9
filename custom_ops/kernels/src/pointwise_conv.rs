//! A 1x1 convolution over NCHW float32 (stride 1, one group, no padding) with a fixed weight
//! and bias: `Y[n, o, p] = sum over c of W[o, c] * X[n, c, p] + B[o]` at every position p of
//! H x W.
//!
//! This is not an `ai.phasornet` op: the exported graph keeps the standard ONNX `Conv`, which
//! onnxruntime runs well. tract 0.23 makes a 1x1 conv an `EinSum` that copies the whole
//! activation into packed panels before the product, on one core (Host B, 384x1248, 2 threads:
//! 220 ms for one 85 -> 32 conv at full resolution, where onnxruntime takes 38 ms). The tract
//! adapter therefore runs these nodes through this kernel (custom_ops/tract/src/pointwise_conv.rs).
//! Each task multiplies one block of positions of one item with matrixmultiply's sgemm, which
//! packs that block in cache-sized panels, and adds the bias while the block is still in cache.
//!
//! sgemm allocates its packing buffers itself, a few hundred KiB per call, as in
//! [`crate::dynamic_conv`].

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::{in_pool, OpError, SharedOut, TensorView};

/// The name errors carry: the standard op, as the tract adapter runs it.
pub const OP_NAME: &str = "Conv (1x1)";

/// Positions per task are sized so that a task's block of X and of Y together is about this many
/// floats (1 MiB): sgemm packs X's block in panels of its own, so the block need not fit in L2,
/// and larger blocks pack the weight fewer times (Host B, 2 threads: 340 -> 128 at 96x312 in
/// 18.5 ms, against 19.7-22.6 ms with blocks of 256 KiB; the full-resolution convs within 3%).
const TILE_FLOATS: usize = 256 * 1024;

/// Positions per task for `plane` positions and `cin + cout` channels: the plane split into equal
/// blocks of 256 to 4096 positions (a multiple of 16, sgemm's widest column panel), or the whole
/// plane if it is smaller.
fn block_len(channels: usize, plane: usize) -> usize {
    let most = (TILE_FLOATS / channels.max(1)).clamp(256, 4096);
    let blocks = plane.div_ceil(most).max(1);
    plane.div_ceil(blocks).next_multiple_of(16).min(plane)
}

/// Computes the 1x1 convolution of `x` (`[N, Cin, H, W]`) by `weight` (`[Cout, Cin]`, row-major)
/// plus `bias` (`[Cout]`, or none) into `y` (`[N, Cout, H, W]`), which need not be initialised:
/// every element is written.
pub fn pointwise_conv(
    x: TensorView,
    weight: &[f32],
    cout: usize,
    bias: Option<&[f32]>,
    y: &mut [MaybeUninit<f32>],
) -> Result<(), OpError> {
    let [n, cin, h, w] = x.shape[..] else {
        return Err(OpError::new(
            OP_NAME,
            format!(
                "input X has rank {}; [N, Cin, H, W] (rank 4) is required",
                x.shape.len()
            ),
        ));
    };
    let plane = h * w;
    if x.data.len() != n * cin * plane {
        return Err(OpError::new(
            OP_NAME,
            "input X's buffer does not match its shape",
        ));
    }
    if weight.len() != cout * cin {
        return Err(OpError::new(
            OP_NAME,
            format!(
                "the weight has {} values; [{cout}, {cin}] (Cout, X's channels) needs {}",
                weight.len(),
                cout * cin
            ),
        ));
    }
    if let Some(b) = bias.filter(|b| b.len() != cout) {
        return Err(OpError::new(
            OP_NAME,
            format!(
                "the bias has {} values; Cout = {cout} are required",
                b.len()
            ),
        ));
    }
    if y.len() != n * cout * plane {
        return Err(OpError::new(
            OP_NAME,
            format!(
                "the output buffer has {} values; [{n}, {cout}, {h}, {w}] needs {}",
                y.len(),
                n * cout * plane
            ),
        ));
    }
    if y.is_empty() {
        return Ok(());
    }
    let len = block_len(cin + cout, plane);
    let blocks = plane.div_ceil(len);
    let out = SharedOut(y.as_mut_ptr().cast::<f32>());
    in_pool(OP_NAME, || {
        (0..n * blocks).into_par_iter().for_each(|task| {
            let (item, col0) = (task / blocks, task % blocks * len);
            let cols = len.min(plane - col0);
            // SAFETY: A is the [Cout, Cin] weight and B positions col0..col0 + cols of the
            // item's Cin planes of X, both in bounds with the strides given (the lengths were
            // checked above). C is the same positions of the item's Cout planes of Y, in bounds
            // since y holds [N, Cout, H, W]; no other task writes them (tasks are distinct
            // (item, block) pairs). beta = 0 makes sgemm write C without reading it, so the
            // uninitialised output is only written, and the bias loop reads what sgemm wrote.
            unsafe {
                let c = out.ptr().add(item * cout * plane + col0);
                matrixmultiply::sgemm(
                    cout,
                    cin,
                    cols,
                    1.0,
                    weight.as_ptr(),
                    cin as isize,
                    1,
                    x.data.as_ptr().add(item * cin * plane + col0),
                    plane as isize,
                    1,
                    0.0,
                    c,
                    plane as isize,
                    1,
                );
                if let Some(b) = bias {
                    for (o, &bo) in b.iter().enumerate() {
                        let row = std::slice::from_raw_parts_mut(c.add(o * plane), cols);
                        row.iter_mut().for_each(|v| *v += bo);
                    }
                }
            }
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{max_error, pseudo_random};

    /// The float64 sum, one product at a time.
    fn reference(
        x: &[f32],
        xs: [usize; 4],
        wt: &[f32],
        cout: usize,
        b: Option<&[f32]>,
    ) -> Vec<f64> {
        let [n, cin, h, w] = xs;
        let plane = h * w;
        let mut y = vec![0f64; n * cout * plane];
        for i in 0..n {
            for o in 0..cout {
                for p in 0..plane {
                    let mut s = b.map_or(0.0, |b| b[o] as f64);
                    for c in 0..cin {
                        s += wt[o * cin + c] as f64 * x[(i * cin + c) * plane + p] as f64;
                    }
                    y[(i * cout + o) * plane + p] = s;
                }
            }
        }
        y
    }

    fn run(xs: [usize; 4], cout: usize, with_bias: bool) -> (Vec<f32>, Vec<f64>) {
        let [n, cin, h, w] = xs;
        let x = pseudo_random(n * cin * h * w, 1);
        let wt = pseudo_random(cout * cin, 2);
        let b = pseudo_random(cout, 3);
        let bias = with_bias.then_some(&b[..]);
        let mut y = vec![MaybeUninit::new(f32::NAN); n * cout * h * w];
        pointwise_conv(
            TensorView {
                shape: &xs,
                data: &x,
            },
            &wt,
            cout,
            bias,
            &mut y,
        )
        .unwrap();
        // SAFETY: the kernel wrote every element (each started as NaN, which max_error counts
        // as an infinite error)
        let y = y.into_iter().map(|v| unsafe { v.assume_init() }).collect();
        (y, reference(&x, xs, &wt, cout, bias))
    }

    #[test]
    fn the_kernel_equals_the_sum_across_items_blocks_and_bias() {
        // two items; planes of one position, of a single row, and of several uneven blocks
        // (5000 positions at 85 + 32 channels: blocks of 1680, 1680 and 1640); Cout not a
        // multiple of 8; with the bias and without
        for (xs, cout, with_bias) in [
            ([2, 85, 50, 100], 32, true),
            ([1, 7, 1, 1], 3, true),
            ([2, 16, 1, 37], 13, false),
            ([1, 3, 9, 11], 1, true),
            ([1, 1, 4, 5], 8, false),
        ] {
            let (y, r) = run(xs, cout, with_bias);
            // float32 sums of Cin <= 85 products of values below 1: rounding stays near
            // Cin * 2^-24 * max |partial sum| (about 1e-5 here); 1e-4 leaves a margin of 10
            // and is still far below one product's size
            let err = max_error(&y, &r);
            assert!(err < 1e-4, "{xs:?} -> {cout}: error {err}");
        }
    }

    #[test]
    fn blocks_split_planes_evenly_and_cover_them() {
        for (channels, plane) in [
            (117, 479_232),
            (64, 1),
            (64, 300),
            (468, 29_952),
            (2, 10_000),
        ] {
            let len = block_len(channels, plane);
            assert!(len >= 1 && len <= plane, "{channels} {plane}: {len}");
            let blocks = plane.div_ceil(len);
            assert!(len * blocks >= plane && len * (blocks - 1) < plane);
            assert!(len == plane || len.is_multiple_of(16));
            assert!(len <= 4096 + 15 && (len == plane || len >= 256));
        }
    }

    #[test]
    fn wrong_buffers_are_refused_with_what_is_wrong() {
        let x = vec![0f32; 2 * 3 * 4];
        let view = TensorView {
            shape: &[1, 2, 3, 4],
            data: &x,
        };
        let mut y = vec![MaybeUninit::new(0f32); 5 * 12];
        let e = pointwise_conv(view, &[0.0; 9], 5, None, &mut y).unwrap_err();
        assert!(e.message.contains("[5, 2]"), "{e}");
        let e = pointwise_conv(view, &[0.0; 10], 5, Some(&[0.0; 4]), &mut y).unwrap_err();
        assert!(e.message.contains("Cout = 5"), "{e}");
        let e = pointwise_conv(view, &[0.0; 10], 5, None, &mut y[..59]).unwrap_err();
        assert!(e.message.contains("[1, 5, 3, 4]"), "{e}");
        let rank3 = TensorView {
            shape: &[2, 3, 4],
            data: &x,
        };
        let e = pointwise_conv(rank3, &[0.0; 10], 5, None, &mut y).unwrap_err();
        assert!(e.message.contains("rank 3"), "{e}");
        assert_eq!(e.op, OP_NAME);
    }
}
