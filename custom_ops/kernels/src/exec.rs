//! How every kernel runs: on the kernels' own thread pool, allocating only through fallible
//! reservations, and under a guard that turns a panic into an error, since no unwind may cross
//! into a runtime or a host.

use crate::OpError;

/// An output buffer shared by a kernel's tasks on the pool. Each kernel that shares one gives
/// every task its own elements to write (its SAFETY comments say which), so no two tasks touch
/// the same float.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut(pub(crate) *mut f32);
// SAFETY: the tasks' writes are disjoint, as above
unsafe impl Send for SharedOut {}
unsafe impl Sync for SharedOut {}

impl SharedOut {
    /// The pointer, through a method: a closure that reads the field would capture the raw
    /// pointer alone, which is not `Sync`.
    pub(crate) fn ptr(self) -> *mut f32 {
        self.0
    }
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

/// Zero-fills a runtime's fresh, uninitialised output buffer on the kernels' pool, so that it can
/// be handed to [`Kernel::compute`] as floats. The first touch of a fresh allocation pays its
/// page faults, so this spreads them over every core; a single-threaded fill (or a zeroed `Vec`
/// copied into the runtime's tensor) is a large part of a full-resolution volume's time in tract
/// (docs/performance.md).
pub fn zero_in_pool(
    op: &'static str,
    buf: &mut [std::mem::MaybeUninit<f32>],
) -> Result<(), OpError> {
    use rayon::prelude::*;
    in_pool(op, || {
        buf.par_chunks_mut(1 << 16)
            .for_each(|c| c.fill(std::mem::MaybeUninit::new(0.0)))
    })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_allocation_names_the_op_the_buffer_and_its_bytes() {
        let n = usize::MAX / 2;
        let e = try_zeroed::<f32>("Dwt2", "an output", n).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "ai.phasornet.Dwt2: cannot allocate an output of {n} elements ({} bytes)",
                n as u128 * 4
            )
        );
    }

    #[test]
    fn guarded_turns_a_panic_into_an_error() {
        let r: Result<(), OpError> = guarded("PhaseOnly", || panic!("boom {}", 7));
        assert_eq!(
            r.unwrap_err().to_string(),
            "ai.phasornet.PhaseOnly: internal error: boom 7"
        );
    }
}
