//! `ai.phasornet.Dwt2` and `ai.phasornet.Idwt2` in a graph: the custom nodes, or depthwise
//! stride-2 Convs and ConvTransposes with the wavelet's fixed filters.

use phasor_graph::{ConvOpts, Dim, Graph, Tensor, Value};
use phasor_ops::{Dwt2, Idwt2, Kernel, Wavelet};

use crate::{check_f32, symbolic, Emit, OpForm};

impl Emit for Dwt2 {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        Ok(dwt2(g, inputs[0], &self.wavelet, form)?.to_vec())
    }
}

impl Emit for Idwt2 {
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>> {
        let bands = [inputs[0], inputs[1], inputs[2], inputs[3]];
        Ok(vec![idwt2(g, bands, &self.wavelet, form)?])
    }
}

fn wavelet_attrs(w: &Wavelet) -> Vec<phasor_graph::proto::AttributeProto> {
    vec![
        phasor_graph::attr_string("wavelet", w.name),
        phasor_graph::attr_string("mode", w.mode.name()),
    ]
}

/// The depthwise 2-D filter of subband `band` (LL, LH, HL, HH), `[C, 1, L, L]`, with `rows` the
/// filter along H and `cols` along W: `k[a][b] = rows[a] * cols[b]`.
fn subband_weight(rows: &[f32], cols: &[f32], channels: usize) -> Tensor {
    let l = rows.len();
    let mut k = Vec::with_capacity(channels * l * l);
    for _ in 0..channels {
        for &r in rows {
            k.extend(cols.iter().map(|&c| r * c));
        }
    }
    Tensor::f32(&[channels, 1, l, l], k)
}

/// Emits `Dwt2(x)`: the custom node, or four depthwise stride-2 Convs (zero mode only).
pub fn dwt2(
    g: &mut Graph,
    x: Value,
    wavelet: &Wavelet,
    form: OpForm,
) -> phasor_graph::Result<[Value; 4]> {
    let op = Dwt2 {
        wavelet: wavelet.clone(),
    };
    match form {
        OpForm::Custom => {
            let ctx = g.begin(Dwt2::OP_TYPE);
            check_f32(g, &ctx, x)?;
            let s = symbolic(g, &[x], |s| op.output_shape(s[0])).map_err(|e| ctx.err(e.message))?;
            let outs = crate::custom_node(g, &ctx, &[x], wavelet_attrs(wavelet), vec![s; 4])?;
            Ok([outs[0], outs[1], outs[2], outs[3]])
        }
        OpForm::Standard => g.scoped("dwt2", |g| {
            let ctx = g.begin(Dwt2::OP_TYPE);
            check_f32(g, &ctx, x)?;
            symbolic(g, &[x], |s| op.output_shape(s[0])).map_err(|e| ctx.err(e.message))?;
            let c = crate::channels_of(g, &ctx, x)?;
            // correlation with flipped filters; pads L-2 before and L-1 after give floor((n+L-1)/2)
            let [dec_lo, dec_hi, _, _] = wavelet.filters();
            let flip = |f: &[f32]| f.iter().rev().copied().collect::<Vec<f32>>();
            let (lo, hi) = (flip(&dec_lo), flip(&dec_hi));
            let l = wavelet.len() as i64;
            let opts = ConvOpts::valid()
                .stride(2)
                .pads(&[l - 2, l - 2, l - 1, l - 1])
                .groups(c as i64);
            let mut outs = Vec::new();
            for (rows, cols) in [(&lo, &lo), (&hi, &lo), (&lo, &hi), (&hi, &hi)] {
                let wv = g.constant(subband_weight(rows, cols, c))?;
                outs.push(g.conv(x, wv, None, &opts)?);
            }
            Ok([outs[0], outs[1], outs[2], outs[3]])
        }),
    }
}

