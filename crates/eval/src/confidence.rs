//! How far a disparity map can be trusted, pixel by pixel, and what keeping only its trusted
//! pixels buys ([`sparsification`]).
//!
//! A pixel's confidence (0 to 1) is the product of two terms:
//! - the **peak**: the largest softmax weight of the finest cost volume there (the model's
//!   `peak` output, `phasor export --peak`), near 1 where one hypothesis dominates and near
//!   1/D where the volume is flat, as it is on a plain wall;
//! - the **left-right check**: the left disparity d at x, and the right view's disparity at
//!   x - d (from the mirrored pair: both views flipped and swapped), must agree. The term is 1
//!   within [`LR_AGREE`] px, falls linearly to 0 at [`LR_REFUSE`] px (D1's own 3 px), and is 0
//!   where x - d leaves the right view or either map is unknown.

use std::path::Path;

use crate::formats::{self, FormatError};
use crate::metrics;
use crate::Disparity;

/// The bytes of a confidence file in the format `path`'s extension names: a 16-bit grey PNG
/// (65535 is 1, so that image viewers show it), or float32 `.npy` or `.pfm`.
pub fn encode(path: &Path, width: usize, height: usize, c: &[f32]) -> Result<Vec<u8>, FormatError> {
    assert_eq!(
        c.len(),
        width * height,
        "confidence does not fill {width}x{height}"
    );
    match formats::extension(path).as_str() {
        "png" => {
            let raw = c
                .iter()
                .map(|&v| (v.clamp(0.0, 1.0) * 65535.0).round() as u16)
                .collect();
            formats::encode_png16(path, width, height, raw)
        }
        _ => formats::encode_disparity(path, &Disparity::new(width, height, c.to_vec())),
    }
}

/// Reads a confidence file that [`encode`] wrote (or any 16-bit PNG, `.npy` or `.pfm` map of 0
/// to 1), for `phasor depth` and `phasor eval`.
pub fn read(path: &Path) -> Result<Disparity, FormatError> {
    let d = if formats::extension(path) == "png" {
        // KITTI's reader divides by 256; a confidence PNG is scaled by 65535, and 0 is 0
        let k = formats::read_kitti_png(path)?;
        let data = k
            .data
            .iter()
            .map(|&v| {
                if v.is_finite() {
                    v * 256.0 / 65535.0
                } else {
                    0.0
                }
            })
            .collect();
        Disparity::new(k.width, k.height, data)
    } else {
        formats::read_disparity(path)?
    };
    if let Some(v) = d.data.iter().find(|v| !(0.0..=1.0).contains(*v)) {
        return Err(FormatError::Invalid {
            path: path.to_path_buf(),
            message: format!("a confidence is from 0 to 1, this map holds {v}"),
        });
    }
    Ok(d)
}

/// Left and right disparities this close (px) agree fully: the 1 px of a left-right check.
pub const LR_AGREE: f32 = 1.0;
/// Left and right disparities this far apart (px) or more do not agree at all: D1's 3 px.
pub const LR_REFUSE: f32 = 3.0;

/// Flips a map left to right, in place: the right view's disparity from the mirrored pair's.
pub fn mirror(d: &mut Disparity) {
    for row in d.data.chunks_mut(d.width) {
        row.reverse();
    }
}

/// `|d_L(x) - d_R(x - d_L(x))|` per left pixel, `d_R` read with linear interpolation;
/// infinity where x - d leaves the right view or either value is unknown.
pub fn left_right_difference(left: &Disparity, right: &Disparity) -> Vec<f32> {
    assert_eq!(
        (left.width, left.height),
        (right.width, right.height),
        "the two views' maps differ in size"
    );
    let w = left.width;
    let mut out = Vec::with_capacity(left.data.len());
    for (l, r) in left.data.chunks(w).zip(right.data.chunks(w)) {
        for (x, &d) in l.iter().enumerate() {
            let xr = x as f32 - d;
            // the last column's centre is w - 1: beyond it there is nothing to interpolate
            if !d.is_finite() || !(0.0..=(w - 1) as f32).contains(&xr) {
                out.push(f32::INFINITY);
                continue;
            }
            let i = xr.floor() as usize;
            let t = xr - i as f32;
            // at a whole x the neighbour is not read: an unknown one would void an exact match
            let at = if t > 0.0 && i + 1 < w {
                r[i] * (1.0 - t) + r[i + 1] * t
            } else {
                r[i]
            };
            out.push(if at.is_finite() {
                (d - at).abs()
            } else {
                f32::INFINITY
            });
        }
    }
    out
}

