//! Deterministic stratified sampling of mesh surfaces, shared by Metro and the fold test.
//!
//! Samples are allocated to items (triangles, edges) in proportion to a weight by systematic
//! sampling with one random shift, and placed inside a triangle on an R2 lattice (Roberts 2018)
//! with a per-triangle random shift. Every sample is a pure function of (seed, index), so
//! results do not depend on the thread count.

use crate::mesh::Mesh;

pub(crate) fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// A uniform number in [0, 1) from 53 bits of `x`.
pub(crate) fn unit(x: u64) -> f64 {
    (x >> 11) as f64 / (1u64 << 53) as f64
}

/// Systematic allocation of `n` samples over items with the given weights: cumulative counts
/// (len = items + 1, last = n).
pub(crate) fn allocate(weights: impl Iterator<Item = f64>, n: u64, r: f64) -> Vec<u64> {
    let weights: Vec<f64> = weights.collect();
    let total: f64 = weights.iter().sum();
    let mut prefix = Vec::with_capacity(weights.len() + 1);
    prefix.push(0);
    if total <= 0.0 || n == 0 {
        prefix.resize(weights.len() + 1, 0);
        return prefix;
    }
    let mut acc = 0.0;
    for w in &weights {
        acc += w;
        let c = ((n as f64) * (acc / total) + r).floor() as u64;
        prefix.push(c.min(n));
    }
    // Rounding in the last cumulative sum must not lose or add samples.
    *prefix.last_mut().unwrap() = n;
    for i in (0..weights.len()).rev() {
        prefix[i] = prefix[i].min(prefix[i + 1]);
    }
    prefix
}

/// Area-proportional stratified samples on a mesh's triangles.
pub(crate) struct FaceSamples {
    /// Cumulative sample counts per triangle (len = triangles + 1).
    prefix: Vec<u64>,
    seed: u64,
}

impl FaceSamples {
    pub(crate) fn new(mesh: &Mesh, n: u64, seed: u64) -> FaceSamples {
        let seed = splitmix(seed);
        let areas = (0..mesh.triangle_count()).map(|t| mesh.triangle_area(t));
        FaceSamples { prefix: allocate(areas, n, unit(splitmix(seed ^ 2))), seed }
    }

    pub(crate) fn len(&self) -> u64 {
        *self.prefix.last().unwrap()
    }

    /// Sample `i`: its triangle and barycentric weights (w0, w1, w2) of the corners.
    pub(crate) fn get(&self, i: u64) -> (usize, [f64; 3]) {
        let t = self.prefix.partition_point(|&c| c <= i) - 1;
        let k = i - self.prefix[t];
        let h = splitmix(self.seed ^ (t as u64).wrapping_mul(0xd1b5_4a32_d192_ed03));
        const A1: f64 = 0.754_877_666_246_692_8;
        const A2: f64 = 0.569_840_290_998_053_3;
        let mut u = (unit(h) + k as f64 * A1).fract();
        let mut v = (unit(splitmix(h)) + k as f64 * A2).fract();
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        (t, [1.0 - u - v, u, v])
    }
}