/// Emits `Idwt2(ll, lh, hl, hh)`: the custom node, or four depthwise stride-2 ConvTransposes whose
/// pads crop to `2n-L+2` (zero mode only), summed.
pub fn idwt2(
    g: &mut Graph,
    bands: [Value; 4],
    wavelet: &Wavelet,
    form: OpForm,
) -> phasor_graph::Result<Value> {
    let op = Idwt2 {
        wavelet: wavelet.clone(),
    };
    let shape_check = |g: &Graph, ctx: &phasor_graph::NodeCtx| -> phasor_graph::Result<Vec<Dim>> {
        for b in bands {
            check_f32(g, ctx, b)?;
        }
        symbolic(g, &bands, |s| op.output_shape(s)).map_err(|e| ctx.err(e.message))
    };
    match form {
        OpForm::Custom => {
            let ctx = g.begin(Idwt2::OP_TYPE);
            let s = shape_check(g, &ctx)?;
            Ok(crate::custom_node(g, &ctx, &bands, wavelet_attrs(wavelet), vec![s])?[0])
        }
        OpForm::Standard => g.scoped("idwt2", |g| {
            let ctx = g.begin(Idwt2::OP_TYPE);
            shape_check(g, &ctx)?;
            let c = crate::channels_of(g, &ctx, bands[0])?;
            let [_, _, rec_lo, rec_hi] = wavelet.filters();
            let l = wavelet.len() as i64;
            let opts = ConvOpts::valid()
                .stride(2)
                .pads(&[l - 2, l - 2, l - 2, l - 2])
                .groups(c as i64);
            let mut acc: Option<Value> = None;
            for (b, rows, cols) in [
                (bands[0], &rec_lo, &rec_lo),
                (bands[1], &rec_hi, &rec_lo),
                (bands[2], &rec_lo, &rec_hi),
                (bands[3], &rec_hi, &rec_hi),
            ] {
                let wv = g.constant(subband_weight(rows, cols, c))?;
                let y = g.conv_transpose(b, wv, None, &opts)?;
                acc = Some(match acc {
                    None => y,
                    Some(a) => g.add(a, y)?,
                });
            }
            Ok(acc.expect("four subbands"))
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasor_graph::DType;
    use phasor_ops::wavelet::WAVELETS;

    #[test]
    fn the_builder_gives_both_forms_the_kernel_s_shapes_and_the_custom_node_its_attributes() {
        for name in WAVELETS {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            for form in [OpForm::Custom, OpForm::Standard] {
                let mut g = Graph::new("g");
                let dims: Vec<Dim> = [2, 3, 21, 14].map(Dim::from).to_vec();
                let x = g.input("x", DType::F32, &dims).unwrap();
                let bands = dwt2(&mut g, x, &w, form).unwrap();
                let sub = [2, 3, w.analysis_len(&21), w.analysis_len(&14)].map(Dim::from);
                for b in bands {
                    assert_eq!(g.shape(b), sub, "{name} {form:?}");
                }
                let y = idwt2(&mut g, bands, &w, form).unwrap();
                let full = [2, 3, w.synthesis_len(&sub[2].as_const().unwrap()), 14];
                assert_eq!(g.shape(y), full.map(Dim::from), "{name} {form:?}");

                let ids = g.input("ids", DType::I64, &dims).unwrap();
                let e = dwt2(&mut g, ids, &w, form).unwrap_err().to_string();
                assert!(
                    e.contains("input `ids` is int64; only float32"),
                    "{name} {form:?}: {e}"
                );
                let e = idwt2(&mut g, [bands[0], bands[1], bands[2], ids], &w, form).unwrap_err();
                assert!(
                    e.to_string().contains("input `ids` is int64"),
                    "{name} {form:?}: {e}"
                );

                g.output(y, "y").unwrap();
                let model = g.to_model().unwrap();
                let nodes = model.graph.unwrap().node;
                let custom: Vec<_> = nodes
                    .iter()
                    .filter(|n| n.domain.as_deref() == Some(phasor_ops::DOMAIN))
                    .collect();
                match form {
                    OpForm::Standard => assert!(custom.is_empty(), "{name}: {custom:?}"),
                    OpForm::Custom => {
                        assert_eq!(custom.len(), 2, "{name}");
                        for n in custom {
                            let attr = |k: &str| {
                                let a = n.attribute.iter().find(|a| a.name.as_deref() == Some(k));
                                a.and_then(|a| a.s.clone())
                                    .map(|s| String::from_utf8(s).unwrap())
                            };
                            assert_eq!(attr("wavelet").as_deref(), Some(name), "{n:?}");
                            assert_eq!(attr("mode").as_deref(), Some("zero"), "{n:?}");
                        }
                    }
                }
            }
        }
    }
}
