//! The benchmarks' disparity metrics, over valid ground-truth pixels (and a mask, if given).
//!
//! - EPE (ETH3D's AvgErr): mean |d - d_gt|. RMS: sqrt(mean (d - d_gt)^2).
//! - Bad-t: percentage of pixels with |d - d_gt| > t, for t in 0.5, 1, 2, 3, 4.
//! - D1 (KITTI): percentage with |d - d_gt| > 3 px AND > 5% of d_gt.
//! - D1-edge: D1 over the pixels within 3 px (Chebyshev distance, a 7x7 square) of a ground-truth
//!   disparity edge. An edge pixel is a valid pixel whose valid 4-neighbour differs from it by
//!   more than 1 px (a depth discontinuity in disparity).
//!
//! A prediction that is not finite at a valid ground-truth pixel counts as an error of infinity:
//! it fails every threshold and makes EPE and RMS infinite, rather than being skipped.

use serde::Serialize;

use crate::formats::Disparity;

pub const BAD_THRESHOLDS: [f32; 5] = [0.5, 1.0, 2.0, 3.0, 4.0];
pub const EDGE_JUMP: f32 = 1.0;
pub const EDGE_RADIUS: usize = 3;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// Pixels scored: valid ground truth inside the mask.
    pub pixels: usize,
    pub epe: f64,
    pub rms: f64,
    /// (t, percentage of pixels with error > t)
    pub bad: Vec<(f32, f64)>,
    pub d1: f64,
    /// Pixels near ground-truth edges among those scored.
    pub edge_pixels: usize,
    /// D1 over those pixels; NaN when there are none.
    pub d1_edge: f64,
}

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct MetricsError(pub String);

/// Ground-truth edge neighbourhoods (see the module docs).
pub fn edge_region(gt: &Disparity) -> Vec<bool> {
    let (w, h) = (gt.width, gt.height);
    let mut edge = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let v = gt.at(x, y);
            if !v.is_finite() {
                continue;
            }
            let mut check = |xx: usize, yy: usize| {
                let u = gt.at(xx, yy);
                if u.is_finite() && (u - v).abs() > EDGE_JUMP {
                    edge[y * w + x] = true;
                    edge[yy * w + xx] = true;
                }
            };
            if x + 1 < w {
                check(x + 1, y);
            }
            if y + 1 < h {
                check(x, y + 1);
            }
        }
    }
    // dilate by EDGE_RADIUS: rows, then columns (separable square)
    let r = EDGE_RADIUS;
    let mut rows = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            rows[y * w + x] = (a..=b).any(|xx| edge[y * w + xx]);
        }
    }
    let mut out = vec![false; w * h];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            out[y * w + x] = (a..=b).any(|yy| rows[yy * w + x]);
        }
    }
    out
}

/// A pixel's error against a known truth `g`: infinite where the prediction is unknown, so that
/// it fails every threshold. The difference is taken in f32, the thresholds in f64.
pub fn pixel_error(p: f32, g: f32) -> f64 {
    if p.is_finite() {
        (p - g).abs() as f64
    } else {
        f64::INFINITY
    }
}

/// Whether an error `e` against truth `g` is a D1 outlier: over 3 px and over 5% of `g`.
pub fn is_d1(e: f64, g: f32) -> bool {
    e > 3.0 && e > 0.05 * g.abs() as f64
}

/// Scores `pred` against `gt` over valid ground-truth pixels where `mask` (if any) is true.
pub fn evaluate(
    pred: &Disparity,
    gt: &Disparity,
    mask: Option<&[bool]>,
) -> Result<Metrics, MetricsError> {
    if (pred.width, pred.height) != (gt.width, gt.height) {
        return Err(MetricsError(format!(
            "prediction is {}x{} but ground truth is {}x{}",
            pred.width, pred.height, gt.width, gt.height
        )));
    }
    if let Some(m) = mask {
        if m.len() != gt.data.len() {
            return Err(MetricsError(format!(
                "mask has {} pixels, ground truth {}x{}",
                m.len(),
                gt.width,
                gt.height
            )));
        }
    }
    let edges = edge_region(gt);
    let (mut n, mut sum, mut sq, mut d1, mut en, mut ed1) =
        (0usize, 0f64, 0f64, 0usize, 0usize, 0usize);
    let mut bad = [0usize; 5];
    for i in 0..gt.data.len() {
        let g = gt.data[i];
        if !g.is_finite() || mask.is_some_and(|m| !m[i]) {
            continue;
        }
        let e = pixel_error(pred.data[i], g);
        n += 1;
        sum += e;
        sq += e * e;
        for (k, t) in BAD_THRESHOLDS.iter().enumerate() {
            if e > *t as f64 {
                bad[k] += 1;
            }
        }
        let outlier = is_d1(e, g);
        d1 += outlier as usize;
        if edges[i] {
            en += 1;
            ed1 += outlier as usize;
        }
    }
    if n == 0 {
        return Err(MetricsError("no valid ground-truth pixels to score".into()));
    }
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    Ok(Metrics {
        pixels: n,
        epe: sum / n as f64,
        rms: (sq / n as f64).sqrt(),
        bad: BAD_THRESHOLDS
            .iter()
            .zip(bad)
            .map(|(t, k)| (*t, pct(k)))
            .collect(),
        d1: pct(d1),
        edge_pixels: en,
        d1_edge: if en == 0 {
            f64::NAN
        } else {
            100.0 * ed1 as f64 / en as f64
        },
    })
}

/// Pixel-weighted totals of per-image metrics (what the benchmarks report over a split).
pub fn combine(all: &[Metrics]) -> Option<Metrics> {
    let n: usize = all.iter().map(|m| m.pixels).sum();
    if n == 0 {
        return None;
    }
    let w = |f: &dyn Fn(&Metrics) -> f64| {
        all.iter().map(|m| f(m) * m.pixels as f64).sum::<f64>() / n as f64
    };
    let en: usize = all.iter().map(|m| m.edge_pixels).sum();
    Some(Metrics {
        pixels: n,
        epe: w(&|m| m.epe),
        rms: w(&|m| m.rms * m.rms).sqrt(),
        bad: (0..BAD_THRESHOLDS.len())
            .map(|k| (BAD_THRESHOLDS[k], w(&|m| m.bad[k].1)))
            .collect(),
        d1: w(&|m| m.d1),
        edge_pixels: en,
        d1_edge: if en == 0 {
            f64::NAN
        } else {
            all.iter()
                .filter(|m| m.edge_pixels > 0)
                .map(|m| m.d1_edge * m.edge_pixels as f64)
                .sum::<f64>()
                / en as f64
        },
    })
}
