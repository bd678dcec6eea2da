//! What every entry point shares: the thread-local last-error message, the panic barrier, and the
//! pointer checks.

use super::KdrStatus;
use crate::error::{Error, ErrorKind, Result};
use std::cell::{Cell, RefCell};
use std::ffi::{CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

thread_local! {
    /// `None` after a successful call: success then costs no allocation.
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
    /// Whether `LAST_ERROR` holds a message. A success checks this one flag (a plain load)
    /// instead of taking the `RefCell` mutably (two stores and a load on its borrow count) and
    /// storing `None` again: every traced ray or packet is a call.
    static HAS_ERROR: Cell<bool> = const { Cell::new(false) };
    /// How many C intersection filters this thread is inside (a filter may trace, and that
    /// trace may call another filter).
    static IN_FILTER: Cell<u32> = const { Cell::new(0) };
}

/// A C filter's call, for as long as it runs: calls that change a scene are refused on this
/// thread meanwhile, since the trace that called the filter holds its scene shared.
pub(super) struct FilterCall(());

impl FilterCall {
    pub(super) fn enter() -> FilterCall {
        IN_FILTER.with(|n| n.set(n.get() + 1));
        FilterCall(())
    }

    /// `KDR_ERROR_INVALID_STATE` inside a filter.
    pub(super) fn refuse_inside() -> Result<()> {
        if IN_FILTER.with(Cell::get) == 0 {
            return Ok(());
        }
        Err(Error::new(
            ErrorKind::InvalidState,
            "called from an intersection filter, which may trace scenes but not change them",
        ))
    }
}

impl Drop for FilterCall {
    fn drop(&mut self) {
        IN_FILTER.with(|n| n.set(n.get() - 1));
    }
}

/// The message of the last failed call on this thread, or "".
pub(super) fn last_error_ptr() -> *const c_char {
    LAST_ERROR
        .try_with(|e| match &*e.borrow() {
            Some(m) => m.as_ptr(),
            None => c"".as_ptr(),
        })
        .unwrap_or(c"".as_ptr())
}

/// After a success: "" from now on. Inline, so that a success after a success costs the one
/// flag load.
#[inline]
fn clear_last_error() {
    if HAS_ERROR.get() {
        set_last_error(None);
    }
}

fn set_last_error(message: Option<String>) {
    let message = message.map(|m| {
        // A message cannot carry a NUL into C; a path with one is reported with it replaced.
        CString::new(m.replace('\0', "\\0")).unwrap_or_default()
    });
    HAS_ERROR.set(message.is_some());
    // During thread teardown the slot may be gone: then there is nobody left to read it.
    let _ = LAST_ERROR.try_with(|e| *e.borrow_mut() = message);
}

pub(super) fn status_of(kind: ErrorKind) -> KdrStatus {
    match kind {
        ErrorKind::NullPointer => KdrStatus::KDR_ERROR_NULL_POINTER,
        ErrorKind::InvalidArgument => KdrStatus::KDR_ERROR_INVALID_ARGUMENT,
        ErrorKind::InvalidGeometry => KdrStatus::KDR_ERROR_INVALID_GEOMETRY,
        ErrorKind::InvalidState => KdrStatus::KDR_ERROR_INVALID_STATE,
        ErrorKind::OutOfMemory => KdrStatus::KDR_ERROR_OUT_OF_MEMORY,
        ErrorKind::Io => KdrStatus::KDR_ERROR_IO,
        ErrorKind::Parse => KdrStatus::KDR_ERROR_PARSE,
        ErrorKind::Internal => KdrStatus::KDR_ERROR_INTERNAL,
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(no message)"
    }
}

/// Runs the body of the status-returning entry point `function`: maps its error to a status and
/// a message prefixed with `function`, a panic to `KDR_ERROR_INTERNAL`, success to `KDR_OK` and
/// the message "".
pub(super) fn entry(function: &str, body: impl FnOnce() -> Result<()>) -> KdrStatus {
    // The bodies mutate the scene only as their last, infallible step (or through the safe API,
    // which leaves the scene unchanged on error), so state seen after a panic is consistent.
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            clear_last_error();
            KdrStatus::KDR_OK
        }
        Ok(Err(e)) => failed(function, e),
        Err(payload) => panicked(function, payload),
    }
}

/// An entry point's error recorded and mapped to its status: out of line, so that the calls'
/// common path does not set up the message's pieces.
#[cold]
#[inline(never)]
fn failed(function: &str, e: Error) -> KdrStatus {
    let e = e.context(function);
    set_last_error(Some(e.message().to_owned()));
    status_of(e.kind())
}

/// An entry point's panic recorded as `KDR_ERROR_INTERNAL`.
#[cold]
#[inline(never)]
fn panicked(function: &str, payload: Box<dyn std::any::Any + Send>) -> KdrStatus {
    set_last_error(Some(format!(
        "{function}: internal error (panic): {}",
        panic_message(&*payload)
    )));
    KdrStatus::KDR_ERROR_INTERNAL
}