/// The left-right term of one pixel from its difference: 1 within [`LR_AGREE`], 0 from
/// [`LR_REFUSE`] on, linear between.
pub fn left_right_term(difference: f32) -> f32 {
    if difference.is_nan() {
        return 0.0;
    }
    ((LR_REFUSE - difference) / (LR_REFUSE - LR_AGREE)).clamp(0.0, 1.0)
}

/// Each pixel's confidence, 0 to 1: its peak (1 where no peak is given) times its left-right
/// term. A non-finite or out-of-range peak counts as 0.
pub fn confidence(peak: Option<&[f32]>, lr_difference: &[f32]) -> Vec<f32> {
    if let Some(p) = peak {
        assert_eq!(
            p.len(),
            lr_difference.len(),
            "peak and check differ in size"
        );
    }
    lr_difference
        .iter()
        .enumerate()
        .map(|(i, &diff)| {
            let p = peak.map_or(1.0, |p| p[i]);
            let p = if (0.0..=1.0).contains(&p) { p } else { 0.0 };
            p * left_right_term(diff)
        })
        .collect()
}

/// Marks the pixels whose confidence is below `threshold` unknown (NaN) in `d`; returns how many
/// it marked.
pub fn mask_below(d: &mut Disparity, confidence: &[f32], threshold: f32) -> usize {
    assert_eq!(
        d.data.len(),
        confidence.len(),
        "map and confidence differ in size"
    );
    let mut n = 0;
    for (v, &c) in d.data.iter_mut().zip(confidence) {
        // a NaN confidence is below every threshold
        if c.is_nan() || c < threshold {
            *v = f32::NAN;
            n += 1;
        }
    }
    n
}

/// One scored pixel: its confidence and whether it is a D1 outlier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    pub confidence: f32,
    pub outlier: bool,
}

/// The scored pixels of one map: those with a known truth (and inside `mask`, where given).
/// A pixel the prediction leaves unknown is an outlier, as [`crate::metrics::evaluate`] counts it.
pub fn scored_pixels(
    pred: &Disparity,
    gt: &Disparity,
    mask: Option<&[bool]>,
    confidence: &[f32],
) -> Vec<Scored> {
    assert_eq!(
        pred.data.len(),
        gt.data.len(),
        "prediction and truth differ in size"
    );
    assert_eq!(
        pred.data.len(),
        confidence.len(),
        "map and confidence differ in size"
    );
    (0..gt.data.len())
        .filter(|&i| gt.data[i].is_finite() && mask.is_none_or(|m| m[i]))
        .map(|i| {
            let g = gt.data[i];
            Scored {
                confidence: confidence[i],
                outlier: metrics::is_d1(metrics::pixel_error(pred.data[i], g), g),
            }
        })
        .collect()
}

/// One point of a sparsification curve.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct KeptPoint {
    /// The share of scored pixels kept (the most confident first), 0 to 1.
    pub kept: f64,
    /// The confidence of the least confident pixel kept.
    pub threshold: f32,
    /// D1 over the kept pixels, in percent.
    pub d1: f64,
}

/// D1 over the most confident `kept` share of `pixels` for each share in `shares` (pixels of
/// one confidence are kept or dropped together in confidence order, ties in input order).
pub fn sparsification(pixels: &[Scored], shares: &[f64]) -> Vec<KeptPoint> {
    let mut sorted = pixels.to_vec();
    // most confident first; NaN confidences last
    sorted.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let mut outliers_before = Vec::with_capacity(sorted.len() + 1);
    outliers_before.push(0usize);
    for s in &sorted {
        outliers_before.push(outliers_before.last().unwrap() + s.outlier as usize);
    }
    shares
        .iter()
        .filter_map(|&share| {
            let n = ((share * sorted.len() as f64).round() as usize).min(sorted.len());
            (n > 0).then(|| KeptPoint {
                kept: n as f64 / sorted.len() as f64,
                threshold: sorted[n - 1].confidence,
                d1: 100.0 * outliers_before[n] as f64 / n as f64,
            })
        })
        .collect()
}

