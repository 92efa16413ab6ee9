//! `Idwt2`: the synthesis, along H on whole rows, then along W into each output row's even and
//! odd samples.

use rayon::prelude::*;

use super::{add_scaled, plane_dims, Wavelet};
use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, TensorView};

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
