//! The `ai.phasornet` ops for tract: parse the node, check dtypes, and hand the kernel its buffers.
//!
//! tract's op register is keyed by op_type alone, so each builder checks that the node's domain
//! is `ai.phasornet`; the op names are ones no standard op has.

pub mod pointwise_conv;
pub use pointwise_conv::run_pointwise_convs_natively;

use tract_onnx::model::{OnnxOpRegister, ParsingContext};
use tract_onnx::pb::NodeProto;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::internal::*;

use phasor_ops::{
    guarded, register_all, Attrs, DimLike, Kernel, Registrar, TensorView, DOMAIN, DOMAIN_VERSION,
};
use tract_onnx::pb::attribute_proto::AttributeType;

/// Adds the domain's ops (`phasor_ops::register_all`) to a tract ONNX parser.
pub fn register(onnx: &mut tract_onnx::Onnx) {
    register_ops(&mut onnx.op_register);
}

pub fn register_ops(reg: &mut OnnxOpRegister) {
    struct Builders<'a>(&'a mut OnnxOpRegister);
    impl Registrar for Builders<'_> {
        type Error = std::convert::Infallible;
        fn add<K: Kernel>(&mut self) -> Result<(), Self::Error> {
            self.0.insert(K::OP_TYPE, build::<K>);
            Ok(())
        }
    }
    let Ok(()) = register_all(&mut Builders(reg));
}

struct NodeAttrs<'a>(&'a NodeProto);

impl NodeAttrs<'_> {
    /// The attribute of that name if it has type `want`; `Ok(None)` if the node has none.
    fn typed(
        &self,
        name: &str,
        want: AttributeType,
    ) -> Result<Option<&tract_onnx::pb::AttributeProto>, String> {
        match self.0.attribute.iter().find(|a| a.name == name) {
            None => Ok(None),
            Some(a) if a.r#type == want as i32 => Ok(Some(a)),
            Some(a) => {
                let found = AttributeType::try_from(a.r#type)
                    .map(|t| t.as_str_name())
                    .unwrap_or("UNDEFINED");
                Err(phasor_ops::wrong_type(found, want.as_str_name()))
            }
        }
    }
}

impl Attrs for NodeAttrs<'_> {
    fn float(&self, name: &str) -> Result<Option<f32>, String> {
        Ok(self.typed(name, AttributeType::Float)?.map(|a| a.f))
    }

    fn int(&self, name: &str) -> Result<Option<i64>, String> {
        Ok(self.typed(name, AttributeType::Int)?.map(|a| a.i))
    }

    fn string(&self, name: &str) -> Result<Option<String>, String> {
        self.typed(name, AttributeType::String)?
            .map(|a| String::from_utf8(a.s.clone()).map_err(|_| "is not UTF-8".to_string()))
            .transpose()
    }
}

/// Refuses a node whose model does not import the domain at the version the kernels implement.
fn check_domain_version(ctx: &ParsingContext, node: &NodeProto) -> TractResult<()> {
    let imported = ctx
        .model
        .opset_import
        .iter()
        .find(|o| o.domain == DOMAIN)
        .map(|o| o.version);
    match imported {
        Some(DOMAIN_VERSION) => Ok(()),
        Some(v) => bail!(
            "node `{}`: the model imports {DOMAIN} version {v}; these kernels implement version {DOMAIN_VERSION} only",
            node.name
        ),
        None => bail!(
            "node `{}`: op {DOMAIN}.{} is used but the model does not import the {DOMAIN} domain (opset_import {{ domain: \"{DOMAIN}\", version: {DOMAIN_VERSION} }})",
            node.name,
            node.op_type
        ),
    }
}

/// An f32 tensor's elements as possibly uninitialised floats, for a kernel that writes each one
/// before anything reads it.
pub(crate) fn uninit_floats(t: &mut Tensor) -> &mut [std::mem::MaybeUninit<f32>] {
    let len = t.len();
    // SAFETY: the tensor holds `len` f32s (callers make f32 tensors only), borrowed exclusively
    // for the slice's life; seen as MaybeUninit, no element is read before it is written
    unsafe {
        std::slice::from_raw_parts_mut(
            t.as_ptr_mut_unchecked::<f32>()
                .cast::<std::mem::MaybeUninit<f32>>(),
            len,
        )
    }
}

fn build<K: Kernel>(
    ctx: &ParsingContext,
    node: &NodeProto,
) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    if node.domain != DOMAIN {
        bail!(
            "node `{}`: op `{}` of domain `{}` is not supported (the `{}` custom op of domain {DOMAIN} shares its name)",
            node.name,
            node.op_type,
            if node.domain.is_empty() { "ai.onnx" } else { &node.domain },
            K::OP_TYPE
        );
    }
    check_domain_version(ctx, node)?;
    let kernel =
        K::from_attrs(&NodeAttrs(node)).map_err(|e| anyhow!("node `{}`: {e}", node.name))?;
    Ok((expand(Parsed(kernel)), vec![]))
}

/// The op as parsed: shape rules for tract's inference, then wired as a [`TractOp`].
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Parsed<K: Kernel>(K);

/// The op in a typed (optimised) tract model.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct TractOp<K: Kernel>(pub K);

/// tract's symbolic dims, for the kernels' shape rules.
#[derive(Clone, Debug, PartialEq)]
struct Td(TDim);

