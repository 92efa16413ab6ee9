//! What the two onnxruntime adapters (in-process through `ort`, and the plugin) share below ort's
//! safe API: reading a node's attributes through the C API's `OrtKernelInfo`.
//!
//! onnxruntime answers "absent" and "present with another type" with the same error status, and
//! truncates nothing only when the string's length is used. The reader tells the two apart by
//! probing the other attribute types, so a wrong type is an error and never silently the default.

use std::ffi::{c_char, CStr, CString};
use std::ptr;

use ort_sys::{OrtApi, OrtKernelInfo, OrtStatusPtr};

/// An error message out of a status, releasing it.
///
/// # Safety
/// `s` is a status returned by `api`, or null.
pub unsafe fn check(api: &OrtApi, s: OrtStatusPtr) -> Result<(), String> {
    if s.0.is_null() {
        return Ok(());
    }
    let msg = CStr::from_ptr((api.GetErrorMessage)(s.0))
        .to_string_lossy()
        .into_owned();
    (api.ReleaseStatus)(s.0);
    Err(msg)
}

/// The attributes of the node a kernel is created for.
pub struct InfoAttrs<'a> {
    api: &'a OrtApi,
    info: *const OrtKernelInfo,
}

impl<'a> InfoAttrs<'a> {
    /// # Safety
    /// `info` is the kernel info onnxruntime passed to kernel creation, valid while this lives.
    pub unsafe fn new(api: &'a OrtApi, info: *const OrtKernelInfo) -> InfoAttrs<'a> {
        InfoAttrs { api, info }
    }

    /// A scalar attribute through one of the C API's typed getters.
    fn scalar<T: Default>(
        &self,
        name: &CStr,
        getter: unsafe extern "system" fn(
            *const OrtKernelInfo,
            *const c_char,
            *mut T,
        ) -> OrtStatusPtr,
    ) -> Result<T, String> {
        let mut v = T::default();
        unsafe { check(self.api, getter(self.info, name.as_ptr(), &mut v)) }.map(|()| v)
    }

    /// The whole string, embedded NUL bytes included (onnxruntime reports its length).
    fn get_string(&self, name: &CStr) -> Result<String, String> {
        let get = self.api.KernelInfoGetAttribute_string;
        let mut size = 0usize;
        unsafe {
            check(
                self.api,
                get(self.info, name.as_ptr(), ptr::null_mut(), &mut size),
            )?;
            let mut buf = vec![0u8; size.max(1)];
            check(
                self.api,
                get(
                    self.info,
                    name.as_ptr(),
                    buf.as_mut_ptr() as *mut c_char,
                    &mut size,
                ),
            )?;
            // `size` counts the terminating NUL
            buf.truncate(size.saturating_sub(1).min(buf.len()));
            String::from_utf8(buf).map_err(|_| "is not UTF-8".to_string())
        }
    }

    fn has_tensor(&self, name: &CStr) -> bool {
        unsafe {
            let mut alloc = ptr::null_mut();
            if check(
                self.api,
                (self.api.GetAllocatorWithDefaultOptions)(&mut alloc),
            )
            .is_err()
            {
                return false;
            }
            let mut value = ptr::null_mut();
            let found = check(
                self.api,
                (self.api.KernelInfoGetAttribute_tensor)(
                    self.info,
                    name.as_ptr(),
                    alloc,
                    &mut value,
                ),
            )
            .is_ok();
            if !value.is_null() {
                (self.api.ReleaseValue)(value);
            }
            found
        }
    }

    /// Whether an array getter reads the attribute (asking only for its length).
    fn has_array<T>(
        &self,
        name: &CStr,
        getter: unsafe extern "system" fn(
            *const OrtKernelInfo,
            *const c_char,
            *mut T,
            *mut usize,
        ) -> OrtStatusPtr,
    ) -> bool {
        let mut n = 0usize;
        unsafe {
            check(
                self.api,
                getter(self.info, name.as_ptr(), ptr::null_mut(), &mut n),
            )
        }
        .is_ok()
    }

    /// The ONNX type name of an attribute that is present, as far as the C API can tell.
    fn type_of(&self, name: &CStr) -> Option<&'static str> {
        let api = self.api;
        if self.scalar(name, api.KernelInfoGetAttribute_float).is_ok() {
            Some("FLOAT")
        } else if self.scalar(name, api.KernelInfoGetAttribute_int64).is_ok() {
            Some("INT")
        } else if self.get_string(name).is_ok() {
            Some("STRING")
        } else if self.has_tensor(name) {
            // before FLOATS: onnxruntime also reads a float tensor as a float array
            Some("TENSOR")
        } else if self.has_array(name, api.KernelInfoGetAttributeArray_int64)
            || self.has_array(name, api.KernelInfoGetAttributeArray_float)
        {
            // onnxruntime reads either array type as the other
            Some("INTS or FLOATS")
        } else {
            None
        }
    }

    /// Turns a failed typed read into absent (`Ok(None)`) or a wrong-type error.
    fn failed<T>(&self, name: &CStr, want: &str, message: String) -> Result<Option<T>, String> {
        match self.type_of(name) {
            Some(found) => Err(phasor_ops::wrong_type(found, want)),
            // onnxruntime's wording for a node without the attribute (1.17 to 1.32)
            None if message.contains("No attribute with name") => Ok(None),
            None => Err(format!("cannot be read as {want} (onnxruntime: {message})")),
        }
    }
}

fn c_name(name: &str) -> Result<CString, String> {
    CString::new(name).map_err(|_| "name contains a NUL byte".to_string())
}

impl phasor_ops::Attrs for InfoAttrs<'_> {
    fn float(&self, name: &str) -> Result<Option<f32>, String> {
        let c = c_name(name)?;
        match self.scalar(&c, self.api.KernelInfoGetAttribute_float) {
            Ok(v) => Ok(Some(v)),
            Err(m) => self.failed(&c, "FLOAT", m),
        }
    }

    fn int(&self, name: &str) -> Result<Option<i64>, String> {
        let c = c_name(name)?;
        match self.scalar(&c, self.api.KernelInfoGetAttribute_int64) {
            Ok(v) => Ok(Some(v)),
            Err(m) => self.failed(&c, "INT", m),
        }
    }

    fn string(&self, name: &str) -> Result<Option<String>, String> {
        let c = c_name(name)?;
        match self.get_string(&c) {
            Ok(v) => Ok(Some(v)),
            Err(m) if m == "is not UTF-8" => Err(m),
            Err(m) => self.failed(&c, "STRING", m),
        }
    }
}
