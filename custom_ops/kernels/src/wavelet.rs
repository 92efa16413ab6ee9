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

use rayon::prelude::*;

use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, TensorView};

/// The Daubechies scaling filters (PyWavelets' `rec_lo`), from which the other three derive.
const DB1: [f64; 2] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
];
const DB2: [f64; 4] = [
    0.48296291314453416,
    0.8365163037378079,
    0.2241438680420134,
    -0.12940952255126037,
];
const DB3: [f64; 6] = [
    0.33267055295008263,
    0.8068915093110925,
    0.45987750211849154,
    -0.13501102001025458,
    -0.08544127388202666,
    0.03522629188570953,
];
const DB4: [f64; 8] = [
    0.2303778133088965,
    0.7148465705529157,
    0.6308807679298589,
    -0.027983769416859854,
    -0.18703481171909309,
    0.030841381835560764,
    0.0328830116668852,
    -0.010597401785069032,
];

pub const WAVELETS: [&str; 5] = ["haar", "db1", "db2", "db3", "db4"];

/// Signal extension at the borders. Only PyWavelets' "zero" is implemented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    Zero,
}

impl Mode {
    pub fn name(self) -> &'static str {
        "zero"
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Wavelet {
    pub name: &'static str,
    pub mode: Mode,
}

impl Wavelet {
    pub fn new(name: &str, mode: &str, op: &'static str) -> Result<Wavelet, OpError> {
        let name = WAVELETS
            .iter()
            .find(|w| **w == name)
            .copied()
            .ok_or_else(|| {
                OpError::new(
                    op,
                    format!(
                        "unknown wavelet `{name}`; supported: {}",
                        WAVELETS.join(", ")
                    ),
                )
            })?;
        let mode = match mode {
            "zero" => Mode::Zero,
            other => {
                return Err(OpError::new(
                    op,
                    format!("unknown mode `{other}`; supported: zero"),
                ))
            }
        };
        Ok(Wavelet { name, mode })
    }

    pub fn db3() -> Wavelet {
        Wavelet {
            name: "db3",
            mode: Mode::Zero,
        }
    }

    fn from_attrs(attrs: &dyn Attrs, op: &'static str) -> Result<Wavelet, OpError> {
        let get = |k: &str, d: &str| -> Result<String, OpError> {
            let v = attrs
                .string(k)
                .map_err(|e| OpError::new(op, format!("attribute `{k}`: {e}")))?
                .unwrap_or_else(|| d.to_string());
            if v.contains('\0') {
                return Err(OpError::new(
                    op,
                    format!("attribute `{k}` contains a NUL byte ({v:?})"),
                ));
            }
            Ok(v)
        };
        Wavelet::new(&get("wavelet", "db3")?, &get("mode", "zero")?, op)
    }

    /// PyWavelets' `rec_lo`.
    pub fn rec_lo(&self) -> &'static [f64] {
        match self.name {
            "haar" | "db1" => &DB1,
            "db2" => &DB2,
            "db3" => &DB3,
            _ => &DB4,
        }
    }

    /// The filters' length, 2 to 8 (a wavelet is never empty, hence no `is_empty`).
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        self.rec_lo().len()
    }

    /// (dec_lo, dec_hi, rec_lo, rec_hi) as float32, PyWavelets' definitions.
    pub fn filters(&self) -> [Vec<f32>; 4] {
        let db = self.rec_lo();
        let l = db.len();
        let sign = |i: usize| if i.is_multiple_of(2) { 1.0 } else { -1.0 };
        let dec_lo = (0..l).map(|i| db[l - 1 - i] as f32).collect();
        let dec_hi = (0..l).map(|i| (sign(l - 1 - i) * db[i]) as f32).collect();
        let rec_lo = db.iter().map(|&v| v as f32).collect();
        let rec_hi = (0..l).map(|i| (sign(i) * db[l - 1 - i]) as f32).collect();
        [dec_lo, dec_hi, rec_lo, rec_hi]
    }

    /// Coefficients per axis from a signal of length `n`.
    pub fn analysis_len<D: DimLike>(&self, n: &D) -> D {
        n.add_i(self.len() as i64 - 1).div_floor_i(2)
    }

    /// Signal length reconstructed from `n` coefficients per axis.
    pub fn synthesis_len<D: DimLike>(&self, n: &D) -> D {
        n.mul_i(2).add_i(2 - self.len() as i64)
    }
}

