//! Animating the layered model (paper section 3): per frame, the skeleton's pose skins the
//! control mesh, and the captured detail is rebuilt on the deformed control mesh, either
//! (a) exactly, from the parameterisation's (r, alpha, beta, d) of every detail vertex, or
//! (b) at subdivision level k, from the displacement map. Both are eq 6 on the deformed
//! control mesh with its vertex normals recomputed, so the detail rides on the surface.
//!
//! The work that does not depend on the pose (subdividing, reading the map, the detail
//! vertices' parameters) is done once in [`Detail`]; a frame costs the skinning of the control
//! mesh, its vertex normals and one eq 6 evaluation per detail vertex.

use glam::Vec3;
use rayon::prelude::*;

use super::deform::{Skinning, skin_checked};
use super::io::glb::WeightFormat;
use super::motion::Clip;
use super::skeleton::{Pose, Skeleton};
use super::weights::SkinWeights;
use crate::displacement::rebuild::{ImageLookup, face_values_by_vertex};
use crate::displacement::{Atlas, Subdivision};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::param::Param;
use crate::param::mapper::control_corners;

/// One detail vertex over the control mesh: eq 6's (r, alpha, beta, d), or a control vertex
/// carried as it is (`triangle == u32::MAX`, `alpha` holding its index: an unreferenced
/// control vertex of a subdivision).
#[derive(Clone, Copy, Debug, PartialEq)]
struct DetailPoint {
    triangle: u32,
    alpha: f64,
    beta: f64,
    d: f64,
}

/// The detail layer, ready to be rebuilt on any deformation of its control mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Detail {
    points: Vec<DetailPoint>,
    triangles: Vec<[u32; 3]>,
    control_vertices: usize,
    control_triangles: Vec<[u32; 3]>,
}

impl Detail {
    /// The exact detail: every point of `param` (its mesh's vertices, in order) with the detail
    /// mesh's `triangles`.
    pub fn from_param(param: &Param, triangles: Vec<[u32; 3]>) -> Result<Detail> {
        let n = param.points().len();
        if let Some((t, tri)) = triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&v| v as usize >= n))
        {
            return Err(Error::InvalidArgument(format!(
                "detail triangle {t} {tri:?} references a vertex beyond the parameterisation's {n} points"
            )));
        }
        let points = param
            .points()
            .iter()
            .map(|p| DetailPoint { triangle: p.triangle, alpha: p.alpha, beta: p.beta, d: p.d })
            .collect();
        Ok(Detail {
            points,
            triangles,
            control_vertices: param.control().vertex_count(),
            control_triangles: param.control().triangles().to_vec(),
        })
    }

    /// Level-k detail from a displacement image over `atlas` (bilinear, as
    /// [`crate::displacement::rebuild_image`] reads it).
    pub fn from_image(
        control: &Mesh,
        atlas: &Atlas,
        values: &[f32],
        width: u32,
        height: u32,
        level: u32,
    ) -> Result<Detail> {
        let image = ImageLookup::new(control, atlas, values, width, height)?;
        let sub = Subdivision::new(control, level)?;
        let points = sub
            .samples
            .par_iter()
            .enumerate()
            .map(|(v, s)| {
                if s.triangle == u32::MAX {
                    return DetailPoint { triangle: u32::MAX, alpha: v as f64, beta: 0.0, d: 0.0 };
                }
                DetailPoint { triangle: s.triangle, alpha: s.alpha(), beta: s.beta(), d: image.d(s) }
            })
            .collect::<Vec<_>>();
        if let Some(v) = points.iter().position(|p| !p.d.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "displacement at subdivision vertex {v} is not finite"
            )));
        }
        Ok(Detail::from_subdivision(control, sub, points))
    }

    /// Level-k detail from per-face arrays (`samples_per_face(level)` values per control
    /// triangle, lattice order), as [`crate::displacement::rebuild_faces`] reads them.
    pub fn from_faces(control: &Mesh, values: &[f32], level: u32) -> Result<Detail> {
        let (sub, by_vertex) = face_values_by_vertex(control, values, level)?;
        let points = sub
            .samples
            .iter()
            .enumerate()
            .map(|(v, s)| match s.triangle {
                u32::MAX => DetailPoint { triangle: u32::MAX, alpha: v as f64, beta: 0.0, d: 0.0 },
                t => DetailPoint { triangle: t, alpha: s.alpha(), beta: s.beta(), d: by_vertex[v] as f64 },
            })
            .collect();
        Ok(Detail::from_subdivision(control, sub, points))
    }

    fn from_subdivision(control: &Mesh, sub: Subdivision, points: Vec<DetailPoint>) -> Detail {
        Detail {
            points,
            triangles: sub.triangles,
            control_vertices: control.vertex_count(),
            control_triangles: control.triangles().to_vec(),
        }
    }

    pub fn vertex_count(&self) -> usize {
        self.points.len()
    }

    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Checks that `control` has the topology this detail was built over.
    pub fn check_control(&self, control: &Mesh) -> Result<()> {
        if control.vertex_count() != self.control_vertices
            || control.triangles() != self.control_triangles.as_slice()
        {
            return Err(Error::InvalidArgument(format!(
                "the control mesh ({} vertices, {} triangles) is not the one the detail was built over ({} vertices, {} \
                 triangles, same triangle list)",
                control.vertex_count(),
                control.triangle_count(),
                self.control_vertices,
                self.control_triangles.len()
            )));
        }
        Ok(())
    }

    /// The detail vertices over a control mesh of the right topology (its normals recomputed).
    pub fn positions(&self, control: &Mesh) -> Result<Vec<Vec3>> {
        self.check_control(control)?;
        Ok(self.positions_unchecked(control))
    }

    fn positions_unchecked(&self, control: &Mesh) -> Vec<Vec3> {
        let corners = control_corners(control);
        let mut out = vec![Vec3::ZERO; self.points.len()];
        out.par_chunks_mut(4096).zip(self.points.par_chunks(4096)).for_each(|(out, points)| {
            for (o, p) in out.iter_mut().zip(points) {
                *o = if p.triangle == u32::MAX {
                    control.positions()[p.alpha as usize]
                } else {
                    corners[p.triangle as usize].point(p.alpha, p.beta, p.d).as_vec3()
                };
            }
        });
        out
    }

    /// Skin weights for the detail vertices: the control weights of each one's triangle,
    /// blended barycentrically (weights clamped at 0) as [`SkinWeights::blend`] cuts them to four.
    pub fn weights(&self, control_weights: &SkinWeights) -> Result<SkinWeights> {
        if control_weights.len() != self.control_vertices {
            return Err(Error::InvalidArgument(format!(
                "{} control weights for a control mesh of {} vertices",
                control_weights.len(),
                self.control_vertices
            )));
        }
        let influences = self
            .points
            .par_iter()
            .map(|p| {
                if p.triangle == u32::MAX {
                    return control_weights.influences()[p.alpha as usize];
                }
                let [a, b, c] = self.control_triangles[p.triangle as usize];
                let g = 1.0 - p.alpha - p.beta;
                control_weights.blend(&[(a, p.alpha.max(0.0)), (b, p.beta.max(0.0)), (c, g.max(0.0))])
            })
            .collect();
        Ok(SkinWeights::from_influences(influences))
    }
}

