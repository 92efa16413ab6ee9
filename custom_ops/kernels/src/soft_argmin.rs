//! `ai.phasornet.SoftArgmin`: the expected disparity of a cost volume, per position.
//!
//! Contract (domain version 1):
//! - input X: float32 `[N, D, ...]` (rank >= 2, not empty), D hypotheses per position;
//! - output Y: float32 `[N, 1, ...]`;
//! - attribute `step`: float, default 1, finite: the disparity between two hypotheses;
//! - attribute `window`: int, default 0, from 0 to 2^31 - 1: 0 sums over all D hypotheses; r > 0
//!   sums only over the hypotheses d with `|d - p| <= r`, where p is the first index of the
//!   largest value (single-modal weighting: at a depth edge, whose volume has two peaks, Y is one
//!   of the two depths and not a mean between them);
//! - at each position, over the D values there: `m = max(x)`,
//!   `Y = step * sum_d d * w_d exp(x_d - m) / sum_d w_d exp(x_d - m)`, with `w_d` 1 within the
//!   window and 0 outside it. In numpy:
//!   `e = np.exp(x - x.max(1, keepdims=True)) * w; step * (e * d).sum(1, keepdims=True) / e.sum(1, keepdims=True)`
//!   with `d = np.arange(D).reshape(1, D, 1, ...)` and
//!   `w = np.abs(d - x.argmax(1)[:, None]) <= r` (or 1 with `window` 0).
//! - A position holding a NaN or +inf, or only -inf, gives NaN, as the decomposition does
//!   (`x - m` is NaN there). A -inf elsewhere is a weight of 0.
//! - The exp is a polynomial within 2 float32 ulps of the true one. On x86-64 CPUs with AVX2 and
//!   FMA its multiply-adds are fused, so the last bits of Y differ from other CPUs'.
//!
//! The standard form is that decomposition: `ReduceMax`, `Sub`, `Exp`, one 1x1 `Conv` for both
//! sums, `Split`, `Div`; with a window, `ArgMax`, `Sub`, `Abs`, `Less` and `Cast` first give the
//! hypotheses outside it, and 1e30 is subtracted there (a weight of exactly 0 after the `Exp`).
//! It streams the volume through memory four times and writes it twice; at full resolution that
//! is a 192-hypothesis volume of 368 MB at 384x1248. The kernel reads a block of positions into
//! cache once and writes one value per position. tract runs the decomposition's `ReduceMax`,
//! `Sub` and `Exp` on one core; the kernel uses every core.

use rayon::prelude::*;

use crate::{in_pool, Attrs, DimLike, Kernel, OpError, TensorView};

#[derive(Clone, Debug, PartialEq)]
pub struct SoftArgmin {
    pub step: f32,
    /// 0: every hypothesis; r: those within r of the largest.
    pub window: u32,
}

impl Eq for SoftArgmin {}

impl std::hash::Hash for SoftArgmin {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.step.to_bits().hash(h);
        self.window.hash(h)
    }
}

impl Default for SoftArgmin {
    fn default() -> Self {
        SoftArgmin {
            step: 1.0,
            window: 0,
        }
    }
}

/// Positions per task, at most: the block's sums live on the stack.
const MAX_BLOCK: usize = 1024;

/// Positions per task for `d` hypotheses: a block of `d x block` inputs is about 128 KiB, so the
/// second read (after the maximum) comes from the core's cache.
fn block_len(d: usize) -> usize {
    ((32 * 1024) / d.max(1)).clamp(16, MAX_BLOCK) / 16 * 16
}

