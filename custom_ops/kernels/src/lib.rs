//! The `ai.phasornet` custom operators: their contract and their kernels, with no ONNX types.
//!
//! Domain `ai.phasornet`, version 1. This crate is the one place the contract is written; the
//! tract, onnxruntime and plugin crates are thin adapters that parse attributes, check dtypes and
//! call [`Kernel::output_shapes`] and [`Kernel::compute`], and `phasor-ops-onnx` emits each op
//! into a graph (as the custom node, or lowered to standard ONNX ops).
//!
//! | op | inputs -> outputs | attributes | semantics |
//! |---|---|---|---|
//! | `PhaseOnly` | X -> Y | `epsilon` float = 1e-5 | see [`phase_only`] |
//! | `Dwt2` | X -> LL, LH, HL, HH | `wavelet` = "db3", `mode` = "zero" | see [`wavelet`] |
//! | `Idwt2` | LL, LH, HL, HH -> Y | same as Dwt2 | see [`wavelet`] |
//! | `ChannelLayerNorm` | X, Scale, Bias -> Y | `epsilon` float = 1e-5 | see [`channel_layer_norm`] |
//! | `UpsampleVolume` | X -> Y | none | see [`upsample_volume`] |
//! | `SoftArgmin` | X -> Y | `step` float = 1, `window` int = 0 | see [`soft_argmin`] |
//! | `DynamicConv3x3` | X, W -> Y | none | see [`dynamic_conv`] |
//!
//! Beside the domain's ops, [`pointwise_conv`] is the kernel the tract adapter runs the graph's
//! standard 1x1 `Conv`s through (tract's own packs the whole activation on one core).
//!
//! All tensors are float32. Errors (wrong rank or dtype, mismatched subbands or parameters,
//! unknown wavelet or mode, empty input) are [`OpError`]s naming the op; no kernel panics across
//! an FFI boundary: adapters run kernels under [`guarded`].

pub mod channel_layer_norm;
mod dims;
pub mod dynamic_conv;
mod exec;
pub mod phase_only;
pub mod pointwise_conv;
pub mod soft_argmin;
pub mod upsample_volume;
pub mod wavelet;

pub use channel_layer_norm::ChannelLayerNorm;
pub use dims::{format_dims, DimLike};
pub use dynamic_conv::DynamicConv3x3;
pub(crate) use exec::SharedOut;
pub use exec::{guarded, in_pool, try_zeroed, zero_in_pool};
pub use phase_only::PhaseOnly;
pub use soft_argmin::SoftArgmin;
pub use upsample_volume::UpsampleVolume;
pub use wavelet::{Dwt2, Idwt2, Wavelet};

pub const DOMAIN: &str = "ai.phasornet";
pub const DOMAIN_VERSION: i64 = 1;

/// Takes each op of the domain by type. tract's, onnxruntime's and the plugin's adapters
/// implement it, so that the list in [`register_all`] is the only one.
pub trait Registrar {
    type Error;
    fn add<K: Kernel>(&mut self) -> Result<(), Self::Error>;
}

/// The domain's ops, the one list every runtime adapter registers.
pub fn register_all<R: Registrar>(registrar: &mut R) -> Result<(), R::Error> {
    registrar.add::<PhaseOnly>()?;
    registrar.add::<Dwt2>()?;
    registrar.add::<Idwt2>()?;
    registrar.add::<ChannelLayerNorm>()?;
    registrar.add::<UpsampleVolume>()?;
    registrar.add::<SoftArgmin>()?;
    registrar.add::<DynamicConv3x3>()
}

/// [`Kernel::summed_terms`] of the domain's op `op_type` with its attributes from `attrs`, for
/// these input shapes. `None`: the domain has no such op, or the attributes are refused.
pub fn summed_terms(op_type: &str, attrs: &dyn Attrs, inputs: &[&[usize]]) -> Option<usize> {
    struct Terms<'a> {
        op_type: &'a str,
        attrs: &'a dyn Attrs,
        inputs: &'a [&'a [usize]],
        found: Option<usize>,
    }
    impl Registrar for Terms<'_> {
        type Error = std::convert::Infallible;
        fn add<K: Kernel>(&mut self) -> Result<(), Self::Error> {
            if K::OP_TYPE == self.op_type && self.inputs.len() == K::NUM_INPUTS {
                self.found = K::from_attrs(self.attrs)
                    .ok()
                    .map(|k| k.summed_terms(self.inputs));
            }
            Ok(())
        }
    }
    let mut t = Terms {
        op_type,
        attrs,
        inputs,
        found: None,
    };
    let Ok(()) = register_all(&mut t);
    t.found
}

