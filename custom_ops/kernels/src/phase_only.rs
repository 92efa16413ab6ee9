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

use phasor_graph::{DType, Dim, Graph, Value};

use crate::{check_f32, in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, OpForm, TensorView};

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

    fn shapes<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        Ok(vec![self.output_shape(inputs[0])?])
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        let s = self.output_shape(inputs[0])?;
        if s.contains(&0) {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("input of shape {s:?} is empty"),
            ));
        }
        Ok(vec![s])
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

    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(vec![phase_only(g, inputs[0], self.epsilon, form)?])
    }
}

/// Emits `PhaseOnly(x)` into `g`, as the custom node or as products with DFT matrices.
pub fn phase_only(
    g: &mut Graph,
    x: Value,
    epsilon: f32,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    // before the forms part: the standard form would fail deep inside its products
    if g.dtype(x) != DType::F32 {
        let ctx = g.begin(PhaseOnly::OP_TYPE);
        check_f32(g, &ctx, x)?;
    }
    match form {
        OpForm::Custom => {
            crate::import_domain(g);
            let ctx = g.begin(PhaseOnly::OP_TYPE);
            let shape = PhaseOnly { epsilon }
                .output_shape(g.shape(x))
                .map_err(|e| ctx.err(e.message))?;
            let attrs = vec![phasor_graph::attr_float("epsilon", epsilon)];
            Ok(g.emit(
                &ctx,
                crate::DOMAIN,
                &[Some(x)],
                attrs,
                vec![(DType::F32, shape)],
            )?[0])
        }
        OpForm::Standard => phase_only_standard(g, x, epsilon),
    }
}

/// `PhaseOnly` as products with DFT matrices: `F = E_H X E_W` and `Y = Re(E_H* G E_W*) / (H W)`,
/// `G = F/(|F|+eps)`, `E_n = C_n - i S_n` with `C_n[k, m] = cos(2 pi km/n)`. Along W only the
/// `W/2+1` bins of the real input's half spectrum are kept, and the inverse is the matching
/// complex-to-real sum (bins 1..W/2 counted twice), as in the kernel. The matrices are computed
/// in the graph from the input's shape (`Range`, `Mod`, `Cos`, `Sin`), so H and W stay symbolic;
/// `km mod n` is taken in int64 so the angles are exact before the f32 `Cos`. This replaced a
/// lowering through four opset-20 `DFT`s: onnxruntime's CPU `DFT` is radix-2 only, and OpenVINO
/// 2026.5 ignores `DFT`'s axis input, which cost a transposition per transform (docs/deploy.md).
fn phase_only_standard(g: &mut Graph, x: Value, epsilon: f32) -> phasor_graph::Result<Value> {
    let rank = g.rank(x);
    if rank < 2 {
        let ctx = g.begin(PhaseOnly::OP_TYPE);
        return Err(ctx.err(format!("input has rank {rank}; rank >= 2 is required")));
    }
    g.scoped("phase_only", |g| {
        let s = g.shape(x).to_vec();
        let planes = s[..rank - 2]
            .iter()
            .fold(Dim::from(1i64), |acc, d| &acc * d);
        let (h, w) = (s[rank - 2].clone(), s[rank - 1].clone());
        let bins = &w.div_floor(2) + &Dim::from(1i64);
        let x3 = g.reshape(x, &[planes, h.clone(), w.clone()])?;

        let (c_w, s_w) = dft_matrices(g, &w, &bins, &w)?; // [W, bins]
        let (c_h, s_h) = dft_matrices(g, &h, &h, &h)?; // [H, H]
        let fwd_w = g.concat(&[c_w, s_w], 1)?;
        let left_h = g.concat(&[c_h, s_h], 0)?; // [C_H; S_H], [2H, H]

        // P = X E_W, held as [Re P | -Im P]; then [C_H; S_H] P gives the four real products
        let p = g.matmul(x3, fwd_w)?;
        let m = g.matmul(left_h, p)?;
        let [ch_re, ch_im_neg, sh_re, sh_im_neg] = quarters(g, m, &h, &bins)?;
        let f_re = g.sub(ch_re, sh_im_neg)?;
        let f_im_neg = g.add(ch_im_neg, sh_re)?;

        let mag = {
            let a = g.mul(f_re, f_re)?;
            let b = g.mul(f_im_neg, f_im_neg)?;
            let sum = g.add(a, b)?;
            g.sqrt(sum)?
        };
        let den = g.add_scalar(mag, epsilon)?;
        let g_re = g.div(f_re, den)?;
        let g_im_neg = g.div(f_im_neg, den)?;

        // Q = E_H* G, then Y = Re(Q E_W*) over the half spectrum
        let gq = g.concat(&[g_re, g_im_neg], 2)?;
        let n = g.matmul(left_h, gq)?;
        let [chg_re, chg_im_neg, shg_re, shg_im_neg] = quarters(g, n, &h, &bins)?;
        let q_re = g.add(chg_re, shg_im_neg)?;
        let q_im = g.sub(shg_re, chg_im_neg)?;

        // the inverse's [bins, W] matrices are the forward ones transposed (the angles are symmetric)
        let c_wi = g.transpose(c_w, &[1, 0])?;
        let s_wi = g.transpose(s_w, &[1, 0])?;
        let weight = half_spectrum_weights(g, &bins, &w, &(&h * &w))?; // [bins, 1]
        let c_wi = g.mul(c_wi, weight)?;
        let s_wi = g.mul(s_wi, weight)?;
        let s_wi = g.neg(s_wi)?;
        let inv_w = g.concat(&[c_wi, s_wi], 0)?; // [2 bins, W]
        let q = g.concat(&[q_re, q_im], 2)?;
        let y = g.matmul(q, inv_w)?;
        g.reshape_as(y, x)
    })
}

