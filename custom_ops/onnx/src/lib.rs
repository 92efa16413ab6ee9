//! The `ai.phasornet` ops' ONNX face: each op emitted into a [`phasor_graph::Graph`] in one of two
//! [`OpForm`]s, as the domain's custom node (with its attributes) or lowered to standard ONNX ops.
//!
//! The contract and the kernels live in `phasor-ops`, which knows no ONNX type; this crate is
//! what the model, the tests and `phasor check` build graphs with. One file per op family, as in
//! the kernels' crate.

use std::fmt;

use phasor_graph::{DType, Dim, Graph, NodeCtx, Value};
use phasor_ops::{Attrs, DimLike, Kernel, OpError};

pub mod channel_layer_norm;
pub mod dynamic_conv;
pub mod phase_only;
pub mod soft_argmin;
pub mod upsample_volume;
pub mod wavelet;

pub use channel_layer_norm::channel_layer_norm;
pub use dynamic_conv::dynamic_conv3x3;
pub use phase_only::phase_only;
pub use soft_argmin::soft_argmin;
pub use upsample_volume::{deepen_volume, upsample_volume};
pub use wavelet::{dwt2, idwt2};

/// How a graph carries the domain's ops: as custom nodes, or lowered to standard ONNX.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OpForm {
    Custom,
    Standard,
}

impl OpForm {
    pub fn name(self) -> &'static str {
        match self {
            OpForm::Custom => "custom",
            OpForm::Standard => "standard",
        }
    }
}

