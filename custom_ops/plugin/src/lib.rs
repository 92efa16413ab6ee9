//! `libphasornet_ops.so`: the `ai.phasornet` ops as an onnxruntime custom-op library, for any host
//! (Python `SessionOptions.register_custom_ops_library`, C/C++ `RegisterCustomOpsLibrary`, C#).
//!
//! It links no onnxruntime of its own: it uses the API table the host passes to
//! `RegisterCustomOps`, requested at version 17, so it loads in onnxruntime 1.17 and newer. On an
//! older host it returns an error status instead of crashing. Every entry point runs under
//! `catch_unwind`: a panic becomes an error status, never an unwind into the host.

use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr;
use std::sync::OnceLock;

use ort_sys::{
    ONNXTensorElementDataType, OrtApi, OrtApiBase, OrtCustomOp,
    OrtCustomOpInputOutputCharacteristic, OrtErrorCode, OrtKernelContext, OrtKernelInfo,
    OrtMemType, OrtSessionOptions, OrtStatus, OrtStatusPtr, OrtValue,
};

use phasor_ops::{register_all, Kernel, OpError, Registrar, TensorView, DOMAIN, DOMAIN_VERSION};
use phasor_ops_capi::{check, InfoAttrs};

/// The onnxruntime C API version requested from the host (onnxruntime 1.17).
pub const API_VERSION: u32 = 17;

/// An OrtCustomOp followed by what its callbacks need; onnxruntime sees only the first field.
#[repr(C)]
struct PluginOp {
    base: OrtCustomOp,
    name: CString,
    inputs: usize,
    outputs: usize,
}

struct Instance<K> {
    kernel: K,
    api: &'static OrtApi,
}

unsafe fn status(api: &OrtApi, code: OrtErrorCode, msg: &str) -> OrtStatusPtr {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    (api.CreateStatus)(code, c.as_ptr())
}

fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Runs an entry point's body: errors and panics become a status for onnxruntime.
unsafe fn ffi_guard(
    api: &OrtApi,
    op: &str,
    f: impl FnOnce() -> Result<(), OpError>,
) -> OrtStatusPtr {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => OrtStatusPtr(ptr::null_mut()),
        Ok(Err(e)) => status(api, OrtErrorCode::ORT_INVALID_ARGUMENT, &e.to_string()),
        Err(p) => status(
            api,
            OrtErrorCode::ORT_FAIL,
            &format!("{DOMAIN}.{op}: internal error: {}", panic_message(p)),
        ),
    }
}

unsafe fn plugin_op<'a>(op: *const OrtCustomOp) -> &'a PluginOp {
    &*(op as *const PluginOp)
}

unsafe extern "system" fn get_name(op: *const OrtCustomOp) -> *const c_char {
    plugin_op(op).name.as_ptr()
}

unsafe extern "system" fn get_ep(_: *const OrtCustomOp) -> *const c_char {
    ptr::null()
}

unsafe extern "system" fn get_type(_: *const OrtCustomOp, _: usize) -> ONNXTensorElementDataType {
    ONNXTensorElementDataType::ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT
}

unsafe extern "system" fn input_count(op: *const OrtCustomOp) -> usize {
    plugin_op(op).inputs
}

unsafe extern "system" fn output_count(op: *const OrtCustomOp) -> usize {
    plugin_op(op).outputs
}

unsafe extern "system" fn required(
    _: *const OrtCustomOp,
    _: usize,
) -> OrtCustomOpInputOutputCharacteristic {
    OrtCustomOpInputOutputCharacteristic::INPUT_OUTPUT_REQUIRED
}

unsafe extern "system" fn memory_type(_: *const OrtCustomOp, _: usize) -> OrtMemType {
    OrtMemType::OrtMemTypeDefault
}

unsafe extern "system" fn one(_: *const OrtCustomOp) -> i32 {
    1
}

/// The first and last domain version of every op: the one the kernels implement.
unsafe extern "system" fn domain_version(_: *const OrtCustomOp) -> i32 {
    DOMAIN_VERSION as i32
}

unsafe extern "system" fn create_kernel<K: Kernel>(
    _op: *const OrtCustomOp,
    api: *const OrtApi,
    info: *const OrtKernelInfo,
    out: *mut *mut c_void,
) -> OrtStatusPtr {
    let api: &'static OrtApi = &*api;
    ffi_guard(api, K::OP_TYPE, || {
        let kernel = K::from_attrs(&InfoAttrs::new(api, info))?;
        *out = Box::into_raw(Box::new(Instance { kernel, api })) as *mut c_void;
        Ok(())
    })
}

