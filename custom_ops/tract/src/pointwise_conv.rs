//! tract runs the graph's standard 1x1 `Conv`s through `phasor_ops::pointwise_conv`.
//!
//! tract 0.23 declutters a 1x1 conv into an `EinSum` that, at full resolution, copies the whole
//! activation into packed panels on one core before the product (Host B, 384x1248: 220 ms for
//! one 85 -> 32 conv, where onnxruntime takes 38 ms). [`run_pointwise_convs_natively`] replaces
//! each such node of a typed model, before tract declutters it, by [`PointwiseConv`], which
//! holds the node's constant weight and bias. The exported file is unchanged; every other conv
//! stays tract's.

use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::nn::DataFormat;
use tract_onnx::tract_hir::internal::*;

use phasor_ops::pointwise_conv::{pointwise_conv, OP_NAME};
use phasor_ops::{guarded, TensorView};

/// A 1x1, stride-1, one-group float32 conv over NCHW, with its weight `[Cout, Cin]` and bias
/// `[Cout]` (none where the node's is zero).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PointwiseConv {
    weight: Arc<Tensor>,
    bias: Option<Arc<Tensor>>,
}

impl PointwiseConv {
    fn cout(&self) -> usize {
        self.weight.shape()[0]
    }
    fn cin(&self) -> usize {
        self.weight.shape()[1]
    }

    /// The op for `conv` (a node of `model`), or `None` where it is not a float32 1x1 conv
    /// without stride, dilation, padding or groups, whose weight and bias are constants.
    fn for_node(model: &TypedModel, node: &TypedNode, conv: &Conv) -> TractResult<Option<Self>> {
        let spec = &conv.pool_spec;
        let facts = model.node_input_facts(node.id)?;
        if conv.q_params.is_some()
            || conv.group != 1
            || facts.len() != 3
            || spec.data_format != DataFormat::NCHW
            || conv.kernel_fmt != KernelFormat::OIHW
            || spec.kernel_shape.iter().any(|&k| k != 1)
            || spec.strides().iter().any(|&s| s != 1)
            || spec.dilations().iter().any(|&d| d != 1)
            || facts.iter().any(|f| f.datum_type != f32::datum_type())
            || facts[0].rank() != 4
        {
            return Ok(None);
        }
        let hw = &facts[0].shape.to_tvec()[2..];
        if !spec
            .computed_padding(hw)
            .iter()
            .all(|p| p.pad_before == 0.to_dim() && p.pad_after == 0.to_dim())
        {
            return Ok(None);
        }
        let (cout, cin) = (spec.output_channels, spec.input_channels);
        let (Some(weight), Some(bias)) = (&facts[1].konst, &facts[2].konst) else {
            return Ok(None);
        };
        if weight.shape() != [cout, cin, 1, 1] {
            return Ok(None);
        }
        let bias = match bias.shape() {
            [] if bias.is_zero()? => None,
            [] => Some(Arc::new(Tensor::from_shape(
                &[cout],
                &vec![*bias.try_as_plain_ram()?.to_scalar::<f32>()?; cout],
            )?)),
            [c] if *c == cout => Some(bias.clone()),
            _ => return Ok(None),
        };
        let weight = Arc::new(weight.clone().into_tensor().into_shape(&[cout, cin])?);
        Ok(Some(PointwiseConv { weight, bias }))
    }
}

/// Replaces each 1x1 conv of `model` that [`PointwiseConv`] covers; returns how many it
/// replaced. Run it on the typed model before decluttering, which makes those convs `EinSum`s.
pub fn run_pointwise_convs_natively(model: &mut TypedModel) -> TractResult<usize> {
    // the bias reaches the conv through a cast that only constant propagation folds
    model.prop_consts()?;
    let mut replaced = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(conv) = node.op_as::<Conv>() else {
            continue;
        };
        let Some(op) = PointwiseConv::for_node(model, node, conv)
            .with_context(|| format!("node `{}`", node.name))?
        else {
            continue;
        };
        let patch = TypedModelPatch::replace_single_op(model, node, &node.inputs[..1], op)?;
        patch.apply(model)?;
        replaced += 1;
    }
    Ok(replaced)
}

impl Op for PointwiseConv {
    fn name(&self) -> StaticName {
        "PointwiseConv".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "{} -> {} channels, {}",
            self.cin(),
            self.cout(),
            if self.bias.is_some() {
                "bias"
            } else {
                "no bias"
            }
        )])
    }

    op_as_typed_op!();
}

impl EvalOp for PointwiseConv {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = args_1!(inputs);
        let xa = x.to_plain_array_view::<f32>()?;
        let data = xa
            .as_slice()
            .context("tract handed a non-contiguous tensor")?;
        let shape = xa.shape();
        let mut out_shape = shape.to_vec();
        if out_shape.len() == 4 {
            out_shape[1] = self.cout();
        }
        let weight = self.weight.try_as_plain_ram()?.as_slice::<f32>()?;
        let bias = match &self.bias {
            Some(b) => Some(b.try_as_plain_ram()?.as_slice::<f32>()?),
            None => None,
        };
        // SAFETY: floats that the kernel writes, every one, before anything reads them; it only
        // writes through the MaybeUninit view below
        let mut y = unsafe { Tensor::uninitialized::<f32>(&out_shape)? };
        let raw = crate::uninit_floats(&mut y);
        guarded(OP_NAME, || {
            pointwise_conv(TensorView { shape, data }, weight, self.cout(), bias, raw)
        })
        .map_err(|e| anyhow!("{e}"))?;
        Ok(tvec!(y.into_tvalue()))
    }
}

impl TypedOp for PointwiseConv {
    as_op!();

    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let x = inputs[0];
        if x.datum_type != f32::datum_type() || x.rank() != 4 || x.shape[1] != self.cin().to_dim() {
            bail!(
                "{OP_NAME}: input X is {:?} {:?}; float32 [N, {}, H, W] is required",
                x.datum_type,
                x.shape,
                self.cin()
            );
        }
        let mut shape = x.shape.to_tvec();
        shape[1] = self.cout().to_dim();
        Ok(tvec!(f32::fact(shape)))
    }
}
