//! Skeletons, motion, skins and the animated layered model through the C ABI (paper sections
//! 2.1 and 3): LmSkeleton (joints: names, parents, bind transforms), LmMotion (a clip of poses of
//! its own skeleton, from BVH or glTF, retargetable), LmSkin (a skeleton, a control mesh and its
//! weights: given, automatic by bone heat, or from a glTF skin), LmDetail (the detail layer over
//! a control mesh: exact through a parameterisation, or level k from a displacement map),
//! posing, animating and .glb export.
//!
//! **Poses** are passed as `rotations`: 4 doubles per joint, a unit quaternion x, y, z, w
//! (normalised on input; non-finite or zero is LM_STATUS_INVALID_ARGUMENT), the joint's local
//! rotation (relative to its parent; a root's in world space), and `translations`: 3 doubles per
//! joint, the local translation, or NULL for the bind translations (most motion moves the
//! root only: pass the bind translations with the root's changed). The bind pose skins to the
//! rest mesh bit for bit.

use std::ffi::{CString, c_char};
use std::path::Path;

use glam::{DQuat, DVec3, Vec3};

use super::args::{alloc, copy_out, read_path, require_aligned, require_capacity, require_out, write_out};
use super::displacement::LmAtlas;
use super::guard::{entry, infallible};
use super::handle;
use super::mesh::LmMesh;
use super::options::{Versioned, report_size, write_report};
use super::param::LmParam;
use super::status::{FfiError, LmStatus};
use crate::error::Error;
use crate::mesh::Mesh;
use crate::skin::{
    Clip, Detail, HeatOptions, LayeredExport, LayeredModel, MapLayer, Pose, RetargetOptions, Rigid, Skeleton,
    SkinWeights, Skinning, WeightFormat, bone_heat, read_bvh, read_gltf_model, retarget,
};

/// Skinning method (lm_skin_pose, lm_animate_frame): linear blend.
pub const LM_SKINNING_LINEAR: u32 = 0;
/// Skinning method: dual quaternion (keeps volume under twist).
pub const LM_SKINNING_DUAL_QUATERNION: u32 = 1;

/// A skeleton: joints with names, parents and bind (rest) local transforms. Opaque; create
/// with lm_skeleton_create or lm_skeleton_load, or get one from lm_motion_skeleton or
/// lm_skin_skeleton; free with lm_skeleton_destroy. Immutable and thread-safe.
pub struct LmSkeleton {
    pub(crate) skeleton: Skeleton,
    names: Vec<CString>,
}

/// A motion clip: a pose of its skeleton per frame at a fixed frame time. Opaque; from
/// lm_motion_load or lm_motion_retarget; free with lm_motion_destroy.
pub struct LmMotion {
    skeleton: Skeleton,
    clip: Clip,
}

/// A skin: skeleton, control mesh at the bind pose, and at most 4 weights per vertex. Opaque;
/// from lm_skin_create, lm_skin_create_automatic or lm_skin_load; free with lm_skin_destroy.
pub struct LmSkin {
    model: LayeredModel,
}

/// The detail layer over a control mesh, ready to be rebuilt on any deformation of it. Opaque;
/// from lm_detail_from_param or lm_detail_from_image; free with lm_detail_destroy.
pub struct LmDetail {
    detail: Detail,
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<LmSkeleton>();
    send_sync::<LmMotion>();
    send_sync::<LmSkin>();
    send_sync::<LmDetail>();
};

impl LmSkeleton {
    fn new(skeleton: Skeleton) -> LmSkeleton {
        let names = skeleton
            .joints()
            .iter()
            .map(|j| CString::new(j.name.replace('\0', "?")).unwrap_or_default())
            .collect();
        LmSkeleton { skeleton, names }
    }
}

/// What lm_skin_create and lm_skin_load repaired in the weights they were given.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmWeightRepairs {
    /// Set to sizeof(LmWeightRepairs) before the call.
    pub size: u32,
    /// Written as 0.
    pub reserved0: u32,
    /// Vertices whose weights did not sum to 1 (within 1e-6) and were rescaled.
    pub renormalized: u64,
    /// Vertices with more than 4 positive influences, cut to the 4 largest (lm_skin_load
    /// reads 4 per vertex, so 0 there).
    pub truncated: u64,
    /// The same joint given twice for one vertex, merged.
    pub merged_duplicates: u64,
    /// The smallest and largest weight sum given (1 when there were no vertices).
    pub min_sum: f64,
    pub max_sum: f64,
    /// lm_skin_load: vertices merged by welding (0 without weld).
    pub welded_vertices: u64,
}
unsafe impl Versioned for LmWeightRepairs {
    const MIN_SIZE: usize = std::mem::size_of::<LmWeightRepairs>();
}

