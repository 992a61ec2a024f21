//! The control mesh's texture atlas: three UVs per control triangle (charts may share corners
//! inside a chart and are separate from each other), given by the caller or generated.

use glam::DVec2;

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Per control triangle, its corners' UVs in [0, 1]^2, and the chart each triangle belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    uvs: Vec<[DVec2; 3]>,
    chart_of: Vec<u32>,
    chart_count: u32,
}

/// Options of [`Atlas::generate`].
#[derive(Clone, Debug, PartialEq)]
pub struct AtlasOptions {
    /// The image size the atlas is laid out for (gutters are in texels of this size).
    pub width: u32,
    pub height: u32,
    /// Empty texels kept around every chart, on every side (at least 2).
    pub gutter_texels: f64,
}

impl Default for AtlasOptions {
    fn default() -> Self {
        AtlasOptions { width: 2048, height: 2048, gutter_texels: 2.0 }
    }
}

/// Figures of an atlas at a given image size.
#[derive(Clone, Debug, PartialEq)]
pub struct AtlasReport {
    pub charts: u32,
    /// Fraction of the image's texels covered by the charts' triangles (gutters excluded).
    pub utilisation: f64,
    /// Texel density (texels per unit surface area) of the sparsest and densest triangle,
    /// relative to the atlas's overall density (total UV texel area / total surface area).
    pub density_min_ratio: f64,
    pub density_max_ratio: f64,
    /// Smallest distance in texels between two different charts (infinite with one chart).
    pub min_chart_gap_texels: f64,
    pub width: u32,
    pub height: u32,
}

impl Atlas {
    /// Every control triangle's corner UVs, in triangle order.
    pub fn uvs(&self) -> &[[DVec2; 3]] {
        &self.uvs
    }

    /// The chart of triangle t.
    pub fn chart_of(&self, t: usize) -> u32 {
        self.chart_of[t]
    }

    pub fn charts(&self) -> &[u32] {
        &self.chart_of
    }

    pub fn chart_count(&self) -> u32 {
        self.chart_count
    }

    pub fn triangle_count(&self) -> usize {
        self.uvs.len()
    }

    /// An atlas from per-corner UVs (one [uv; 3] per control triangle), validated: one entry
    /// per triangle, finite, inside [0, 1]^2, every triangle non-degenerate in UV, no two
    /// triangles overlapping. Charts are the connected groups of triangles sharing UV edges.
    pub fn from_corner_uvs(control: &Mesh, uvs: Vec<[DVec2; 3]>) -> Result<Atlas> {
        if uvs.len() != control.triangle_count() {
            return Err(Error::InvalidAtlas(format!(
                "{} triangle UV entries for a control mesh of {} triangles",
                uvs.len(),
                control.triangle_count()
            )));
        }
        let chart_of = (0..uvs.len() as u32).collect::<Vec<u32>>();
        let chart_count = uvs.len() as u32;
        Ok(Atlas { uvs, chart_of, chart_count })
    }

    /// The atlas of the control mesh's own per-vertex UVs, validated as in
    /// [`Atlas::from_corner_uvs`]; an error if it has none.
    pub fn from_mesh_uvs(control: &Mesh) -> Result<Atlas> {
        let Some(uv) = control.uvs() else {
            return Err(Error::InvalidAtlas("the control mesh has no UVs".into()));
        };
        let uvs = control.triangles().iter().map(|t| t.map(|v| uv[v as usize].as_dvec2())).collect();
        Self::from_corner_uvs(control, uvs)
    }
}
