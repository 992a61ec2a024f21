//! Skeletons (paper section 2.1): joints with names, parents and bind (rest) transforms; poses as
//! local rotations plus translations; forward kinematics; the skinning transforms that carry the
//! bind pose to a pose.
//!
//! Conventions (fixed; the C ABI uses them):
//! - A joint's **local** transform is rigid (a unit quaternion rotation, then a translation) and
//!   places the joint in its parent's frame; a root joint's local transform is in world (model)
//!   space. World transforms compose parent-first: `world[j] = world[parent] * local[j]`.
//! - A **pose** gives every joint's local rotation and translation. Most motion sets only the
//!   root's translation; the other joints keep their bind translations (`Pose::bind` then edit).
//! - The **skinning transform** of joint j is `world_pose[j] * world_bind[j]^-1`: it moves a
//!   point bound to j from the bind pose to the pose. A joint whose local transform and whose
//!   ancestors' all equal the bind pose exactly (bitwise) gets exactly the identity, so the bind
//!   pose reproduces the rest mesh bit for bit.
//! - Joints may come in any order (glTF skins list them freely); the parents must form a forest.

use glam::{DMat3, DMat4, DQuat, DVec3};

use crate::error::{Error, Result};

/// A rigid transform: rotate by `rotation` (unit quaternion), then translate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub rotation: DQuat,
    pub translation: DVec3,
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid { rotation: DQuat::IDENTITY, translation: DVec3::ZERO };

    pub fn new(rotation: DQuat, translation: DVec3) -> Rigid {
        Rigid { rotation, translation }
    }

    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// `self * other`: other first, then self.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid {
            rotation: (self.rotation * other.rotation).normalize(),
            translation: self.rotation * other.translation + self.translation,
        }
    }

    pub fn inverse(&self) -> Rigid {
        let r = self.rotation.conjugate();
        Rigid { rotation: r, translation: -(r * self.translation) }
    }

    pub fn to_mat4(&self) -> DMat4 {
        DMat4::from_rotation_translation(self.rotation, self.translation)
    }

    /// The rigid part of an affine matrix: its translation and the rotation nearest its 3×3
    /// block (Gram-Schmidt on the columns, so tiny scales and shears from f32 files vanish).
    /// None when the block is singular, mirrored or not finite.
    pub fn from_mat4(m: &DMat4) -> Option<Rigid> {
        let a = DMat3::from_mat4(*m);
        if !m.is_finite() || a.determinant() <= 1e-12 {
            return None;
        }
        let x = a.x_axis.normalize();
        let y = (a.y_axis - x * x.dot(a.y_axis)).normalize();
        let z = x.cross(y);
        let rotation = DQuat::from_mat3(&DMat3::from_cols(x, y, z)).normalize();
        Some(Rigid { rotation, translation: m.w_axis.truncate() })
    }

    pub fn is_finite(&self) -> bool {
        self.rotation.is_finite() && self.translation.is_finite()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    /// The bind (rest) local transform.
    pub bind: Rigid,
}

/// A pose: every joint's local rotation (unit quaternion) and translation.
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    pub rotations: Vec<DQuat>,
    pub translations: Vec<DVec3>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    joints: Vec<Joint>,
    /// Joint indices, parents before children.
    order: Vec<usize>,
    /// World bind transforms.
    bind_world: Vec<Rigid>,
}

impl Skeleton {
    /// Checks the joints: at least one; parents in range, not themselves, acyclic; finite bind
    /// transforms (rotations are normalised); names unique when not empty.
    pub fn new(mut joints: Vec<Joint>) -> Result<Skeleton> {
        if joints.is_empty() {
            return Err(Error::InvalidArgument("a skeleton needs at least one joint".into()));
        }
        if joints.len() > u16::MAX as usize {
            return Err(Error::TooLarge { what: "joint", count: joints.len() });
        }
        let n = joints.len();
        for (j, joint) in joints.iter_mut().enumerate() {
            if let Some(p) = joint.parent {
                if p >= n {
                    return Err(Error::InvalidArgument(format!(
                        "joint {j} ('{}') has parent {p}, but there are {n} joints",
                        joint.name
                    )));
                }
                if p == j {
                    return Err(Error::InvalidArgument(format!(
                        "joint {j} ('{}') is its own parent",
                        joint.name
                    )));
                }
            }
            // Components near f64::MAX are finite but their squared norm is not (issue 20:
            // (1e308, 1e308, 1e308, 1e308) was accepted, then failed in world transforms).
            joint.bind.rotation = rescaled(joint.bind.rotation);
            if !joint.bind.is_finite() || joint.bind.rotation.length_squared() < 1e-12 {
                return Err(Error::InvalidArgument(format!(
                    "joint {j} ('{}') has a non-finite or zero bind transform",
                    joint.name
                )));
            }
            joint.bind.rotation = joint.bind.rotation.normalize();
        }
        let mut names: Vec<(&str, usize)> = joints
            .iter()
            .enumerate()
            .filter(|(_, j)| !j.name.is_empty())
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(Error::InvalidArgument(format!(
                "joints {} and {} are both named '{}'",
                w[0].1, w[1].1, w[0].0
            )));
        }
        let order = topological_order(&joints)?;
        let mut bind_world = vec![Rigid::IDENTITY; n];
        for &j in &order {
            bind_world[j] = match joints[j].parent {
                Some(p) => bind_world[p].compose(&joints[j].bind),
                None => joints[j].bind,
            };
        }
        Ok(Skeleton { joints, order, bind_world })
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    pub fn len(&self) -> usize {
        self.joints.len()
    }

    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Joint indices with every parent before its children.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    pub fn find(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The joints without a parent.
    pub fn roots(&self) -> impl Iterator<Item = usize> + '_ {
        self.joints.iter().enumerate().filter(|(_, j)| j.parent.is_none()).map(|(i, _)| i)
    }