fn repairs_report(r: &crate::skin::WeightRepairs, welded: usize) -> LmWeightRepairs {
    LmWeightRepairs {
        size: 0,
        reserved0: 0,
        renormalized: r.renormalized as u64,
        truncated: r.truncated as u64,
        merged_duplicates: r.merged_duplicates as u64,
        min_sum: r.min_sum,
        max_sum: r.max_sum,
        welded_vertices: welded as u64,
    }
}

/// Reads `n` records of `N` doubles; all finite.
///
/// # Safety
/// When `n > 0` and `ptr` is non-NULL, `ptr` must point to `n * N` doubles.
unsafe fn read_f64n<const N: usize>(
    ptr: *const f64,
    n: usize,
    name: &str,
) -> Result<Vec<[f64; N]>, FfiError> {
    if n == 0 {
        return Ok(Vec::new());
    }
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    require_aligned(ptr as *mut f64, name)?;
    let total = n
        .checked_mul(N)
        .filter(|&t| t <= isize::MAX as usize / 8)
        .ok_or_else(|| FfiError::invalid(format!("{name}: {n} records overflow")))?;
    // SAFETY: the caller's array of n * N doubles (contract above), aligned (checked).
    let flat = unsafe { std::slice::from_raw_parts(ptr, total) };
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        return Err(FfiError::invalid(format!("{name}[{i}] is not finite")));
    }
    let mut out = alloc(n, name)?;
    out.extend(flat.chunks_exact(N).map(|c| std::array::from_fn(|k| c[k])));
    Ok(out)
}

/// A pose of `skeleton` from the caller's arrays (translations NULL: the bind translations).
///
/// # Safety
/// `rotations` must hold 4 doubles per joint, `translations` NULL or 3 per joint.
unsafe fn read_pose(
    skeleton: &Skeleton,
    rotations: *const f64,
    translations: *const f64,
) -> Result<Pose, FfiError> {
    let n = skeleton.len();
    let r = unsafe { read_f64n::<4>(rotations, n, "rotations")? };
    let mut pose = skeleton.bind_pose();
    pose.rotations = r.iter().map(|q| DQuat::from_xyzw(q[0], q[1], q[2], q[3])).collect();
    if !translations.is_null() {
        pose.translations = unsafe { read_f64n::<3>(translations, n, "translations")? }
            .iter()
            .map(|t| DVec3::from_array(*t))
            .collect();
    }
    Ok(skeleton.check_pose(&pose)?)
}

/// Writes rigid transforms as 4 + 3 doubles per joint.
///
/// # Safety
/// `out_rotations` must hold 4 * n doubles and `out_translations` 3 * n (n = transforms).
unsafe fn write_rigids(transforms: &[(DQuat, DVec3)], out_rotations: *mut f64, out_translations: *mut f64) {
    for (j, (q, t)) in transforms.iter().enumerate() {
        for (k, v) in [q.x, q.y, q.z, q.w].into_iter().enumerate() {
            unsafe { out_rotations.add(4 * j + k).write(v) };
        }
        for (k, v) in t.to_array().into_iter().enumerate() {
            unsafe { out_translations.add(3 * j + k).write(v) };
        }
    }
}

fn outputs(out_rotations: *mut f64, out_translations: *mut f64) -> Result<(), FfiError> {
    require_out(out_rotations, "out_rotations")?;
    require_out(out_translations, "out_translations")?;
    require_aligned(out_rotations, "out_rotations")?;
    require_aligned(out_translations, "out_translations")
}

