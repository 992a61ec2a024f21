//! The collapse loop.

use super::{SimplifyOptions, SimplifyReport};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::param::Param;
use crate::progress::Progress;

/// Simplifies `mesh` by edge collapse; returns the control mesh, the parameterisation of
/// `mesh`'s vertices over it, and the report.
pub fn injective(
    _mesh: &Mesh,
    _options: &SimplifyOptions,
    _progress: Option<&dyn Progress>,
) -> Result<(Mesh, Param, SimplifyReport)> {
    Err(Error::Unsupported("simplify: in progress".into()))
}