/// An op of the domain as a graph carries it.
pub trait Emit: Kernel {
    /// Emits this op on `inputs` (NUM_INPUTS of them) in `form`: the custom node, or its
    /// standard decomposition. [`emit_node`] takes a model's node this way, so that `phasor check`
    /// can hold each custom node to its standard form on the activations the model gives it.
    fn emit(
        &self,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> phasor_graph::Result<Vec<Value>>;
}

/// Emits the domain's op `op_type`, its attributes read from `attrs`, on `inputs` in `form`.
/// `None`: the domain has no such op.
pub fn emit_node(
    op_type: &str,
    attrs: &dyn Attrs,
    g: &mut Graph,
    inputs: &[Value],
    form: OpForm,
) -> Option<Result<Vec<Value>, String>> {
    type Emitter = fn(&dyn Attrs, &mut Graph, &[Value], OpForm) -> Result<Vec<Value>, String>;
    fn by<K: Emit>(
        attrs: &dyn Attrs,
        g: &mut Graph,
        inputs: &[Value],
        form: OpForm,
    ) -> Result<Vec<Value>, String> {
        phasor_ops::check_arity::<K>(inputs.len()).map_err(|e| e.to_string())?;
        let k = K::from_attrs(attrs).map_err(|e| e.to_string())?;
        k.emit(g, inputs, form).map_err(|e| e.to_string())
    }
    // phasor_ops::register_all's list, whose kernels know no graph; a test holds the two equal
    let emitters: [(&str, Emitter); 7] = [
        (phasor_ops::PhaseOnly::OP_TYPE, by::<phasor_ops::PhaseOnly>),
        (phasor_ops::Dwt2::OP_TYPE, by::<phasor_ops::Dwt2>),
        (phasor_ops::Idwt2::OP_TYPE, by::<phasor_ops::Idwt2>),
        (
            phasor_ops::ChannelLayerNorm::OP_TYPE,
            by::<phasor_ops::ChannelLayerNorm>,
        ),
        (
            phasor_ops::UpsampleVolume::OP_TYPE,
            by::<phasor_ops::UpsampleVolume>,
        ),
        (
            phasor_ops::SoftArgmin::OP_TYPE,
            by::<phasor_ops::SoftArgmin>,
        ),
        (
            phasor_ops::DynamicConv3x3::OP_TYPE,
            by::<phasor_ops::DynamicConv3x3>,
        ),
    ];
    let (_, emit) = emitters.iter().find(|(t, _)| *t == op_type)?;
    Some(emit(attrs, g, inputs, form))
}

/// The domain's custom node that `ctx` began, on `inputs`, with `attrs`, its float32 outputs of
/// `shapes`; the domain's opset is declared.
pub(crate) fn custom_node(
    g: &mut Graph,
    ctx: &NodeCtx,
    inputs: &[Value],
    attrs: Vec<phasor_graph::proto::AttributeProto>,
    shapes: Vec<Vec<Dim>>,
) -> phasor_graph::Result<Vec<Value>> {
    import_domain(g);
    let inputs: Vec<Option<Value>> = inputs.iter().map(|v| Some(*v)).collect();
    let outputs = shapes.into_iter().map(|s| (DType::F32, s)).collect();
    g.emit(ctx, phasor_ops::DOMAIN, &inputs, attrs, outputs)
}

/// Declares the domain's opset in `g` (idempotent).
pub fn import_domain(g: &mut Graph) {
    g.set_opset(phasor_ops::DOMAIN, phasor_ops::DOMAIN_VERSION);
}

/// A builder dim under a kernel's shape rule: the rules are written once over [`DimLike`], which
/// the kernels' crate implements for concrete sizes only.
#[derive(Clone, PartialEq, Debug)]
pub struct Sym(pub Dim);

impl fmt::Display for Sym {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl DimLike for Sym {
    fn add_i(&self, c: i64) -> Self {
        Sym(&self.0 + c)
    }
    fn mul_i(&self, c: i64) -> Self {
        Sym(&self.0 * c)
    }
    fn div_floor_i(&self, d: i64) -> Self {
        Sym(self.0.div_floor(d))
    }
    fn as_known(&self) -> Option<i64> {
        self.0.as_const()
    }
}

/// A kernel's shape `rule` over the builder's shapes of `values`, as builder dims.
pub(crate) fn symbolic(
    g: &Graph,
    values: &[Value],
    rule: impl FnOnce(&[&[Sym]]) -> Result<Vec<Sym>, OpError>,
) -> Result<Vec<Dim>, OpError> {
    let shapes: Vec<Vec<Sym>> = values
        .iter()
        .map(|v| g.shape(*v).iter().cloned().map(Sym).collect())
        .collect();
    let refs: Vec<&[Sym]> = shapes.iter().map(Vec::as_slice).collect();
    Ok(rule(&refs)?.into_iter().map(|s| s.0).collect())
}

/// The builder's error for a non-float32 input, worded as [`phasor_ops::dtype_error`].
pub(crate) fn check_f32(g: &Graph, ctx: &NodeCtx, v: Value) -> phasor_graph::Result<()> {
    if g.dtype(v) != DType::F32 {
        return Err(ctx.err(format!(
            "input `{}` is {}; only float32 is supported",
            g.name_of(v),
            g.dtype(v)
        )));
    }
    Ok(())
}

/// The channel count (axis 1) of `v`, which a standard-op form's fixed weights need known.
pub(crate) fn channels_of(g: &Graph, ctx: &NodeCtx, v: Value) -> phasor_graph::Result<usize> {
    g.shape(v)
        .get(1)
        .and_then(|d| d.as_const())
        .map(|c| c as usize)
        .ok_or_else(|| ctx.err("the standard-op form needs a constant channel count (axis 1)"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasor_ops::Wavelet;

    /// A node with no attributes: every op takes its defaults.
    struct Bare;

    impl Attrs for Bare {
        fn float(&self, _: &str) -> Result<Option<f32>, String> {
            Ok(None)
        }
        fn int(&self, _: &str) -> Result<Option<i64>, String> {
            Ok(None)
        }
        fn string(&self, _: &str) -> Result<Option<String>, String> {
            Ok(None)
        }
    }

    #[test]
    fn every_op_of_the_domain_is_emitted_under_its_own_type() {
        let shapes: [(&str, &[&[i64]]); 7] = [
            ("PhaseOnly", &[&[1, 2, 8, 8]]),
            ("Dwt2", &[&[1, 2, 8, 8]]),
            (
                "Idwt2",
                &[&[1, 2, 6, 6], &[1, 2, 6, 6], &[1, 2, 6, 6], &[1, 2, 6, 6]],
            ),
            ("ChannelLayerNorm", &[&[1, 2, 8, 8], &[2], &[2]]),
            ("UpsampleVolume", &[&[1, 4, 8, 8]]),
            ("SoftArgmin", &[&[1, 4, 8, 8]]),
            ("DynamicConv3x3", &[&[1, 2, 8, 8], &[1, 3, 2, 3, 3]]),
        ];
        assert_eq!(
            shapes.map(|(t, _)| t).to_vec(),
            phasor_ops::op_types(),
            "the emitters and the kernels' registry list the same ops"
        );
        for (op_type, ins) in shapes {
            let mut g = Graph::new("g");
            let inputs: Vec<Value> = ins
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let dims: Vec<Dim> = s.iter().map(|&d| Dim::from(d)).collect();
                    g.input(&format!("x{i}"), DType::F32, &dims).unwrap()
                })
                .collect();
            let outs = emit_node(op_type, &Bare, &mut g, &inputs, OpForm::Custom)
                .unwrap_or_else(|| panic!("{op_type} is not emitted"))
                .unwrap();
            let model = {
                for (i, o) in outs.iter().enumerate() {
                    g.output(*o, &format!("y{i}")).unwrap();
                }
                g.to_model().unwrap()
            };
            let nodes = model.graph.unwrap().node;
            assert_eq!(nodes.len(), 1, "{op_type}");
            assert_eq!(nodes[0].op_type.as_deref(), Some(op_type));
            assert_eq!(nodes[0].domain.as_deref(), Some(phasor_ops::DOMAIN));
            let e = emit_node(op_type, &Bare, &mut g, &inputs[..0], OpForm::Custom).unwrap();
            assert!(e.unwrap_err().contains("takes"), "{op_type}");
        }
        assert!(emit_node("Conv", &Bare, &mut Graph::new("g"), &[], OpForm::Custom).is_none());
    }

    #[test]
    fn symbolic_and_concrete_shape_rules_agree() {
        let h = Sym(Dim::sym("H"));
        for name in ["haar", "db3", "db4"] {
            let w = Wavelet::new(name, "zero", "Dwt2").unwrap();
            for n in [4i64, 7, 8, 61] {
                let at_n = |d: Sym| d.0.eval(&|s| (s == "H").then_some(n));
                assert_eq!(
                    at_n(w.analysis_len(&h)),
                    Some(w.analysis_len(&n)),
                    "{name} {n}"
                );
                assert_eq!(
                    at_n(w.synthesis_len(&h)),
                    Some(w.synthesis_len(&n)),
                    "{name} {n}"
                );
            }
        }
        // db3 keeps (n + 5) / 2 coefficients and rebuilds 2n - 4 samples
        let db3 = Wavelet::db3();
        assert_eq!((db3.analysis_len(&9i64), db3.synthesis_len(&9i64)), (7, 14));
    }

    #[test]
    fn forms_and_the_domain_are_named_as_exports_write_them() {
        assert_eq!(
            (OpForm::Custom.name(), OpForm::Standard.name()),
            ("custom", "standard")
        );
        let mut g = Graph::new("g");
        assert_eq!(g.opset(phasor_ops::DOMAIN), None);
        import_domain(&mut g);
        assert_eq!(g.opset("ai.phasornet"), Some(1));
    }
}
