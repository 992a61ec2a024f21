//! Retargeting a motion clip from one skeleton onto another (e.g. a CMU BVH clip onto the
//! model's 19-joint skin).
//!
//! **Joint map.** Given as (source name, target name) pairs, or guessed. The guess recognises
//! the humanoid structure of each skeleton, whatever the naming scheme (CMU, Mixamo, Unreal,
//! SMPL, unnamed glTF nodes): hips = the first joint from the root with three or more children;
//! spine = the hips' child with the largest subtree, followed to the chest (the next joint with
//! three or more children); neck and head = the chest's child with the smallest subtree (ties to
//! the chain reaching highest); arms = the chest's two other largest chains, legs = the hips'
//! other two, lowest first. In each limb the upper bone
//! (thigh, upper arm) and the next are the consecutive pair of bones with the largest summed
//! length whose first joint is not at the branching joint (clavicles and CMU's zero-length hip
//! joints are not upper bones). Left and right come from the joint names (`Left`, `L_`, `_l`,
//! `.L`, a leading `L` before a capital, ...) and, when names do not tell, from the rest pose:
//! left = up × forward, up from the hips to the chest, forward from the feet to the toes.
//! Spine and neck chains of different lengths are matched first-to-first, last-to-last and
//! proportionally between.
//!
//! **Motion transfer.** Source and target may have different proportions and rest poses (a
//! T-pose clip on an A-pose model). Let G rotate the source's (up, forward) rest frame onto the
//! target's. For a mapped target joint j (source joint s) with rest world rotation T0_j, the
//! rotation A_j turns j's rest bone direction (towards its mapped descendant, the one reaching
//! highest when several) onto G times the source's rest bone direction. Then at each frame
//! `world_rot_j = G S_s S0_s^-1 G^-1 A_j T0_j`: at the source's rest pose every mapped target
//! bone points as the source's does, and from there it turns as the source turns. Unmapped
//! joints keep their rest local rotation; joints without a mapped descendant use the A of their
//! nearest mapped ancestor. Only rotations transfer, plus the root's motion (see
//! [`RootMotion`]), rotated by G and scaled by the ratio of leg lengths (thigh + shin; or the
//! given scale); bone lengths stay the target's.
//!
//! **Limits.** No foot-contact or self-contact fixing (feet can slide or sink when proportions
//! differ), no finger mapping beyond the hand, twist about a bone is taken from the source as
//! is. Without a recognisable humanoid structure on both sides, a joint map is required, and
//! G is the least-squares rotation between the mapped joints' rest positions.

use glam::{DMat3, DQuat, DVec3};

use super::motion::Clip;
use super::skeleton::{Pose, Rigid, Skeleton};
use crate::error::{Error, Result};
use crate::numeric::Similarity;
use crate::options::{OptionError, positive};

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RetargetOptions {
    /// (source joint name, target joint name) pairs; None: guessed.
    pub map: Option<Vec<(String, String)>>,
    /// Factor on the root's displacement; None: the ratio of leg lengths (or of the mapped
    /// joints' spread without a humanoid structure).
    pub scale: Option<f64>,
    /// Keep the target's feet on the ground (the default): see [`RootMotion`].
    pub root_motion: RootMotion,
}

impl RetargetOptions {
    /// The rule of the options that needs no skeleton: `scale` (when given) finite and > 0.
    /// The joint map's names are checked against the skeletons by [`retarget`].
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        positive("scale", self.scale)
    }
}

