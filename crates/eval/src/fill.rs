//! An edge-aware fill of a disparity map's unknown pixels (those `--min-confidence` refuses),
//! guided by the left image, as OpenCV's WLS filter serves SGBM: a normalised domain-transform
//! filter (Gastal and Oliveira's recursive form, 2011). The distance between two pixels grows
//! with the colour steps crossed on the way, so a hole takes the disparities of the known pixels
//! on its own surface, not those across an edge. Known pixels keep their values.

use crate::Disparity;

/// How far the fill reaches (`space`, in pixels) and how strong a colour step must be to stop
/// it (`colour`, in grey levels summed over the three channels).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillParams {
    pub space: f32,
    pub colour: f32,
}

/// Chosen on the first 20 held-out photo scenes (docs/eval.md), never on a real pair: of the
/// reaches and steps tried, the lowest D1 there.
pub const DEFAULT: FillParams = FillParams {
    space: 100.0,
    colour: 60.0,
};

/// Horizontal and vertical passes, each iteration at a narrower radius: three take the
/// recursive filter's stripes below one grey level in Gastal and Oliveira's measure.
const ITERATIONS: i32 = 3;

/// A pixel's weight is the share of the fill's kernel (mass 1) that falls on known pixels. Below
/// this share, the nearest known pixel lies about 5 `space`s of distance away (e^(-5 sqrt 2) is
/// 1e-3): beyond a strong edge, or far across an unknown surface, and the pixel stays unknown.
const NO_WEIGHT: f32 = 1e-3;

