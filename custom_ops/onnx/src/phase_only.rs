//! `ai.phasornet.PhaseOnly` in a graph: the custom node, or products with DFT matrices.

use phasor_graph::{DType, Dim, Graph, Value};
use phasor_ops::{Kernel, PhaseOnly};

use crate::{check_f32, Emit, OpForm};

impl Emit for PhaseOnly {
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
            let ctx = g.begin(PhaseOnly::OP_TYPE);
            let shape = PhaseOnly { epsilon }
                .output_shape(g.shape(x))
                .map_err(|e| ctx.err(e.message))?;
            let attrs = vec![phasor_graph::attr_float("epsilon", epsilon)];
            Ok(crate::custom_node(g, &ctx, &[x], attrs, vec![shape])?[0])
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