/// The op types of the domain, in [`register_all`]'s order.
pub fn op_types() -> Vec<&'static str> {
    struct Names(Vec<&'static str>);
    impl Registrar for Names {
        type Error = std::convert::Infallible;
        fn add<K: Kernel>(&mut self) -> Result<(), Self::Error> {
            self.0.push(K::OP_TYPE);
            Ok(())
        }
    }
    let mut names = Names(Vec::new());
    let Ok(()) = register_all(&mut names);
    names.0
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{DOMAIN}.{op}: {message}")]
pub struct OpError {
    pub op: &'static str,
    pub message: String,
}

impl OpError {
    pub fn new(op: &'static str, message: impl Into<String>) -> OpError {
        OpError {
            op,
            message: message.into(),
        }
    }
}

/// An output as `evaluate` returns it: its shape and its row-major data.
pub type OwnedTensor = (Vec<usize>, Vec<f32>);

/// A read-only float32 tensor handed to a kernel.
#[derive(Clone, Copy, Debug)]
pub struct TensorView<'a> {
    pub shape: &'a [usize],
    pub data: &'a [f32],
}

/// Attribute access as each runtime provides it. `Ok(None)`: the node has no such attribute, and
/// the default applies. `Err`: it has one of another type ([`wrong_type`] words it), which is
/// never replaced by the default. Strings come whole, NUL bytes included, for the kernel to refuse.
pub trait Attrs {
    fn float(&self, name: &str) -> Result<Option<f32>, String>;
    fn int(&self, name: &str) -> Result<Option<i64>, String>;
    fn string(&self, name: &str) -> Result<Option<String>, String>;
}

/// For the kernels' tests: a node whose every FLOAT attribute is this value, and which has no
/// other attribute.
#[cfg(test)]
pub(crate) struct EveryFloat(pub f32);

#[cfg(test)]
impl Attrs for EveryFloat {
    fn float(&self, _: &str) -> Result<Option<f32>, String> {
        Ok(Some(self.0))
    }
    fn int(&self, _: &str) -> Result<Option<i64>, String> {
        Ok(None)
    }
    fn string(&self, _: &str) -> Result<Option<String>, String> {
        Ok(None)
    }
}

/// For the kernels' tests: `n` values in [-1, 1) from the project's seeded stream.
#[cfg(test)]
pub(crate) fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
    let mut s = phasor_io::XorShift::new(seed);
    (0..n).map(|_| s.signed_f32()).collect()
}

/// For the kernels' tests: the largest |got - want| against a float64 reference, where a NaN is
/// an infinite error, not one that `f64::max` skips.
#[cfg(test)]
pub(crate) fn max_error(got: &[f32], want: &[f64]) -> f64 {
    assert_eq!(
        got.len(),
        want.len(),
        "an output and its reference differ in length"
    );
    got.iter().zip(want).fold(0.0f64, |m, (a, b)| {
        let d = (*a as f64 - b).abs();
        if d.is_nan() {
            f64::INFINITY
        } else {
            m.max(d)
        }
    })
}

/// The message for an attribute of the wrong type, with ONNX's type names (`FLOAT`, `INT`, ...).
pub fn wrong_type(found: &str, expected: &str) -> String {
    format!("has type {found}; {expected} is expected")
}

/// The float attribute `epsilon` of `op`: `default` when absent; finite and >= 0 when present.
pub(crate) fn epsilon_attr(
    attrs: &dyn Attrs,
    op: &'static str,
    default: f32,
) -> Result<f32, OpError> {
    let epsilon = attrs
        .float("epsilon")
        .map_err(|e| OpError::new(op, format!("attribute `epsilon`: {e}")))?
        .unwrap_or(default);
    if !epsilon.is_finite() || epsilon < 0.0 {
        return Err(OpError::new(
            op,
            format!("attribute `epsilon` must be finite and >= 0, got {epsilon}"),
        ));
    }
    Ok(epsilon)
}