fn extension(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

fn read_file(path: &Path) -> Result<Vec<u8>, FfiError> {
    Ok(crate::files::read(path)?)
}

/// A skeleton and its clips from a .bvh, .glb or .gltf file.
fn load_motion_file(path: &Path) -> Result<(Skeleton, Vec<Clip>), FfiError> {
    let name = path.display().to_string();
    let bytes = read_file(path)?;
    match extension(path).as_str() {
        "bvh" => {
            let (skeleton, clip, _) = read_bvh(&bytes, &name)?;
            Ok((skeleton, vec![clip]))
        }
        "glb" | "gltf" => {
            let model = read_gltf_model(&bytes, &name, Some(path.parent().unwrap_or(Path::new(""))))?;
            Ok((model.skeleton, model.clips))
        }
        other => Err(Error::Unsupported(format!(
            "{name}: unsupported skeleton file (.{other}); expected .bvh, .glb or .gltf"
        ))
        .into()),
    }
}

/// Creates a skeleton from arrays.
///
/// - `parents`: per joint the parent index, or -1 for a root; the parents must form a tree or
///   a forest (any order).
/// - `names`: per joint a NUL-terminated UTF-8 name (unique when not empty), or NULL for no
///   names (joints are then named "joint_<i>").
/// - `bind_rotations`: 4 doubles per joint (x, y, z, w), the bind local rotation;
///   `bind_translations`: 3 doubles per joint, the bind local translation.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (no joints, a parent out of range
/// or on a cycle, duplicate names, non-finite values, a zero quaternion), _OUT_OF_MEMORY,
/// _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_create(
    joint_count: usize,
    parents: *const i32,
    names: *const *const c_char,
    bind_rotations: *const f64,
    bind_translations: *const f64,
    out_skeleton: *mut *mut LmSkeleton,
) -> LmStatus {
    entry("lm_skeleton_create", || {
        require_out(out_skeleton, "out_skeleton")?;
        if joint_count == 0 || joint_count > u16::MAX as usize {
            return Err(FfiError::invalid(format!("joint_count {joint_count} must be in 1..=65535")));
        }
        if parents.is_null() {
            return Err(FfiError::null("parents"));
        }
        require_aligned(parents as *mut i32, "parents")?;
        // SAFETY: the caller's array of joint_count int32 values.
        let parents = unsafe { std::slice::from_raw_parts(parents, joint_count) };
        let r = unsafe { read_f64n::<4>(bind_rotations, joint_count, "bind_rotations")? };
        let t = unsafe { read_f64n::<3>(bind_translations, joint_count, "bind_translations")? };
        let mut joints = alloc(joint_count, "joints")?;
        for j in 0..joint_count {
            let name = if names.is_null() {
                format!("joint_{j}")
            } else {
                // SAFETY: the caller's array of joint_count string pointers.
                let p = unsafe { *names.add(j) };
                if p.is_null() {
                    return Err(FfiError::null(&format!("names[{j}]")));
                }
                unsafe { std::ffi::CStr::from_ptr(p) }
                    .to_str()
                    .map_err(|_| FfiError::invalid(format!("names[{j}] is not valid UTF-8")))?
                    .to_string()
            };
            let parent = match parents[j] {
                -1 => None,
                p if p >= 0 => Some(p as usize),
                p => {
                    return Err(FfiError::invalid(format!(
                        "parents[{j}] is {p}: must be -1 or a joint index"
                    )));
                }
            };
            let q = DQuat::from_xyzw(r[j][0], r[j][1], r[j][2], r[j][3]);
            joints.push(crate::skin::Joint { name, parent, bind: Rigid::new(q, DVec3::from_array(t[j])) });
        }
        let skeleton = Skeleton::new(joints)?;
        unsafe { write_out(out_skeleton, handle::into_raw(LmSkeleton::new(skeleton))) };
        Ok(())
    })
}

/// Loads a skeleton: a BVH file's hierarchy (bind = OFFSETs, no rotation) or a glTF file's
/// skins[0] joints (bind from the inverse bind matrices), chosen by the extension (.bvh, .glb,
/// .gltf). Returns LM_STATUS_OK, _NULL_ARGUMENT, _IO, _PARSE (with the line or element),
/// _UNSUPPORTED, _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_load(
    path: *const c_char,
    out_skeleton: *mut *mut LmSkeleton,
) -> LmStatus {
    entry("lm_skeleton_load", || {
        require_out(out_skeleton, "out_skeleton")?;
        let path = unsafe { read_path(path, "path")? };
        let (skeleton, _) = load_motion_file(&path)?;
        unsafe { write_out(out_skeleton, handle::into_raw(LmSkeleton::new(skeleton))) };
        Ok(())
    })
}

/// Releases a skeleton; NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_destroy(skeleton: *mut LmSkeleton) {
    infallible((), || unsafe { handle::destroy(skeleton) })
}

/// The number of joints (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_joint_count(skeleton: *const LmSkeleton) -> usize {
    infallible(0, || unsafe { handle::borrow(skeleton, "skeleton") }.map_or(0, |s| s.skeleton.len()))
}

/// Joint `joint`'s parent: its index, -1 for a root, -2 for NULL or `joint` out of range.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_joint_parent(skeleton: *const LmSkeleton, joint: usize) -> i32 {
    infallible(-2, || match unsafe { handle::borrow(skeleton, "skeleton") } {
        Ok(s) => s.skeleton.joints().get(joint).map_or(-2, |j| j.parent.map_or(-1, |p| p as i32)),
        Err(_) => -2,
    })
}

/// Joint `joint`'s name (UTF-8, owned by the skeleton, valid while it lives), or NULL for NULL
/// or `joint` out of range.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_joint_name(skeleton: *const LmSkeleton, joint: usize) -> *const c_char {
    infallible(std::ptr::null(), || match unsafe { handle::borrow(skeleton, "skeleton") } {
        Ok(s) => s.names.get(joint).map_or(std::ptr::null(), |n| n.as_ptr()),
        Err(_) => std::ptr::null(),
    })
}

