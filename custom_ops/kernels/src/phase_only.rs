//! `ai.phasornet.PhaseOnly`: phase-only reconstruction over the last two axes.
//!
//! Contract (domain version 1):
//! - input X: float32, rank >= 2, not empty; output Y: float32, X's shape;
//! - attribute `epsilon`: float, default 1e-5, finite and >= 0;
//! - `Y = Re(IFFT2(F / (|F| + epsilon)))` with `F = FFT2(X)` over the last two axes, unnormalised
//!   forward transform, `1/(H*W)` inverse: numpy's `np.fft.ifft2(F / (np.abs(F) + eps)).real`.
//!
//! Conditioning: where |F| is at the level of rounding noise (an exactly-zero bin), the phase of
//! that bin is the phase of the noise, and any float32 implementation (numpy's included) differs
//! from a float64 one by up to about 1/(H*W) per such bin. Natural images do not have such bins.
//!
//! X is real, so F is Hermitian and so is F/(|F|+eps): the kernel uses a real-to-complex FFT
//! along W (W/2+1 bins), a complex FFT along H, and the complex-to-real inverse, which is half
//! the work of a complex 2-D FFT. Plans are cached per (H, W); planes run in parallel.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, TensorView};

#[derive(Clone, Debug, PartialEq)]
pub struct PhaseOnly {
    pub epsilon: f32,
}

impl Eq for PhaseOnly {}

impl std::hash::Hash for PhaseOnly {
    fn hash<H: std::hash::Hasher>(&self, h: &mut H) {
        self.epsilon.to_bits().hash(h)
    }
}

pub const DEFAULT_EPSILON: f32 = 1e-5;

impl Default for PhaseOnly {
    fn default() -> Self {
        PhaseOnly {
            epsilon: DEFAULT_EPSILON,
        }
    }
}

struct Plans {
    r2c: Arc<dyn RealToComplex<f32>>,
    c2r: Arc<dyn ComplexToReal<f32>>,
    fwd: Arc<dyn Fft<f32>>,
    inv: Arc<dyn Fft<f32>>,
}

/// One set of FFT plans per (height, width), shared by every call and thread.
type PlanCache = Mutex<HashMap<(usize, usize), Arc<Plans>>>;

fn plans(h: usize, w: usize) -> Arc<Plans> {
    static CACHE: OnceLock<PlanCache> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut map = cache.lock().unwrap_or_else(|p| p.into_inner());
    map.entry((h, w))
        .or_insert_with(|| {
            let mut real = RealFftPlanner::<f32>::new();
            let mut cplx = FftPlanner::<f32>::new();
            Arc::new(Plans {
                r2c: real.plan_fft_forward(w),
                c2r: real.plan_fft_inverse(w),
                fwd: cplx.plan_fft_forward(h),
                inv: cplx.plan_fft_inverse(h),
            })
        })
        .clone()
}

impl PhaseOnly {
    /// The shape rule, for any dimension type.
    pub fn output_shape<D: Clone>(&self, input: &[D]) -> Result<Vec<D>, OpError> {
        if input.len() < 2 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("input has rank {}; rank >= 2 is required", input.len()),
            ));
        }
        Ok(input.to_vec())
    }

    /// One plane, with `work`'s buffers. The transforms along H run on a few columns at a
    /// time, gathered into `work.tile`, so that a column's forward transform, normalisation and
    /// inverse happen while it is in cache, and no transposed copy of the plane is written.
    fn plane(&self, p: &Plans, work: &mut Work, x: &[f32], y: &mut [f32]) -> Result<(), OpError> {
        let (h, w) = (work.h, work.w);
        let wc = w / 2 + 1;
        let err = |e: realfft::FftError| OpError::new(Self::OP_TYPE, format!("fft: {e}"));
        let Work {
            row,
            spec,
            tile,
            scratch,
            ..
        } = work;
        for r in 0..h {
            row.copy_from_slice(&x[r * w..(r + 1) * w]);
            p.r2c
                .process_with_scratch(row, &mut spec[r * wc..(r + 1) * wc], scratch)
                .map_err(err)?;
        }
        let eps = self.epsilon;
        let tile_cols = tile.len() / h;
        for c0 in (0..wc).step_by(tile_cols) {
            let n = tile_cols.min(wc - c0);
            let t = &mut tile[..n * h];
            for r in 0..h {
                for (j, z) in spec[r * wc + c0..r * wc + c0 + n].iter().enumerate() {
                    t[j * h + r] = *z;
                }
            }
            p.fwd.process_with_scratch(t, scratch);
            for z in t.iter_mut() {
                // |z| as a square root where the square is a normal float, which vectorises;
                // hypot where it would overflow or lose precision
                let n2 = z.re * z.re + z.im * z.im;
                let norm = if n2.is_normal() {
                    n2.sqrt()
                } else {
                    z.re.hypot(z.im)
                };
                *z *= 1.0 / (norm + eps);
            }
            p.inv.process_with_scratch(t, scratch);
            for r in 0..h {
                for (j, z) in spec[r * wc + c0..r * wc + c0 + n].iter_mut().enumerate() {
                    *z = t[j * h + r];
                }
            }
        }
        let scale = 1.0 / (h * w) as f32;
        for r in 0..h {
            let s = &mut spec[r * wc..(r + 1) * wc];
            // Hermitian input: these bins are real up to rounding; taking the real part of the
            // inverse is what dropping their imaginary parts does.
            s[0].im = 0.0;
            if w.is_multiple_of(2) {
                s[wc - 1].im = 0.0;
            }
            let out = &mut y[r * w..(r + 1) * w];
            p.c2r.process_with_scratch(s, out, scratch).map_err(err)?;
            for v in out.iter_mut() {
                *v *= scale;
            }
        }
        Ok(())
    }
}