/// The layered model: skeleton, skinned control mesh, and optionally the detail over it.
#[derive(Clone, Debug)]
pub struct LayeredModel {
    pub skeleton: Skeleton,
    /// The control mesh at the bind pose.
    pub control: Mesh,
    pub weights: SkinWeights,
    pub skinning: Skinning,
    pub detail: Option<Detail>,
}

/// One animated frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub control: Vec<Vec3>,
    pub detail: Option<Vec<Vec3>>,
}

impl LayeredModel {
    pub fn new(
        skeleton: Skeleton,
        control: Mesh,
        weights: SkinWeights,
        skinning: Skinning,
    ) -> Result<LayeredModel> {
        if weights.len() != control.vertex_count() {
            return Err(Error::InvalidArgument(format!(
                "{} skin weights for a control mesh of {} vertices",
                weights.len(),
                control.vertex_count()
            )));
        }
        if let Some(v) = weights.influences().iter().position(|i| i.iter().any(|(j, _)| j >= skeleton.len()))
        {
            return Err(Error::InvalidArgument(format!(
                "control vertex {v} is weighted to a joint the skeleton ({} joints) does not have",
                skeleton.len()
            )));
        }
        Ok(LayeredModel { skeleton, control, weights, skinning, detail: None })
    }

    pub fn with_detail(mut self, detail: Detail) -> Result<LayeredModel> {
        detail.check_control(&self.control)?;
        self.detail = Some(detail);
        Ok(self)
    }

    /// The control mesh skinned into `pose`.
    pub fn pose_control(&self, pose: &Pose) -> Result<Mesh> {
        self.pose_control_with(pose, self.skinning)
    }

