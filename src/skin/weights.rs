//! Skin weights: at most four (joint, weight) influences per vertex, non-negative, summing to 1.
//!
//! Input from files and callers is messy (210 of CesiumMan's vertices have weight sums from 0.18 to 0.99); building weights
//! repairs what has one right answer and counts it in [`WeightRepairs`]: influences beyond four
//! keep the four largest, zero influences are dropped, sums are renormalised to 1. What cannot be
//! repaired is an error: a negative or non-finite weight, a joint out of range, a vertex with no
//! positive weight.

use crate::error::{Error, Result};

pub const MAX_INFLUENCES: usize = 4;
/// The share of the gap between the fourth and the fifth largest blended weight (the gap at
/// most the fifth) that [`SkinWeights::blend`] subtracts on top of the fifth: near a trade the
/// fourth joint then fades at 0.7 of the rate at which the two part. Measured on SMPL +
/// CesiumMan, model.glb's largest detail / control edge stretch over the walk and the CMU
/// clip: 1.552 / 1.322 at 0, 1.509 / 1.306 at 0.2, 1.489 / 1.324 at 0.3, 1.474 / 1.397 at
/// 0.5 (docs/skin.md).
pub(crate) const BLEND_CUT_GAP_SHARE: f64 = 0.3;

/// One vertex's influences, largest weight first; unused slots have weight 0 and joint 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Influences {
    pub joints: [u16; MAX_INFLUENCES],
    pub weights: [f64; MAX_INFLUENCES],
}

impl Influences {
    /// The used slots.
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.joints.iter().zip(&self.weights).filter(|(_, w)| **w > 0.0).map(|(&j, &w)| (j as usize, w))
    }
}

/// What building weights changed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WeightRepairs {
    /// Vertices whose weights did not sum to 1 (within 1e-6) and were rescaled.
    pub renormalized: usize,
    /// The smallest and largest input sum seen (1 when nothing was given).
    pub min_sum: f64,
    pub max_sum: f64,
    /// Vertices with more than four positive influences, cut to their four largest.
    pub truncated: usize,
    /// Influences with weight exactly 0, dropped.
    pub zero_influences: usize,
    /// The same joint listed twice for a vertex, merged.
    pub merged_duplicates: usize,
}