/// The one output's shape for `inputs`, once X's data fills its shape and the one output buffer
/// has that shape's size: the checks of a one-input, one-output [`Kernel::compute`], which the
/// onnxruntime adapters call directly (SoftArgmin, UpsampleVolume and DynamicConv3x3).
pub(crate) fn single_output_shape<K: Kernel>(
    k: &K,
    inputs: &[TensorView],
    outputs: &[&mut [f32]],
) -> Result<Vec<usize>, OpError> {
    let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape).collect();
    let out_shape = k.output_shapes(&shapes)?.remove(0);
    let fills = |len: usize, shape: &[usize]| len == shape.iter().product::<usize>();
    if outputs.len() != 1
        || !fills(outputs[0].len(), &out_shape)
        || !fills(inputs[0].data.len(), inputs[0].shape)
    {
        return Err(OpError::new(K::OP_TYPE, "buffers do not match the shapes"));
    }
    Ok(out_shape)
}

/// An operator of the domain: attributes, shape rule, and kernel.
pub trait Kernel:
    Sized + Clone + std::fmt::Debug + PartialEq + Eq + std::hash::Hash + Send + Sync + 'static
{
    const OP_TYPE: &'static str;
    const NUM_INPUTS: usize;
    const NUM_OUTPUTS: usize;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError>;

    /// The shape rule over any dimension type (symbolic in tract and in the builder), given
    /// NUM_INPUTS shapes. It checks ranks and subband agreement; emptiness and sizes need
    /// concrete dims ([`Kernel::output_shapes`]).
    fn shape_rule<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError>;

    /// [`Kernel::shape_rule`] after the check of the number of inputs.
    fn shapes<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError> {
        check_arity::<Self>(inputs.len())?;
        self.shape_rule(inputs)
    }

    /// Checks the concrete input shapes and returns the output shapes: the shape rule, then the
    /// check that X (the first input) is not empty. Ops with size limits of their own add them.
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError> {
        let dims: Vec<Vec<i64>> = inputs
            .iter()
            .map(|s| s.iter().map(|&d| d as i64).collect())
            .collect();
        let refs: Vec<&[i64]> = dims.iter().map(Vec::as_slice).collect();
        let out = self.shapes(&refs)?;
        if inputs[0].contains(&0) {
            return Err(OpError::new(
                Self::OP_TYPE,
                format!("input X of shape {:?} is empty", inputs[0]),
            ));
        }
        Ok(out
            .into_iter()
            .map(|s| s.into_iter().map(|d| d as usize).collect())
            .collect())
    }

    /// Fills `outputs`, whose lengths match [`Kernel::output_shapes`].
    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError>;

    /// At most how many float32 terms one output value sums, for these input shapes. Two
    /// correct float32 evaluations that sum in other orders differ by about sqrt(terms) ulps of
    /// the terms' size: the certificate's bound between a kernel and its standard form.
    fn summed_terms(&self, _inputs: &[&[usize]]) -> usize {
        1
    }

    /// Checks, allocates and computes: the whole op on owned buffers.
    fn evaluate(&self, inputs: &[TensorView]) -> Result<Vec<OwnedTensor>, OpError> {
        self.evaluate_into(
            inputs,
            |s| try_zeroed(Self::OP_TYPE, "an output", s.iter().product()),
            |b| b.as_mut_slice(),
        )
    }

    /// Checks the inputs, has `alloc` make each output of its shape (initialised: the kernel
    /// reads nothing from it), and computes into them: the whole op on buffers a runtime owns,
    /// such as tract's tensors, with no copy. `view` gives a buffer's floats.
    fn evaluate_into<B>(
        &self,
        inputs: &[TensorView],
        mut alloc: impl FnMut(&[usize]) -> Result<B, OpError>,
        view: impl Fn(&mut B) -> &mut [f32],
    ) -> Result<Vec<(Vec<usize>, B)>, OpError> {
        check_arity::<Self>(inputs.len())?;
        let shapes: Vec<&[usize]> = inputs.iter().map(|t| t.shape).collect();
        for t in inputs {
            if t.data.len() != t.shape.iter().product::<usize>() {
                return Err(OpError::new(
                    Self::OP_TYPE,
                    "input data does not fill its shape",
                ));
            }
        }
        let out_shapes = self.output_shapes(&shapes)?;
        let mut bufs: Vec<B> = out_shapes
            .iter()
            .map(|s| alloc(s))
            .collect::<Result<_, _>>()?;
        {
            let mut views: Vec<&mut [f32]> = bufs.iter_mut().map(&view).collect();
            self.compute(inputs, &mut views)?;
        }
        Ok(out_shapes.into_iter().zip(bufs).collect())
    }
}