unsafe fn tensor_shape(
    api: &OrtApi,
    v: *const OrtValue,
    op: &'static str,
    i: usize,
) -> Result<Vec<usize>, OpError> {
    let fail = |m: String| OpError::new(op, m);
    let mut info = ptr::null_mut();
    check(api, (api.GetTensorTypeAndShape)(v, &mut info)).map_err(fail)?;
    let result = (|| {
        let mut ty = ONNXTensorElementDataType::ONNX_TENSOR_ELEMENT_DATA_TYPE_UNDEFINED;
        check(api, (api.GetTensorElementType)(info, &mut ty)).map_err(fail)?;
        if ty != ONNXTensorElementDataType::ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT {
            return Err(phasor_ops::dtype_error(op, i, &format!("{ty:?}")));
        }
        let mut n = 0usize;
        check(api, (api.GetDimensionsCount)(info, &mut n)).map_err(fail)?;
        let mut dims = vec![0i64; n];
        check(api, (api.GetDimensions)(info, dims.as_mut_ptr(), n)).map_err(fail)?;
        Ok(dims.into_iter().map(|d| d.max(0) as usize).collect())
    })();
    (api.ReleaseTensorTypeAndShapeInfo)(info);
    result
}

unsafe fn data_of<'a>(
    api: &OrtApi,
    v: *mut OrtValue,
    len: usize,
    op: &'static str,
) -> Result<&'a mut [f32], OpError> {
    if len == 0 {
        return Ok(&mut []);
    }
    let mut p = ptr::null_mut();
    check(api, (api.GetTensorMutableData)(v, &mut p)).map_err(|m| OpError::new(op, m))?;
    if p.is_null() {
        return Err(OpError::new(op, "tensor has no data"));
    }
    Ok(std::slice::from_raw_parts_mut(p as *mut f32, len))
}

unsafe fn compute<K: Kernel>(
    inst: &Instance<K>,
    ctx: *mut OrtKernelContext,
) -> Result<(), OpError> {
    let api = inst.api;
    let fail = |m: String| OpError::new(K::OP_TYPE, m);
    let mut n = 0usize;
    check(api, (api.KernelContext_GetInputCount)(ctx, &mut n)).map_err(fail)?;
    phasor_ops::check_arity::<K>(n)?;
    let mut shapes = Vec::with_capacity(n);
    let mut datas: Vec<&[f32]> = Vec::with_capacity(n);
    for i in 0..n {
        let mut v: *const OrtValue = ptr::null();
        check(api, (api.KernelContext_GetInput)(ctx, i, &mut v)).map_err(fail)?;
        if v.is_null() {
            return Err(fail(format!("input {i} is missing")));
        }
        let shape = tensor_shape(api, v, K::OP_TYPE, i)?;
        let len = shape.iter().product();
        datas.push(data_of(api, v as *mut OrtValue, len, K::OP_TYPE)?);
        shapes.push(shape);
    }
    let refs: Vec<&[usize]> = shapes.iter().map(|s| s.as_slice()).collect();
    let out_shapes = inst.kernel.output_shapes(&refs)?;
    let mut outs: Vec<&mut [f32]> = Vec::with_capacity(out_shapes.len());
    for (j, s) in out_shapes.iter().enumerate() {
        let dims: Vec<i64> = s.iter().map(|&d| d as i64).collect();
        let mut v = ptr::null_mut();
        check(
            api,
            (api.KernelContext_GetOutput)(ctx, j, dims.as_ptr(), dims.len(), &mut v),
        )
        .map_err(fail)?;
        outs.push(data_of(api, v, s.iter().product(), K::OP_TYPE)?);
    }
    let views: Vec<TensorView> = shapes
        .iter()
        .zip(&datas)
        .map(|(s, d)| TensorView { shape: s, data: d })
        .collect();
    inst.kernel.compute(&views, &mut outs)
}

unsafe extern "system" fn compute_kernel<K: Kernel>(
    kernel: *mut c_void,
    ctx: *mut OrtKernelContext,
) -> OrtStatusPtr {
    let inst = &*(kernel as *const Instance<K>);
    ffi_guard(inst.api, K::OP_TYPE, || compute::<K>(inst, ctx))
}

unsafe extern "system" fn destroy_kernel<K: Kernel>(kernel: *mut c_void) {
    if !kernel.is_null() {
        let _ = catch_unwind(AssertUnwindSafe(|| {
            drop(Box::from_raw(kernel as *mut Instance<K>))
        }));
    }
}

