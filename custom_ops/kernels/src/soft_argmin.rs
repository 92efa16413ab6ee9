//! `ai.phasornet.SoftArgmin`: the expected disparity of a cost volume, per position.
//!
//! Contract (domain version 1):
//! - input X: float32 `[N, D, ...]` (rank >= 2, not empty), D hypotheses per position;
//! - output Y: float32 `[N, 1, ...]`;
//! - attribute `step`: float, default 1, finite: the disparity between two hypotheses;
//! - at each position, over the D values there: `m = max(x)`,
//!   `Y = step * sum_d d * exp(x_d - m) / sum_d exp(x_d - m)`. In numpy:
//!   `e = np.exp(x - x.max(1, keepdims=True)); step * (e * d).sum(1, keepdims=True) / e.sum(1, keepdims=True)`
//!   with `d = np.arange(D).reshape(1, D, 1, ...)`.
//! - A position holding a NaN or +inf, or only -inf, gives NaN, as the decomposition does
//!   (`x - m` is NaN there).
//! - The exp is a polynomial within 2 float32 ulps of the true one. On x86-64 CPUs with AVX2 and
//!   FMA its multiply-adds are fused, so the last bits of Y differ from other CPUs'.
//!
//! The standard form is that decomposition: `ReduceMax`, `Sub`, `Exp`, one 1x1 `Conv` for both
//! sums, `Split`, `Div`. It streams the volume through memory four times and writes it twice; at
//! full resolution that is a 192-hypothesis volume of 368 MB at 384x1248. The kernel reads a
//! block of positions into cache once and writes one value per position. tract runs the
//! decomposition's `ReduceMax`, `Sub` and `Exp` on one core; the kernel uses every core.

use rayon::prelude::*;

use phasor_graph::{ConvOpts, DType, Graph, Tensor, Value};

use crate::{check_f32, in_pool, Attrs, DimLike, Kernel, OpError, OpForm, TensorView};

#[derive(Clone, Debug, PartialEq)]
pub struct SoftArgmin {
    pub step: f32,
}

impl Eq for SoftArgmin {}

impl std::hash::Hash for SoftArgmin {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.step.to_bits().hash(h)
    }
}

impl Default for SoftArgmin {
    fn default() -> Self {
        SoftArgmin { step: 1.0 }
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
    /// The op with hypotheses `step` apart; `step` must be finite.
    pub fn new(step: f32) -> Result<Self, OpError> {
        if !step.is_finite() {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("attribute `step` must be finite, got {step}"),
            ));
        }
        Ok(SoftArgmin { step })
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