pub fn check_arity<K: Kernel>(n: usize) -> Result<(), OpError> {
    if n != K::NUM_INPUTS {
        return Err(OpError::new(
            K::OP_TYPE,
            format!("takes {} inputs, got {n}", K::NUM_INPUTS),
        ));
    }
    Ok(())
}

/// The error for a non-float32 input, worded the same in every runtime.
pub fn dtype_error(op: &'static str, index: usize, found: &str) -> OpError {
    OpError::new(
        op,
        format!("input {index} is {found}; only float32 is supported"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registry_lists_the_domains_seven_ops_once() {
        assert_eq!(
            op_types(),
            [
                "PhaseOnly",
                "Dwt2",
                "Idwt2",
                "ChannelLayerNorm",
                "UpsampleVolume",
                "SoftArgmin",
                "DynamicConv3x3"
            ]
        );
    }

    /// A node with no attributes, or with every attribute of the wrong type (an INT where a
    /// FLOAT or STRING belongs), as tract's and the C API's adapters report it.
    struct Node {
        wrong_types: bool,
    }

    impl Attrs for Node {
        fn float(&self, _: &str) -> Result<Option<f32>, String> {
            match self.wrong_types {
                true => Err(wrong_type("INT", "FLOAT")),
                false => Ok(None),
            }
        }
        fn int(&self, _: &str) -> Result<Option<i64>, String> {
            match self.wrong_types {
                true => Err(wrong_type("FLOAT", "INT")),
                false => Ok(None),
            }
        }
        fn string(&self, _: &str) -> Result<Option<String>, String> {
            match self.wrong_types {
                true => Err(wrong_type("INT", "STRING")),
                false => Ok(None),
            }
        }
    }

    #[test]
    fn absent_attributes_take_the_defaults_and_mistyped_ones_are_refused() {
        let bare = Node { wrong_types: false };
        assert_eq!(PhaseOnly::from_attrs(&bare).unwrap().epsilon, 1e-5);
        assert_eq!(Dwt2::from_attrs(&bare).unwrap().wavelet, Wavelet::db3());
        assert_eq!(Idwt2::from_attrs(&bare).unwrap().wavelet, Wavelet::db3());
        let typed = Node { wrong_types: true };
        let e = |r: Result<(), OpError>| r.unwrap_err().to_string();
        assert_eq!(
            e(PhaseOnly::from_attrs(&typed).map(drop)),
            "ai.phasornet.PhaseOnly: attribute `epsilon`: has type INT; FLOAT is expected"
        );
        assert_eq!(
            e(Dwt2::from_attrs(&typed).map(drop)),
            "ai.phasornet.Dwt2: attribute `wavelet`: has type INT; STRING is expected"
        );
    }

    #[test]
    fn every_op_refuses_another_number_of_inputs() {
        let x = TensorView {
            shape: &[1, 1, 4, 4],
            data: &[0.0; 16],
        };
        let cases: [(&str, Result<_, OpError>); 4] = [
            (
                "PhaseOnly: takes 1 inputs, got 2",
                PhaseOnly::default().evaluate(&[x, x]),
            ),
            (
                "Dwt2: takes 1 inputs, got 0",
                Dwt2 {
                    wavelet: Wavelet::db3(),
                }
                .evaluate(&[]),
            ),
            (
                "Idwt2: takes 4 inputs, got 3",
                Idwt2 {
                    wavelet: Wavelet::db3(),
                }
                .evaluate(&[x, x, x]),
            ),
            (
                "Idwt2: takes 4 inputs, got 5",
                Idwt2 {
                    wavelet: Wavelet::db3(),
                }
                .evaluate(&[x; 5]),
            ),
        ];
        for (want, got) in cases {
            assert_eq!(got.unwrap_err().to_string(), format!("ai.phasornet.{want}"));
        }
        let shapes = PhaseOnly::default().shapes::<i64>(&[&[1, 4], &[1, 4]]);
        assert_eq!(
            shapes.unwrap_err().to_string(),
            "ai.phasornet.PhaseOnly: takes 1 inputs, got 2"
        );
    }
}