/// Forward kinematics: every joint's world transform in a pose (see the module conventions;
/// `rotations` NULL: the bind pose). Writes 4 doubles (x, y, z, w) per joint to
/// `out_rotations` and 3 per joint to `out_translations`, each joint_count records.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skeleton_world(
    skeleton: *const LmSkeleton,
    rotations: *const f64,
    translations: *const f64,
    out_rotations: *mut f64,
    out_translations: *mut f64,
) -> LmStatus {
    entry("lm_skeleton_world", || {
        let s = unsafe { handle::borrow(skeleton, "skeleton")? };
        outputs(out_rotations, out_translations)?;
        let pose = if rotations.is_null() {
            s.skeleton.bind_pose()
        } else {
            unsafe { read_pose(&s.skeleton, rotations, translations)? }
        };
        let world: Vec<(DQuat, DVec3)> =
            s.skeleton.world(&pose)?.iter().map(|r| (r.rotation, r.translation)).collect();
        unsafe { write_rigids(&world, out_rotations, out_translations) };
        Ok(())
    })
}

/// Loads a motion clip with its own skeleton: a BVH file's motion, or a glTF file's
/// animations[`clip_index`] (sampled at its smallest key interval), by extension. `clip_index`
/// must be 0 for BVH. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (no such clip),
/// _IO, _PARSE (with the line or element), _UNSUPPORTED, _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_load(
    path: *const c_char,
    clip_index: usize,
    out_motion: *mut *mut LmMotion,
) -> LmStatus {
    entry("lm_motion_load", || {
        require_out(out_motion, "out_motion")?;
        let path = unsafe { read_path(path, "path")? };
        let (skeleton, mut clips) = load_motion_file(&path)?;
        if clip_index >= clips.len() {
            return Err(FfiError::invalid(format!(
                "{}: clip_index {clip_index}, but the file has {} clips",
                path.display(),
                clips.len()
            )));
        }
        let clip = clips.swap_remove(clip_index);
        unsafe { write_out(out_motion, handle::into_raw(LmMotion { skeleton, clip })) };
        Ok(())
    })
}

/// Releases a motion; NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_destroy(motion: *mut LmMotion) {
    infallible((), || unsafe { handle::destroy(motion) })
}

/// Frames in the clip (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_frame_count(motion: *const LmMotion) -> usize {
    infallible(0, || unsafe { handle::borrow(motion, "motion") }.map_or(0, |m| m.clip.frames.len()))
}

/// Seconds between frames (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_frame_time(motion: *const LmMotion) -> f64 {
    infallible(0.0, || unsafe { handle::borrow(motion, "motion") }.map_or(0.0, |m| m.clip.frame_time))
}

/// A new handle to the clip's skeleton. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_skeleton(
    motion: *const LmMotion,
    out_skeleton: *mut *mut LmSkeleton,
) -> LmStatus {
    entry("lm_motion_skeleton", || {
        let m = unsafe { handle::borrow(motion, "motion")? };
        require_out(out_skeleton, "out_skeleton")?;
        unsafe { write_out(out_skeleton, handle::into_raw(LmSkeleton::new(m.skeleton.clone()))) };
        Ok(())
    })
}

/// Frame `frame`'s pose: local rotations (4 doubles per joint) and translations (3 per joint)
/// of the clip's skeleton. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (frame out of
/// range), _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_pose(
    motion: *const LmMotion,
    frame: usize,
    out_rotations: *mut f64,
    out_translations: *mut f64,
) -> LmStatus {
    entry("lm_motion_pose", || {
        let m = unsafe { handle::borrow(motion, "motion")? };
        outputs(out_rotations, out_translations)?;
        let pose = m.clip.frames.get(frame).ok_or_else(|| {
            FfiError::invalid(format!(
                "frame {frame} is out of range: the clip has {} frames",
                m.clip.frames.len()
            ))
        })?;
        let locals: Vec<(DQuat, DVec3)> =
            pose.rotations.iter().copied().zip(pose.translations.iter().copied()).collect();
        unsafe { write_rigids(&locals, out_rotations, out_translations) };
        Ok(())
    })
}