/// `a * b + c`, fused where `FMA` says the caller was compiled with the instruction (unfused, a
/// `mul_add` would be a libm call).
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `exp(x)` for `x <= 0`, to about 2 float32 ulps (Cephes' `expf` polynomial on
/// `x = n ln 2 + r`, `|r| <= ln 2 / 2`), with no branch, libm call or float-to-int conversion,
/// so that a loop over it vectorises; fused multiply-adds where `FMA`. Below -87.3 it gives
/// about 1e-38 instead of underflowing to 0: a term that small cannot move a sum that is at
/// least 1 (the maximum's own term).
#[inline(always)]
fn exp_nonpositive_with<const FMA: bool>(x: f32) -> f32 {
    const LOG2_E: f32 = std::f32::consts::LOG2_E;
    // ln 2 in two parts, so that n * LN2_HI is exact for the n that occur (|n| <= 126)
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 * 2^23: adding it rounds to an integer n, held in the low mantissa bits
    const ROUND: f32 = 12_582_912.0;
    let x = x.max(-87.3);
    let t = madd::<FMA>(x, LOG2_E, ROUND);
    let n = t - ROUND;
    let r = madd::<FMA>(-n, LN2_LO, madd::<FMA>(-n, LN2_HI, x));
    let mut p = 1.987_569_2e-4f32;
    for c in [
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ] {
        p = madd::<FMA>(p, r, c);
    }
    let e = madd::<FMA>(p * r, r, r + 1.0);
    // 2^n: t's bits are 0x4B40_0000 + n, and shifting n + 127 into the exponent drops the rest
    // (n >= -126 after the clamp, so the power is a normal float)
    let pow2 = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
    e * pow2
}

impl SoftArgmin {
    /// The op with hypotheses `step` apart (finite), summing over those within `window` of the
    /// largest (0: all of them).
    pub fn new(step: f32, window: u32) -> Result<Self, OpError> {
        if !step.is_finite() {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("attribute `step` must be finite, got {step}"),
            ));
        }
        if window > i32::MAX as u32 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("attribute `window` must be from 0 to 2^31 - 1, got {window}"),
            ));
        }
        Ok(SoftArgmin { step, window })
    }

    /// The shape rule, for any dimension type: Y is X's shape with one hypothesis.
    pub fn output_shape<D: DimLike>(&self, x: &[D]) -> Result<Vec<D>, OpError> {
        if x.len() < 2 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "input X has rank {}; [N, D, ...] (rank >= 2) is required",
                    x.len()
                ),
            ));
        }
        let mut y = x.to_vec();
        // 0 * D + 1: a dim of X's own type that is the constant 1
        y[1] = x[1].mul_i(0).add_i(1);
        Ok(y)
    }

    /// The expected disparity at positions `start..start + out.len()` of one item's `[D, hw]`
    /// plane `x`.
    fn block(&self, x: &[f32], hw: usize, start: usize, out: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for
            return unsafe { self.block_avx2(x, hw, start, out) };
        }
        self.block_with::<false>(x, hw, start, out)
    }

    /// [`SoftArgmin::block`] compiled for AVX2 and FMA: twice the lanes of the x86-64 baseline
    /// (SSE2), and the exp's polynomial fused. The exp is the kernel's cost, not the memory.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block_avx2(&self, x: &[f32], hw: usize, start: usize, out: &mut [f32]) {
        self.block_with::<true>(x, hw, start, out)
    }

    /// [`SoftArgmin::block`] with fused multiply-adds where `FMA`; without a window, the peak's
    /// index is neither tracked nor compared (the default model's path pays nothing for it).
    #[inline(always)]
    fn block_with<const FMA: bool>(&self, x: &[f32], hw: usize, start: usize, out: &mut [f32]) {
        match self.window {
            0 => self.block_windowed::<FMA, false>(x, hw, start, out),
            _ => self.block_windowed::<FMA, true>(x, hw, start, out),
        }
    }

    #[inline(always)]
    fn block_windowed<const FMA: bool, const WINDOWED: bool>(
        &self,
        x: &[f32],
        hw: usize,
        start: usize,
        out: &mut [f32],
    ) {
        let len = out.len();
        let d = x.len() / hw;
        let radius = self.window as f32;
        let mut top = [f32::NEG_INFINITY; MAX_BLOCK];
        let mut peak = [0.0f32; MAX_BLOCK];
        let mut nans = [0.0f32; MAX_BLOCK];
        let mut den = [0.0f32; MAX_BLOCK];
        let mut num = [0.0f32; MAX_BLOCK];
        let (top, peak) = (&mut top[..len], &mut peak[..len]);
        let (nans, den, num) = (&mut nans[..len], &mut den[..len], &mut num[..len]);
        let row = |k: usize| &x[k * hw + start..k * hw + start + len];
        // index loops over slices of one length: the bounds checks go, and the loops vectorise
        for k in 0..d {
            // the maximum and its first index skip NaNs, which are counted apart (branch-free)
            let (v, at) = (row(k), k as f32);
            for i in 0..len {
                if WINDOWED {
                    peak[i] = if v[i] > top[i] { at } else { peak[i] };
                }
                top[i] = if v[i] > top[i] { v[i] } else { top[i] };
                nans[i] += if v[i].is_nan() { 1.0 } else { 0.0 };
            }
        }
        for k in 0..d {
            let (v, at) = (row(k), k as f32);
            for i in 0..len {
                let e = exp_nonpositive_with::<FMA>(v[i] - top[i]);
                // indices below 2^24 are exact in float32, and so is their difference
                let e = if !WINDOWED || (at - peak[i]).abs() <= radius {
                    e
                } else {
                    0.0
                };
                den[i] += e;
                num[i] += e * at;
            }
        }
        // a NaN, a +inf maximum or an all -inf position is NaN; a -inf below a finite maximum
        // is a weight of ~1e-38 through the exp's clamp
        for (y, ((m, nan), (s0, s1))) in out
            .iter_mut()
            .zip(top.iter().zip(nans.iter()).zip(den.iter().zip(num.iter())))
        {
            *y = if m.is_finite() && *nan == 0.0 {
                self.step * (s1 / s0)
            } else {
                f32::NAN
            };
        }
    }
}

