//! layermesh: captured 3D surface shape to layered animation models (skeleton, control mesh,
//! displacement map), after Hilton, Starck & Collins, "From 3D Shape Capture to Animated Models".
//!
//! This crate is the safe Rust library; `include/layermesh.h` is its C ABI (module `ffi`).

pub mod demo;
pub mod displacement;
pub mod error;
pub mod files;
pub mod fit;
pub mod hull;
pub mod mesh;

pub use error::{Error, Result};
pub use mesh::Mesh;
pub mod metro;
pub mod numeric;
pub mod options;
pub mod parallel;
pub mod pipeline;
pub mod progress;
pub mod render;
mod sampling;
pub mod spatial;

#[doc(hidden)]
pub mod ffi;
pub mod param;
pub mod simplify;
pub mod skin;
/// Fixtures shared with the integration tests (one file, `tests/common/fixtures.rs`).
#[cfg(test)]
#[path = "../tests/common/fixtures.rs"]
pub(crate) mod test_fixtures;
