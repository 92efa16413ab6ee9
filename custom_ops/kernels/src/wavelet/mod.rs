//! `ai.phasornet.Dwt2` and `ai.phasornet.Idwt2`: one-level 2-D discrete wavelet transform over
//! the last two axes, and its inverse, as PyWavelets defines them.
//!
//! Contract (domain version 1):
//! - attributes `wavelet`: "haar", "db1", "db2", "db3" (default) or "db4"; `mode`: "zero"
//!   (the default, and the only mode supported);
//! - `Dwt2(X) -> (LL, LH, HL, HH)`: X float32 [N, C, H, W], not empty. Each output is
//!   [N, C, floor((H+L-1)/2), floor((W+L-1)/2)] for filter length L. Equal to `pywt.dwt2(X, wavelet, mode, axes=(-2, -1))` =
//!   `(cA, (cH, cV, cD))`: LH is high-pass along H and low-pass along W.
//! - `Idwt2(LL, LH, HL, HH) -> Y`: four float32 [N, C, h, w] of one shape. Y is
//!   [N, C, 2h-L+2, 2w-L+2]. Equal to
//!   `pywt.idwt2((LL, (LH, HL, HH)), wavelet, mode, axes=(-2, -1))`.
//!
//! 1-D analysis in zero mode: `y[k] = sum_j dec[j] * x[2k+1-j]`, x zero outside [0, N).
//! Synthesis: `x[i] = sum_k c[k] * rec[i+L-2-2k]`. Both are direct separable filtering, row by
//! row: along W through the rows' even and odd samples (each tap a contiguous multiply-add), and
//! along H on whole rows, so that no temporary plane is written.

mod dwt2;
mod filters;
mod idwt2;

pub use dwt2::Dwt2;
pub use filters::{Mode, Wavelet, WAVELETS};
pub use idwt2::Idwt2;

use crate::OpError;

/// `dst += f * src`, elementwise over rows of one length.
fn add_scaled(dst: &mut [f32], f: f32, src: &[f32]) {
    dst.iter_mut().zip(src).for_each(|(d, s)| *d += f * s);
}

