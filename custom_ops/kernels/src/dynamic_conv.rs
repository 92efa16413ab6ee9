//! `ai.phasornet.DynamicConv3x3`: a 3x3 convolution whose weight is a per-sample input, as
//! ODConv (CDGA's CDC3) computes it at run time.
//!
//! Contract (domain version 1):
//! - inputs X: float32 `[N, Cin, H, W]`, not empty; W: float32 `[N, Cout, Cin, 3, 3]`, one
//!   PyTorch conv weight per batch item;
//! - output Y: float32 `[N, Cout, H, W]`; no attributes;
//! - `Y[n] = Conv(X[n:n+1], W[n])` with stride 1, no dilation, one group and one zero pixel of
//!   padding on every side: `Y[n, o, h, w] = sum over c, a, e of W[n, o, c, a, e] *
//!   X[n, c, h + a - 1, w + e - 1]`, reading 0 outside X. In PyTorch:
//!   `torch.cat([F.conv2d(x[i:i+1], w[i], padding=1) for i in range(N)])`.
//!
//! ONNX `Conv` takes its weight as a tensor of fixed batch meaning: a per-sample weight needs
//! `group = N`, an attribute, and N is symbolic. The standard form is therefore the explicit
//! unfold (a pad, nine shifted slices, their concatenation to `[N, 9 Cin, H W]`, and one batched
//! `MatMul`), which builds a nine-fold copy of X at full resolution. tract spent 1.3 s on that
//! at GCFRM's finest level (384x1248, 32 channels, Host B). The kernel unfolds one cache-sized
//! run of positions at a time into a thread's own buffer and multiplies it there (matrixmultiply's
//! sgemm, which picks AVX2/FMA or AVX-512 at run time), writing Y once.
//!
//! sgemm allocates its packing buffers itself, a few hundred KiB per call; every buffer the
//! kernel sizes by the input is allocated with `try_reserve` and refused with an error.

use rayon::prelude::*;

use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, SharedOut, TensorView};

#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct DynamicConv3x3;

/// The unfold buffer of one task is at most about this many floats (256 KiB): it is written and
/// then read by the product while it sits in the core's L2.
const TILE_FLOATS: usize = 64 * 1024;

/// Positions per task along a row of `width` for `depth = 9 Cin` unfolded rows: the row split
/// into equal runs of at most about [`TILE_FLOATS`] / `depth` positions, a multiple of 8 (the
/// product's column block) unless the whole row is shorter.
fn run_len(depth: usize, width: usize) -> usize {
    let most = (TILE_FLOATS / depth.max(1)).clamp(32, 1024);
    let runs = width.div_ceil(most);
    width.div_ceil(runs).next_multiple_of(8).min(width)
}

impl DynamicConv3x3 {
    /// The shape rule, for any dimension type: `[N, Cout, H, W]` from X `[N, Cin, H, W]` and W
    /// `[N, Cout, Cin, 3, 3]`.
    pub fn output_shape<D: DimLike>(&self, x: &[D], w: &[D]) -> Result<Vec<D>, OpError> {
        if x.len() != 4 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "input X has rank {}; [N, Cin, H, W] (rank 4) is required",
                    x.len()
                ),
            ));
        }
        let three = |d: &D| d.as_known().is_none_or(|v| v == 3);
        if w.len() != 5
            || w[0].known_different(&x[0])
            || w[2].known_different(&x[1])
            || !three(&w[3])
            || !three(&w[4])
        {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "input W has shape {}; [{}, Cout, {}, 3, 3] (X's batch and channels) is required",
                    crate::format_dims(w),
                    x[0],
                    x[1]
                ),
            ));
        }
        Ok(vec![x[0].clone(), w[1].clone(), x[2].clone(), x[3].clone()])
    }
}