/// For the entry points without a status (`kdr_scene_destroy`): an
/// error or a panic is recorded as the message (there is no status to return, and a panic must
/// not unwind into C); success leaves the message alone.
pub(super) fn entry_void(function: &str, body: impl FnOnce() -> Result<()>) {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => set_last_error(Some(e.context(function).message().to_owned())),
        Err(payload) => set_last_error(Some(format!(
            "{function}: internal error (panic): {}",
            panic_message(&*payload)
        ))),
    }
}

/// `NULL` -> `KDR_ERROR_NULL_POINTER` naming the argument.
#[inline(always)]
pub(super) fn non_null<T>(p: *const T, name: &str) -> Result<()> {
    if p.is_null() {
        Err(null_error(name))
    } else {
        Ok(())
    }
}

/// [`non_null`]'s error, out of line.
#[cold]
#[inline(never)]
fn null_error(name: &str) -> Error {
    Error::new(ErrorKind::NullPointer, format!("{name} is NULL"))
}

/// Array arguments become Rust slices, which need their element type's alignment.
pub(super) fn aligned<T>(p: *const T, name: &str) -> Result<()> {
    if p.is_aligned() {
        Ok(())
    } else {
        Err(Error::invalid_argument(format!(
            "{name} ({p:p}) is not aligned to {} bytes",
            std::mem::align_of::<T>()
        )))
    }
}

/// `NULL` is fine for an empty array; otherwise non-null and aligned.
pub(super) fn array<T>(p: *const T, count: usize, name: &str) -> Result<()> {
    if count == 0 {
        return Ok(());
    }
    non_null(p, name)?;
    aligned(p, name)?;
    if count
        .checked_mul(std::mem::size_of::<T>())
        .is_none_or(|b| b > isize::MAX as usize)
    {
        return Err(Error::invalid_argument(format!(
            "{name}: {count} elements exceed the address space"
        )));
    }
    Ok(())
}

/// Whether `[a, a + a_bytes)` and `[b, b + b_bytes)` share a byte.
pub(super) fn overlap<A, B>(a: *const A, a_bytes: usize, b: *const B, b_bytes: usize) -> bool {
    let (a, b) = (a as usize, b as usize);
    a_bytes != 0 && b_bytes != 0 && a < b.saturating_add(b_bytes) && b < a.saturating_add(a_bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message() -> String {
        // SAFETY: `last_error_ptr` returns a NUL-terminated string, valid until the next call.
        unsafe { std::ffi::CStr::from_ptr(last_error_ptr()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_becomes_internal_with_its_message() {
        let st = entry("kdr_test", || panic!("boom {}", 42));
        assert_eq!(st, KdrStatus::KDR_ERROR_INTERNAL);
        assert_eq!(message(), "kdr_test: internal error (panic): boom 42");
        assert_eq!(entry("kdr_test", || Ok(())), KdrStatus::KDR_OK);
        assert_eq!(message(), "");
        entry_void("kdr_void", || panic!("static str"));
        assert_eq!(message(), "kdr_void: internal error (panic): static str");
    }

    #[test]
    fn errors_map_to_their_status_and_prefix_the_function() {
        let st = entry("kdr_f", || Err(Error::new(ErrorKind::Parse, "bad")));
        assert_eq!(st, KdrStatus::KDR_ERROR_PARSE);
        assert_eq!(message(), "kdr_f: bad");
        // A NUL in a message (e.g. from a path) cannot end the C string early.
        entry("kdr_f", || Err(Error::new(ErrorKind::Io, "a\0b")));
        assert_eq!(message(), "kdr_f: a\\0b");
    }

    #[test]
    fn a_success_clears_the_message_and_calls_without_status_leave_it() {
        entry("kdr_f", || Err(Error::new(ErrorKind::Parse, "bad")));
        // No status to return: the message stays the last failed call's.
        entry_void("kdr_v", || Ok(()));
        assert_eq!(message(), "kdr_f: bad");
        assert_eq!(entry("kdr_g", || Ok(())), KdrStatus::KDR_OK);
        assert_eq!(message(), "");
        // A success after a success only checks the flag; the message stays "".
        assert_eq!(entry("kdr_g", || Ok(())), KdrStatus::KDR_OK);
        assert_eq!(message(), "");
        entry("kdr_h", || panic!("boom"));
        assert!(message().starts_with("kdr_h: internal error (panic): boom"));
        assert_eq!(entry("kdr_g", || Ok(())), KdrStatus::KDR_OK);
        assert_eq!(message(), "");
    }

    #[test]
    fn overlap_is_exact_at_the_edges() {
        let base = 1000 as *const u8;
        assert!(!overlap(base, 16, base.wrapping_add(16), 16));
        assert!(overlap(base, 17, base.wrapping_add(16), 16));
        assert!(!overlap(base, 0, base, 16));
    }
}