impl Kernel for SoftArgmin {
    const OP_TYPE: &'static str = "SoftArgmin";
    const NUM_INPUTS: usize = 1;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError> {
        let step = attrs
            .float("step")
            .map_err(|e| OpError::new(Self::OP_TYPE, format!("attribute `step`: {e}")))?
            .unwrap_or(1.0);
        let window = attrs
            .int("window")
            .map_err(|e| OpError::new(Self::OP_TYPE, format!("attribute `window`: {e}")))?
            .unwrap_or(0);
        let window = u32::try_from(window).map_err(|_| {
            OpError::new(
                Self::OP_TYPE,
                format!("attribute `window` must be from 0 to 2^31 - 1, got {window}"),
            )
        })?;
        SoftArgmin::new(step, window)
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs[0])?])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        crate::single_output_shape(self, inputs, outputs)?;
        let shape = inputs[0].shape;
        let (d, hw) = (shape[1], shape[2..].iter().product::<usize>());
        let x = inputs[0].data;
        let y = &mut *outputs[0];
        let block = block_len(d);
        in_pool(Self::OP_TYPE, || {
            // one task per (item, block of positions); each owns its part of Y
            y.par_chunks_mut(hw).enumerate().for_each(|(item, plane)| {
                let vol = &x[item * d * hw..(item + 1) * d * hw];
                plane
                    .par_chunks_mut(block)
                    .enumerate()
                    .for_each(|(k, out)| self.block(vol, hw, k * block, out));
            })
        })
    }

    fn summed_terms(&self, inputs: &[&[usize]]) -> usize {
        inputs[0].get(1).copied().unwrap_or(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pseudo_random;
    use crate::EveryFloat;

    /// The contract's formula in float64, over the hypotheses within `window` of the first
    /// largest (0: all).
    fn reference(x: &[f32], shape: &[usize], step: f64, window: usize) -> Vec<f64> {
        let (n, d, hw) = (shape[0], shape[1], shape[2..].iter().product::<usize>());
        let mut y = vec![0.0; n * hw];
        for item in 0..n {
            for p in 0..hw {
                let v = |k: usize| x[item * d * hw + k * hw + p] as f64;
                let peak = (0..d).fold(0, |best, k| if v(k) > v(best) { k } else { best });
                let m = v(peak);
                let near = |k: &usize| window == 0 || k.abs_diff(peak) <= window;
                let den: f64 = (0..d).filter(near).map(|k| (v(k) - m).exp()).sum();
                let num: f64 = (0..d)
                    .filter(near)
                    .map(|k| k as f64 * (v(k) - m).exp())
                    .sum();
                y[item * hw + p] = step * num / den;
            }
        }
        y
    }

    #[test]
    fn the_polynomial_exp_is_within_two_ulps_of_libm_down_to_underflow() {
        let mut worst = 0.0f64;
        let mut x = 0.0f32;
        while x > -87.0 {
            let want = (x as f64).exp();
            for got in [
                exp_nonpositive_with::<false>(x),
                exp_nonpositive_with::<true>(x),
            ] {
                worst = worst.max((got as f64 - want).abs() / want);
            }
            x -= 0.00731;
        }
        // float32's ulp is 2^-23 = 1.19e-7 relative: two ulps
        assert!(worst < 2.4e-7, "{worst}");
        assert_eq!(exp_nonpositive_with::<false>(0.0), 1.0);
        assert!(exp_nonpositive_with::<true>(f32::NEG_INFINITY) < 1e-37);
    }

    #[test]
    fn the_kernel_equals_the_formula_across_blocks_items_ranks_and_steps() {
        // 1100 positions at 32 hypotheses: one whole block and a partial one; peaked and flat
        // volumes, so a wrong maximum or a hypothesis off by one shows
        // Windows from 1 to wider than the volume; a window that left out its edges or counted
        // from the last largest shows against the formula
        for (shape, step, gain, window) in [
            (vec![2usize, 32, 25, 44], 1.0f32, 8.0f32, 0u32),
            (vec![1, 3, 7], 4.0, 1.0, 0),
            (vec![3, 192, 2, 9], 2.0, 30.0, 0),
            (vec![2, 5], -0.5, 3.0, 0),
            (vec![1, 1, 4, 4], 1.0, 1.0, 0),
            (vec![2, 32, 25, 44], 1.0, 8.0, 1),
            (vec![3, 192, 2, 9], 2.0, 3.0, 8),
            (vec![1, 48, 1100], 4.0, 2.0, 3),
            (vec![2, 5], 1.0, 3.0, 7),
        ] {
            let len: usize = shape.iter().product();
            let x: Vec<f32> = pseudo_random(len, 9).iter().map(|v| v * gain).collect();
            let out = SoftArgmin::new(step, window)
                .unwrap()
                .evaluate(&[TensorView {
                    shape: &shape,
                    data: &x,
                }])
                .unwrap();
            let mut want_shape = shape.clone();
            want_shape[1] = 1;
            assert_eq!(out[0].0, want_shape);
            let want = reference(&x, &shape, step as f64, window as usize);
            let err = crate::max_error(&out[0].1, &want);
            // Y is at most step * (D - 1) = 382; float32 sums of up to 192 terms, each with the
            // exp's 2 ulps, round to a few 1e-7 relative: 1e-5 of the range
            let range = (step.abs() as f64 * (shape[1] - 1) as f64).max(1.0);
            assert!(err < 1e-5 * range, "{shape:?} window {window}: {err}");
        }
    }

    #[test]
    fn the_fused_and_the_plain_instruction_paths_both_equal_the_formula() {
        // `evaluate` takes one path per CPU; each is called here directly, on one block of 100
        // positions of a peaked 192-hypothesis volume (FMA without the CPU feature is libm's
        // fmaf: slow, and just as exact)
        let shape = [1usize, 192, 100];
        let x: Vec<f32> = pseudo_random(192 * 100, 13)
            .iter()
            .map(|v| v * 20.0)
            .collect();
        for window in [0, 8] {
            let want = reference(&x, &shape, 1.0, window as usize);
            let k = SoftArgmin::new(1.0, window).unwrap();
            for fused in [false, true] {
                let mut y = vec![0.0f32; 100];
                match fused {
                    false => k.block_with::<false>(&x, 100, 0, &mut y),
                    true => k.block_with::<true>(&x, 100, 0, &mut y),
                }
                let err = crate::max_error(&y, &want);
                // as above: 1e-5 of the range of 191 hypotheses
                assert!(err < 1e-5 * 191.0, "fused {fused} window {window}: {err}");
            }
        }
    }

    #[test]
    fn a_window_gives_the_largest_peak_of_a_two_peaked_volume_not_a_mean() {
        // a depth edge: two peaks, 50 hypotheses apart, the larger at 60 and then at 10; at the
        // third position the two are equal, and the first (10) is the window's centre
        let d = 96;
        let mut x = vec![-20.0f32; d * 3];
        for (p, (near, far)) in [(0usize, (10usize, 60usize)), (1, (60, 10))] {
            x[near * 3 + p] = 0.0;
            x[far * 3 + p] = (1.5f32).ln();
            x[(far + 1) * 3 + p] = -1.0;
        }
        x[10 * 3 + 2] = 0.0;
        x[60 * 3 + 2] = 0.0;
        let run = |window| {
            SoftArgmin::new(1.0, window)
                .unwrap()
                .evaluate(&[TensorView {
                    shape: &[1, d, 3],
                    data: &x,
                }])
                .unwrap()
                .remove(0)
                .1
        };
        // without a window, a mean more than 15 hypotheses from either peak
        let all = run(0);
        assert!(
            all.iter()
                .all(|y| (y - 10.0).abs() > 15.0 && (y - 60.0).abs() > 15.0),
            "{all:?}"
        );
        // with one, the larger peak and its neighbour (the rest weigh e^-20 each)
        let one = run(4);
        let e = (-1.0f64 - 1.5f64.ln()).exp();
        let peak_side = |p: f64| (p + (p + 1.0) * e) / (1.0 + e);
        assert!((one[0] as f64 - peak_side(60.0)).abs() < 1e-4, "{one:?}");
        assert!((one[1] as f64 - peak_side(10.0)).abs() < 1e-4, "{one:?}");
        assert!((one[2] - 10.0).abs() < 1e-4, "{one:?}");
    }

    #[test]
    fn nan_and_infinite_positions_give_nan_as_the_decomposition_does() {
        let inf = f32::INFINITY;
        // five positions of three hypotheses: clean, NaN, +inf, all -inf, one -inf
        let hypotheses = [
            [0.0, 0.0, 0.0, -inf, 0.0],
            [1.0, f32::NAN, inf, -inf, -inf],
            [2.0, 0.0, 0.0, -inf, 5.0],
        ];
        let x = hypotheses.concat();
        let out = SoftArgmin::default()
            .evaluate(&[TensorView {
                shape: &[1, 3, 5],
                data: &x,
            }])
            .unwrap();
        let y = &out[0].1;
        let e = |v: f64| v.exp();
        let clean = (e(1.0) + 2.0 * e(2.0)) / (1.0 + e(1.0) + e(2.0));
        assert!((y[0] as f64 - clean).abs() < 1e-6, "{}", y[0]);
        assert!(y[1].is_nan() && y[2].is_nan() && y[3].is_nan(), "{y:?}");
        // -inf is a hypothesis of weight 0: (0 * 1 + 2 * e^5) / (1 + e^5)
        let one_minus_inf = 2.0 * e(5.0) / (1.0 + e(5.0));
        assert!((y[4] as f64 - one_minus_inf).abs() < 1e-6, "{}", y[4]);
    }

    #[test]
    fn wrong_shapes_and_attributes_are_refused() {
        let k = SoftArgmin::default();
        let e = |r: Result<Vec<Vec<usize>>, OpError>| r.unwrap_err().to_string();
        assert_eq!(
            e(k.output_shapes(&[&[4]])),
            "ai.phasornet.SoftArgmin: input X has rank 1; [N, D, ...] (rank >= 2) is required"
        );
        assert_eq!(
            e(k.output_shapes(&[&[1, 0, 2]])),
            "ai.phasornet.SoftArgmin: input X of shape [1, 0, 2] is empty"
        );
        assert_eq!(SoftArgmin::from_attrs(&EveryFloat(4.0)).unwrap().step, 4.0);
        for bad in [f32::NAN, f32::INFINITY] {
            assert!(SoftArgmin::from_attrs(&EveryFloat(bad))
                .unwrap_err()
                .to_string()
                .contains("attribute `step` must be finite"));
        }
    }

    #[test]
    fn blocks_stay_within_the_stack_buffers() {
        for d in [1, 3, 48, 96, 192, 4096] {
            let b = block_len(d);
            assert!(
                (16..=MAX_BLOCK).contains(&b) && b.is_multiple_of(16),
                "{d}: {b}"
            );
        }
        assert_eq!(block_len(192), 160);
    }
}