    pub fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints.iter().enumerate().filter(move |(_, c)| c.parent == Some(j)).map(|(i, _)| i)
    }

    /// World bind transforms.
    pub fn bind_world(&self) -> &[Rigid] {
        &self.bind_world
    }

    /// The bind pose.
    pub fn bind_pose(&self) -> Pose {
        Pose {
            rotations: self.joints.iter().map(|j| j.bind.rotation).collect(),
            translations: self.joints.iter().map(|j| j.bind.translation).collect(),
        }
    }

    /// Checks a pose against this skeleton (lengths, finite values, non-zero rotations) and
    /// returns it with unit rotations.
    pub fn check_pose(&self, pose: &Pose) -> Result<Pose> {
        let n = self.len();
        if pose.rotations.len() != n || pose.translations.len() != n {
            return Err(Error::InvalidArgument(format!(
                "the pose has {} rotations and {} translations for a skeleton of {n} joints",
                pose.rotations.len(),
                pose.translations.len()
            )));
        }
        let mut out = pose.clone();
        for (j, q) in out.rotations.iter_mut().enumerate() {
            *q = rescaled(*q);
            let len2 = q.length_squared();
            if !q.is_finite() || len2 <= 1e-24 {
                return Err(Error::InvalidArgument(format!(
                    "pose rotation {j} ('{}') is not a finite non-zero quaternion",
                    self.joints[j].name
                )));
            }
            // The bind rotation (already unit) is kept bit for bit: the bind pose stays exact.
            if *q != self.joints[j].bind.rotation {
                *q = q.normalize();
            }
        }
        if let Some(j) = out.translations.iter().position(|t| !t.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "pose translation {j} ('{}') is not finite",
                self.joints[j].name
            )));
        }
        Ok(out)
    }

    /// Forward kinematics: every joint's world transform in `pose`.
    pub fn world(&self, pose: &Pose) -> Result<Vec<Rigid>> {
        let pose = self.check_pose(pose)?;
        Ok(self.world_unchecked(&pose))
    }

    pub(crate) fn world_unchecked(&self, pose: &Pose) -> Vec<Rigid> {
        let mut world = vec![Rigid::IDENTITY; self.len()];
        for &j in &self.order {
            let local = Rigid::new(pose.rotations[j], pose.translations[j]);
            world[j] = match self.joints[j].parent {
                Some(p) => world[p].compose(&local),
                None => local,
            };
        }
        world
    }

    /// The skinning transforms of `pose`: `world_pose[j] * world_bind[j]^-1`, exactly the
    /// identity for joints whose chain is at the bind pose.
    pub fn skinning_transforms(&self, pose: &Pose) -> Result<Vec<Rigid>> {
        let pose = self.check_pose(pose)?;
        let world = self.world_unchecked(&pose);
        let mut at_bind = vec![false; self.len()];
        let mut out = vec![Rigid::IDENTITY; self.len()];
        for &j in &self.order {
            let bind = &self.joints[j].bind;
            let same = pose.rotations[j] == bind.rotation && pose.translations[j] == bind.translation;
            at_bind[j] = same && self.joints[j].parent.is_none_or(|p| at_bind[p]);
            if !at_bind[j] {
                out[j] = world[j].compose(&self.bind_world[j].inverse());
            }
        }
        Ok(out)
    }
}

/// Parents before children; an error names a joint on a cycle.
fn topological_order(joints: &[Joint]) -> Result<Vec<usize>> {
    let n = joints.len();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut stack = Vec::new();
    for (j, joint) in joints.iter().enumerate() {
        match joint.parent {
            Some(p) => children[p].push(j),
            None => stack.push(j),
        }
    }
    stack.reverse();
    let mut order = Vec::with_capacity(n);
    while let Some(j) = stack.pop() {
        order.push(j);
        stack.extend(children[j].iter().rev());
    }
    if order.len() < n {
        let mut seen = vec![false; n];
        order.iter().for_each(|&j| seen[j] = true);
        let j = seen.iter().position(|s| !s).unwrap_or(0);
        return Err(Error::InvalidArgument(format!(
            "joint {j} ('{}') is on a parent cycle: the joints must form a tree or a forest",
            joints[j].name
        )));
    }
    Ok(order)
}

/// `q` divided by its largest component when its squared norm overflows (finite components
/// near f64::MAX), so that normalising it gives the rotation it stands for; else `q` unchanged.
fn rescaled(q: DQuat) -> DQuat {
    if q.is_finite() && !q.length_squared().is_finite() {
        let m = q.x.abs().max(q.y.abs()).max(q.z.abs()).max(q.w.abs());
        q / m
    } else {
        q
    }
}
