//! Mesh file formats: OBJ and PLY (ASCII, binary little- and big-endian), by file extension.
//! (Being written; see the io helper task.)

use std::path::Path;

use super::Mesh;
use crate::error::Result;

/// What a loader did beyond producing the mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Triangles dropped because they repeat a vertex (e.g. PLY strip restarts, degenerate faces).
    pub dropped_triangles: usize,
    /// Polygons with more than three corners, fan-triangulated.
    pub triangulated_polygons: usize,
}

pub fn load(_path: &Path) -> Result<(Mesh, LoadReport)> {
    todo!()
}

pub fn save(_mesh: &Mesh, _path: &Path) -> Result<()> {
    todo!()
}