/// Retargets a clip onto `target` (see the library documentation of skin::retarget):
/// `map_source_names` and `map_target_names` (each `map_count` NUL-terminated names, or both
/// NULL with map_count 0 to guess the map from the humanoid structure and the names);
/// `scale` multiplies the root's motion (0: the ratio of leg lengths). Returns LM_STATUS_OK,
/// _NULL_ARGUMENT, _INVALID_ARGUMENT (a name not in its skeleton, a joint mapped twice, no
/// humanoid structure to guess from, a bad scale), _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_motion_retarget(
    motion: *const LmMotion,
    target: *const LmSkeleton,
    map_source_names: *const *const c_char,
    map_target_names: *const *const c_char,
    map_count: usize,
    scale: f64,
    out_motion: *mut *mut LmMotion,
) -> LmStatus {
    entry("lm_motion_retarget", || {
        let m = unsafe { handle::borrow(motion, "motion")? };
        let t = unsafe { handle::borrow(target, "target")? };
        require_out(out_motion, "out_motion")?;
        let map = if map_count == 0 {
            None
        } else {
            if map_source_names.is_null() || map_target_names.is_null() {
                return Err(FfiError::null("map_source_names or map_target_names"));
            }
            let read = |names: *const *const c_char, which: &str, i: usize| -> Result<String, FfiError> {
                // SAFETY: the caller's array of map_count string pointers.
                let p = unsafe { *names.add(i) };
                let path = unsafe { read_path(p, &format!("{which}[{i}]"))? };
                Ok(path.to_string_lossy().into_owned())
            };
            let mut pairs = alloc(map_count, "map")?;
            for i in 0..map_count {
                pairs.push((
                    read(map_source_names, "map_source_names", i)?,
                    read(map_target_names, "map_target_names", i)?,
                ));
            }
            Some(pairs)
        };
        // 0 (or -0) selects the ratio of leg lengths.
        let scale = if scale == 0.0 { None } else { Some(scale) };
        let options = RetargetOptions { map, scale, ..Default::default() };
        options
            .validate()
            .map_err(|e| FfiError::invalid(format!("{e}, or 0 for the ratio of leg lengths")))?;
        let (clip, _) = retarget(&m.skeleton, &m.clip, &t.skeleton, &options)?;
        unsafe { write_out(out_motion, handle::into_raw(LmMotion { skeleton: t.skeleton.clone(), clip })) };
        Ok(())
    })
}

fn method(value: u32) -> Result<Skinning, FfiError> {
    match value {
        LM_SKINNING_LINEAR => Ok(Skinning::LinearBlend),
        LM_SKINNING_DUAL_QUATERNION => Ok(Skinning::DualQuaternion),
        v => Err(FfiError::invalid(format!(
            "skinning method {v} is unknown: LM_SKINNING_LINEAR (0) or LM_SKINNING_DUAL_QUATERNION (1)"
        ))),
    }
}

fn give_skin(
    out: *mut *mut LmSkin,
    skeleton: Skeleton,
    control: Mesh,
    weights: SkinWeights,
) -> Result<(), FfiError> {
    let model = LayeredModel::new(skeleton, control, weights, Skinning::LinearBlend)?;
    unsafe { write_out(out, handle::into_raw(LmSkin { model })) };
    Ok(())
}

/// Creates a skin: `skeleton`, the control mesh `control` at the bind pose, and per vertex 4
/// joint indices (`joints`, uint32) and 4 weights (`weights`, float), i.e. 4 * vertex_count of
/// each. Weights must be finite and non-negative with a positive sum per vertex; they are
/// renormalised to sum to 1, and duplicates merged (joints of zero weights are ignored), which
/// `out_report` (may be NULL; set its size) counts. Returns LM_STATUS_OK, _NULL_ARGUMENT,
/// _INVALID_ARGUMENT, _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_create(
    skeleton: *const LmSkeleton,
    control: *const LmMesh,
    joints: *const u32,
    weights: *const f32,
    out_skin: *mut *mut LmSkin,
    out_report: *mut LmWeightRepairs,
) -> LmStatus {
    entry("lm_skin_create", || {
        let s = unsafe { handle::borrow(skeleton, "skeleton")? };
        let c = unsafe { handle::borrow(control, "control")? };
        require_out(out_skin, "out_skin")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let n = c.mesh.vertex_count();
        let j = unsafe { super::args::read_u32s(joints, n, 4, "joints", "vertex count")? };
        if weights.is_null() {
            return Err(FfiError::null("weights"));
        }
        require_aligned(weights as *mut f32, "weights")?;
        // SAFETY: the caller's array of 4 * vertex_count floats.
        let w = unsafe { std::slice::from_raw_parts(weights, 4 * n) };
        let slots_j: Vec<[u32; 4]> = j.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        let slots_w: Vec<[f64; 4]> =
            w.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]].map(f64::from)).collect();
        let (weights, repairs) = SkinWeights::from_slots(&slots_j, &slots_w, s.skeleton.len())?;
        give_skin(out_skin, s.skeleton.clone(), c.mesh.clone(), weights)?;
        unsafe { write_report(out_report, size, repairs_report(&repairs, 0)) };
        Ok(())
    })
}