/// `cos` and `sin` of `2 pi (k m mod n) / n` for `k` in `0..rows`, `m` in `0..cols`: `[rows, cols]`.
fn dft_matrices(
    g: &mut Graph,
    rows: &Dim,
    cols: &Dim,
    n: &Dim,
) -> phasor_graph::Result<(Value, Value)> {
    let k = g.range(rows)?;
    let k = g.unsqueeze(k, &[1])?;
    let m = g.range(cols)?;
    let m = g.unsqueeze(m, &[0])?;
    let km = g.mul(k, m)?;
    let n_i = g.dim_value(n)?;
    let turns = g.modulo(km, n_i)?;
    let turns = g.cast(turns, DType::F32)?;
    let n_f = g.cast(n_i, DType::F32)?;
    let two_pi = g.scalar_f32(std::f32::consts::TAU)?;
    let step = g.div(two_pi, n_f)?;
    let angle = g.mul(turns, step)?;
    Ok((g.cos(angle)?, g.sin(angle)?))
}

/// The complex-to-real inverse's weight of each of the `bins` half-spectrum bins, over `scale`:
/// 1 for bin 0 and for bin W/2 (W even), 2 for the others, whose mirror bins are not held.
fn half_spectrum_weights(
    g: &mut Graph,
    bins: &Dim,
    w: &Dim,
    scale: &Dim,
) -> phasor_graph::Result<Value> {
    let k = g.range(bins)?;
    let zero = g.const_i64(&[0])?;
    let two = g.const_i64(&[2])?;
    let w_i = g.dim_value(w)?;
    let is_dc = g.equal(k, zero)?;
    let k2 = g.mul(k, two)?;
    let is_nyquist = g.equal(k2, w_i)?;
    let is_dc = g.cast(is_dc, DType::F32)?;
    let is_nyquist = g.cast(is_nyquist, DType::F32)?;
    let two_f = g.scalar_f32(2.0)?;
    let weight = g.sub(two_f, is_dc)?;
    let weight = g.sub(weight, is_nyquist)?;
    let scale = g.dim_value(scale)?;
    let scale = g.cast(scale, DType::F32)?;
    let weight = g.div(weight, scale)?;
    g.unsqueeze(weight, &[1])
}

/// The four `[rows, cols]` blocks of a `[B, 2 rows, 2 cols]` tensor: top-left, top-right,
/// bottom-left, bottom-right.
fn quarters(g: &mut Graph, t: Value, rows: &Dim, cols: &Dim) -> phasor_graph::Result<[Value; 4]> {
    let (r2, c2) = (rows * &Dim::from(2i64), cols * &Dim::from(2i64));
    let zero = Dim::from(0i64);
    let mut out = Vec::with_capacity(4);
    for (r0, r1) in [(&zero, rows), (rows, &r2)] {
        for (c0, c1) in [(&zero, cols), (cols, &c2)] {
            out.push(g.slice(
                t,
                &[(1, r0.clone(), r1.clone()), (2, c0.clone(), c1.clone())],
            )?);
        }
    }
    Ok([out[0], out[1], out[2], out[3]])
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

    #[test]
    fn the_builder_takes_float32_and_names_any_other_input() {
        for form in [OpForm::Custom, OpForm::Standard] {
            let mut g = Graph::new("g");
            let x = g
                .input("x", DType::F32, &[1.into(), 4.into(), 6.into()])
                .unwrap();
            let y = phase_only(&mut g, x, 1e-5, form).unwrap();
            assert_eq!(g.shape(y), g.shape(x), "{form:?}");
            let i = g.input("ids", DType::I64, &[4.into(), 6.into()]).unwrap();
            let e = phase_only(&mut g, i, 1e-5, form).unwrap_err().to_string();
            assert!(
                e.contains("input `ids` is int64; only float32 is supported"),
                "{form:?}: {e}"
            );
        }
    }
}