/// How the root's motion transfers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RootMotion {
    /// Across the up axis, the source hips' displacement from their rest position (rotated by
    /// G, scaled); along it, the hips' height above the clip's floor (its lowest joint over
    /// all frames), scaled, set above the target's lowest rest joint. Clips whose rest pose
    /// floats (CMU BVH rest hips at y = 0) then stand on the ground.
    #[default]
    Grounded,
    /// The source hips' displacement from their rest position, rotated by G and scaled, in all
    /// three axes.
    Relative,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RetargetReport {
    /// "given" or "structure".
    pub method: &'static str,
    /// (source name, target name) of every mapped pair, in target joint order.
    pub pairs: Vec<(String, String)>,
    pub unmapped_target_joints: Vec<String>,
    pub scale: f64,
    /// The rotation G between the rest frames, in degrees.
    pub frame_rotation_degrees: f64,
    /// How the left/right sides were told apart on each skeleton ("names" or "rest pose").
    pub sides: [&'static str; 2],
}

/// A humanoid's joints by role.
#[derive(Clone, Debug)]
struct Humanoid {
    hips: usize,
    /// From the hips' child to the chest, inclusive.
    spine: Vec<usize>,
    /// From the chest's child to the head.
    neck: Vec<usize>,
    /// Left, right.
    legs: [Limb; 2],
    arms: [Limb; 2],
    up: DVec3,
    forward: DVec3,
    sides: &'static str,
}

#[derive(Clone, Debug)]
struct Limb {
    chain: Vec<usize>,
    /// Index in `chain` of the upper bone's joint.
    upper: usize,
}

impl Limb {
    fn length(&self, pos: &[DVec3]) -> f64 {
        let c = &self.chain;
        let seg = |i: usize| c.get(i + 1).map(|&b| (pos[b] - pos[c[i]]).length()).unwrap_or(0.0);
        seg(self.upper) + seg(self.upper + 1)
    }
}

fn subtree_sizes(s: &Skeleton) -> Vec<usize> {
    let mut size = vec![1usize; s.len()];
    for &j in s.order().iter().rev() {
        if let Some(p) = s.joints()[j].parent {
            size[p] += size[j];
        }
    }
    size
}

/// From `start`, the child with the largest subtree at each step (ties to the smaller index).
fn chain_from(s: &Skeleton, start: usize, size: &[usize]) -> Vec<usize> {
    let mut chain = vec![start];
    let mut at = start;
    while let Some(next) = s.children(at).max_by(|&a, &b| size[a].cmp(&size[b]).then(b.cmp(&a))) {
        chain.push(next);
        at = next;
    }
    chain
}

fn limb(chain: Vec<usize>, base: DVec3, pos: &[DVec3]) -> Option<Limb> {
    let seg = |i: usize| chain.get(i + 1).map(|&b| (pos[b] - pos[chain[i]]).length()).unwrap_or(0.0);
    let scale = (0..chain.len()).map(seg).sum::<f64>();
    let upper = (0..chain.len().saturating_sub(2))
        .filter(|&i| (pos[chain[i]] - base).length() > 1e-3 * scale)
        .max_by(|&a, &b| (seg(a) + seg(a + 1)).total_cmp(&(seg(b) + seg(b + 1))).then(b.cmp(&a)))?;
    Some(Limb { chain, upper })
}

/// +1 left, -1 right, 0 unknown, from a chain's joint names.
fn side_of_names(s: &Skeleton, chain: &[usize]) -> i32 {
    let mut vote = 0i32;
    for &j in chain {
        let name = &s.joints()[j].name;
        let base = name.rsplit([':', '|']).next().unwrap_or(name);
        let lower = base.to_ascii_lowercase();
        let tokens: Vec<&str> =
            lower.split(|c: char| !c.is_ascii_alphanumeric()).filter(|t| !t.is_empty()).collect();
        let capital_after =
            |c: char| base.starts_with(c) && base[1..].starts_with(|x: char| x.is_ascii_uppercase());
        let left = lower.contains("left") || tokens.contains(&"l") || capital_after('L');
        let right = lower.contains("right") || tokens.contains(&"r") || capital_after('R');
        vote += left as i32 - right as i32;
    }
    vote.signum()
}

fn humanoid(s: &Skeleton) -> Option<Humanoid> {
    let pos: Vec<DVec3> = s.bind_world().iter().map(|r| r.translation).collect();
    let size = subtree_sizes(s);
    let mut hips = s.roots().next()?;
    while s.children(hips).count() < 3 {
        hips = s.children(hips).max_by_key(|&c| size[c])?;
    }
    let mut kids: Vec<usize> = s.children(hips).collect();
    kids.sort_by(|&a, &b| size[b].cmp(&size[a]).then(a.cmp(&b)));
    let spine_start = kids[0];
    let mut spine = vec![spine_start];
    let mut chest = spine_start;
    while s.children(chest).count() < 3 {
        chest = s.children(chest).max_by(|&a, &b| size[a].cmp(&size[b]).then(b.cmp(&a)))?;
        spine.push(chest);
    }
    let up = (pos[chest] - pos[hips]).try_normalize()?;
    let lowest =
        |c: usize| chain_from(s, c, &size).iter().map(|&j| pos[j].dot(up)).fold(f64::INFINITY, f64::min);
    let mut legs: Vec<usize> = kids[1..].to_vec();
    legs.sort_by(|&a, &b| lowest(a).total_cmp(&lowest(b)).then(a.cmp(&b)));
    let legs: Vec<Limb> = legs
        .iter()
        .take(2)
        .map(|&c| limb(chain_from(s, c, &size), pos[hips], &pos))
        .collect::<Option<_>>()?;
    // The neck has the smallest subtree (arms carry hands), ties to the chain reaching highest.
    let highest =
        |c: usize| chain_from(s, c, &size).iter().map(|&j| pos[j].dot(up)).fold(f64::NEG_INFINITY, f64::max);
    let mut tops: Vec<usize> = s.children(chest).collect();
    tops.sort_by(|&a, &b| size[a].cmp(&size[b]).then(highest(b).total_cmp(&highest(a))).then(a.cmp(&b)));
    let neck = chain_from(s, tops[0], &size);
    let mut arms: Vec<usize> = tops[1..].to_vec();
    arms.sort_by(|&a, &b| size[b].cmp(&size[a]).then(a.cmp(&b)));
    let arms: Vec<Limb> = arms
        .iter()
        .take(2)
        .map(|&c| limb(chain_from(s, c, &size), pos[chest], &pos))
        .collect::<Option<_>>()?;
    if legs.len() < 2 || arms.len() < 2 {
        return None;
    }
    // Forward: the feet towards the toes (the joint after the foot), across the up axis.
    let mut forward = DVec3::ZERO;
    for l in &legs {
        if let (Some(&foot), Some(&toe)) = (l.chain.get(l.upper + 2), l.chain.get(l.upper + 3)) {
            let d = pos[toe] - pos[foot];
            forward += d - up * d.dot(up);
        }
    }
    // Sides: names, else the rest pose (left = up x forward).
    let (mut legs, mut arms) = (legs, arms);
    let named = |limbs: &[Limb]| (side_of_names(s, &limbs[0].chain), side_of_names(s, &limbs[1].chain));
    let (nl, na) = (named(&legs), named(&arms));
    let sides = if nl.0 * nl.1 == -1 && na.0 * na.1 == -1 {
        if nl.0 < 0 {
            legs.swap(0, 1);
        }
        if na.0 < 0 {
            arms.swap(0, 1);
        }
        // Names fix the sides; forward follows from them if the feet did not give it.
        if forward.length() < 1e-9 {
            let left = pos[legs[0].chain[legs[0].upper]] - pos[legs[1].chain[legs[1].upper]];
            forward = left.cross(up);
        }
        "names"
    } else {
        if forward.length() < 1e-9 {
            return None;
        }
        let left = up.cross(forward);
        for limbs in [&mut legs, &mut arms] {
            let d = pos[limbs[0].chain[limbs[0].upper]] - pos[limbs[1].chain[limbs[1].upper]];
            if d.dot(left) < 0.0 {
                limbs.swap(0, 1);
            }
        }
        "rest pose"
    };
    let forward = (forward - up * forward.dot(up)).try_normalize()?;
    let [l0, l1] = <[Limb; 2]>::try_from(legs).ok()?;
    let [a0, a1] = <[Limb; 2]>::try_from(arms).ok()?;
    Some(Humanoid { hips, spine, neck, legs: [l0, l1], arms: [a0, a1], up, forward, sides })
}

/// Pairs (source, target) by role.
fn role_pairs(src: &Humanoid, tgt: &Humanoid) -> Vec<(usize, usize)> {
    let mut pairs = vec![(src.hips, tgt.hips)];
    let proportional = |s: &[usize], t: &[usize], pairs: &mut Vec<(usize, usize)>| {
        let (m, n) = (s.len() - 1, t.len() - 1);
        for (k, &tj) in t.iter().enumerate() {
            let sk = (k * m + n / 2).checked_div(n).unwrap_or(m);
            pairs.push((s[sk], tj));
        }
    };
    proportional(&src.spine, &tgt.spine, &mut pairs);
    proportional(&src.neck, &tgt.neck, &mut pairs);
    for (s_limbs, t_limbs, ends) in [(&src.legs, &tgt.legs, 4usize), (&src.arms, &tgt.arms, 3)] {
        for (s, t) in s_limbs.iter().zip(t_limbs.iter()) {
            if s.upper > 0 && t.upper > 0 {
                pairs.push((s.chain[s.upper - 1], t.chain[t.upper - 1]));
            }
            for k in 0..ends {
                if let (Some(&a), Some(&b)) = (s.chain.get(s.upper + k), t.chain.get(t.upper + k)) {
                    pairs.push((a, b));
                }
            }
        }
    }
    // One source per target joint (the first role wins).
    let mut seen = std::collections::HashSet::new();
    pairs.retain(|&(_, t)| seen.insert(t));
    pairs
}

fn frame(up: DVec3, forward: DVec3) -> DMat3 {
    DMat3::from_cols(up.cross(forward), up, forward)
}

/// Retargets `clip` (poses of `source`) onto `target`.
pub fn retarget(
    source: &Skeleton,
    clip: &Clip,
    target: &Skeleton,
    options: &RetargetOptions,
) -> Result<(Clip, RetargetReport)> {
    options.validate()?;
    clip.check(source)?;
    let src_h = humanoid(source);
    let tgt_h = humanoid(target);
    let (pairs, method) = match &options.map {
        Some(map) => {
            let mut pairs = Vec::new();
            for (s, t) in map {
                let sj = source.find(s).ok_or_else(|| {
                    Error::InvalidArgument(format!("joint map: the source skeleton has no joint '{s}'"))
                })?;
                let tj = target.find(t).ok_or_else(|| {
                    Error::InvalidArgument(format!("joint map: the target skeleton has no joint '{t}'"))
                })?;
                if pairs.iter().any(|&(_, x)| x == tj) {
                    return Err(Error::InvalidArgument(format!(
                        "joint map: target joint '{t}' is mapped twice"
                    )));
                }
                pairs.push((sj, tj));
            }
            if pairs.is_empty() {
                return Err(Error::InvalidArgument("joint map: no pairs given".into()));
            }
            (pairs, "given")
        }
        None => match (&src_h, &tgt_h) {
            (Some(s), Some(t)) => (role_pairs(s, t), "structure"),
            _ => {
                let which = if src_h.is_none() { "source" } else { "target" };
                return Err(Error::InvalidArgument(format!(
                    "cannot guess a joint map: the {which} skeleton has no recognisable humanoid structure (hips with three \
                     children, a chest with three); give the map"
                )));
            }
        },
    };
    if let Some(&(s, t)) = pairs.iter().find(|&&(s, t)| s >= source.len() || t >= target.len()) {
        return Err(Error::InvalidArgument(format!("joint map pair ({s}, {t}) is out of range")));
    }
    let s_pos: Vec<DVec3> = source.bind_world().iter().map(|r| r.translation).collect();
    let t_pos: Vec<DVec3> = target.bind_world().iter().map(|r| r.translation).collect();

    let (g, auto_scale) = frame_rotation(src_h.as_ref(), tgt_h.as_ref(), &pairs, &s_pos, &t_pos);
    // A given scale was validated; the guessed one is guarded here.
    let scale = options.scale.unwrap_or(auto_scale);
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "the guessed retarget scale {scale} is not a positive number"
        )));
    }
    let up = tgt_h.as_ref().map(|h| h.up).unwrap_or(DVec3::Y);

    let mut source_of = vec![None; target.len()];
    for &(s, t) in &pairs {
        source_of[t] = Some(s);
    }
    let align = alignments(target, &source_of, &s_pos, &t_pos, g, up);
    // The source joint whose motion is the root's: the hips, else the first mapped joint.
    let s_root = src_h.as_ref().map(|h| h.hips).unwrap_or(pairs[0].0);
    let source_worlds: Vec<Vec<Rigid>> =
        clip.frames.iter().map(|p| source.world(p)).collect::<Result<_>>()?;
    let s_up = g.conjugate() * up;
    let transfer = Transfer {
        target,
        source_of: &source_of,
        align: &align,
        g,
        s_rest: source.bind_world(),
        t_rest: target.bind_world(),
        scale,
        up,
        s_up,
        s_root,
        t_hips: tgt_h.as_ref().map(|h| h.hips).unwrap_or_else(|| target.roots().next().unwrap_or(0)),
        t_pos: &t_pos,
        grounded: options.root_motion == RootMotion::Grounded,
        floor: source_worlds.iter().flatten().map(|r| r.translation.dot(s_up)).fold(f64::INFINITY, f64::min),
        t_lowest: t_pos.iter().map(|p| p.dot(up)).fold(f64::INFINITY, f64::min),
    };
    let frames: Vec<Pose> = source_worlds.iter().map(|sw| transfer.frame(sw)).collect();
    let report = RetargetReport {
        method,
        pairs: {
            let mut p: Vec<(usize, usize)> = pairs.clone();
            p.sort_by_key(|&(_, t)| t);
            p.iter()
                .map(|&(s, t)| (source.joints()[s].name.clone(), target.joints()[t].name.clone()))
                .collect()
        },
        unmapped_target_joints: (0..target.len())
            .filter(|&j| source_of[j].is_none())
            .map(|j| target.joints()[j].name.clone())
            .collect(),
        scale,
        frame_rotation_degrees: 2.0 * g.w.abs().min(1.0).acos().to_degrees(),
        sides: [src_h.map(|h| h.sides).unwrap_or("-"), tgt_h.map(|h| h.sides).unwrap_or("-")],
    };
    Ok((Clip { name: clip.name.clone(), frame_time: clip.frame_time, frames }, report))
}