/// The descriptor of op `K`, for the domain version the kernels implement.
///
/// onnxruntime keeps one schema per op name, whose since-version is its first kernel's, and
/// matches kernels against that, not against the version the model imports: a model importing
/// `ai.phasornet` version 2, or not importing it at all, still gets these kernels, and the C API
/// shows a kernel nothing of the model's imports. Hosts that must refuse such models check the
/// imports themselves, as `phasor-runtime` does.
fn describe<K: Kernel>() -> PluginOp {
    // SAFETY: every field of OrtCustomOp is a u32 or an Option of a function pointer; all-zero is
    // version 0 with every callback absent. Fields past version 17 stay absent.
    let mut base: OrtCustomOp = unsafe { std::mem::zeroed() };
    base.version = API_VERSION;
    base.GetName = Some(get_name);
    base.GetExecutionProviderType = Some(get_ep);
    base.GetInputType = Some(get_type);
    base.GetInputTypeCount = Some(input_count);
    base.GetOutputType = Some(get_type);
    base.GetOutputTypeCount = Some(output_count);
    base.GetInputCharacteristic = Some(required);
    base.GetOutputCharacteristic = Some(required);
    base.GetInputMemoryType = Some(memory_type);
    base.GetVariadicInputMinArity = Some(one);
    base.GetVariadicInputHomogeneity = Some(one);
    base.GetVariadicOutputMinArity = Some(one);
    base.GetVariadicOutputHomogeneity = Some(one);
    base.CreateKernelV2 = Some(create_kernel::<K>);
    base.KernelComputeV2 = Some(compute_kernel::<K>);
    base.KernelDestroy = Some(destroy_kernel::<K>);
    base.GetStartVersion = Some(domain_version);
    base.GetEndVersion = Some(domain_version);
    PluginOp {
        base,
        name: CString::new(K::OP_TYPE).expect("op names have no NUL"),
        inputs: K::NUM_INPUTS,
        outputs: K::NUM_OUTPUTS,
    }
}

struct Ops(Vec<&'static PluginOp>);
// SAFETY: the descriptors are immutable after construction and only read by onnxruntime.
unsafe impl Sync for Ops {}
unsafe impl Send for Ops {}

fn ops() -> &'static Ops {
    static OPS: OnceLock<Ops> = OnceLock::new();
    OPS.get_or_init(|| {
        struct Descriptors(Vec<&'static PluginOp>);
        impl Registrar for Descriptors {
            type Error = std::convert::Infallible;
            fn add<K: Kernel>(&mut self) -> Result<(), Self::Error> {
                self.0.push(Box::leak(Box::new(describe::<K>())));
                Ok(())
            }
        }
        let mut ops = Descriptors(Vec::new());
        let Ok(()) = register_all(&mut ops);
        Ops(ops.0)
    })
}

unsafe fn register(api: &'static OrtApi, options: *mut OrtSessionOptions) -> Result<(), OpError> {
    let fail = |m: String| OpError::new("RegisterCustomOps", m);
    let name = CString::new(DOMAIN).expect("domain has no NUL");
    let mut domain = ptr::null_mut();
    check(api, (api.CreateCustomOpDomain)(name.as_ptr(), &mut domain)).map_err(fail)?;
    for op in &ops().0 {
        check(api, (api.CustomOpDomain_Add)(domain, &op.base)).map_err(fail)?;
    }
    // The domain is leaked on purpose: onnxruntime keeps pointing at it for every session made
    // with these options, and never tells the library when they are gone.
    check(api, (api.AddCustomOpDomain)(options, domain)).map_err(fail)
}

/// The entry point onnxruntime calls when a host registers this library.
///
/// # Safety
/// Called by onnxruntime with valid session options and API base.
#[no_mangle]
pub unsafe extern "C" fn RegisterCustomOps(
    options: *mut OrtSessionOptions,
    api_base: *const OrtApiBase,
) -> *mut OrtStatus {
    if api_base.is_null() || options.is_null() {
        return ptr::null_mut();
    }
    let base = &*api_base;
    let api = (base.GetApi)(API_VERSION);
    if api.is_null() {
        // API 1 exists in every onnxruntime, and CreateStatus is its first entry.
        let v1 = (base.GetApi)(1);
        if v1.is_null() {
            return ptr::null_mut();
        }
        let version = CStr::from_ptr((base.GetVersionString)())
            .to_string_lossy()
            .into_owned();
        let msg = format!("libphasornet_ops needs onnxruntime 1.17 or newer (C API {API_VERSION}); this host is onnxruntime {version}");
        return status(&*v1, OrtErrorCode::ORT_FAIL, &msg).0;
    }
    let api: &'static OrtApi = &*api;
    ffi_guard(api, "RegisterCustomOps", || register(api, options)).0
}
