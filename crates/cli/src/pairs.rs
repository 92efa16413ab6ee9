//! Checks on a pair before its disparity is trusted: whether the two views look swapped.

use ndarray::Array4;

/// The blocks of the coarse views that vote, each for the direction of its own best match:
/// a scene holds many depths, so one shift for the whole view is a weak witness.
const BLOCK: (usize, usize) = (16, 32);

/// The widest the views are compared at: the check needs the direction of the parallax, not
/// its size, so a coarse copy is enough and costs little.
const CHECK_WIDTH: usize = 256;

/// Whether the views of `left` and `right` ([1, 3, H, W], 0..255) look swapped, with the
/// blocks that voted for a rightward and for a leftward match. In a rectified pair a point at
/// left column x is at right column x - d, d >= 0: the right view's content lies to the left.
/// Both views become luma, box-downsampled to at most [`CHECK_WIDTH`] columns, and their
/// horizontal gradients (so that a gain between the views does not count) are matched block by
/// block over shifts up to a quarter of the width each way. Flat blocks, and blocks whose best
/// shift is within a pixel of 0, do not vote. The pair looks swapped when at least 4 blocks vote
/// leftward and more than 3 times as many as vote rightward: on the real test pairs, at three
/// sizes each, the true order gets at most 1 leftward vote against 14 to 31 rightward, and
/// the swapped order the mirror of that.
pub fn looks_swapped(left: &Array4<f32>, right: &Array4<f32>) -> (bool, usize, usize) {
    let (h, w) = (left.shape()[2], left.shape()[3]);
    let k = w.div_ceil(CHECK_WIDTH).max(1);
    let (hs, ws) = (h / k, w / k);
    let gradient = |img: &Array4<f32>| -> Vec<f64> {
        let mut luma = vec![0f64; hs * ws];
        for y in 0..hs * k {
            for x in 0..ws * k {
                let v = 0.299 * img[[0, 0, y, x]] as f64
                    + 0.587 * img[[0, 1, y, x]] as f64
                    + 0.114 * img[[0, 2, y, x]] as f64;
                luma[(y / k) * ws + x / k] += v / (k * k) as f64;
            }
        }
        let mut g = vec![0f64; hs * ws];
        for y in 0..hs {
            for x in 0..ws.saturating_sub(1) {
                g[y * ws + x] = luma[y * ws + x + 1] - luma[y * ws + x];
            }
        }
        g
    };
    let (gl, gr) = (gradient(left), gradient(right));
    let (bh, bw) = BLOCK;
    let reach = ws / 4;
    let (mut rightward, mut leftward) = (0, 0);
    for y0 in (0..hs.saturating_sub(bh - 1)).step_by(bh) {
        for x0 in (reach..ws.saturating_sub(reach + bw - 1)).step_by(bw) {
            let at = |g: &[f64], y: usize, x: usize| g[(y0 + y) * ws + x];
            let n = (bh * bw) as f64;
            let mean = (0..bh)
                .flat_map(|y| (0..bw).map(move |x| (y, x)))
                .map(|(y, x)| at(&gl, y, x0 + x))
                .sum::<f64>()
                / n;
            let var = (0..bh)
                .flat_map(|y| (0..bw).map(move |x| (y, x)))
                .map(|(y, x)| (at(&gl, y, x0 + x) - mean).powi(2))
                .sum::<f64>()
                / n;
            if var < 1.0 {
                continue;
            }
            let cost = |s: isize| -> f64 {
                let mut sum = 0.0;
                for y in 0..bh {
                    for x in 0..bw {
                        let xr = (x0 + x) as isize - s;
                        sum += (at(&gl, y, x0 + x) - at(&gr, y, xr as usize)).abs();
                    }
                }
                sum
            };
            let r = reach as isize;
            let best = (-r..=r)
                .map(|s| (cost(s), s))
                .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
                .1;
            if best > 1 {
                rightward += 1;
            } else if best < -1 {
                leftward += 1;
            }
        }
    }
    (
        leftward >= 4 && leftward > 3 * rightward,
        rightward,
        leftward,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured [1, 3, H, W] view whose content at column x is `pattern(x + shift)`.
    fn view(h: usize, w: usize, shift: f32) -> Array4<f32> {
        Array4::from_shape_fn((1, 3, h, w), |(_, c, y, x)| {
            let u = x as f32 + shift;
            let v = (u * 0.37).sin() * 60.0 + (u * 0.11 + y as f32 * 0.05).cos() * 50.0;
            120.0 + v + c as f32 * 3.0
        })
    }

    #[test]
    fn a_pair_is_swapped_when_its_right_view_leads_instead_of_trails() {
        // the right view shows the left's column x at x - 12: content to the left, as it must
        let (left, right) = (view(96, 320, 0.0), view(96, 320, 12.0));
        let (swapped, rightward, leftward) = looks_swapped(&left, &right);
        assert!(
            !swapped && rightward >= 4 && leftward == 0,
            "{rightward} {leftward}"
        );
        let (swapped, ..) = looks_swapped(&right, &left);
        assert!(swapped);
        // no parallax: nothing to say either way
        let (swapped, ..) = looks_swapped(&left, &left);
        assert!(!swapped);
        // a view too small to judge
        assert!(!looks_swapped(&view(1, 4, 0.0), &view(1, 4, 1.0)).0);
    }
}