/// Creates a skin with automatic weights by bone-heat diffusion (Baran and Popovic 2007; see
/// the library documentation of skin::heat): the skeleton must be placed inside the control
/// mesh at the bind pose. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (no bone of
/// positive length, non-finite result), _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_create_automatic(
    skeleton: *const LmSkeleton,
    control: *const LmMesh,
    out_skin: *mut *mut LmSkin,
) -> LmStatus {
    entry("lm_skin_create_automatic", || {
        let s = unsafe { handle::borrow(skeleton, "skeleton")? };
        let c = unsafe { handle::borrow(control, "control")? };
        require_out(out_skin, "out_skin")?;
        let (weights, _) = bone_heat(&c.mesh, &s.skeleton, &HeatOptions::default())?;
        give_skin(out_skin, s.skeleton.clone(), c.mesh.clone(), weights)
    })
}

/// Loads a skinned glTF model (.glb/.gltf): the mesh in its bind pose, skins[0]'s skeleton and
/// its JOINTS_0/WEIGHTS_0, repaired (weights renormalised; `out_report` counts it). With
/// `weld` non-zero, vertices at identical positions are merged first (glTF meshes are split at
/// UV seams), each keeping the weights of its first copy. Returns LM_STATUS_OK,
/// _NULL_ARGUMENT, _IO, _PARSE (with the element), _UNSUPPORTED, _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_load(
    path: *const c_char,
    weld: i32,
    out_skin: *mut *mut LmSkin,
    out_report: *mut LmWeightRepairs,
) -> LmStatus {
    entry("lm_skin_load", || {
        require_out(out_skin, "out_skin")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let path = unsafe { read_path(path, "path")? };
        let (mesh, weights, skeleton, repairs, welded) = load_skin_file(&path, weld != 0)?;
        give_skin(out_skin, skeleton, mesh, weights)?;
        unsafe { write_report(out_report, size, repairs_report(&repairs, welded)) };
        Ok(())
    })
}

/// A skinned glTF file's mesh (welded when asked, weights following their first copy).
pub(crate) fn load_skin_file(
    path: &Path,
    weld: bool,
) -> Result<(Mesh, SkinWeights, Skeleton, crate::skin::WeightRepairs, usize), Error> {
    let name = path.display().to_string();
    let bytes = crate::files::read(path)?;
    let model = read_gltf_model(&bytes, &name, Some(path.parent().unwrap_or(Path::new(""))))?;
    if !weld {
        return Ok((model.mesh, model.weights, model.skeleton, model.repairs, 0));
    }
    let (welded, report) = model.mesh.weld(0.0)?;
    Ok((
        welded,
        model.weights.select(&report.first_members()),
        model.skeleton,
        model.repairs,
        report.merged_vertices,
    ))
}

/// Releases a skin; NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_destroy(skin: *mut LmSkin) {
    infallible((), || unsafe { handle::destroy(skin) })
}

/// The control mesh's vertex count (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_vertex_count(skin: *const LmSkin) -> usize {
    infallible(0, || unsafe { handle::borrow(skin, "skin") }.map_or(0, |s| s.model.control.vertex_count()))
}

/// New handles to the skin's skeleton and bind-pose control mesh (either output may be NULL
/// if not wanted). Returns LM_STATUS_OK, _NULL_ARGUMENT, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_parts(
    skin: *const LmSkin,
    out_skeleton: *mut *mut LmSkeleton,
    out_control: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_skin_parts", || {
        let s = unsafe { handle::borrow(skin, "skin")? };
        if !out_skeleton.is_null() {
            unsafe { write_out(out_skeleton, handle::into_raw(LmSkeleton::new(s.model.skeleton.clone()))) };
        }
        if !out_control.is_null() {
            unsafe { write_out(out_control, handle::into_raw(LmMesh { mesh: s.model.control.clone() })) };
        }
        Ok(())
    })
}

/// The weights: per vertex 4 joint indices and 4 weights (largest first, unused slots 0),
/// `capacity_vertices` >= lm_skin_vertex_count. Returns LM_STATUS_OK, _NULL_ARGUMENT,
/// _INVALID_ARGUMENT (misaligned), _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_copy_weights(
    skin: *const LmSkin,
    out_joints: *mut u32,
    out_weights: *mut f32,
    capacity_vertices: usize,
) -> LmStatus {
    entry("lm_skin_copy_weights", || {
        let s = unsafe { handle::borrow(skin, "skin")? };
        require_out(out_joints, "out_joints")?;
        require_out(out_weights, "out_weights")?;
        require_aligned(out_joints, "out_joints")?;
        require_aligned(out_weights, "out_weights")?;
        let inf = s.model.weights.influences();
        require_capacity(capacity_vertices, inf.len(), "out_joints/out_weights", "vertices")?;
        let j: Vec<u32> = inf.iter().flat_map(|i| i.joints.map(u32::from)).collect();
        let w: Vec<f32> = inf.iter().flat_map(|i| i.weights.map(|x| x as f32)).collect();
        unsafe { copy_out(out_joints, &j) };
        unsafe { copy_out(out_weights, &w) };
        Ok(())
    })
}