/// G, the rotation from the source's body frame to the target's, and the root scale: from
/// the humanoid structures (up and forward; mean leg lengths) when both have one, else the
/// similarity that best matches the mapped joints' bind positions (with at least 3 pairs).
fn frame_rotation(
    src_h: Option<&Humanoid>,
    tgt_h: Option<&Humanoid>,
    pairs: &[(usize, usize)],
    s_pos: &[DVec3],
    t_pos: &[DVec3],
) -> (DQuat, f64) {
    match (src_h, tgt_h) {
        (Some(s), Some(t)) => {
            let g =
                DQuat::from_mat3(&(frame(t.up, t.forward) * frame(s.up, s.forward).transpose())).normalize();
            let ls = (s.legs[0].length(s_pos) + s.legs[1].length(s_pos)) / 2.0;
            let lt = (t.legs[0].length(t_pos) + t.legs[1].length(t_pos)) / 2.0;
            (g, if ls > 0.0 { lt / ls } else { 1.0 })
        }
        _ => {
            let matched = pairs.iter().map(|&(s, t)| (s_pos[s], t_pos[t], 1.0));
            match Similarity::fit(matched, true) {
                Some(sim) if pairs.len() >= 3 => (sim.rotation, sim.scale),
                _ => (DQuat::IDENTITY, 1.0),
            }
        }
    }
}