impl WeightRepairs {
    pub fn is_empty(&self) -> bool {
        self.renormalized == 0 && self.truncated == 0 && self.merged_duplicates == 0
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SkinWeights {
    influences: Vec<Influences>,
}

impl SkinWeights {
    /// From per-vertex (joint, weight) lists of any length for a skeleton of `joints` joints.
    pub fn from_lists<I>(lists: I, joints: usize) -> Result<(SkinWeights, WeightRepairs)>
    where
        I: IntoIterator,
        I::Item: AsRef<[(usize, f64)]>,
    {
        let mut repairs =
            WeightRepairs { min_sum: f64::INFINITY, max_sum: f64::NEG_INFINITY, ..Default::default() };
        let mut influences = Vec::new();
        let mut scratch: Vec<(usize, f64)> = Vec::new();
        for (v, list) in lists.into_iter().enumerate() {
            scratch.clear();
            for &(j, w) in list.as_ref() {
                if j >= joints {
                    return Err(Error::InvalidArgument(format!(
                        "vertex {v}: influence joint {j} is out of range (the skeleton has {joints} joints)"
                    )));
                }
                if !w.is_finite() || w < 0.0 {
                    return Err(Error::InvalidArgument(format!(
                        "vertex {v}: weight {w} of joint {j} is negative or not finite"
                    )));
                }
                if w == 0.0 {
                    repairs.zero_influences += 1;
                    continue;
                }
                match scratch.iter_mut().find(|(k, _)| *k == j) {
                    Some(slot) => {
                        slot.1 += w;
                        repairs.merged_duplicates += 1;
                    }
                    None => scratch.push((j, w)),
                }
            }
            let sum: f64 = scratch.iter().map(|x| x.1).sum();
            if sum.is_nan() || sum <= 0.0 {
                return Err(Error::InvalidArgument(format!("vertex {v} has no positive skin weight")));
            }
            repairs.min_sum = repairs.min_sum.min(sum);
            repairs.max_sum = repairs.max_sum.max(sum);
            // Largest first, ties to the smaller joint: the same input gives the same weights.
            scratch.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            if scratch.len() > MAX_INFLUENCES {
                repairs.truncated += 1;
                scratch.truncate(MAX_INFLUENCES);
            }
            let kept: f64 = scratch.iter().map(|x| x.1).sum();
            if (kept - 1.0).abs() > 1e-6 {
                repairs.renormalized += 1;
            }
            let mut inf = Influences { joints: [0; MAX_INFLUENCES], weights: [0.0; MAX_INFLUENCES] };
            for (k, &(j, w)) in scratch.iter().enumerate() {
                inf.joints[k] = j as u16;
                inf.weights[k] = w / kept;
            }
            influences.push(inf);
        }
        if influences.is_empty() {
            repairs.min_sum = 1.0;
            repairs.max_sum = 1.0;
        }
        Ok((SkinWeights { influences }, repairs))
    }

    /// From fixed four-slot arrays (glTF JOINTS_0/WEIGHTS_0 layout, the C ABI's).
    pub fn from_slots(
        joints_of: &[[u32; 4]],
        weights_of: &[[f64; 4]],
        joints: usize,
    ) -> Result<(SkinWeights, WeightRepairs)> {
        if joints_of.len() != weights_of.len() {
            return Err(Error::InvalidArgument(format!(
                "{} joint slots for {} weight slots",
                joints_of.len(),
                weights_of.len()
            )));
        }
        // A zero weight's joint index is meaningless (often 0 or garbage): drop it before the
        // range check.
        let cleaned: Vec<Vec<(usize, f64)>> = joints_of
            .iter()
            .zip(weights_of)
            .map(|(j, w)| (0..4).filter(|&k| w[k] != 0.0).map(|k| (j[k] as usize, w[k])).collect())
            .collect();
        let dropped = weights_of.iter().flatten().filter(|&&w| w == 0.0).count();
        let (weights, mut repairs) = SkinWeights::from_lists(cleaned, joints)?;
        repairs.zero_influences += dropped;
        Ok((weights, repairs))
    }

    pub fn len(&self) -> usize {
        self.influences.len()
    }

    pub fn is_empty(&self) -> bool {
        self.influences.is_empty()
    }

    pub fn influences(&self) -> &[Influences] {
        &self.influences
    }

    /// The weights of `vertices` copied out (one vertex repeated at will): weights follow a
    /// vertex through welding or a remap.
    pub fn select(&self, vertices: &[u32]) -> SkinWeights {
        SkinWeights { influences: vertices.iter().map(|&v| self.influences[v as usize]).collect() }
    }

    /// Blends vertices' weights, e.g. barycentrically over a triangle: sums the products and
    /// keeps the four largest, each less the fifth largest plus [`BLEND_CUT_GAP_SHARE`] of the
    /// gap between the fourth and the fifth (at most of the fifth), renormalised.
    ///
    /// Subtracting at least the fifth makes the cut continuous in the terms: where a fourth
    /// and a fifth joint trade places across a triangle, both weigh the same and so get 0 on
    /// either side. Keeping the four largest as they are jumps by the dropped weight there,
    /// which tore the detail mesh of an exported model apart at the chest (issue 17). The
    /// share of the gap makes the fourth fade more gently; held to the fifth, it is 0 where
    /// there is no fifth, so a blend of at most four joints (a point on a control vertex) is
    /// exact.
    pub fn blend(&self, terms: &[(u32, f64)]) -> Influences {
        let mut acc: Vec<(usize, f64)> = Vec::with_capacity(12);
        for &(v, t) in terms {
            if t.is_nan() || t <= 0.0 {
                continue;
            }
            for (j, w) in self.influences[v as usize].iter() {
                match acc.iter_mut().find(|(k, _)| *k == j) {
                    Some(slot) => slot.1 += w * t,
                    None => acc.push((j, w * t)),
                }
            }
        }
        acc.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let fifth = acc.get(MAX_INFLUENCES).map_or(0.0, |x| x.1);
        acc.truncate(MAX_INFLUENCES);
        // Five or more tied at the top leave nothing above the fifth: keep the four as they are.
        if acc.first().is_some_and(|x| x.1 > fifth) {
            let fourth = acc.get(MAX_INFLUENCES - 1).map_or(0.0, |x| x.1);
            let cut = fifth + BLEND_CUT_GAP_SHARE * (fourth - fifth).min(fifth);
            acc.iter_mut().for_each(|x| x.1 -= cut);
            acc.retain(|x| x.1 > 0.0);
        }
        let sum: f64 = acc.iter().map(|x| x.1).sum();
        let mut inf = Influences { joints: [0; MAX_INFLUENCES], weights: [0.0; MAX_INFLUENCES] };
        if sum > 0.0 {
            for (k, &(j, w)) in acc.iter().enumerate() {
                inf.joints[k] = j as u16;
                inf.weights[k] = w / sum;
            }
        } else if let Some(&(v, _)) = terms.first() {
            inf = self.influences[v as usize];
        }
        inf
    }

    pub(crate) fn from_influences(influences: Vec<Influences>) -> SkinWeights {
        SkinWeights { influences }
    }
}