/// The polyphase parts of a row for the analysis along W: `even[pad + i] = x[2i]`,
/// `odd[pad + i] = x[2i+1]`, zero elsewhere, with `pad = L/2 - 1` zeros in front. Tap pair
/// `(2m, 2m+1)` of `y[k] = sum_j f[j] x[2k+1-j]` then reads `odd[k-m]` and `even[k-m]`: contiguous
/// runs, one multiply-add per tap and output, in the order of j.
struct Polyphase {
    even: Vec<f32>,
    odd: Vec<f32>,
    pad: usize,
}

impl Polyphase {
    fn new(op: &'static str, taps: usize, n: usize) -> Result<Polyphase, OpError> {
        let pad = taps / 2 - 1;
        Ok(Polyphase {
            even: try_zeroed(op, "a row's even samples", pad + n)?,
            odd: try_zeroed(op, "a row's odd samples", pad + n)?,
            pad,
        })
    }

    fn load(&mut self, x: &[f32]) {
        let pad = self.pad;
        self.even[pad..].fill(0.0);
        self.odd[pad..].fill(0.0);
        for (i, pair) in x.chunks(2).enumerate() {
            self.even[pad + i] = pair[0];
            if let [_, b] = pair {
                self.odd[pad + i] = *b;
            }
        }
    }

    /// Adds the analysis of the loaded row with `lo` and with `hi` into `out_lo` and `out_hi`
    /// (n values each).
    fn analyse(&self, lo: &[f32], hi: &[f32], out_lo: &mut [f32], out_hi: &mut [f32]) {
        let n = out_lo.len();
        let out_hi = &mut out_hi[..n];
        for m in 0..lo.len() / 2 {
            let start = self.pad - m;
            let (o, e) = (&self.odd[start..start + n], &self.even[start..start + n]);
            let (lo_o, lo_e, hi_o, hi_e) = (lo[2 * m], lo[2 * m + 1], hi[2 * m], hi[2 * m + 1]);
            for k in 0..n {
                out_lo[k] = out_lo[k] + lo_o * o[k] + lo_e * e[k];
                out_hi[k] = out_hi[k] + hi_o * o[k] + hi_e * e[k];
            }
        }
    }
}

/// The synthesis along W of `c` (n values) with `f`, into `even` and `odd` (n - L/2 + 1 values
/// each): `x[2p+r] = sum_q c[p+q] f[r+L-2-2q]` for q in 0..L/2, in the order of k = p + q. Every
/// coefficient it reads exists: the output is only the 2n-L+2 samples the signal had.
fn synthesise_phases(f: &[f32], c: &[f32], even: &mut [f32], odd: &mut [f32]) {
    let (l, p) = (f.len(), even.len());
    let odd = &mut odd[..p];
    even.fill(0.0);
    odd.fill(0.0);
    for q in 0..l / 2 {
        let (fe, fo) = (f[l - 2 - 2 * q], f[l - 1 - 2 * q]);
        let src = &c[q..q + p];
        for i in 0..p {
            even[i] += src[i] * fe;
            odd[i] += src[i] * fo;
        }
    }
}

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

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Dwt2 {
    pub wavelet: Wavelet,
}

impl Dwt2 {
    pub fn output_shape<D: DimLike>(&self, x: &[D]) -> Result<Vec<D>, OpError> {
        if x.len() != 4 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("input has rank {}; [N, C, H, W] is required", x.len()),
            ));
        }
        Ok(vec![
            x[0].clone(),
            x[1].clone(),
            self.wavelet.analysis_len(&x[2]),
            self.wavelet.analysis_len(&x[3]),
        ])
    }
}