/// A_j per target joint, parents first: the rotation taking the target bone towards its
/// highest mapped descendant onto the matching source bone (turned by G); joints without a
/// mapped source or usable bone inherit their parent's.
fn alignments(
    target: &Skeleton,
    source_of: &[Option<usize>],
    s_pos: &[DVec3],
    t_pos: &[DVec3],
    g: DQuat,
    up: DVec3,
) -> Vec<DQuat> {
    let mut align = vec![DQuat::IDENTITY; target.len()];
    let descendants = mapped_descendants(target, source_of);
    for &j in target.order() {
        let inherited = target.joints()[j].parent.map(|p| align[p]).unwrap_or(DQuat::IDENTITY);
        align[j] = inherited;
        let Some(s) = source_of[j] else { continue };
        let best = descendants[j]
            .iter()
            .filter_map(|&d| {
                let dt = t_pos[d] - t_pos[j];
                let ds = s_pos[source_of[d]?] - s_pos[s];
                (dt.length() > 1e-9 && ds.length() > 1e-9).then_some((dt.normalize(), ds.normalize()))
            })
            .max_by(|a, b| a.0.dot(up).total_cmp(&b.0.dot(up)));
        if let Some((dt, ds)) = best {
            align[j] = DQuat::from_rotation_arc(dt, (g * ds).normalize());
        }
    }
    align
}