/// D1 and the share kept over the pixels whose confidence is at least `threshold`.
pub fn above(pixels: &[Scored], threshold: f32) -> Option<KeptPoint> {
    let kept: Vec<&Scored> = pixels
        .iter()
        .filter(|s| s.confidence >= threshold)
        .collect();
    (!kept.is_empty()).then(|| KeptPoint {
        kept: kept.len() as f64 / pixels.len() as f64,
        threshold,
        d1: 100.0 * kept.iter().filter(|s| s.outlier).count() as f64 / kept.len() as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(w: usize, h: usize, v: &[f32]) -> Disparity {
        Disparity::new(w, h, v.to_vec())
    }

    #[test]
    fn mirror_reverses_each_row() {
        let mut d = map(3, 2, &[1., 2., 3., 4., 5., 6.]);
        mirror(&mut d);
        assert_eq!(d.data, [3., 2., 1., 6., 5., 4.]);
    }

    #[test]
    fn a_consistent_plane_agrees_and_its_left_border_does_not() {
        // a fronto-parallel plane at 2.5 px: the right view sees it at the same disparity
        let left = map(8, 1, &[2.5; 8]);
        let right = map(8, 1, &[2.5; 8]);
        let diff = left_right_difference(&left, &right);
        // x - 2.5 < 0 for x = 0, 1, 2: those pixels are not in the right view
        assert!(diff[..3].iter().all(|d| d.is_infinite()), "{diff:?}");
        assert!(diff[3..].iter().all(|&d| d == 0.0), "{diff:?}");
    }

    #[test]
    fn the_right_map_is_read_at_x_minus_d_with_interpolation() {
        // right view: a ramp r(x) = x; left pixel 5 at d = 1.5 reads r(3.5) = 3.5
        let right = map(8, 1, &[0., 1., 2., 3., 4., 5., 6., 7.]);
        let mut left = map(8, 1, &[f32::INFINITY; 8]);
        left.data[5] = 1.5;
        let diff = left_right_difference(&left, &right);
        assert_eq!(diff[5], 2.0);
        assert!(diff
            .iter()
            .enumerate()
            .all(|(i, d)| i == 5 || d.is_infinite()));
    }

    #[test]
    fn an_unknown_right_value_refuses_the_pixel() {
        let left = map(4, 1, &[1.0; 4]);
        let right = map(4, 1, &[1.0, f32::NAN, 1.0, 1.0]);
        let diff = left_right_difference(&left, &right);
        // x = 2 reads r(1) = NaN; x = 1 reads r(0)
        assert_eq!(diff[1], 0.0);
        assert!(diff[2].is_infinite());
        assert_eq!(diff[3], 0.0);
    }

    #[test]
    fn the_left_right_term_is_one_within_1px_and_zero_from_3px() {
        assert_eq!(left_right_term(0.0), 1.0);
        assert_eq!(left_right_term(1.0), 1.0);
        assert_eq!(left_right_term(2.0), 0.5);
        assert_eq!(left_right_term(3.0), 0.0);
        assert_eq!(left_right_term(f32::INFINITY), 0.0);
        assert_eq!(left_right_term(f32::NAN), 0.0);
    }

    #[test]
    fn confidence_is_peak_times_check_and_a_bad_peak_is_zero() {
        let c = confidence(Some(&[0.5, 1.0, f32::NAN, 1.5]), &[0.0, 2.0, 0.0, 0.0]);
        assert_eq!(c, [0.5, 0.5, 0.0, 0.0]);
        assert_eq!(confidence(None, &[0.0, 2.0]), [1.0, 0.5]);
    }

    #[test]
    fn masking_marks_exactly_the_pixels_below() {
        let mut d = map(4, 1, &[1., 2., 3., 4.]);
        let n = mask_below(&mut d, &[0.2, 0.5, f32::NAN, 0.9], 0.5);
        assert_eq!(n, 2);
        assert!(d.data[0].is_nan() && d.data[2].is_nan());
        assert_eq!((d.data[1], d.data[3]), (2.0, 4.0));
    }

    #[test]
    fn the_curve_drops_the_least_confident_first() {
        // four pixels: the two outliers are the least confident
        let px = [
            Scored {
                confidence: 0.9,
                outlier: false,
            },
            Scored {
                confidence: 0.1,
                outlier: true,
            },
            Scored {
                confidence: 0.8,
                outlier: false,
            },
            Scored {
                confidence: 0.2,
                outlier: true,
            },
        ];
        let curve = sparsification(&px, &[1.0, 0.75, 0.5, 0.25]);
        let d1: Vec<f64> = curve.iter().map(|p| p.d1).collect();
        assert_eq!(d1, [50.0, 100.0 / 3.0, 0.0, 0.0]);
        assert_eq!(curve[1].threshold, 0.2);
        assert_eq!(curve[2].threshold, 0.8);
        let a = above(&px, 0.5).unwrap();
        assert_eq!((a.kept, a.d1), (0.5, 0.0));
    }

    #[test]
    fn scoring_counts_unknown_predictions_as_outliers_and_skips_unknown_truth() {
        let pred = map(4, 1, &[10.0, f32::NAN, 10.0, 20.0]);
        let gt = map(4, 1, &[10.0, 10.0, f32::INFINITY, 10.0]);
        let s = scored_pixels(&pred, &gt, None, &[1.0; 4]);
        let outliers: Vec<bool> = s.iter().map(|s| s.outlier).collect();
        assert_eq!(outliers, [false, true, true]);
    }
}
