//! The `ai.phasornet` custom operators: their contract, their kernels, and the graph forms that
//! emit them (as the custom node, or lowered to standard ONNX ops).
//!
//! Domain `ai.phasornet`, version 1. This crate is the one place the contract is written; the
//! tract, onnxruntime and plugin crates are thin adapters that parse attributes, check dtypes and
//! call [`Kernel::output_shapes`] and [`Kernel::compute`].
//!
//! | op | inputs -> outputs | attributes | semantics |
//! |---|---|---|---|
//! | `PhaseOnly` | X -> Y | `epsilon` float = 1e-5 | see [`phase_only`] |
//! | `Dwt2` | X -> LL, LH, HL, HH | `wavelet` = "db3", `mode` = "zero" | see [`wavelet`] |
//! | `Idwt2` | LL, LH, HL, HH -> Y | same as Dwt2 | see [`wavelet`] |
//!
//! All tensors are float32. Errors (wrong rank or dtype, mismatched subbands, unknown wavelet or
//! mode, empty input) are [`OpError`]s naming the op; no kernel panics across an FFI boundary:
//! adapters run kernels under [`guarded`].

pub mod phase_only;
pub mod wavelet;

pub use phase_only::PhaseOnly;
pub use wavelet::{Dwt2, Idwt2, Wavelet};

pub const DOMAIN: &str = "ai.phasornet";
pub const DOMAIN_VERSION: i64 = 1;

/// The op types of the domain, for adapters that register them.
pub const OP_TYPES: [&str; 3] = [PhaseOnly::OP_TYPE, Dwt2::OP_TYPE, Idwt2::OP_TYPE];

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
    fn string(&self, name: &str) -> Result<Option<String>, String>;
}

/// The message for an attribute of the wrong type, with ONNX's type names (`FLOAT`, `INT`, ...).
pub fn wrong_type(found: &str, expected: &str) -> String {
    format!("has type {found}; {expected} is expected")
}

/// No attributes at all: every default applies.
pub struct NoAttrs;

impl Attrs for NoAttrs {
    fn float(&self, _: &str) -> Result<Option<f32>, String> {
        Ok(None)
    }
    fn string(&self, _: &str) -> Result<Option<String>, String> {
        Ok(None)
    }
}