/// What turns one source frame (world transforms) into a target pose.
struct Transfer<'a> {
    target: &'a Skeleton,
    source_of: &'a [Option<usize>],
    align: &'a [DQuat],
    g: DQuat,
    s_rest: &'a [Rigid],
    t_rest: &'a [Rigid],
    scale: f64,
    /// The target's up, and the same direction in the source's frame.
    up: DVec3,
    s_up: DVec3,
    /// The source joint whose motion is the root's, and the target's hips.
    s_root: usize,
    t_hips: usize,
    /// The target's bind positions.
    t_pos: &'a [DVec3],
    grounded: bool,
    /// The lowest source joint over the clip along `s_up`, and the lowest target bind joint.
    floor: f64,
    t_lowest: f64,
}

impl Transfer<'_> {
    /// Mapped joints take the source's world rotation change (in the target's frame, after
    /// A_j); unmapped ones keep their bind rotation relative to their parent. The roots follow
    /// the source root's translation, scaled, lifted to keep the feet on the floor when
    /// grounded.
    fn frame(&self, sw: &[Rigid]) -> Pose {
        let (target, g, up, scale) = (self.target, self.g, self.up, self.scale);
        let (s_rest, t_rest, s_root) = (self.s_rest, self.t_rest, self.s_root);
        let mut world_rot = vec![DQuat::IDENTITY; target.len()];
        let mut out = target.bind_pose();
        for &j in target.order() {
            let parent = target.joints()[j].parent;
            let parent_rot = parent.map(|p| world_rot[p]).unwrap_or(DQuat::IDENTITY);
            world_rot[j] = match self.source_of[j] {
                Some(s) => (g
                    * sw[s].rotation
                    * s_rest[s].rotation.conjugate()
                    * g.conjugate()
                    * self.align[j]
                    * t_rest[j].rotation)
                    .normalize(),
                None => (parent_rot * target.joints()[j].bind.rotation).normalize(),
            };
            out.rotations[j] = (parent_rot.conjugate() * world_rot[j]).normalize();
        }
        let mut delta = g * (sw[s_root].translation - s_rest[s_root].translation) * scale;
        if self.grounded && self.floor.is_finite() {
            let height = self.t_lowest + scale * (sw[s_root].translation.dot(self.s_up) - self.floor);
            delta += up * (height - (self.t_pos[self.t_hips].dot(up) + delta.dot(up)));
        }
        for r in target.roots() {
            out.translations[r] = target.joints()[r].bind.translation + delta;
        }
        out
    }
}

/// For each joint, its nearest mapped descendants (one per child subtree at most).
fn mapped_descendants(s: &Skeleton, source_of: &[Option<usize>]) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); s.len()];
    for (j, found) in out.iter_mut().enumerate() {
        let mut stack: Vec<usize> = s.children(j).collect();
        while let Some(c) = stack.pop() {
            if source_of[c].is_some() {
                found.push(c);
            } else {
                stack.extend(s.children(c));
            }
        }
    }
    out
}
