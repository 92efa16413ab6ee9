//! `ai.phasornet.UpsampleVolume`: a cost volume brought to the next scale, twice the hypotheses
//! and twice the size, in one pass.
//!
//! Contract (domain version 1):
//! - input X: float32 `[N, D, H, W]`, not empty;
//! - output Y: float32 `[N, 2D, 2H, 2W]`; no attributes;
//! - first along the hypotheses, `Z[2i] = X[i]` and `Z[2i+1] = (X[i] + X[min(i+1, D-1)]) / 2`
//!   (the next scale's hypotheses are half as far apart; the last one repeats);
//! - then in space, Y is Z resized by 2 with bilinear weights at half-pixel centres, borders
//!   clamped: ONNX `Resize` (linear, `half_pixel`, scales 2) and PyTorch's `interpolate`
//!   (bilinear, `align_corners=False`). Along each axis, output 2k is `0.75 z[k] + 0.25 z[k-1]`
//!   and 2k+1 is `0.75 z[k] + 0.25 z[k+1]`, with the index clamped to the axis.
//!
//! The standard form is the 1x1 `Conv` that interleaves the hypotheses (a fixed `[2D, D]`
//! matrix) followed by `Resize`: both maps are linear and commute, and this order runs the conv
//! at a quarter of the pixels. Its conv is dense, 2D x D multiply-adds per pixel where the map
//! needs at most two, and tract runs its `Resize` on one core, one axis at a time: at 384x1248
//! that node was tract's slowest (1.5 s on Host A, 3.2 s on Host B). The kernel computes each
//! output row from two input rows, on every core.

use rayon::prelude::*;

use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, TensorView};

#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct UpsampleVolume;

impl UpsampleVolume {
    /// The shape rule, for any dimension type: `[N, 2D, 2H, 2W]`.
    pub fn output_shape<D: DimLike>(&self, x: &[D]) -> Result<Vec<D>, OpError> {
        if x.len() != 4 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "input X has rank {}; [N, D, H, W] (rank 4) is required",
                    x.len()
                ),
            ));
        }
        Ok(vec![
            x[0].clone(),
            x[1].mul_i(2),
            x[2].mul_i(2),
            x[3].mul_i(2),
        ])
    }
}

/// Bilinear doubling of one row: `out[2c] = 0.75 v[c] + 0.25 v[c-1]`,
/// `out[2c+1] = 0.75 v[c] + 0.25 v[c+1]`, the neighbours clamped.
fn double_row(v: &[f32], out: &mut [f32]) {
    let w = v.len();
    for (c, pair) in out.chunks_exact_mut(2).enumerate() {
        let (left, right) = (v[c.saturating_sub(1)], v[(c + 1).min(w - 1)]);
        pair[0] = 0.75 * v[c] + 0.25 * left;
        pair[1] = 0.75 * v[c] + 0.25 * right;
    }
}

