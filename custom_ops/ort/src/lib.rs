//! The `ai.phasornet` ops for onnxruntime in-process, through `ort`'s typed `Operator` trait.
//!
//! ort has no `catch_unwind` around compute, and onnxruntime aborts on an unwind, so every kernel
//! body runs under [`phasor_ops::guarded`].

use std::marker::PhantomData;

use ort::operator::{
    Kernel as OrtKernelTrait, KernelContext, Operator, OperatorDomain, OperatorInput,
    OperatorOutput,
};
use ort::value::TensorElementType;

use std::ops::RangeInclusive;

use ort::AsPointer;
use phasor_ops::{guarded, register_all, Kernel, Registrar, TensorView, DOMAIN, DOMAIN_VERSION};
use phasor_ops_capi::InfoAttrs;

/// A domain holding the ops of `phasor_ops::register_all`, for `SessionBuilder::with_operators`. Keep it alive
/// as long as any session made with it.
pub fn domain() -> ort::Result<OperatorDomain> {
    // `OperatorDomain::add` takes the domain and gives it back
    struct Domain(Option<OperatorDomain>);
    impl Registrar for Domain {
        type Error = ort::Error;
        fn add<K: Kernel>(&mut self) -> ort::Result<()> {
            if let Some(domain) = self.0.take() {
                self.0 = Some(domain.add(OrtOp::<K>::default())?);
            }
            Ok(())
        }
    }
    let mut domain = Domain(Some(OperatorDomain::new(DOMAIN)?));
    register_all(&mut domain)?;
    // only a failed add leaves it empty, and that returned above
    domain
        .0
        .ok_or_else(|| ort::Error::new("the ai.phasornet domain was lost while adding its ops"))
}

pub struct OrtOp<K>(PhantomData<K>);

impl<K> Default for OrtOp<K> {
    fn default() -> Self {
        OrtOp(PhantomData)
    }
}

impl<K: Kernel> Operator for OrtOp<K> {
    type Kernel<'attr> = OrtKernel<K>;

    fn name(&self) -> &str {
        K::OP_TYPE
    }

    fn inputs(&self) -> impl IntoIterator<Item = OperatorInput> {
        (0..K::NUM_INPUTS).map(|_| OperatorInput::required(TensorElementType::Float32))
    }

    fn outputs(&self) -> impl IntoIterator<Item = OperatorOutput> {
        (0..K::NUM_OUTPUTS).map(|_| OperatorOutput::required(TensorElementType::Float32))
    }

    fn versions(&self) -> RangeInclusive<u32> {
        DOMAIN_VERSION as u32..=DOMAIN_VERSION as u32
    }

    fn create_kernel<'attr>(&self, kctx: &KernelContext<'attr>) -> ort::Result<OrtKernel<K>> {
        let node = kctx.node_name().unwrap_or_default();
        // SAFETY: the kernel info of the node being created, alive for this call.
        let attrs = unsafe { InfoAttrs::new(ort::api(), kctx.ptr()) };
        guarded(K::OP_TYPE, || K::from_attrs(&attrs))
            .map(OrtKernel)
            .map_err(|e| ort::Error::new(format!("node `{node}`: {e}")))
    }
}

pub struct OrtKernel<K>(K);

impl<K: Kernel> OrtKernelTrait for OrtKernel<K> {
    fn compute(&mut self, ctx: &ort::operator::ComputeContext) -> ort::Result<()> {
        let kernel = &self.0;
        let result = guarded(K::OP_TYPE, || {
            let fail = |m: String| phasor_ops::OpError::new(K::OP_TYPE, m);
            let mut inputs = Vec::with_capacity(K::NUM_INPUTS);
            for i in 0..K::NUM_INPUTS {
                inputs.push(
                    ctx.input(i)
                        .map_err(|e| fail(e.to_string()))?
                        .ok_or_else(|| fail(format!("input {i} is missing")))?,
                );
            }
            let mut shapes = Vec::with_capacity(inputs.len());
            let mut datas = Vec::with_capacity(inputs.len());
            for (i, v) in inputs.iter().enumerate() {
                let (shape, data) = v
                    .try_extract_tensor::<f32>()
                    .map_err(|e| phasor_ops::dtype_error(K::OP_TYPE, i, &e.to_string()))?;
                shapes.push(shape.iter().map(|&d| d as usize).collect::<Vec<usize>>());
                datas.push(data);
            }
            let shape_refs: Vec<&[usize]> = shapes.iter().map(|s| s.as_slice()).collect();
            let out_shapes = kernel.output_shapes(&shape_refs)?;
            let views: Vec<TensorView> = shapes
                .iter()
                .zip(&datas)
                .map(|(s, d)| TensorView { shape: s, data: d })
                .collect();
            let mut outs = Vec::with_capacity(out_shapes.len());
            for (j, s) in out_shapes.iter().enumerate() {
                let dims: Vec<i64> = s.iter().map(|&d| d as i64).collect();
                outs.push(
                    ctx.output(j, dims)
                        .map_err(|e| fail(e.to_string()))?
                        .ok_or_else(|| fail(format!("output {j} is missing")))?,
                );
            }
            let mut bufs = Vec::with_capacity(outs.len());
            for o in outs.iter_mut() {
                bufs.push(
                    o.try_extract_tensor_mut::<f32>()
                        .map_err(|e| fail(e.to_string()))?
                        .1,
                );
            }
            kernel.compute(&views, &mut bufs)
        });
        result.map_err(|e| ort::Error::new(e.to_string()))
    }
}