    /// The control mesh skinned into `pose` by `method`.
    pub fn pose_control_with(&self, pose: &Pose, method: Skinning) -> Result<Mesh> {
        // The weights were checked against the skeleton and the mesh in `new`.
        let p = skin_checked(&self.skeleton, &self.weights, self.control.positions(), pose, method)?;
        let positions: Vec<Vec3> = p.iter().map(|v| v.as_vec3()).collect();
        if let Some(i) = positions.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "skinned control vertex {i} is not finite (f32 overflow)"
            )));
        }
        Ok(Mesh::from_valid_parts(positions, self.control.triangles().to_vec()))
    }

    /// Skins the control mesh, then rebuilds the detail on it.
    pub fn frame(&self, pose: &Pose) -> Result<Frame> {
        let control = self.pose_control(pose)?;
        let detail = self.detail.as_ref().map(|d| d.positions_unchecked(&control));
        if let Some(i) = detail.as_ref().and_then(|d| d.iter().position(|v| !v.is_finite())) {
            return Err(Error::InvalidArgument(format!("rebuilt detail vertex {i} is not finite")));
        }
        Ok(Frame { control: control.positions().to_vec(), detail })
    }
}

/// A displacement image to put in an export, over the control mesh's atlas.
#[derive(Clone, Copy, Debug)]
pub struct MapLayer<'a> {
    pub atlas: &'a Atlas,
    /// Row-major d values, row 0 at the top.
    pub values: &'a [f32],
    pub width: u32,
    pub height: u32,
    /// The PNG's quantisation step at least (d units; 0 = the finest the value range allows;
    /// see [`crate::displacement::image::quantisation_with_step`]).
    pub step: f64,
}

/// What [`LayeredModel::to_glb`] writes besides the skeleton and the skinned control mesh.
#[derive(Clone, Copy, Debug, Default)]
pub struct LayeredExport<'a> {
    /// The animation (poses of the model's skeleton).
    pub clip: Option<&'a Clip>,
    /// The displacement map, stored as a 16-bit PNG with the atlas as the control mesh's
    /// TEXCOORD_0 (the control vertices are split where the atlas has seams; the weights follow).
    pub map: Option<MapLayer<'a>>,
    /// Also write the detail mesh (the model's [`Detail`] rebuilt at the bind pose), skinned with
    /// weights blended from the control mesh's through the parameterisation.
    pub detail: bool,
    /// How the skin weights are stored (default f32).
    pub weights: WeightFormat,
}

impl LayeredModel {
    /// A .glb of the layered model: skeleton, skinned control mesh ("control"), optionally the
    /// skinned detail mesh ("detail"), the clip and the displacement map.
    pub fn to_glb(&self, export: &LayeredExport) -> Result<Vec<u8>> {
        use super::io::glb::{ExportImage, ExportMesh, GltfExport, write_glb};
        let (control, control_weights, png) = match &export.map {
            Some(map) => {
                let (mesh, vertices) = split_at_atlas_seams(&self.control, map.atlas)?;
                let image = crate::displacement::image::DisplacementImage {
                    width: map.width,
                    height: map.height,
                    values: map.values.to_vec(),
                };
                if map.values.len() != map.width as usize * map.height as usize || map.values.is_empty() {
                    return Err(Error::InvalidArgument(format!(
                        "displacement image of {} values does not match its size {} x {}",
                        map.values.len(),
                        map.width,
                        map.height
                    )));
                }
                // A NaN would drop out of the value range and be written as code 0 (issue 20).
                if let Some(i) = map.values.iter().position(|d| !d.is_finite()) {
                    let (x, y) = (i % map.width as usize, i / map.width as usize);
                    return Err(Error::InvalidArgument(format!(
                        "displacement image texel ({x}, {y}) (x, y from the top left) is {}; values must be finite",
                        map.values[i]
                    )));
                }
                let q = crate::displacement::image::quantisation_with_step(map.values, None, map.step);
                let png = crate::displacement::image::encode_png(&image, None, q, "displacement")?;
                (mesh, self.weights.select(&vertices), Some((png, q)))
            }
            None => (self.control.clone(), self.weights.clone(), None),
        };
        let detail = match (&self.detail, export.detail) {
            (Some(d), true) => {
                let mesh = Mesh::new(d.positions(&self.control)?, d.triangles().to_vec())?;
                Some((mesh, d.weights(&self.weights)?))
            }
            (None, true) => {
                return Err(Error::InvalidArgument(
                    "export of the detail mesh asked for, but the model has no detail".into(),
                ));
            }
            _ => None,
        };
        let mut meshes = vec![ExportMesh {
            name: "control",
            mesh: &control,
            weights: Some(&control_weights),
            displacement: png.is_some(),
        }];
        if let Some((mesh, weights)) = &detail {
            meshes.push(ExportMesh { name: "detail", mesh, weights: Some(weights), displacement: false });
        }
        let generator = format!("layermesh {}", env!("CARGO_PKG_VERSION"));
        write_glb(&GltfExport {
            skeleton: Some(&self.skeleton),
            meshes,
            clip: export.clip,
            // glTF reads a 16-bit texel as c / 65535: d = offset + (scale * 65535) * that.
            displacement: png.as_ref().map(|(bytes, q)| ExportImage {
                png: bytes,
                offset: q.offset,
                scale: q.scale * 65535.0,
            }),
            generator: &generator,
            weights: export.weights,
        })
    }
}