fn write_positions(out: *mut f32, capacity_floats: usize, positions: &[Vec3]) -> Result<(), FfiError> {
    require_out(out, "out_positions")?;
    require_aligned(out, "out_positions")?;
    require_capacity(capacity_floats, positions.len().saturating_mul(3), "out_positions", "floats")?;
    let flat: Vec<f32> = positions.iter().flat_map(|p| p.to_array()).collect();
    unsafe { copy_out(out, &flat) };
    Ok(())
}

/// Skins the control mesh into a pose (module conventions): writes xyz per control vertex to
/// `out_positions` (capacity >= 3 * lm_skin_vertex_count floats). `method`: LM_SKINNING_*.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT, _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_skin_pose(
    skin: *const LmSkin,
    rotations: *const f64,
    translations: *const f64,
    method: u32,
    out_positions: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_skin_pose", || {
        let s = unsafe { handle::borrow(skin, "skin")? };
        let method = self::method(method)?;
        require_capacity(out_capacity_floats, 3 * s.model.control.vertex_count(), "out_positions", "floats")?;
        let pose = unsafe { read_pose(&s.model.skeleton, rotations, translations)? };
        let posed = s.model.pose_control_with(&pose, method)?;
        write_positions(out_positions, out_capacity_floats, posed.positions())
    })
}

/// The exact detail layer: the points of `param` (the detail mesh's vertices) with the detail
/// mesh `detail`'s triangles (the mesh the parameterisation was built from). Returns
/// LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (vertex counts differ), _OUT_OF_MEMORY,
/// _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_from_param(
    param: *const LmParam,
    detail: *const LmMesh,
    out_detail: *mut *mut LmDetail,
) -> LmStatus {
    entry("lm_detail_from_param", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let d = unsafe { handle::borrow(detail, "detail")? };
        require_out(out_detail, "out_detail")?;
        if d.mesh.vertex_count() != p.param.points().len() {
            return Err(FfiError::invalid(format!(
                "detail has {} vertices, the parameterisation {} points",
                d.mesh.vertex_count(),
                p.param.points().len()
            )));
        }
        let detail = Detail::from_param(&p.param, d.mesh.triangles().to_vec())?;
        unsafe { write_out(out_detail, handle::into_raw(LmDetail { detail })) };
        Ok(())
    })
}

/// The level-`level` detail layer from a displacement image over `atlas` (width * height
/// floats, row 0 at the top), over `control`. Returns LM_STATUS_OK, _NULL_ARGUMENT,
/// _INVALID_ARGUMENT, _INVALID_ATLAS, _OUT_OF_MEMORY, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_from_image(
    control: *const LmMesh,
    atlas: *const LmAtlas,
    values: *const f32,
    width: u32,
    height: u32,
    level: u32,
    out_detail: *mut *mut LmDetail,
) -> LmStatus {
    entry("lm_detail_from_image", || {
        let c = unsafe { handle::borrow(control, "control")? };
        let a = unsafe { handle::borrow(atlas, "atlas")? };
        require_out(out_detail, "out_detail")?;
        let v = unsafe { image_values(values, width, height)? };
        let detail = Detail::from_image(&c.mesh, &a.atlas, v, width, height, level)?;
        unsafe { write_out(out_detail, handle::into_raw(LmDetail { detail })) };
        Ok(())
    })
}

/// # Safety
/// `values` must be NULL or hold width * height floats.
unsafe fn image_values<'a>(values: *const f32, width: u32, height: u32) -> Result<&'a [f32], FfiError> {
    if values.is_null() {
        return Err(FfiError::null("values"));
    }
    require_aligned(values as *mut f32, "values")?;
    if width == 0 || height == 0 || width > 32768 || height > 32768 {
        return Err(FfiError::invalid(format!("image size {width} x {height} must be in 1..=32768 each")));
    }
    // SAFETY: the caller's width * height floats.
    Ok(unsafe { std::slice::from_raw_parts(values, width as usize * height as usize) })
}

/// Releases a detail layer; NULL is a no-op.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_destroy(detail: *mut LmDetail) {
    infallible((), || unsafe { handle::destroy(detail) })
}

/// The detail's vertex count (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_vertex_count(detail: *const LmDetail) -> usize {
    infallible(0, || unsafe { handle::borrow(detail, "detail") }.map_or(0, |d| d.detail.vertex_count()))
}