impl Kernel for Dwt2 {
    const OP_TYPE: &'static str = "Dwt2";
    const NUM_INPUTS: usize = 1;
    const NUM_OUTPUTS: usize = 4;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError> {
        Ok(Dwt2 {
            wavelet: Wavelet::from_attrs(attrs, Self::OP_TYPE)?,
        })
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs[0])?; 4])
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        plane_dims(Self::OP_TYPE, inputs[0], "input")?;
        let x: Vec<i64> = inputs[0].iter().map(|&d| d as i64).collect();
        let s: Vec<usize> = self
            .output_shape(&x)?
            .into_iter()
            .map(|d| d as usize)
            .collect();
        Ok(vec![s; 4])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let out_shape = self.output_shapes(&[inputs[0].shape])?.remove(0);
        let (planes, h, w) = plane_dims(Self::OP_TYPE, inputs[0].shape, "input")?;
        let (ho, wo) = (out_shape[2], out_shape[3]);
        let [dec_lo, dec_hi, _, _] = self.wavelet.filters();
        let x = inputs[0].data;
        let [ll, lh, hl, hh] = outputs else {
            return Err(OpError::new(
                Self::OP_TYPE,
                "four output buffers are required",
            ));
        };
        let n = ho * wo;
        let op = Self::OP_TYPE;
        // planes in parallel; in each, rows filtered along W into a ring of the last L rows,
        // and each output row from the ring rows its taps reach along H: no temporary plane
        in_pool(op, || {
            ll.par_chunks_mut(n)
                .zip(lh.par_chunks_mut(n))
                .zip(hl.par_chunks_mut(n).zip(hh.par_chunks_mut(n)))
                .zip(x.par_chunks(h * w))
                .take(planes)
                .try_for_each(|(((ll, lh), (hl, hh)), xp)| {
                    dwt2_plane(&dec_lo, &dec_hi, xp, w, [ll, lh, hl, hh], wo)
                })
        })?
    }

    fn summed_terms(&self, _inputs: &[&[usize]]) -> usize {
        self.wavelet.rec_lo().len().pow(2)
    }
}

/// One plane of Dwt2, its input `x` of rows of `w` values. Output row k of a subband is
/// `sum_j f[j] * row[2k+1-j]` over the W-filtered rows that exist, in the order of j.
fn dwt2_plane(
    dec_lo: &[f32],
    dec_hi: &[f32],
    x: &[f32],
    w: usize,
    [ll, lh, hl, hh]: [&mut [f32]; 4],
    wo: usize,
) -> Result<(), OpError> {
    let op = Dwt2::OP_TYPE;
    let (l, h, ho) = (dec_lo.len(), x.len() / w, ll.len() / wo);
    let mut ring_lo: Vec<f32> = try_zeroed(op, "the W-filtered rows", l * wo)?;
    let mut ring_hi: Vec<f32> = try_zeroed(op, "the W-filtered rows", l * wo)?;
    let mut phases = Polyphase::new(op, l, wo)?;
    let mut filtered = 0;
    for k in 0..ho {
        // the rows this output row reads: 2k+2-L ..= 2k+1, those inside the plane
        while filtered <= (2 * k + 1).min(h - 1) {
            phases.load(&x[filtered * w..(filtered + 1) * w]);
            let slot = (filtered % l) * wo;
            let (lo, hi) = (&mut ring_lo[slot..slot + wo], &mut ring_hi[slot..slot + wo]);
            lo.fill(0.0);
            hi.fill(0.0);
            phases.analyse(dec_lo, dec_hi, lo, hi);
            filtered += 1;
        }
        let row = k * wo..(k + 1) * wo;
        let mut outs = [
            &mut ll[row.clone()],
            &mut lh[row.clone()],
            &mut hl[row.clone()],
            &mut hh[row],
        ];
        for out in outs.iter_mut() {
            out.fill(0.0);
        }
        let [ll, lh, hl, hh] = outs;
        for j in (2 * k + 2).saturating_sub(h)..=(2 * k + 1).min(l - 1) {
            let slot = ((2 * k + 1 - j) % l) * wo;
            let (lo, hi) = (&ring_lo[slot..slot + wo], &ring_hi[slot..slot + wo]);
            // LH: low along W, high along H
            add_scaled(ll, dec_lo[j], lo);
            add_scaled(lh, dec_hi[j], lo);
            add_scaled(hl, dec_lo[j], hi);
            add_scaled(hh, dec_hi[j], hi);
        }
    }
    Ok(())
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Idwt2 {
    pub wavelet: Wavelet,
}

impl Idwt2 {
    pub fn output_shape<D: DimLike>(&self, bands: &[&[D]]) -> Result<Vec<D>, OpError> {
        if bands.len() != 4 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("takes 4 subbands, got {}", bands.len()),
            ));
        }
        let s = bands[0];
        if s.len() != 4 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("subband LL has rank {}; [N, C, h, w] is required", s.len()),
            ));
        }
        for (name, b) in ["LH", "HL", "HH"].iter().zip(&bands[1..]) {
            if b.len() != s.len() || b.iter().zip(s).any(|(x, y)| x.known_different(y)) {
                return Err(OpError::new(
                    Self::OP_TYPE,
                    format!(
                        "subband {name} has shape {}, LL has {}; all four must match",
                        crate::format_dims(b),
                        crate::format_dims(s)
                    ),
                ));
            }
        }
        Ok(vec![
            s[0].clone(),
            s[1].clone(),
            self.wavelet.synthesis_len(&s[2]),
            self.wavelet.synthesis_len(&s[3]),
        ])
    }
}