/// An operator of the domain: attributes, shape rule, and kernel.
pub trait Kernel:
    Sized + Clone + std::fmt::Debug + PartialEq + Eq + std::hash::Hash + Send + Sync + 'static
{
    const OP_TYPE: &'static str;
    const NUM_INPUTS: usize;
    const NUM_OUTPUTS: usize;

    fn from_attrs(attrs: &dyn Attrs) -> Result<Self, OpError>;

    /// The shape rule over any dimension type (symbolic in tract and in the builder). It checks
    /// ranks and subband agreement; emptiness and sizes need concrete dims ([`Kernel::output_shapes`]).
    fn shapes<D: DimLike>(&self, inputs: &[&[D]]) -> Result<Vec<Vec<D>>, OpError>;

    /// Checks the concrete input shapes and returns the output shapes.
    fn output_shapes(&self, inputs: &[&[usize]]) -> Result<Vec<Vec<usize>>, OpError>;

    /// Fills `outputs`, whose lengths match [`Kernel::output_shapes`].
    fn compute(&self, inputs: &[TensorView], outputs: &mut [&mut [f32]]) -> Result<(), OpError>;

    /// Checks, allocates and computes: the whole op on owned buffers.
    fn evaluate(&self, inputs: &[TensorView]) -> Result<Vec<(Vec<usize>, Vec<f32>)>, OpError> {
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
        let mut bufs: Vec<Vec<f32>> = out_shapes
            .iter()
            .map(|s| try_zeroed(Self::OP_TYPE, "an output", s.iter().product()))
            .collect::<Result<_, _>>()?;
        {
            let mut views: Vec<&mut [f32]> = bufs.iter_mut().map(|b| b.as_mut_slice()).collect();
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

/// A zero-filled buffer of `len` elements, or an error naming the op and the size. Kernels never
/// allocate with `vec!`: a failed allocation there aborts the process (and with it any host that
/// loaded the plugin), which `catch_unwind` cannot stop.
pub fn try_zeroed<T: Default + Clone>(
    op: &'static str,
    what: &str,
    len: usize,
) -> Result<Vec<T>, OpError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| {
        let bytes = (len as u128) * std::mem::size_of::<T>() as u128;
        OpError::new(
            op,
            format!("cannot allocate {what} of {len} elements ({bytes} bytes)"),
        )
    })?;
    v.resize(len, T::default());
    Ok(v)
}

/// Runs `f` on the kernels' own thread pool, built on first use. Building it can fail (threads
/// are refused under memory or process limits); that is an error, and the next call tries again.
/// rayon's global pool would panic instead, inside whatever iterator first needed it.
pub fn in_pool<T: Send>(op: &'static str, f: impl FnOnce() -> T + Send) -> Result<T, OpError> {
    use std::sync::{Arc, Mutex};
    static POOL: Mutex<Option<Arc<rayon::ThreadPool>>> = Mutex::new(None);
    let pool = {
        let mut slot = POOL.lock().unwrap_or_else(|p| p.into_inner());
        match &*slot {
            Some(p) => p.clone(),
            None => {
                let p = rayon::ThreadPoolBuilder::new()
                    .thread_name(|i| format!("phasornet-ops-{i}"))
                    .build()
                    .map_err(|e| {
                        OpError::new(op, format!("cannot start the kernel threads: {e}"))
                    })?;
                slot.insert(Arc::new(p)).clone()
            }
        }
    };
    Ok(pool.install(f))
}

/// Runs `f`, turning a panic into an [`OpError`]: no unwind may cross into onnxruntime or a host.
pub fn guarded<T>(op: &'static str, f: impl FnOnce() -> Result<T, OpError>) -> Result<T, OpError> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(OpError::new(op, format!("internal error: {msg}")))
        }
    }
}

/// Integer dimension arithmetic shared by concrete sizes, builder dims and tract's TDim, so each
/// shape rule is written once.
pub trait DimLike: Clone + PartialEq + std::fmt::Debug + std::fmt::Display {
    fn add_i(&self, c: i64) -> Self;
    fn mul_i(&self, c: i64) -> Self;
    fn div_floor_i(&self, d: i64) -> Self;
    /// True when the two dims are known to differ. Symbolic dims that may still be equal at run
    /// time are not (the concrete check then happens in the kernel).
    fn known_different(&self, other: &Self) -> bool {
        self != other
    }
}

impl DimLike for i64 {
    fn add_i(&self, c: i64) -> i64 {
        self + c
    }
    fn mul_i(&self, c: i64) -> i64 {
        self * c
    }
    fn div_floor_i(&self, d: i64) -> i64 {
        self.div_euclid(d)
    }
}

impl DimLike for phasor_graph::Dim {
    fn add_i(&self, c: i64) -> Self {
        self + c
    }
    fn mul_i(&self, c: i64) -> Self {
        self * c
    }
    fn div_floor_i(&self, d: i64) -> Self {
        self.div_floor(d)
    }
}

/// `[a, b, c]`, for error messages.
pub fn format_dims<D: std::fmt::Display>(dims: &[D]) -> String {
    let parts: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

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

/// Declares the domain's opset in `g` (idempotent).
pub fn import_domain(g: &mut phasor_graph::Graph) {
    g.set_opset(DOMAIN, DOMAIN_VERSION);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guarded_turns_a_panic_into_an_error() {
        let r: Result<(), OpError> = guarded("PhaseOnly", || panic!("boom {}", 7));
        assert_eq!(
            r.unwrap_err().to_string(),
            "ai.phasornet.PhaseOnly: internal error: boom 7"
        );
    }
}