/// The control mesh with one vertex per (vertex, atlas uv) pair and the uvs attached, and for
/// each new vertex its original.
fn split_at_atlas_seams(control: &Mesh, atlas: &Atlas) -> Result<(Mesh, Vec<u32>)> {
    if atlas.triangle_count() != control.triangle_count() {
        return Err(Error::InvalidAtlas(format!(
            "the atlas has {} triangles, the control mesh {}",
            atlas.triangle_count(),
            control.triangle_count()
        )));
    }
    let mut index = std::collections::HashMap::new();
    let (mut positions, mut uvs, mut original) = (Vec::new(), Vec::new(), Vec::new());
    let mut triangles = Vec::with_capacity(control.triangle_count());
    for (t, tri) in control.triangles().iter().enumerate() {
        let mut out = [0u32; 3];
        for k in 0..3 {
            let uv = atlas.uvs()[t][k].as_vec2();
            let key = (tri[k], uv.x.to_bits(), uv.y.to_bits());
            out[k] = *index.entry(key).or_insert_with(|| {
                positions.push(control.positions()[tri[k] as usize]);
                uvs.push(uv);
                original.push(tri[k]);
                (positions.len() - 1) as u32
            });
        }
        triangles.push(out);
    }
    Ok((Mesh::new(positions, triangles)?.with_uvs(uvs)?, original))
}

/// Moves a skeleton into a reshaped copy of its skin's mesh (a generic model fitted to a scan,
/// paper section 2.2): each joint goes where the similarity that best carries its influenced
/// vertices (least squares, weighted by the skin weights) from `rest` to `fitted` takes it; a
/// joint influencing no vertex follows its parent's similarity. World bind rotations are kept
/// (so the joints' frames stay as the model's rig had them), only positions move; the new
/// local translations follow. Returns the skeleton and the weighted RMS distance between the
/// fitted vertices and their joints' similarities (how far the reshaping is from rigid per
/// joint).
pub fn refit_skeleton(
    skeleton: &Skeleton,
    weights: &SkinWeights,
    rest: &[Vec3],
    fitted: &[Vec3],
) -> Result<(Skeleton, f64)> {
    use crate::numeric::Similarity;
    if rest.len() != weights.len() || fitted.len() != weights.len() {
        return Err(Error::InvalidArgument(format!(
            "{} rest and {} fitted positions for {} weighted vertices",
            rest.len(),
            fitted.len(),
            weights.len()
        )));
    }
    let n = skeleton.len();
    let mut members: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (v, inf) in weights.influences().iter().enumerate() {
        for (j, w) in inf.iter() {
            members[j].push((v, w));
        }
    }
    let mut sims: Vec<Option<Similarity>> = vec![None; n];
    let (mut residual, mut total) = (0.0, 0.0);
    for &j in skeleton.order() {
        let pairs = members[j].iter().map(|&(v, w)| (rest[v].as_dvec3(), fitted[v].as_dvec3(), w));
        sims[j] = if members[j].len() >= 3 { Similarity::fit(pairs, true) } else { None }
            .or_else(|| skeleton.joints()[j].parent.and_then(|p| sims[p]));
        if let Some(s) = &sims[j] {
            for &(v, w) in &members[j] {
                residual += w * (s.apply(rest[v].as_dvec3()) - fitted[v].as_dvec3()).length_squared();
                total += w;
            }
        }
    }
    let world = skeleton.bind_world();
    let moved: Vec<glam::DVec3> = (0..n)
        .map(|j| sims[j].map(|s| s.apply(world[j].translation)).unwrap_or(world[j].translation))
        .collect();
    let joints = skeleton
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let translation = match joint.parent {
                Some(p) => world[p].rotation.conjugate() * (moved[j] - moved[p]),
                None => moved[j],
            };
            super::skeleton::Joint {
                bind: super::skeleton::Rigid::new(joint.bind.rotation, translation),
                ..joint.clone()
            }
        })
        .collect();
    Ok((Skeleton::new(joints)?, if total > 0.0 { (residual / total).sqrt() } else { 0.0 }))
}