    #[inline(always)]
    fn block_with<const FMA: bool>(&self, x: &[f32], hw: usize, start: usize, out: &mut [f32]) {
        let len = out.len();
        let d = x.len() / hw;
        let mut top = [f32::NEG_INFINITY; MAX_BLOCK];
        let mut nans = [0.0f32; MAX_BLOCK];
        let mut den = [0.0f32; MAX_BLOCK];
        let mut num = [0.0f32; MAX_BLOCK];
        let top = &mut top[..len];
        let (nans, den, num) = (&mut nans[..len], &mut den[..len], &mut num[..len]);
        let row = |k: usize| &x[k * hw + start..k * hw + start + len];
        // index loops over slices of one length: the bounds checks go, and the loops vectorise
        for k in 0..d {
            // the maximum skips NaNs, which are counted apart (branch-free)
            let v = row(k);
            for i in 0..len {
                top[i] = if v[i] > top[i] { v[i] } else { top[i] };
                nans[i] += if v[i].is_nan() { 1.0 } else { 0.0 };
            }
        }
        for k in 0..d {
            let (v, at) = (row(k), k as f32);
            for i in 0..len {
                let e = exp_nonpositive_with::<FMA>(v[i] - top[i]);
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
        SoftArgmin::new(step)
    }

    fn shapes<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        Ok(vec![self.output_shape(inputs[0])?])
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        crate::concrete_shape(Self::OP_TYPE, inputs[0], |x| self.output_shape(x))
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape).collect();
        let out_shape = self.output_shapes(&shapes)?.remove(0);
        let shape = inputs[0].shape;
        let (d, hw) = (shape[1], shape[2..].iter().product::<usize>());
        let x = inputs[0].data;
        let y = &mut *outputs[0];
        if y.len() != out_shape.iter().product::<usize>() || x.len() != shape[0] * d * hw {
            return Err(OpError::new(
                Self::OP_TYPE,
                "buffers do not match the shapes",
            ));
        }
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
}

/// Emits the soft-argmin of the volume `x` (`[N, D, ...]`) with hypotheses `step` apart: the
/// custom node, or its standard decomposition (which needs D known).
pub fn soft_argmin(
    g: &mut Graph,
    x: Value,
    step: f32,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    let ctx = g.begin(SoftArgmin::OP_TYPE);
    check_f32(g, &ctx, x)?;
    let op = SoftArgmin::new(step).map_err(|e| ctx.err(e.message))?;
    let shape = op
        .output_shape(g.shape(x))
        .map_err(|e| ctx.err(e.message))?;
    match form {
        OpForm::Custom => {
            crate::import_domain(g);
            let attrs = vec![phasor_graph::attr_float("step", step)];
            Ok(g.emit(
                &ctx,
                crate::DOMAIN,
                &[Some(x)],
                attrs,
                vec![(DType::F32, shape)],
            )?[0])
        }
        OpForm::Standard => {
            let d = crate::channels_of(g, &ctx, x)?;
            let m = g.reduce_max(x, &[1], true)?;
            let shifted = g.sub(x, m)?;
            let e = g.exp(shifted)?;
            // one 1x1 conv gives both sums: onnxruntime's Softmax over a non-last axis
            // transposes the whole volume twice
            let weights = (0..d)
                .map(|_| 1.0)
                .chain((0..d).map(|i| i as f32 * step))
                .collect();
            let rank = shape.len();
            let mut wshape = vec![2, d];
            wshape.resize(rank, 1);
            let weights = g.constant(Tensor::f32(&wshape, weights))?;
            let sums = g.conv(e, weights, None, &ConvOpts::valid())?;
            let parts = g.split(sums, 1, &[1, 1])?;
            g.div(parts[1], parts[0])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The contract's formula in float64.
    fn reference(x: &[f32], shape: &[usize], step: f64) -> Vec<f64> {
        let (n, d, hw) = (shape[0], shape[1], shape[2..].iter().product::<usize>());
        let mut y = vec![0.0; n * hw];
        for item in 0..n {
            for p in 0..hw {
                let v = |k: usize| x[item * d * hw + k * hw + p] as f64;
                let m = (0..d).map(v).fold(f64::NEG_INFINITY, f64::max);
                let den: f64 = (0..d).map(|k| (v(k) - m).exp()).sum();
                let num: f64 = (0..d).map(|k| k as f64 * (v(k) - m).exp()).sum();
                y[item * hw + p] = step * num / den;
            }
        }
        y
    }

    fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
        let mut s = phasor_graph::XorShift::new(seed);
        (0..n).map(|_| s.signed_f32()).collect()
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
        for (shape, step, gain) in [
            (vec![2usize, 32, 25, 44], 1.0f32, 8.0f32),
            (vec![1, 3, 7], 4.0, 1.0),
            (vec![3, 192, 2, 9], 2.0, 30.0),
            (vec![2, 5], -0.5, 3.0),
            (vec![1, 1, 4, 4], 1.0, 1.0),
        ] {
            let len: usize = shape.iter().product();
            let x: Vec<f32> = pseudo_random(len, 9).iter().map(|v| v * gain).collect();
            let out = SoftArgmin { step }
                .evaluate(&[TensorView {
                    shape: &shape,
                    data: &x,
                }])
                .unwrap();
            let mut want_shape = shape.clone();
            want_shape[1] = 1;
            assert_eq!(out[0].0, want_shape);
            let want = reference(&x, &shape, step as f64);
            let err = out[0]
                .1
                .iter()
                .zip(&want)
                .map(|(a, w)| (*a as f64 - w).abs())
                .fold(0.0, f64::max);
            // Y is at most step * (D - 1) = 382; float32 sums of up to 192 terms, each with the
            // exp's 2 ulps, round to a few 1e-7 relative: 1e-5 of the range
            let range = (step.abs() as f64 * (shape[1] - 1) as f64).max(1.0);
            assert!(err < 1e-5 * range, "{shape:?}: {err}");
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
        let want = reference(&x, &shape, 1.0);
        let k = SoftArgmin::default();
        for fused in [false, true] {
            let mut y = vec![0.0f32; 100];
            match fused {
                false => k.block_with::<false>(&x, 100, 0, &mut y),
                true => k.block_with::<true>(&x, 100, 0, &mut y),
            }
            let err = y
                .iter()
                .zip(&want)
                .map(|(a, w)| (*a as f64 - w).abs())
                .fold(0.0, f64::max);
            // as above: 1e-5 of the range of 191 hypotheses
            assert!(err < 1e-5 * 191.0, "fused {fused}: {err}");
        }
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
        struct Step(f32);
        impl Attrs for Step {
            fn float(&self, _: &str) -> Result<Option<f32>, String> {
                Ok(Some(self.0))
            }
            fn string(&self, _: &str) -> Result<Option<String>, String> {
                Ok(None)
            }
        }
        assert_eq!(SoftArgmin::from_attrs(&Step(4.0)).unwrap().step, 4.0);
        for bad in [f32::NAN, f32::INFINITY] {
            assert!(SoftArgmin::from_attrs(&Step(bad))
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