/// Writes the unfolded rows of positions `col0..col0 + len` of row `row` of one item's
/// `[Cin, H, W]` plane `x` into `buf` (`[Cin * 9, len]`, row `c * 9 + 3a + e` holding channel c
/// shifted by (a - 1, e - 1)), zero outside the plane.
fn unfold_run(x: &[f32], (h, w): (usize, usize), row: usize, col0: usize, buf: &mut [f32]) {
    let len = buf.len() / (x.len() / (h * w) * 9);
    // `len` positions per unfolded row
    for (r, dst) in buf.chunks_exact_mut(len).enumerate() {
        let (c, a, e) = (r / 9, r % 9 / 3, r % 3);
        let Some(src_row) = (row + a).checked_sub(1).filter(|&s| s < h) else {
            dst.fill(0.0);
            continue;
        };
        let plane = &x[c * h * w + src_row * w..c * h * w + (src_row + 1) * w];
        // position j reads column col0 + j + e - 1; the valid j form one run
        let first = 1usize.saturating_sub(col0 + e);
        let end = (w + 1).saturating_sub(col0 + e).min(len);
        if first >= end {
            dst.fill(0.0);
            continue;
        }
        dst[..first].fill(0.0);
        let src0 = col0 + first + e - 1;
        dst[first..end].copy_from_slice(&plane[src0..src0 + end - first]);
        dst[end..].fill(0.0);
    }
}

