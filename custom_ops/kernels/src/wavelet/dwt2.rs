//! `Dwt2`: the analysis, two filters along W through the rows' even and odd samples, then
//! along H on whole rows.

use rayon::prelude::*;

use super::{add_scaled, plane_dims, Wavelet};
use crate::{in_pool, try_zeroed, Attrs, DimLike, Kernel, OpError, TensorView};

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
