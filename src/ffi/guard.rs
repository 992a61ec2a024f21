//! The entry wrapper every exported function runs in: panics are contained and become
//! LM_STATUS_INTERNAL; errors become a status plus the thread's last error message.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};

use super::status::{FfiError, LM_STATUS_INTERNAL, LM_STATUS_OK, LmStatus, clear_last_error, set_last_error};

fn panic_text(payload: &(dyn Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "unknown panic"
    }
}

/// Runs `body`, mapping its outcome to a status. `AssertUnwindSafe` is sound because nothing
/// the caller passed is mutated before success and outputs are written last.
pub(crate) fn entry(function: &'static str, body: impl FnOnce() -> Result<(), FfiError>) -> LmStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            clear_last_error();
            LM_STATUS_OK
        }
        Ok(Err(e)) => {
            set_last_error(function, &e.message);
            e.status
        }
        Err(payload) => {
            set_last_error(function, &format!("internal error (please report): {}", panic_text(&*payload)));
            LM_STATUS_INTERNAL
        }
    }
}

/// For functions that return a value instead of a status: a panic yields `fallback`.
pub(crate) fn infallible<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::status::LM_STATUS_INVALID_ARGUMENT;
    use crate::ffi::test_support::last;

    #[test]
    fn panics_become_internal_with_a_message() {
        let s = entry("lm_test", || panic!("boom {}", 42));
        assert_eq!(s, LM_STATUS_INTERNAL);
        assert_eq!(last(), "lm_test: internal error (please report): boom 42");
        assert_eq!(entry("lm_test", || Ok(())), LM_STATUS_OK);
        assert_eq!(last(), "");
        let s = entry("lm_test", || Err(FfiError::invalid("bad")));
        assert_eq!((s, last().as_str()), (LM_STATUS_INVALID_ARGUMENT, "lm_test: bad"));
        assert_eq!(infallible(7, || panic!("x")), 7);
    }
}
