//! Helpers shared by the ffi modules' unit tests.

use crate::ffi::status::lm_last_error_message;
use crate::mesh::Mesh;

/// The calling thread's last error message.
pub(crate) fn last() -> String {
    unsafe { std::ffi::CStr::from_ptr(lm_last_error_message()) }.to_str().unwrap().to_owned()
}

/// A unit square of two triangles: (0,1,2), (0,2,3).
pub(crate) fn square() -> Mesh {
    let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
    Mesh::new(p.iter().map(|&v| v.into()).collect(), vec![[0, 1, 2], [0, 2, 3]]).unwrap()
}