fn plane_dims(
    op: &'static str,
    shape: &[usize],
    what: &str,
) -> Result<(usize, usize, usize), OpError> {
    if shape.len() != 4 {
        return Err(OpError::new(
            op,
            format!(
                "{what} has rank {} (shape {shape:?}); [N, C, H, W] is required",
                shape.len()
            ),
        ));
    }
    if shape.contains(&0) {
        return Err(OpError::new(
            op,
            format!("{what} of shape {shape:?} is empty"),
        ));
    }
    Ok((shape[0] * shape[1], shape[2], shape[3]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Kernel, TensorView};

    #[test]
    fn the_shape_rules_tract_uses_give_four_subbands_and_one_image() {
        let w = Wavelet::db3();
        let (dwt, idwt) = (Dwt2 { wavelet: w.clone() }, Idwt2 { wavelet: w });
        let sub = vec![2i64, 3, 13, 8];
        assert_eq!(
            dwt.shapes::<i64>(&[&[2, 3, 21, 12]]).unwrap(),
            vec![sub.clone(); 4]
        );
        let s = sub.as_slice();
        assert_eq!(
            idwt.shapes::<i64>(&[s, s, s, s]).unwrap(),
            vec![vec![2, 3, 22, 12]]
        );
    }

    fn run_dwt(w: &Wavelet, shape: [usize; 4], x: &[f32]) -> Vec<crate::OwnedTensor> {
        Dwt2 { wavelet: w.clone() }
            .evaluate(&[TensorView {
                shape: &shape,
                data: x,
            }])
            .unwrap()
    }

    /// PyWavelets 1.9.0's filter banks, `pywt.Wavelet(name).dec_lo, dec_hi, rec_lo, rec_hi`,
    /// copied as numbers: the reference the kernels must equal, independent of `filters()`.
    // the digits as PyWavelets prints them, not std's FRAC_1_SQRT_2: that is the point
    #[allow(clippy::approx_constant)]
    const PYWAVELETS: [(&str, [&[f64]; 4]); 5] = [
        (
            "haar",
            [
                &[0.7071067811865476, 0.7071067811865476],
                &[-0.7071067811865476, 0.7071067811865476],
                &[0.7071067811865476, 0.7071067811865476],
                &[0.7071067811865476, -0.7071067811865476],
            ],
        ),
        (
            "db1",
            [
                &[0.7071067811865476, 0.7071067811865476],
                &[-0.7071067811865476, 0.7071067811865476],
                &[0.7071067811865476, 0.7071067811865476],
                &[0.7071067811865476, -0.7071067811865476],
            ],
        ),
        (
            "db2",
            [
                &[
                    -0.12940952255126037,
                    0.2241438680420134,
                    0.8365163037378079,
                    0.48296291314453416,
                ],
                &[
                    -0.48296291314453416,
                    0.8365163037378079,
                    -0.2241438680420134,
                    -0.12940952255126037,
                ],
                &[
                    0.48296291314453416,
                    0.8365163037378079,
                    0.2241438680420134,
                    -0.12940952255126037,
                ],
                &[
                    -0.12940952255126037,
                    -0.2241438680420134,
                    0.8365163037378079,
                    -0.48296291314453416,
                ],
            ],
        ),
        (
            "db3",
            [
                &[
                    0.03522629188570953,
                    -0.08544127388202666,
                    -0.13501102001025458,
                    0.45987750211849154,
                    0.8068915093110925,
                    0.33267055295008263,
                ],
                &[
                    -0.33267055295008263,
                    0.8068915093110925,
                    -0.45987750211849154,
                    -0.13501102001025458,
                    0.08544127388202666,
                    0.03522629188570953,
                ],
                &[
                    0.33267055295008263,
                    0.8068915093110925,
                    0.45987750211849154,
                    -0.13501102001025458,
                    -0.08544127388202666,
                    0.03522629188570953,
                ],
                &[
                    0.03522629188570953,
                    0.08544127388202666,
                    -0.13501102001025458,
                    -0.45987750211849154,
                    0.8068915093110925,
                    -0.33267055295008263,
                ],
            ],
        ),
        (
            "db4",
            [
                &[
                    -0.010597401785069032,
                    0.0328830116668852,
                    0.030841381835560764,
                    -0.18703481171909309,
                    -0.027983769416859854,
                    0.6308807679298589,
                    0.7148465705529157,
                    0.2303778133088965,
                ],
                &[
                    -0.2303778133088965,
                    0.7148465705529157,
                    -0.6308807679298589,
                    -0.027983769416859854,
                    0.18703481171909309,
                    0.030841381835560764,
                    -0.0328830116668852,
                    -0.010597401785069032,
                ],
                &[
                    0.2303778133088965,
                    0.7148465705529157,
                    0.6308807679298589,
                    -0.027983769416859854,
                    -0.18703481171909309,
                    0.030841381835560764,
                    0.0328830116668852,
                    -0.010597401785069032,
                ],
                &[
                    -0.010597401785069032,
                    -0.0328830116668852,
                    0.030841381835560764,
                    0.18703481171909309,
                    -0.027983769416859854,
                    -0.6308807679298589,
                    0.7148465705529157,
                    -0.2303778133088965,
                ],
            ],
        ),
    ];

    #[test]
    fn filters_equal_pywavelets_filter_banks() {
        for (name, bank) in PYWAVELETS {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            for (i, (got, want)) in w.filters().iter().zip(bank).enumerate() {
                // the kernels hold float32 taps: the float64 values rounded once
                let want: Vec<f32> = want.iter().map(|&v| v as f32).collect();
                assert_eq!(got, &want, "{name} filter {i}");
            }
        }
    }

    #[test]
    fn filters_are_orthogonal_under_double_shifts() {
        // sum_k h[k] h[k + 2m] = delta(m) for each filter, and 0 between the low and high pass:
        // the conditions of an orthogonal two-channel filter bank, which a swapped or negated tap
        // breaks. float32 taps (rounding <= 6e-8 each, <= 8 products) keep sums within 1e-6.
        for name in WAVELETS {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            let [lo, hi, _, _] = w.filters();
            let l = lo.len() as i64;
            let corr = |a: &[f32], b: &[f32], shift: i64| -> f64 {
                (0..l)
                    .filter(|k| (0..l).contains(&(k + shift)))
                    .map(|k| a[k as usize] as f64 * b[(k + shift) as usize] as f64)
                    .sum()
            };
            for m in -(l / 2)..=(l / 2) {
                let delta = if m == 0 { 1.0 } else { 0.0 };
                assert!(
                    (corr(&lo, &lo, 2 * m) - delta).abs() < 1e-6,
                    "{name} lo m={m}"
                );
                assert!(
                    (corr(&hi, &hi, 2 * m) - delta).abs() < 1e-6,
                    "{name} hi m={m}"
                );
                assert!(corr(&lo, &hi, 2 * m).abs() < 1e-6, "{name} lo/hi m={m}");
            }
        }
    }

    #[test]
    fn filters_are_orthonormal_quadrature_mirrors() {
        for name in WAVELETS {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            let [dl, dh, rl, rh] = w.filters();
            let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
            // float32 sums of at most 8 products of taps rounded to float32: errors of a few
            // 1e-7, so 1e-6
            assert!((dot(&dl, &dl) - 1.0).abs() < 1e-6, "{name}");
            assert!(dot(&dl, &dh).abs() < 1e-6, "{name}");
            assert!(
                (dl.iter().sum::<f32>() - 2f32.sqrt()).abs() < 1e-6,
                "{name}"
            );
            assert_eq!(rl, dl.iter().rev().copied().collect::<Vec<_>>());
            assert_eq!(rh, dh.iter().rev().copied().collect::<Vec<_>>());
        }
    }

    #[test]
    fn zero_mode_round_trips_even_sizes_exactly() {
        // For even H, W the zero-mode DWT is perfectly reconstructed by the IDWT.
        for name in WAVELETS {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            let shape = [2, 3, 10, 14];
            let x: Vec<f32> = (0..shape.iter().product())
                .map(|i| (i * 7919 % 211) as f32 / 105.0 - 1.0)
                .collect();
            let bands = run_dwt(&w, shape, &x);
            assert_eq!(
                bands[0].0,
                vec![2, 3, (10 + w.len() - 1) / 2, (14 + w.len() - 1) / 2]
            );
            let views: Vec<TensorView> = bands
                .iter()
                .map(|(s, d)| TensorView { shape: s, data: d })
                .collect();
            let y = Idwt2 { wavelet: w.clone() }.evaluate(&views).unwrap();
            assert_eq!(y[0].0, shape.to_vec());
            let err = y[0].1.iter().zip(&x).fold(0f32, |m, (a, b)| {
                // a NaN is an infinite error, not one that max() skips
                let d = (a - b).abs();
                if d.is_nan() {
                    f32::INFINITY
                } else {
                    m.max(d)
                }
            });
            // float32 filtering of O(1) data, two passes of at most 8 taps each
            assert!(err < 1e-5, "{name}: {err}");
        }
    }

    #[test]
    fn bad_inputs_name_the_problem() {
        assert_eq!(
            Wavelet::new("sym5", "zero", "Dwt2")
                .unwrap_err()
                .to_string(),
            "ai.phasornet.Dwt2: unknown wavelet `sym5`; supported: haar, db1, db2, db3, db4"
        );
        assert!(Wavelet::new("db3", "symmetric", "Idwt2")
            .unwrap_err()
            .message
            .contains("unknown mode `symmetric`"));
        let d = Dwt2 {
            wavelet: Wavelet::db3(),
        };
        assert!(d
            .output_shapes(&[&[3, 4, 5]])
            .unwrap_err()
            .message
            .contains("rank 3"));
        assert!(d
            .output_shapes(&[&[1, 3, 0, 5]])
            .unwrap_err()
            .message
            .contains("empty"));
        let i = Idwt2 {
            wavelet: Wavelet::db3(),
        };
        let e = i
            .output_shapes(&[&[1, 2, 5, 5], &[1, 2, 5, 5], &[1, 2, 5, 6], &[1, 2, 5, 5]])
            .unwrap_err();
        assert_eq!(
            e.message,
            "subband HL has shape [1, 2, 5, 6], LL has [1, 2, 5, 5]; all four must match"
        );
        // too small along H, along W, or both: 2n - 6 + 2 < 1
        for tiny in [[1usize, 1, 1, 1], [1, 1, 1, 5], [1, 1, 5, 1], [1, 1, 2, 7]] {
            let e = i.output_shapes(&[&tiny[..]; 4]).unwrap_err().message;
            assert!(e.contains("too small"), "{tiny:?}: {e}");
        }
        assert_eq!(
            i.output_shapes(&[&[1, 1, 3, 3][..]; 4]).unwrap(),
            vec![vec![1, 1, 2, 2]]
        );
    }
}
