//! Small numerical building blocks shared by the stages: union-find, the undirected edge key,
//! sparse symmetric systems solved by conjugate gradients, and similarity transforms with the
//! 4x4 symmetric eigen solver behind them. Nothing here knows about meshes or the paper.

pub mod similarity;
mod sparse;
mod union_find;

pub use similarity::Similarity;
pub(crate) use similarity::symmetric_eigen;
pub(crate) use sparse::{Csr, conjugate_gradients};
pub(crate) use union_find::UnionFind;

/// The undirected edge (a, b) as the pair (smaller, larger): one key for both directions.
#[inline]
pub(crate) fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}