/// The size of a tile of columns for the transforms along H: about 64 KB of complex values,
/// so that a tile stays in a core's L2 cache through both transforms.
const TILE_BYTES: usize = 64 * 1024;

/// A worker's buffers, allocated once per rayon job (not per plane) and reused for its planes.
struct Work {
    h: usize,
    w: usize,
    row: Vec<f32>,
    spec: Vec<Complex32>,
    tile: Vec<Complex32>,
    scratch: Vec<Complex32>,
}

impl Work {
    fn new(p: &Plans, h: usize, w: usize) -> Result<Work, OpError> {
        let tile_cols = TILE_BYTES / (h * std::mem::size_of::<Complex32>());
        Work::with_tile(p, h, w, tile_cols)
    }

    fn with_tile(p: &Plans, h: usize, w: usize, tile_cols: usize) -> Result<Work, OpError> {
        let op = PhaseOnly::OP_TYPE;
        let wc = w / 2 + 1;
        let tile_cols = tile_cols.clamp(1, wc);
        let scratch_len = [
            p.r2c.get_scratch_len(),
            p.c2r.get_scratch_len(),
            p.fwd.get_inplace_scratch_len(),
            p.inv.get_inplace_scratch_len(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        Ok(Work {
            h,
            w,
            row: try_zeroed(op, "a row buffer", w)?,
            spec: try_zeroed(op, "the spectrum of a plane", h * wc)?,
            tile: try_zeroed(op, "a tile of columns", h * tile_cols)?,
            scratch: try_zeroed(op, "FFT scratch", scratch_len)?,
        })
    }
}

impl Kernel for PhaseOnly {
    const OP_TYPE: &'static str = "PhaseOnly";
    const NUM_INPUTS: usize = 1;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError> {
        let epsilon = crate::epsilon_attr(attrs, Self::OP_TYPE, DEFAULT_EPSILON)?;
        Ok(PhaseOnly { epsilon })
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs[0])?])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let shape = inputs[0].shape;
        self.output_shapes(&[shape])?;
        let (h, w) = (shape[shape.len() - 2], shape[shape.len() - 1]);
        let p = plans(h, w);
        let x = inputs[0].data;
        let y = &mut *outputs[0];
        if x.len() != y.len() {
            return Err(OpError::new(
                Self::OP_TYPE,
                "output buffer does not match the input",
            ));
        }
        in_pool(Self::OP_TYPE, || {
            x.par_chunks(h * w)
                .zip(y.par_chunks_mut(h * w))
                .try_for_each_init(
                    || Work::new(&p, h, w),
                    |work, (xp, yp)| match work {
                        Ok(work) => self.plane(&p, work, xp, yp),
                        Err(e) => Err(e.clone()),
                    },
                )
        })?
    }

    fn summed_terms(&self, inputs: &[&[usize]]) -> usize {
        // a 2-D transform over the last two axes, each way
        inputs[0].iter().rev().take(2).product()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::max_error;
    use crate::EveryFloat;

    /// Direct O(n^2) DFT in f64: the reference the FFT path must match.
    fn reference(x: &[f32], h: usize, w: usize, eps: f64) -> Vec<f64> {
        use std::f64::consts::PI;
        let mut f = vec![(0.0f64, 0.0f64); h * w];
        for u in 0..h {
            for v in 0..w {
                let (mut re, mut im) = (0.0, 0.0);
                for r in 0..h {
                    for c in 0..w {
                        let a = -2.0 * PI * ((u * r) as f64 / h as f64 + (v * c) as f64 / w as f64);
                        re += x[r * w + c] as f64 * a.cos();
                        im += x[r * w + c] as f64 * a.sin();
                    }
                }
                let m = (re * re + im * im).sqrt() + eps;
                f[u * w + v] = (re / m, im / m);
            }
        }
        let mut y = vec![0.0; h * w];
        for r in 0..h {
            for c in 0..w {
                let mut re = 0.0;
                for u in 0..h {
                    for v in 0..w {
                        let a = 2.0 * PI * ((u * r) as f64 / h as f64 + (v * c) as f64 / w as f64);
                        let (fr, fi) = f[u * w + v];
                        re += fr * a.cos() - fi * a.sin();
                    }
                }
                y[r * w + c] = re / (h * w) as f64;
            }
        }
        y
    }

    /// Values in [-0.5, 0.5) from a xorshift stream: a structured ramp can have exactly-zero
    /// bins, whose phase is noise.
    fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                state as f32 / u32::MAX as f32 - 0.5
            })
            .collect()
    }

    #[test]
    fn matches_a_direct_dft_on_odd_and_even_sizes() {
        // ranks 2 to 5: the planes are the last two axes whatever the rank
        let shapes: [&[usize]; 5] = [&[2, 5, 7], &[6, 8], &[1, 3, 1, 4, 9], &[1, 1, 6], &[7, 1]];
        for shape in shapes {
            let (h, w) = (shape[shape.len() - 2], shape[shape.len() - 1]);
            let n = shape.iter().product::<usize>() / (h * w);
            let x = pseudo_random(n * h * w, 0x9E37_79B9);
            let out = PhaseOnly::default()
                .evaluate(&[TensorView { shape, data: &x }])
                .unwrap();
            assert_eq!(out[0].0, shape.to_vec());
            for p in 0..n {
                let r = reference(&x[p * h * w..(p + 1) * h * w], h, w, 1e-5);
                let scale = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let got = &out[0].1[p * h * w..(p + 1) * h * w];
                let err = max_error(got, &r);
                // float32 FFT rounding is ~1e-7 per butterfly stage: 1e-5 of the output's scale
                assert!(
                    err <= 1e-5 * scale,
                    "{shape:?}: max error {err:e} for scale {scale}"
                );
            }
        }
    }

    #[test]
    fn column_tiles_of_any_width_give_the_same_planes() {
        // the model's planes span many tiles; these small ones do too, with a partial last tile
        let (h, w) = (6, 9);
        let x = pseudo_random(h * w, 0x2545_F491);
        let r = reference(&x, h, w, 1e-5);
        let scale = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let k = PhaseOnly::default();
        let p = plans(h, w);
        for tile_cols in [1, 2, 3, 4, 5] {
            let mut work = Work::with_tile(&p, h, w, tile_cols).unwrap();
            let mut y = vec![f32::NAN; h * w];
            k.plane(&p, &mut work, &x, &mut y).unwrap();
            let err = max_error(&y, &r);
            // the same rounding bound as the direct-DFT test above
            assert!(
                err <= 1e-5 * scale,
                "tile of {tile_cols}: max error {err:e}"
            );
        }
    }

    #[test]
    fn bins_whose_square_overflows_or_underflows_keep_their_phase() {
        // |F|^2 is inf at 1e30 and 0 at 1e-30 in float32: those bins take the hypot path
        let (h, w) = (6, 9);
        let x = pseudo_random(h * w, 0x1234_5679);
        let r = reference(&x, h, w, 0.0);
        let scale = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let k = PhaseOnly { epsilon: 0.0 };
        for factor in [1e30f32, 1e-30] {
            let xs: Vec<f32> = x.iter().map(|v| v * factor).collect();
            let shape = [h, w];
            let out = k
                .evaluate(&[TensorView {
                    shape: &shape,
                    data: &xs,
                }])
                .unwrap();
            let err = max_error(&out[0].1, &r);
            // the phase does not depend on the scale; the direct-DFT test's rounding bound
            assert!(err <= 1e-5 * scale, "x * {factor:e}: max error {err:e}");
        }
    }

    #[test]
    fn rejects_bad_inputs() {
        let k = PhaseOnly::default();
        assert_eq!(
            k.output_shapes(&[&[5]]).unwrap_err().to_string(),
            "ai.phasornet.PhaseOnly: input has rank 1; rank >= 2 is required"
        );
        // rank 2, a single plane, is the smallest accepted (a mutant refusing it survived once)
        assert_eq!(k.output_shapes(&[&[5, 7]]).unwrap(), vec![vec![5, 7]]);
        assert!(k
            .output_shapes(&[&[1, 0, 4]])
            .unwrap_err()
            .message
            .contains("empty"));
        assert!(PhaseOnly::from_attrs(&EveryFloat(-1.0))
            .unwrap_err()
            .message
            .contains("epsilon"));
        assert_eq!(
            PhaseOnly::from_attrs(&EveryFloat(0.5)).unwrap().epsilon,
            0.5
        );
        // zero is allowed: the pure phase, for inputs without empty bins
        assert_eq!(
            PhaseOnly::from_attrs(&EveryFloat(0.0)).unwrap().epsilon,
            0.0
        );
    }
}
