//! The rules of [`SimplifyOptions`], in one place: the C ABI, the CLI and the pipeline call
//! these and only name the fields their way.

use super::SimplifyOptions;
use crate::mesh::Mesh;
use crate::numeric::edge_key;
use crate::options::{OptionError, non_negative, positive};
use crate::param::{CheckOptions, ParamOptions};

impl SimplifyOptions {
    /// The rules that do not depend on the mesh: a stopping criterion, the ranges of the
    /// limits, the fold guard only in the injective mode, the fold-test sample count.
    pub fn check(&self) -> Result<(), OptionError> {
        if self.target_triangles.is_none() && self.max_error.is_none() && self.max_error_relative.is_none() {
            return Err(OptionError::field(
                "target_triangles",
                " is not set, nor is {max_error} or {max_error_relative}: give at least one stopping criterion",
            ));
        }
        non_negative("max_error", self.max_error)?;
        non_negative("max_error_relative", self.max_error_relative)?;
        let deviation = self.max_normal_deviation_degrees;
        if !(deviation > 0.0 && deviation <= 180.0) {
            return Err(OptionError::value(
                "max_normal_deviation_degrees",
                deviation,
                ": must be in (0, 180]",
            ));
        }
        let quality = self.min_triangle_quality;
        if !(0.0..1.0).contains(&quality) {
            return Err(OptionError::value("min_triangle_quality", quality, ": must be in [0, 1)"));
        }
        // The envelope and slack of the parameterisation it keeps, as `Param::build` takes them.
        ParamOptions { max_abs_d: self.max_abs_d, barycentric_tolerance: self.barycentric_tolerance }
            .validate()?;
        positive("fold_guard", self.fold_guard)?;
        CheckOptions { fold_samples: self.fold_samples, ..Default::default() }.validate()
    }

    /// [`check`](Self::check), then the locks against `mesh`: every locked vertex in range,
    /// every locked edge (either order, duplicates allowed) an edge of some triangle.
    pub fn validate(&self, mesh: &Mesh) -> Result<(), OptionError> {
        self.check()?;
        let n = mesh.vertex_count() as u64;
        let out_of_range = format!(", out of range: the mesh has {n} vertices");
        if let Some(i) = self.locked_vertices.iter().position(|&v| v as u64 >= n) {
            return Err(OptionError::element("locked_vertices", i, self.locked_vertices[i], out_of_range));
        }
        if self.locked_edges.is_empty() {
            return Ok(());
        }
        let pair = |[a, b]: [u32; 2]| format!("({a}, {b})");
        for (i, &[a, b]) in self.locked_edges.iter().enumerate() {
            if a as u64 >= n || b as u64 >= n {
                return Err(OptionError::element("locked_edges", i, pair([a, b]), out_of_range));
            }
            if a == b {
                return Err(OptionError::element(
                    "locked_edges",
                    i,
                    pair([a, b]),
                    ": not an edge (both ends are the same vertex)",
                ));
            }
        }
        let mut edges: Vec<(u32, u32)> = mesh
            .triangles()
            .iter()
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
            .map(|(a, b)| edge_key(a, b))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        for (i, &[a, b]) in self.locked_edges.iter().enumerate() {
            if edges.binary_search(&edge_key(a, b)).is_err() {
                return Err(OptionError::element(
                    "locked_edges",
                    i,
                    pair([a, b]),
                    ": not an edge of the mesh (no triangle has both vertices)",
                ));
            }
        }
        Ok(())
    }
}
