//! Tearing, measured: how far an animation stretches a mesh's edges. For each frame, every
//! edge's posed length over its rest length; over a clip, the largest ratio (and its frame)
//! and a high percentile (from a fine logarithmic histogram, so a long clip needs no memory
//! per edge and frame). A layered model tears where its detail stretches much more than its
//! control mesh: [`StretchMeter`] is run on both and the ratio compared.

use glam::Vec3;
use rayon::prelude::*;

use crate::error::{Error, Result};

/// Histogram bins per factor of 10 of the stretch ratio (0.05 % wide).
const BINS_PER_DECADE: f64 = 5000.0;
/// The histogram covers ratios from 10^-LOG_RANGE to 10^LOG_RANGE (clamped beyond).
const LOG_RANGE: f64 = 4.0;

/// The stretch of one mesh over the frames of a clip.
#[derive(Clone, Debug)]
pub struct StretchMeter {
    /// Vertices a posed frame must have (one past the largest index used).
    vertices: usize,
    edges: Vec<[u32; 2]>,
    rest: Vec<f64>,
    histogram: Vec<u64>,
    max: f64,
    worst_frame: usize,
    frames: usize,
}

/// What a [`StretchMeter`] measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stretch {
    /// The largest posed length / rest length of any edge in any frame.
    pub max: f64,
    /// The frame where it occurred (0-based, in the order frames were added).
    pub worst_frame: usize,
    /// The 99.9th percentile over all edges of all frames.
    pub p999: f64,
    pub frames: usize,
    pub edges: usize,
}

impl StretchMeter {
    /// A meter for the edges of `triangles` at their `rest` lengths (edges of zero rest length
    /// are left out: they have no stretch ratio).
    pub fn new(triangles: &[[u32; 3]], rest: &[Vec3]) -> Result<StretchMeter> {
        let mut edges: Vec<[u32; 2]> = Vec::new();
        edges
            .try_reserve(triangles.len().saturating_mul(3))
            .map_err(|_| Error::OutOfMemory(format!("edges of {} triangles", triangles.len())))?;
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                if a.max(b) as usize >= rest.len() {
                    return Err(Error::InvalidArgument(format!(
                        "triangle {t:?} references a vertex beyond the {} rest positions",
                        rest.len()
                    )));
                }
                edges.push([a.min(b), a.max(b)]);
            }
        }
        edges.sort_unstable();
        edges.dedup();
        let length = |e: &[u32; 2]| rest[e[0] as usize].as_dvec3().distance(rest[e[1] as usize].as_dvec3());
        edges.retain(|e| length(e) > 0.0);
        let rest_lengths = edges.iter().map(length).collect();
        let bins = (2.0 * LOG_RANGE * BINS_PER_DECADE) as usize + 1;
        Ok(StretchMeter {
            vertices: edges.iter().map(|e| e[1] as usize + 1).max().unwrap_or(0),
            edges,
            rest: rest_lengths,
            histogram: vec![0; bins],
            max: 0.0,
            worst_frame: 0,
            frames: 0,
        })
    }

    /// Adds one frame: the mesh's vertices posed (same count and order as at rest).
    pub fn add(&mut self, posed: &[Vec3]) -> Result<()> {
        if posed.len() < self.vertices {
            return Err(Error::InvalidArgument(format!(
                "a posed frame of {} vertices for a mesh of {}",
                posed.len(),
                self.vertices
            )));
        }
        if let Some(v) = posed.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidArgument(format!("frame {}: vertex {v} is not finite", self.frames)));
        }
        let bins = self.histogram.len();
        let ratios: Vec<(f64, u32)> = self
            .edges
            .par_iter()
            .zip(self.rest.par_iter())
            .map(|(e, &r)| {
                let ratio = posed[e[0] as usize].as_dvec3().distance(posed[e[1] as usize].as_dvec3()) / r;
                (ratio, bin(ratio, bins) as u32)
            })
            .collect();
        let mut max = 0.0f64;
        for &(ratio, b) in &ratios {
            max = max.max(ratio);
            self.histogram[b as usize] += 1;
        }
        if max > self.max {
            self.max = max;
            self.worst_frame = self.frames;
        }
        self.frames += 1;
        Ok(())
    }

    pub fn result(&self) -> Stretch {
        Stretch {
            max: self.max,
            worst_frame: self.worst_frame,
            p999: self.percentile(0.999),
            frames: self.frames,
            edges: self.edges.len(),
        }
    }

    /// The `q` quantile of all ratios added, to the histogram's resolution (the bin's upper end).
    fn percentile(&self, q: f64) -> f64 {
        let total: u64 = self.histogram.iter().sum();
        if total == 0 {
            return 0.0;
        }
        let rank = (q * total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &count) in self.histogram.iter().enumerate() {
            seen += count;
            if seen >= rank {
                return 10f64.powf((i as f64 + 0.5) / BINS_PER_DECADE - LOG_RANGE).min(self.max);
            }
        }
        self.max
    }
}

fn bin(ratio: f64, bins: usize) -> usize {
    let x = (ratio.max(1e-300).log10() + LOG_RANGE) * BINS_PER_DECADE;
    (x.round().max(0.0) as usize).min(bins - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> (Vec<[u32; 3]>, Vec<Vec3>) {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y];
        (vec![[0, 1, 2], [0, 2, 3]], p)
    }

    #[test]
    fn stretch_of_a_scaled_frame_is_the_scale_and_the_worst_frame_is_found() {
        let (t, p) = square();
        let mut m = StretchMeter::new(&t, &p).unwrap();
        m.add(&p).unwrap();
        m.add(&p.iter().map(|v| *v * 3.0).collect::<Vec<_>>()).unwrap();
        m.add(&p.iter().map(|v| *v * 0.5).collect::<Vec<_>>()).unwrap();
        let s = m.result();
        assert_eq!(s.edges, 5);
        assert_eq!(s.frames, 3);
        assert!((s.max - 3.0).abs() < 1e-6, "{s:?}");
        assert_eq!(s.worst_frame, 1);
        // 15 ratios: 5 x 1, 5 x 3, 5 x 0.5; the 99.9th percentile is the largest, 3.
        assert!((s.p999 - 3.0).abs() < 3.0 * 1e-3, "{s:?}");
    }

    #[test]
    fn one_moved_vertex_stretches_only_its_edges_against_brute_force() {
        let (t, p) = square();
        let mut m = StretchMeter::new(&t, &p).unwrap();
        let mut q = p.clone();
        q[2] = Vec3::new(3.0, 1.0, 0.0);
        m.add(&q).unwrap();
        // Brute force: edges 1-2 (length 1 -> sqrt(5)), 2-3 (1 -> 3), 0-2 (sqrt 2 -> sqrt 10).
        let expected = [5f64.sqrt(), 3.0, 5f64.sqrt()].into_iter().fold(0.0, f64::max);
        assert!((m.result().max - expected).abs() < 1e-6);
    }

    #[test]
    fn bad_frames_are_errors() {
        let (t, p) = square();
        let mut m = StretchMeter::new(&t, &p).unwrap();
        assert!(m.add(&p[..3]).is_err());
        let mut q = p.clone();
        q[1].x = f32::NAN;
        assert!(m.add(&q).is_err());
        assert!(StretchMeter::new(&[[0, 1, 9]], &p).is_err());
    }
}