impl DimLike for Td {
    fn add_i(&self, c: i64) -> Self {
        Td(self.0.clone() + c)
    }
    fn mul_i(&self, c: i64) -> Self {
        Td(self.0.clone() * c)
    }
    fn div_floor_i(&self, d: i64) -> Self {
        Td(self.0.clone() / d as u64)
    }
    fn known_different(&self, other: &Self) -> bool {
        matches!((self.0.to_i64(), other.0.to_i64()), (Ok(a), Ok(b)) if a != b)
    }
    fn as_known(&self) -> Option<i64> {
        self.0.to_i64().ok()
    }
}

impl std::fmt::Display for Td {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

fn symbolic_shapes<K: Kernel>(k: &K, shapes: &[TVec<TDim>]) -> TractResult<Vec<TVec<TDim>>> {
    let wrapped: Vec<Vec<Td>> = shapes
        .iter()
        .map(|s| s.iter().cloned().map(Td).collect())
        .collect();
    let refs: Vec<&[Td]> = wrapped.iter().map(|s| s.as_slice()).collect();
    let out = k.shapes(&refs).map_err(|e| anyhow!("{e}"))?;
    Ok(out
        .into_iter()
        .map(|s| s.into_iter().map(|d| d.0).collect())
        .collect())
}

impl<K: Kernel> Expansion for Parsed<K> {
    fn name(&self) -> StaticName {
        K::OP_TYPE.into()
    }

    fn nboutputs(&self) -> TractResult<usize> {
        Ok(K::NUM_OUTPUTS)
    }

    fn rules<'r, 'p: 'r, 's: 'r>(
        &'s self,
        s: &mut Solver<'r>,
        inputs: &'p [TensorProxy],
        outputs: &'p [TensorProxy],
    ) -> InferenceResult {
        check_input_arity(inputs, K::NUM_INPUTS)?;
        check_output_arity(outputs, K::NUM_OUTPUTS)?;
        for i in inputs {
            s.equals(&i.datum_type, f32::datum_type())?;
        }
        for o in outputs {
            s.equals(&o.datum_type, f32::datum_type())?;
        }
        s.given_all(
            inputs.iter().map(|i| &i.shape),
            move |s, shapes: Vec<TVec<TDim>>| {
                for (o, shape) in outputs.iter().zip(symbolic_shapes(&self.0, &shapes)?) {
                    s.equals(&o.shape, ShapeFactoid::from(shape))?;
                }
                Ok(())
            },
        )
    }

    fn wire(
        &self,
        prefix: &str,
        model: &mut TypedModel,
        inputs: &[OutletId],
    ) -> TractResult<TVec<OutletId>> {
        model.wire_node(prefix, TractOp(self.0.clone()), inputs)
    }
}

impl<K: Kernel> Op for TractOp<K> {
    fn name(&self) -> StaticName {
        K::OP_TYPE.into()
    }

    op_as_typed_op!();
}

impl<K: Kernel> EvalOp for TractOp<K> {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let mut views = Vec::with_capacity(inputs.len());
        for (i, t) in inputs.iter().enumerate() {
            if t.datum_type() != f32::datum_type() {
                bail!(
                    "{}",
                    phasor_ops::dtype_error(K::OP_TYPE, i, &format!("{:?}", t.datum_type()))
                );
            }
        }
        let arrays = inputs
            .iter()
            .map(|t| t.to_plain_array_view::<f32>())
            .collect::<TractResult<Vec<_>>>()?;
        for a in &arrays {
            let data = a
                .as_slice()
                .context("tract handed a non-contiguous tensor")?;
            views.push(TensorView {
                shape: a.shape(),
                data,
            });
        }
        // the kernel writes straight into tract's tensors: no zeroed Vec, and no copy of it
        // into a tensor (tract's `From<ArrayD>` copies), each a pass over the output on one core
        let alloc = |shape: &[usize]| {
            // SAFETY: floats that are zeroed just below, before anything reads them
            let mut t = unsafe { Tensor::uninitialized::<f32>(shape) }
                .map_err(|e| phasor_ops::OpError::new(K::OP_TYPE, e.to_string()))?;
            phasor_ops::zero_in_pool(K::OP_TYPE, uninit_floats(&mut t))?;
            Ok(t)
        };
        fn floats(t: &mut Tensor) -> &mut [f32] {
            // SAFETY: an f32 tensor that `alloc` made and zeroed
            unsafe { t.as_slice_mut_unchecked::<f32>() }
        }
        let outs = guarded(K::OP_TYPE, || self.0.evaluate_into(&views, alloc, floats))
            .map_err(|e| anyhow!("{e}"))?;
        Ok(outs.into_iter().map(|(_, t)| t.into_tvalue()).collect())
    }
}

impl<K: Kernel> TypedOp for TractOp<K> {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        for (i, f) in inputs.iter().enumerate() {
            if f.datum_type != f32::datum_type() {
                bail!(
                    "{}",
                    phasor_ops::dtype_error(K::OP_TYPE, i, &format!("{:?}", f.datum_type))
                );
            }
        }
        let shapes: Vec<TVec<TDim>> = inputs.iter().map(|f| f.shape.to_tvec()).collect();
        Ok(symbolic_shapes(&self.0, &shapes)?
            .into_iter()
            .map(f32::fact)
            .collect())
    }
}
