//! Skinning: the control mesh carried from the bind pose to a pose by its joints.
//!
//! - **Linear blend** (LBS): `v' = sum_i w_i T_i v`, the classic method; it loses volume where
//!   the joints twist or bend far (the "candy wrapper").
//! - **Dual quaternion** (DQS, Kavan et al. 2008): the joints' rigid transforms as unit dual
//!   quaternions, blended linearly (each taken on the hemisphere of the vertex's largest
//!   influence) and normalised, so each vertex moves rigidly and twists keep their volume.
//!
//! Both are computed in the displacement form `v' = v + sum_i w_i (T_i v - v)` with joints at
//! their bind pose (exactly the identity transform, see [`Skeleton::skinning_transforms`])
//! contributing exactly 0, so the bind pose gives back the rest positions bit for bit.

use glam::{DMat3, DQuat, DVec3, Vec3};
use rayon::prelude::*;

use super::skeleton::{Pose, Rigid, Skeleton};
use super::weights::SkinWeights;
use crate::error::{Error, Result};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(u32)]
pub enum Skinning {
    #[default]
    LinearBlend = 0,
    DualQuaternion = 1,
}

/// A joint transform in the forms the two methods use.
#[derive(Clone, Copy)]
struct JointTransform {
    identity: bool,
    matrix: DMat3,
    translation: DVec3,
    /// Unit dual quaternion: real part, dual part.
    real: DQuat,
    dual: DQuat,
}

impl JointTransform {
    fn new(r: &Rigid) -> JointTransform {
        let t = r.translation;
        let dual = DQuat::from_xyzw(t.x, t.y, t.z, 0.0) * r.rotation * 0.5;
        JointTransform {
            identity: *r == Rigid::IDENTITY,
            matrix: DMat3::from_quat(r.rotation),
            translation: t,
            real: r.rotation,
            dual,
        }
    }
}

const CHUNK: usize = 1024;

/// Positions of `rest` skinned into `pose`.
pub fn skin_positions(
    skeleton: &Skeleton,
    weights: &SkinWeights,
    rest: &[Vec3],
    pose: &Pose,
    method: Skinning,
) -> Result<Vec<DVec3>> {
    check_weights(skeleton, weights, rest.len())?;
    skin_checked(skeleton, weights, rest, pose, method)
}

/// One weight entry per vertex, every joint in the skeleton.
fn check_weights(skeleton: &Skeleton, weights: &SkinWeights, vertices: usize) -> Result<()> {
    if weights.len() != vertices {
        return Err(Error::InvalidArgument(format!(
            "{} skin weights for {vertices} vertices",
            weights.len()
        )));
    }
    if let Some(v) = weights.influences().iter().position(|inf| inf.iter().any(|(j, _)| j >= skeleton.len()))
    {
        return Err(Error::InvalidArgument(format!(
            "vertex {v} is weighted to a joint the skeleton ({} joints) does not have",
            skeleton.len()
        )));
    }
    Ok(())
}

/// [`skin_positions`] for weights already checked against the skeleton (lengths, joints).
pub(crate) fn skin_checked(
    skeleton: &Skeleton,
    weights: &SkinWeights,
    rest: &[Vec3],
    pose: &Pose,
    method: Skinning,
) -> Result<Vec<DVec3>> {
    let transforms: Vec<JointTransform> =
        skeleton.skinning_transforms(pose)?.iter().map(JointTransform::new).collect();
    let mut out = vec![DVec3::ZERO; rest.len()];
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
        for (k, o) in chunk.iter_mut().enumerate() {
            let v = c * CHUNK + k;
            let p = rest[v].as_dvec3();
            let inf = &weights.influences()[v];
            *o = p + match method {
                Skinning::LinearBlend => linear_offset(&transforms, inf, p),
                Skinning::DualQuaternion => dual_quaternion_offset(&transforms, inf, p),
            };
        }
    });
    Ok(out)
}

fn linear_offset(transforms: &[JointTransform], inf: &super::Influences, p: DVec3) -> DVec3 {
    let mut offset = DVec3::ZERO;
    for (j, w) in inf.iter() {
        let t = &transforms[j];
        if !t.identity {
            offset += (t.matrix * p + t.translation - p) * w;
        }
    }
    offset
}

fn dual_quaternion_offset(transforms: &[JointTransform], inf: &super::Influences, p: DVec3) -> DVec3 {
    if inf.iter().all(|(j, _)| transforms[j].identity) {
        return DVec3::ZERO;
    }
    let pivot = transforms[inf.joints[0] as usize].real;
    let (mut real, mut dual) = (DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0));
    for (j, w) in inf.iter() {
        let t = &transforms[j];
        let w = if t.real.dot(pivot) < 0.0 { -w } else { w };
        real += t.real * w;
        dual += t.dual * w;
    }
    let len = real.length();
    if len.is_nan() || len <= 1e-12 {
        // Antipodal rotations cancelled: fall back to linear blending.
        return linear_offset(transforms, inf, p);
    }
    let (real, dual) = (real / len, dual / len);
    // The translation of a unit dual quaternion is the vector part of 2 dual conj(real); the
    // part of the blended dual parallel to real only reaches the scalar part.
    let t = dual * real.conjugate() * 2.0;
    real * p + DVec3::new(t.x, t.y, t.z) - p
}

/// The inverse of linear-blend skinning: the rest positions that [`skin_positions`] with
/// [`Skinning::LinearBlend`] carries into `posed` (to move a model posed by its skeleton back
/// to its bind pose, keeping its weights). Per vertex the blended transform
/// `(1 - sum w) I + sum w_i R_i`, `sum w_i t_i` is inverted exactly; where it is singular
/// (antipodal rotations blended) the vertex's largest influence alone is inverted. Returns the
/// positions and how many vertices took that fallback.
pub fn unskin_linear(
    skeleton: &Skeleton,
    weights: &SkinWeights,
    posed: &[Vec3],
    pose: &Pose,
) -> Result<(Vec<Vec3>, usize)> {
    check_weights(skeleton, weights, posed.len())?;
    let transforms = skeleton.skinning_transforms(pose)?;
    let unskinned: Vec<(DVec3, bool)> = posed
        .par_iter()
        .zip(weights.influences().par_iter())
        .map(|(p, inf)| {
            let p = p.as_dvec3();
            let (mut m, mut t, mut sum) = (DMat3::ZERO, DVec3::ZERO, 0.0);
            for (j, w) in inf.iter() {
                m += DMat3::from_quat(transforms[j].rotation) * w;
                t += transforms[j].translation * w;
                sum += w;
            }
            m += DMat3::IDENTITY * (1.0 - sum);
            if m.determinant().abs() > 1e-6 {
                (m.inverse() * (p - t), false)
            } else {
                let main = inf.iter().fold((0, 0.0), |a, (j, w)| if w > a.1 { (j, w) } else { a }).0;
                (transforms[main].inverse().apply(p), true)
            }
        })
        .collect();
    let fallbacks = unskinned.iter().filter(|(_, f)| *f).count();
    let out: Vec<Vec3> = unskinned.iter().map(|(v, _)| v.as_vec3()).collect();
    if let Some(v) = out.iter().position(|v| !v.is_finite()) {
        return Err(Error::InvalidArgument(format!("unskinned vertex {v} is not finite")));
    }
    Ok((out, fallbacks))
}