impl Kernel for Idwt2 {
    const OP_TYPE: &'static str = "Idwt2";
    const NUM_INPUTS: usize = 4;
    const NUM_OUTPUTS: usize = 1;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError> {
        Ok(Idwt2 {
            wavelet: Wavelet::from_attrs(attrs, Self::OP_TYPE)?,
        })
    }

    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        Ok(vec![self.output_shape(inputs)?])
    }

    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError> {
        crate::check_arity::<Self>(inputs.len())?;
        for (name, s) in ["LL", "LH", "HL", "HH"].iter().zip(inputs) {
            plane_dims(Self::OP_TYPE, s, &format!("subband {name}"))?;
        }
        let bands: Vec<Vec<i64>> = inputs
            .iter()
            .map(|s| s.iter().map(|&d| d as i64).collect())
            .collect();
        let refs: Vec<&[i64]> = bands.iter().map(|b| b.as_slice()).collect();
        let out = self.output_shape(&refs)?;
        if out[2] < 1 || out[3] < 1 {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!(
                    "subbands of {}x{} are too small for {} (length {})",
                    inputs[0][2],
                    inputs[0][3],
                    self.wavelet.name,
                    self.wavelet.len()
                ),
            ));
        }
        Ok(vec![out.into_iter().map(|d| d as usize).collect()])
    }

    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError> {
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape).collect();
        let out_shape = self.output_shapes(&shapes)?.remove(0);
        let (planes, h, w) = plane_dims(Self::OP_TYPE, inputs[0].shape, "subband LL")?;
        let (ho, wo) = (out_shape[2], out_shape[3]);
        let [_, _, rec_lo, rec_hi] = self.wavelet.filters();
        let y = &mut *outputs[0];
        let op = Self::OP_TYPE;
        in_pool(op, || {
            y.par_chunks_mut(ho * wo)
                .take(planes)
                .enumerate()
                .try_for_each(|(p, yp)| {
                    let band = |i: usize| &inputs[i].data[p * h * w..(p + 1) * h * w];
                    let bands = [band(0), band(1), band(2), band(3)];
                    idwt2_plane(&rec_lo, &rec_hi, bands, w, yp, wo)
                })
        })?
    }

    fn summed_terms(&self, _inputs: &[&[usize]]) -> usize {
        // four subbands, each a separable transposed conv
        4 * self.wavelet.rec_lo().len().pow(2)
    }
}

/// One plane of Idwt2 from its four subbands (rows of `w` values), row by row: along H the W-low
/// row from (LL, LH) and the W-high row from (HL, HH), then along W both into the output row.
/// Output row `i = 2p + r` reads subband rows `p .. p + L/2`, all of which exist.
fn idwt2_plane(
    rec_lo: &[f32],
    rec_hi: &[f32],
    [ll, lh, hl, hh]: [&[f32]; 4],
    w: usize,
    y: &mut [f32],
    wo: usize,
) -> Result<(), OpError> {
    let op = Idwt2::OP_TYPE;
    let l = rec_lo.len();
    let half = wo / 2;
    let mut lo: Vec<f32> = try_zeroed(op, "a W-low row", w)?;
    let mut hi: Vec<f32> = try_zeroed(op, "a W-high row", w)?;
    let mut even: Vec<f32> = try_zeroed(op, "a row's even samples", half)?;
    let mut odd: Vec<f32> = try_zeroed(op, "a row's odd samples", half)?;
    for (i, out) in y.chunks_mut(wo).enumerate() {
        let (p, r) = (i / 2, i % 2);
        for (acc, (low, high)) in [(&mut lo, (ll, lh)), (&mut hi, (hl, hh))] {
            acc.fill(0.0);
            for (band, f) in [(low, rec_lo), (high, rec_hi)] {
                for q in 0..l / 2 {
                    let row = &band[(p + q) * w..(p + q + 1) * w];
                    add_scaled(acc, f[r + l - 2 - 2 * q], row);
                }
            }
        }
        out.fill(0.0);
        for (row, f) in [(&lo, rec_lo), (&hi, rec_hi)] {
            synthesise_phases(f, row, &mut even, &mut odd);
            for (pair, (e, o)) in out.chunks_exact_mut(2).zip(even.iter().zip(&odd)) {
                pair[0] += e;
                pair[1] += o;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