impl Kernel for UpsampleVolume {
    const OP_TYPE: &'static str = "UpsampleVolume";
    const NUM_INPUTS: usize = 1;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(_: &dyn Attrs) -> Result<Self, OpError> {
        Ok(UpsampleVolume)
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs[0])?])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        crate::single_output_shape(self, inputs, outputs)?;
        let &[_, d, h, w] = inputs[0].shape else {
            unreachable!("output_shapes checked the rank")
        };
        let x = inputs[0].data;
        let y = &mut *outputs[0];
        // per worker: one plane for an odd hypothesis of Z and one vertically blended row
        let scratch = || -> Result<(Vec<f32>, Vec<f32>), OpError> {
            Ok((
                try_zeroed(Self::OP_TYPE, "a plane", h * w)?,
                try_zeroed(Self::OP_TYPE, "a row", w)?,
            ))
        };
        let plane_out = 4 * h * w;
        in_pool(Self::OP_TYPE, || {
            // one task per output plane (item, hypothesis j)
            y.par_chunks_mut(plane_out).enumerate().try_for_each_init(
                scratch,
                |bufs, (plane, out)| -> Result<(), OpError> {
                    let (mean, row) = bufs.as_mut().map_err(|e| e.clone())?;
                    let (item, j) = (plane / (2 * d), plane % (2 * d));
                    let at = |i: usize| &x[(item * d + i) * h * w..(item * d + i + 1) * h * w];
                    let a = at(j / 2);
                    // an even hypothesis is X's own plane; an odd one the mean of two, built once
                    let z: &[f32] = if j.is_multiple_of(2) {
                        a
                    } else {
                        let b = at((j / 2 + 1).min(d - 1));
                        mean.iter_mut()
                            .zip(a.iter().zip(b))
                            .for_each(|(z, (a, b))| *z = (a + b) / 2.0);
                        mean
                    };
                    let zr = |k: usize| &z[k * w..(k + 1) * w];
                    for k in 0..h {
                        let (up, down) = (zr(k.saturating_sub(1)), zr((k + 1).min(h - 1)));
                        for (r, neighbour) in [(2 * k, up), (2 * k + 1, down)] {
                            row.iter_mut()
                                .zip(zr(k).iter().zip(neighbour))
                                .for_each(|(v, (c, n))| *v = 0.75 * c + 0.25 * n);
                            double_row(row, &mut out[r * 2 * w..(r + 1) * 2 * w]);
                        }
                    }
                    Ok(())
                },
            )
        })?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The contract in float64, written as the two maps of the definition: the interleaving,
    /// then the half-pixel bilinear resize evaluated from its coordinate formula.
    fn reference(x: &[f32], shape: [usize; 4]) -> Vec<f64> {
        let [n, d, h, w] = shape;
        let xv = |i: usize, k: usize, c: usize, b: usize| x[((b * d + i) * h + k) * w + c] as f64;
        let z = |j: usize, k: usize, c: usize, b: usize| {
            let i = j / 2;
            if j.is_multiple_of(2) {
                xv(i, k, c, b)
            } else {
                (xv(i, k, c, b) + xv((i + 1).min(d - 1), k, c, b)) / 2.0
            }
        };
        // source coordinate (o + 0.5) / 2 - 0.5, clamped to [0, len - 1]
        let taps = |o: usize, len: usize| {
            let s = ((o as f64 + 0.5) / 2.0 - 0.5).clamp(0.0, (len - 1) as f64);
            let lo = s.floor() as usize;
            let hi = (lo + 1).min(len - 1);
            (lo, hi, s - lo as f64)
        };
        let mut y = Vec::with_capacity(n * 8 * d * h * w);
        for b in 0..n {
            for j in 0..2 * d {
                for r in 0..2 * h {
                    let (k0, k1, fy) = taps(r, h);
                    for q in 0..2 * w {
                        let (c0, c1, fx) = taps(q, w);
                        let top = z(j, k0, c0, b) * (1.0 - fx) + z(j, k0, c1, b) * fx;
                        let bottom = z(j, k1, c0, b) * (1.0 - fx) + z(j, k1, c1, b) * fx;
                        y.push(top * (1.0 - fy) + bottom * fy);
                    }
                }
            }
        }
        y
    }

    #[test]
    fn the_kernel_equals_the_definition_at_borders_and_odd_sizes() {
        for shape in [
            [1usize, 3, 4, 5],
            [2, 1, 1, 1],
            [1, 4, 1, 7],
            [2, 5, 6, 1],
            [1, 48, 9, 13],
        ] {
            let len: usize = shape.iter().product();
            let mut s = phasor_io::XorShift::new(21);
            let x: Vec<f32> = (0..len).map(|_| s.signed_f32() * 3.0).collect();
            let out = UpsampleVolume
                .evaluate(&[TensorView {
                    shape: &shape,
                    data: &x,
                }])
                .unwrap();
            let [n, d, h, w] = shape;
            assert_eq!(out[0].0, [n, 2 * d, 2 * h, 2 * w]);
            let want = reference(&x, shape);
            let err = crate::max_error(&out[0].1, &want);
            // values below 3 in magnitude through three float32 roundings: a few 1e-7
            assert!(err < 2e-6, "{shape:?}: {err}");
        }
    }

    #[test]
    fn wrong_ranks_and_empty_inputs_are_refused() {
        let e = |r: Result<Vec<Vec<usize>>, OpError>| r.unwrap_err().to_string();
        assert_eq!(
            e(UpsampleVolume.output_shapes(&[&[1, 4, 4]])),
            "ai.phasornet.UpsampleVolume: input X has rank 3; [N, D, H, W] (rank 4) is required"
        );
        assert_eq!(
            e(UpsampleVolume.output_shapes(&[&[1, 4, 0, 4]])),
            "ai.phasornet.UpsampleVolume: input X of shape [1, 4, 0, 4] is empty"
        );
    }
}
