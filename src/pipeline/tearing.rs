//! Tearing of the animated layered model, measured (issue 17): over every frame of the clip,
//! the largest edge stretch (posed length / bind length) of the level-L detail mesh against that
//! of the control mesh, both in the library's own frames (the detail rebuilt by eq 6 on the
//! skinned control) and in the exported `model.glb` as a glTF viewer skins it (its joints,
//! weights and inverse bind matrices as written, linear blending); clips longer than
//! [`MAX_FRAMES`] at every k-th frame. With a template, the
//! template's own mesh playing the same clip is the reference for how the control deforms.

use super::figures::{DetailStretch, TearingFigures, TemplateStretch};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::skin::{
    Clip, GltfModel, LayeredModel, Skeleton, SkinWeights, Skinning, Stretch, StretchMeter, skin_positions,
};

/// Most frames measured: a longer clip is measured at every k-th frame (a 2,752-frame, 120 fps
/// mocap clip at every 5th, 24 fps), which keeps the stage to seconds.
const MAX_FRAMES: usize = 600;

/// A template playing a clip on its own mesh.
pub(crate) struct Reference<'a> {
    pub mesh: &'a Mesh,
    pub skeleton: &'a Skeleton,
    pub weights: &'a SkinWeights,
    pub clip: &'a Clip,
}

pub(crate) struct Tearing {
    /// Every `step`-th frame of the clip was measured (1 unless it has over [`MAX_FRAMES`]).
    pub step: usize,
    pub control: Stretch,
    pub detail: Option<Stretch>,
    pub glb_control: Stretch,
    pub glb_detail: Option<Stretch>,
    pub template: Option<Stretch>,
}

/// Measures `layered` playing `clip`, the read-back `glb` playing its own first clip, and the
/// `reference`, if any.
pub(crate) fn measure(
    layered: &LayeredModel,
    clip: &Clip,
    glb: &GltfModel,
    reference: Option<&Reference>,
) -> Result<Tearing> {
    let triangles = layered.control.triangles();
    let mut control = StretchMeter::new(triangles, layered.control.positions())?;
    let mut detail = match &layered.detail {
        Some(d) => Some(StretchMeter::new(d.triangles(), &d.positions(&layered.control)?)?),
        None => None,
    };
    let step = clip.frames.len().div_ceil(MAX_FRAMES).max(1);
    for pose in clip.frames.iter().step_by(step) {
        let frame = layered.frame(pose)?;
        control.add(&frame.control)?;
        if let (Some(meter), Some(points)) = (detail.as_mut(), frame.detail.as_ref()) {
            meter.add(points)?;
        }
    }

    // model.glb holds the control mesh (split at the atlas seams) and then the detail mesh.
    let detail_vertices = layered.detail.as_ref().map_or(0, |d| d.vertex_count());
    let total = glb.mesh.vertex_count();
    let split = total.checked_sub(detail_vertices).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "model.glb has {total} vertices, fewer than the detail's {detail_vertices}"
        ))
    })? as u32;
    let (mut glb_control_triangles, mut glb_detail_triangles) = (Vec::new(), Vec::new());
    for t in glb.mesh.triangles() {
        match (t.iter().all(|&v| v < split), t.iter().all(|&v| v >= split)) {
            (true, _) => glb_control_triangles.push(*t),
            (_, true) => glb_detail_triangles.push(t.map(|v| v - split)),
            _ => return Err(Error::InvalidArgument("model.glb's meshes share a triangle".into())),
        }
    }
    let rest = glb.mesh.positions();
    let (rest_control, rest_detail) = rest.split_at(split as usize);
    let mut glb_control = StretchMeter::new(&glb_control_triangles, rest_control)?;
    let mut glb_detail = match detail_vertices {
        0 => None,
        _ => Some(StretchMeter::new(&glb_detail_triangles, rest_detail)?),
    };
    let glb_clip =
        glb.clips.first().ok_or_else(|| Error::InvalidArgument("model.glb has no animation".into()))?;
    for pose in glb_clip.frames.iter().step_by(step) {
        let posed: Vec<glam::Vec3> =
            skin_positions(&glb.skeleton, &glb.weights, rest, pose, Skinning::LinearBlend)?
                .iter()
                .map(|v| v.as_vec3())
                .collect();
        let (c, d) = posed.split_at(split as usize);
        glb_control.add(c)?;
        if let Some(meter) = glb_detail.as_mut() {
            meter.add(d)?;
        }
    }

    let template = match reference {
        Some(t) => {
            let mut meter = StretchMeter::new(t.mesh.triangles(), t.mesh.positions())?;
            for pose in t.clip.frames.iter().step_by(step) {
                let posed =
                    skin_positions(t.skeleton, t.weights, t.mesh.positions(), pose, Skinning::LinearBlend)?;
                meter.add(&posed.iter().map(|v| v.as_vec3()).collect::<Vec<_>>())?;
            }
            Some(meter.result())
        }
        None => None,
    };
    Ok(Tearing {
        step,
        control: control.result(),
        detail: detail.map(|m| m.result()),
        glb_control: glb_control.result(),
        glb_detail: glb_detail.map(|m| m.result()),
        template,
    })
}

impl Tearing {
    /// The figures, in the animation stage's report.
    pub(crate) fn figures(&self) -> TearingFigures {
        let detail = match (&self.detail, &self.glb_detail) {
            (Some(d), Some(g)) => Some(DetailStretch {
                detail_stretch_max: d.max,
                detail_stretch_p999: d.p999,
                detail_worst_frame: d.worst_frame * self.step,
                detail_to_control_stretch: d.max / self.control.max,
                glb_detail_stretch_max: g.max,
                glb_detail_to_control_stretch: g.max / self.glb_control.max,
            }),
            _ => None,
        };
        TearingFigures {
            control_stretch_max: self.control.max,
            control_stretch_p999: self.control.p999,
            glb_control_stretch_max: self.glb_control.max,
            stretch_frames: self.control.frames,
            stretch_frame_step: self.step,
            detail,
            template: self.template.as_ref().map(|t| TemplateStretch {
                template_stretch_p999: t.p999,
                control_to_template_stretch_p999: self.control.p999 / t.p999,
            }),
        }
    }
}