/// The detail's triangle count (0 for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_triangle_count(detail: *const LmDetail) -> usize {
    infallible(0, || unsafe { handle::borrow(detail, "detail") }.map_or(0, |d| d.detail.triangles().len()))
}

/// Copies the detail's triangles (3 uint32 each; capacity >= 3 * lm_detail_triangle_count).
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT, _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_detail_copy_triangles(
    detail: *const LmDetail,
    out: *mut u32,
    out_capacity: usize,
) -> LmStatus {
    entry("lm_detail_copy_triangles", || {
        let d = unsafe { handle::borrow(detail, "detail")? };
        require_out(out, "out")?;
        require_aligned(out, "out")?;
        let flat: Vec<u32> = d.detail.triangles().iter().flatten().copied().collect();
        require_capacity(out_capacity, flat.len(), "out", "values")?;
        unsafe { copy_out(out, &flat) };
        Ok(())
    })
}

/// One animation frame of the layered model: skins the control mesh into the pose (module
/// conventions; `method` LM_SKINNING_*), then rebuilds the detail on it by eq 6 and writes xyz
/// per detail vertex (capacity >= 3 * lm_detail_vertex_count floats). The detail must have been
/// built over the skin's control mesh. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT
/// (another control mesh, a bad pose), _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_animate_frame(
    skin: *const LmSkin,
    detail: *const LmDetail,
    rotations: *const f64,
    translations: *const f64,
    method: u32,
    out_positions: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_animate_frame", || {
        let s = unsafe { handle::borrow(skin, "skin")? };
        let d = unsafe { handle::borrow(detail, "detail")? };
        let method = self::method(method)?;
        require_capacity(out_capacity_floats, 3 * d.detail.vertex_count(), "out_positions", "floats")?;
        let pose = unsafe { read_pose(&s.model.skeleton, rotations, translations)? };
        let posed = s.model.pose_control_with(&pose, method)?;
        let positions = d.detail.positions(&posed)?;
        write_positions(out_positions, out_capacity_floats, &positions)
    })
}

/// Writes a .glb: the skin's skeleton and skinned control mesh; with `detail` (may be NULL)
/// the skinned detail mesh (rebuilt at the bind pose, weights blended from the control's through
/// the parameterisation, cut to 4: the 4 largest less the fifth); with `motion` (may be NULL;
/// poses of the skin's skeleton, e.g. from lm_motion_retarget) the animation; with `atlas` and
/// `map_values` (both NULL or both given: width * height floats) the displacement map as a
/// 16-bit PNG image, the atlas becoming the control mesh's TEXCOORD_0 (referenced from the
/// material's extras, glTF having no displacement slot). The file passes the Khronos glTF
/// validator. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (also a map value NaN or
/// infinite, naming the texel), _INVALID_ATLAS, _IO, _OUT_OF_MEMORY, _INTERNAL. The file is
/// written to a temporary file beside `path` and renamed into place, so `path` never holds a
/// partial file.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_export_gltf(
    path: *const c_char,
    skin: *const LmSkin,
    detail: *const LmDetail,
    motion: *const LmMotion,
    atlas: *const LmAtlas,
    map_values: *const f32,
    map_width: u32,
    map_height: u32,
) -> LmStatus {
    entry("lm_export_gltf", || {
        let path = unsafe { read_path(path, "path")? };
        let s = unsafe { handle::borrow(skin, "skin")? };
        let mut model = s.model.clone();
        if !detail.is_null() {
            let d = unsafe { handle::borrow(detail, "detail")? };
            model = model.with_detail(d.detail.clone())?;
        }
        let clip = if motion.is_null() {
            None
        } else {
            let m = unsafe { handle::borrow(motion, "motion")? };
            if m.skeleton.len() != model.skeleton.len() {
                return Err(FfiError::invalid(format!(
                    "the motion's skeleton has {} joints, the skin's {}: retarget it first (lm_motion_retarget)",
                    m.skeleton.len(),
                    model.skeleton.len()
                )));
            }
            Some(&m.clip)
        };
        let map = match (atlas.is_null(), map_values.is_null()) {
            (true, true) => None,
            (false, false) => {
                let a = unsafe { handle::borrow(atlas, "atlas")? };
                let values = unsafe { image_values(map_values, map_width, map_height)? };
                Some(MapLayer { atlas: &a.atlas, values, width: map_width, height: map_height, step: 0.0 })
            }
            _ => return Err(FfiError::invalid("atlas and map_values must be both NULL or both given")),
        };
        let bytes = model.to_glb(&LayeredExport {
            clip,
            map,
            detail: !detail.is_null(),
            weights: WeightFormat::F32,
        })?;
        crate::files::write_atomic(&path, &bytes)?;
        Ok(())
    })
}