/// Fills the unknown (non-finite) pixels of `d` from the known ones, guided by `left`, the left
/// image as planar [3, h, w] values in 0..255. Returns how many pixels were filled; a pixel that
/// no known pixel reaches stays unknown.
pub fn fill(d: &mut Disparity, left: &[f32], p: FillParams) -> usize {
    let (w, h) = (d.width, d.height);
    assert_eq!(left.len(), 3 * w * h, "the guide is not [3, {h}, {w}]");
    let unknown: Vec<usize> = (0..w * h).filter(|&i| !d.data[i].is_finite()).collect();
    if unknown.is_empty() || unknown.len() == w * h {
        return 0;
    }
    let mut num: Vec<f32> = d
        .data
        .iter()
        .map(|&v| if v.is_finite() { v } else { 0.0 })
        .collect();
    let mut den: Vec<f32> = d
        .data
        .iter()
        .map(|&v| if v.is_finite() { 1.0 } else { 0.0 })
        .collect();
    // the domain's step between neighbours: 1 plus the colour step in units of `space / colour`
    let ratio = p.space / p.colour;
    let step = |a: usize, b: usize| -> f32 {
        let plane = w * h;
        1.0 + ratio
            * (0..3)
                .map(|c| (left[c * plane + a] - left[c * plane + b]).abs())
                .sum::<f32>()
    };
    // steps into each pixel from its left and from above (index 0 of a row or column unused)
    let dx: Vec<f32> = (0..w * h)
        .map(|i| if i % w == 0 { 0.0 } else { step(i, i - 1) })
        .collect();
    let dy: Vec<f32> = (0..w * h)
        .map(|i| if i < w { 0.0 } else { step(i, i - w) })
        .collect();
    let norm = (4f32.powi(ITERATIONS) - 1.0).sqrt();
    for k in 0..ITERATIONS {
        let sigma = p.space * 3f32.sqrt() * 2f32.powi(ITERATIONS - k - 1) / norm;
        let a = (-(2f32.sqrt()) / sigma).exp();
        let wx: Vec<f32> = dx.iter().map(|&s| a.powf(s)).collect();
        let wy: Vec<f32> = dy.iter().map(|&s| a.powf(s)).collect();
        for f in [&mut num, &mut den] {
            for y in 0..h {
                let row = y * w;
                for x in 1..w {
                    let i = row + x;
                    f[i] += wx[i] * (f[i - 1] - f[i]);
                }
                for x in (0..w - 1).rev() {
                    let i = row + x;
                    f[i] += wx[i + 1] * (f[i + 1] - f[i]);
                }
            }
            for x in 0..w {
                for y in 1..h {
                    let i = y * w + x;
                    f[i] += wy[i] * (f[i - w] - f[i]);
                }
                for y in (0..h - 1).rev() {
                    let i = y * w + x;
                    f[i] += wy[i + w] * (f[i + w] - f[i]);
                }
            }
        }
    }
    let mut filled = 0;
    for i in unknown {
        if den[i] > NO_WEIGHT {
            d.data[i] = num[i] / den[i];
            filled += 1;
        }
    }
    filled
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tests' own reach and step, so that tuning DEFAULT does not move their bounds.
    const P: FillParams = FillParams {
        space: 40.0,
        colour: 20.0,
    };

    /// A left image of two flat halves (grey `a` left of column `edge`, `b` from it on), planar.
    fn halves(w: usize, h: usize, edge: usize, a: f32, b: f32) -> Vec<f32> {
        let plane: Vec<f32> = (0..w * h)
            .map(|i| if i % w < edge { a } else { b })
            .collect();
        [plane.clone(), plane.clone(), plane].concat()
    }

    #[test]
    fn a_hole_takes_its_own_surface_s_disparity_not_the_one_across_an_edge() {
        let (w, h, edge) = (60, 20, 30);
        let truth = |x: usize| if x < edge { 10.0 } else { 30.0 };
        let mut d = Disparity::new(w, h, (0..w * h).map(|i| truth(i % w)).collect());
        // a hole straddling the edge, 16 px wide, and the left image's edge at the surfaces'
        for y in 5..15 {
            for x in 22..38 {
                d.data[y * w + x] = f32::NAN;
            }
        }
        let left = halves(w, h, edge, 60.0, 180.0);
        assert_eq!(fill(&mut d, &left, P), 160);
        for y in 5..15 {
            for x in 22..38 {
                let got = d.data[y * w + x];
                // a step of 3 x 120 grey levels is 721 px of distance at space / colour 2, across
                // which the widest pass's weight falls to e^-29; what is left is the rounding of
                // 24 passes of float32 sums, about 24 x 2^-24 of 30
                assert!((got - truth(x)).abs() < 1e-4, "({x}, {y}): {got}");
            }
        }
        // without the guide's edge, the middle of the hole blends the two sides
        let mut blind = Disparity::new(w, h, (0..w * h).map(|i| truth(i % w)).collect());
        for y in 5..15 {
            for x in 22..38 {
                blind.data[y * w + x] = f32::NAN;
            }
        }
        fill(&mut blind, &halves(w, h, edge, 100.0, 100.0), P);
        let mid = blind.data[10 * w + 29];
        assert!(mid > 12.0 && mid < 28.0, "{mid}");
    }

    #[test]
    fn known_pixels_keep_their_values_and_a_map_with_none_stays_unknown() {
        let (w, h) = (9, 7);
        let left = halves(w, h, 4, 20.0, 90.0);
        let values: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.25).collect();
        let mut d = Disparity::new(w, h, values.clone());
        d.data[3 * w + 4] = f32::INFINITY;
        assert_eq!(fill(&mut d, &left, P), 1);
        for (i, (&got, &was)) in d.data.iter().zip(&values).enumerate() {
            if i != 3 * w + 4 {
                assert_eq!(got, was);
            }
        }
        let filled = d.data[3 * w + 4];
        // a weighted mean of the known values, so within their range
        assert!(filled.is_finite() && (0.0..=values[w * h - 1]).contains(&filled));
        let mut none = Disparity::new(w, h, vec![f32::NAN; w * h]);
        assert_eq!(fill(&mut none, &left, P), 0);
        assert!(none.data.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn a_surface_without_known_pixels_stays_unknown_behind_a_strong_edge_in_any_channel() {
        // the right half unknown, and a step of 255 in the blue channel alone between the halves:
        // 1 + 2 x 255 = 511 px of distance, nearly 13 `space`s, so a share near e^-18 reaches
        // across it, far below NO_WEIGHT
        let (w, h, edge) = (40, 10, 20);
        let mut d = Disparity::new(
            w,
            h,
            (0..w * h)
                .map(|i| if i % w < edge { 7.0 } else { f32::NAN })
                .collect(),
        );
        let mut left = halves(w, h, edge, 90.0, 90.0);
        for i in 0..w * h {
            if i % w >= edge {
                left[2 * w * h + i] = 90.0 + 255.0;
            }
        }
        assert_eq!(fill(&mut d, &left, P), 0);
        assert!((0..w * h).all(|i| (i % w < edge) == d.data[i].is_finite()));
    }

    #[test]
    fn a_plane_s_hole_is_filled_near_the_plane() {
        // a slanted plane d = 5 + 0.1 x on a flat image
        let (w, h) = (80, 30);
        let plane = |x: usize| 5.0 + 0.1 * x as f32;
        let mut d = Disparity::new(w, h, (0..w * h).map(|i| plane(i % w)).collect());
        for y in 10..20 {
            for x in 35..45 {
                d.data[y * w + x] = f32::NAN;
            }
        }
        fill(&mut d, &vec![128.0; 3 * w * h], P);
        for y in 10..20 {
            for x in 35..45 {
                let got = d.data[y * w + x];
                // a mean of the values around a 10 px hole lies between the values at its two
                // sides; the worst is the hole's half-width times the slope, 0.5 px
                assert!(
                    (got - plane(x)).abs() < 0.5 + 1e-3,
                    "({x}, {y}): {got} for {}",
                    plane(x)
                );
            }
        }
    }
}