impl Kernel for DynamicConv3x3 {
    const OP_TYPE: &'static str = "DynamicConv3x3";
    const NUM_INPUTS: usize = 2;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(_: &dyn Attrs) -> Result<Self, OpError> {
        Ok(DynamicConv3x3)
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs[0], inputs[1])?])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let y_shape = crate::single_output_shape(self, inputs, outputs)?;
        let (x, wt) = (inputs[0], inputs[1]);
        let [n, cin, h, w] = x.shape[..] else {
            unreachable!("the shape rule checked the rank")
        };
        let cout = y_shape[1];
        if wt.data.len() != wt.shape.iter().product::<usize>() {
            return Err(OpError::new(
                Self::OP_TYPE,
                "buffers do not match the shapes",
            ));
        }
        let y = &mut *outputs[0];
        if cout == 0 {
            return Ok(());
        }
        let depth = cin * 9;
        let len = run_len(depth, w);
        let runs = w.div_ceil(len);
        let out = SharedOut(y.as_mut_ptr());
        in_pool(Self::OP_TYPE, || {
            (0..n * h * runs).into_par_iter().try_for_each_init(
                || try_zeroed::<f32>(Self::OP_TYPE, "the unfold buffer", depth * len),
                |buf, task| {
                    let buf = buf.as_mut().map_err(|e| e.clone())?;
                    let (item, row, col0) = (task / (h * runs), task / runs % h, task % runs * len);
                    let run = len.min(w - col0);
                    let cols = &mut buf[..depth * run];
                    let plane = &x.data[item * cin * h * w..(item + 1) * cin * h * w];
                    unfold_run(plane, (h, w), row, col0, cols);
                    let weight = &wt.data[item * cout * depth..(item + 1) * cout * depth];
                    // SAFETY: A is the item's [Cout, 9 Cin] weight and B the [9 Cin, run] buffer,
                    // both in bounds with the strides given. C is positions col0..col0 + run of
                    // `row` in each of the item's Cout planes of Y, in bounds since the rule gave
                    // Y [N, Cout, H, W]; no other task writes those positions (tasks are distinct
                    // (item, row, run) triples), and beta = 0 makes sgemm write C without reading it.
                    unsafe {
                        matrixmultiply::sgemm(
                            cout,
                            depth,
                            run,
                            1.0,
                            weight.as_ptr(),
                            depth as isize,
                            1,
                            cols.as_ptr(),
                            run as isize,
                            1,
                            0.0,
                            out.ptr().add(item * cout * h * w + row * w + col0),
                            (h * w) as isize,
                            1,
                        );
                    }
                    Ok(())
                },
            )
        })?
    }

    fn summed_terms(&self, inputs: &[&[usize]]) -> usize {
        9 * inputs[0].get(1).copied().unwrap_or(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pseudo_random;

    /// The contract's sum in float64, output by output.
    fn reference(x: &[f32], xs: [usize; 4], wt: &[f32], cout: usize) -> Vec<f64> {
        let [n, cin, h, w] = xs;
        let mut y = vec![0.0; n * cout * h * w];
        for i in 0..n {
            for o in 0..cout {
                for r in 0..h {
                    for q in 0..w {
                        let mut s = 0.0f64;
                        for c in 0..cin {
                            for a in 0..3 {
                                for e in 0..3 {
                                    let (sr, sq) = (r + a, q + e);
                                    if sr == 0 || sq == 0 || sr > h || sq > w {
                                        continue;
                                    }
                                    let xv = x[((i * cin + c) * h + sr - 1) * w + sq - 1];
                                    let wv = wt[(((i * cout + o) * cin + c) * 3 + a) * 3 + e];
                                    s += xv as f64 * wv as f64;
                                }
                            }
                        }
                        y[((i * cout + o) * h + r) * w + q] = s;
                    }
                }
            }
        }
        y
    }

    #[test]
    fn the_kernel_equals_the_sum_across_items_runs_and_borders() {
        // 1x1 and 1xW planes (every tap but the centre row reads padding), a row split into
        // several runs (depth 27 gives runs of at most 1024, depth 576 runs of 112), two items
        // with different weights, and Cout not a multiple of the product's 8-row block
        for (xs, cout) in [
            ([2usize, 3, 5, 7], 5),
            ([1, 1, 1, 1], 1),
            ([1, 2, 1, 9], 3),
            ([2, 64, 3, 250], 9),
            ([1, 3, 2, 1100], 2),
        ] {
            let x = pseudo_random(xs.iter().product(), 3);
            let wt = pseudo_random(xs[0] * cout * xs[1] * 9, 5);
            let views = [
                TensorView {
                    shape: &xs,
                    data: &x,
                },
                TensorView {
                    shape: &[xs[0], cout, xs[1], 3, 3],
                    data: &wt,
                },
            ];
            let out = DynamicConv3x3.evaluate(&views).unwrap();
            assert_eq!(out[0].0, [xs[0], cout, xs[2], xs[3]]);
            let want = reference(&x, xs, &wt, cout);
            let err = crate::max_error(&out[0].1, &want);
            // sums of at most 576 products of U(-1, 1) values: float32 rounds them to about 1e-5
            // of their size (a few units); a wrong tap or border moves an output by about 0.3
            assert!(err < 1e-4, "{xs:?} {cout}: {err}");
        }
    }

    #[test]
    fn wrong_shapes_are_refused_with_the_input_named() {
        let e = |x: &[usize], w: &[usize]| {
            DynamicConv3x3
                .output_shapes(&[x, w])
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            e(&[1, 4, 4], &[1, 2, 4, 3, 3]),
            "ai.phasornet.DynamicConv3x3: input X has rank 3; [N, Cin, H, W] (rank 4) is required"
        );
        for w in [
            &[1usize, 2, 5, 3, 3][..],
            &[2, 2, 4, 3, 3],
            &[1, 2, 4, 1, 1],
            &[1, 2, 36],
        ] {
            assert_eq!(
                e(&[1, 4, 6, 6], w),
                format!(
                    "ai.phasornet.DynamicConv3x3: input W has shape {}; [1, Cout, 4, 3, 3] (X's batch and channels) is required",
                    crate::format_dims(w)
                )
            );
        }
        assert_eq!(
            e(&[1, 4, 0, 6], &[1, 2, 4, 3, 3]),
            "ai.phasornet.DynamicConv3x3: input X of shape [1, 4, 0, 6] is empty"
        );
    }

    #[test]
    fn runs_split_rows_evenly_and_stay_near_256_kib() {
        // GCFRM's levels at 384x1248: 32, 64 and 128 channels at full, half and quarter width
        assert_eq!(run_len(288, 1248), 208);
        assert_eq!(run_len(576, 624), 104);
        assert_eq!(run_len(1152, 312), 56);
        assert_eq!(run_len(27, 5), 5);
        for (depth, width) in [(9, 3000), (288, 1248), (9 * 512, 100), (27, 1)] {
            let len = run_len(depth, width);
            assert!(len >= 1 && len <= width, "{depth} {width}: {len}");
            assert!(
                depth * len <= TILE_FLOATS + depth * 8 || len <= 32,
                "{depth}: {len}"
            );
        }
    }
}
