//! Metro-style surface distance between two meshes (Cignoni, Rocchini & Scopigno 1998, the
//! paper's ref [1]): each surface is sampled and every sample's exact distance to the other
//! surface is measured; max, mean and RMS per direction, and the symmetric Hausdorff distance.
//!
//! Sampling (per direction, on the sampled mesh):
//! - vertex samples: every vertex referenced by a triangle (on by default, as in Metro);
//! - edge samples: `edge_samples` points over the unique edges, proportional to length,
//!   evenly spaced along each edge with a seeded offset (on by default, as in Metro, with as
//!   many edge samples as face samples). They matter: the largest distance from a coarse mesh
//!   to a scan usually lies on the coarse mesh's creases, which area samples hit only by luck;
//! - face samples: `face_samples` points, area-uniform and stratified: triangle i receives
//!   floor(N C(i+1)/A + r) - floor(N C(i)/A + r) samples (C = cumulative area, one seeded
//!   r in [0,1): systematic sampling, so the total is exactly N and counts follow area), placed
//!   inside the triangle by a rank-1 lattice (the R2 sequence) with a seeded per-triangle shift
//!   folded into the triangle. Expected density is uniform in area, with lower variance than
//!   Monte Carlo.
//!
//! Mean and RMS are over all samples with equal weight (as Metro and MeshLab do). Everything is
//! seeded and deterministic: samples are processed in fixed chunks whose partial sums are
//! combined in order, so the result is bit-identical for any thread count.

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::options::OptionError;
use crate::progress::{Progress, Tracker};
use crate::sampling::{FaceSamples, allocate, splitmix, unit};
use crate::spatial::{PointTree, TriangleBvh, curve_order};

/// Which length the relative figures are divided by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiagonalMode {
    /// The bounding-box diagonal of the first mesh (`a`).
    FirstMesh,
    /// Metro's own convention: the union of both bounding boxes, enlarged on every side by 2 %
    /// of its diagonal.
    MetroUnionBox,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MetroOptions {
    /// Area samples per direction; None = 10 x the larger triangle count (Metro's default),
    /// at most [`DEFAULT_SAMPLE_CAP`].
    pub face_samples: Option<u64>,
    /// Samples over edges per direction; None = as many as face samples (as Metro's default
    /// face count when face sampling is off), 0 = none.
    pub edge_samples: Option<u64>,
    /// Sample every referenced vertex.
    pub sample_vertices: bool,
    pub seed: u64,
    pub diagonal: DiagonalMode,
}

impl Default for MetroOptions {
    fn default() -> Self {
        MetroOptions {
            face_samples: None,
            edge_samples: None,
            sample_vertices: true,
            seed: 0x004d_4554_524f,
            diagonal: DiagonalMode::FirstMesh,
        }
    }
}

/// Distances from the samples of one mesh to the other surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DistanceStats {
    pub max: f64,
    pub mean: f64,
    pub rms: f64,
    pub samples: u64,
    /// Where the maximum was found (a sample point on the sampled mesh).
    pub max_at: DVec3,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetroReport {
    /// Samples on `a` measured against `b`.
    pub forward: DistanceStats,
    /// Samples on `b` measured against `a`.
    pub backward: DistanceStats,
    /// max(forward.max, backward.max).
    pub hausdorff: f64,
    /// The diagonal chosen by `DiagonalMode`; divide by it for relative figures.
    pub diagonal: f64,
}

/// Measures the distance between `a` and `b` both ways.
pub fn metro(
    a: &Mesh,
    b: &Mesh,
    options: &MetroOptions,
    progress: Option<&dyn Progress>,
) -> Result<MetroReport> {
    let (face_samples, edge_samples) =
        sample_counts(options, default_samples(a.triangle_count().max(b.triangle_count())))?;
    let no_samples = || Error::InvalidArgument("no samples: enable vertex, edge or face sampling".into());
    if !options.sample_vertices && face_samples == 0 && edge_samples == 0 {
        return Err(no_samples());
    }
    // The sample plans and the two trees side by side (each the same whatever the threads).
    let ((plan_a, plan_b), (bvh_a, bvh_b)) = rayon::join(
        || {
            rayon::join(
                || SamplePlan::new(a, face_samples, edge_samples, options),
                || SamplePlan::new(b, face_samples, edge_samples, options),
            )
        },
        || rayon::join(|| TriangleBvh::from_mesh(a), || TriangleBvh::from_mesh(b)),
    );
    let total = plan_a.total() + plan_b.total();
    if total == 0 {
        return Err(no_samples());
    }
    let tracker = Tracker::new(progress, total);
    let forward = plan_a.measure(a, &bvh_b, &tracker)?;
    let backward = plan_b.measure(b, &bvh_a, &tracker)?;
    tracker.finish()?;
    let diagonal = match options.diagonal {
        DiagonalMode::FirstMesh => a.bbox_diagonal(),
        DiagonalMode::MetroUnionBox => {
            let (la, ha) = a.bbox();
            let (lb, hb) = b.bbox();
            let (lo, hi) = (la.min(lb), ha.max(hb));
            let pad = DVec3::splat(0.02 * (hi - lo).length());
            ((hi + pad) - (lo - pad)).length()
        }
    };
    Ok(MetroReport { forward, backward, hausdorff: forward.max.max(backward.max), diagonal })
}

/// The default face sample count per direction for meshes of at most `triangles` triangles
/// each: Metro's 10 per triangle, at most [`DEFAULT_SAMPLE_CAP`].
pub fn default_samples(triangles: usize) -> u64 {
    (10 * triangles as u64).min(DEFAULT_SAMPLE_CAP)
}

/// Face and edge samples per direction: the options' counts, else `default_samples` faces and
/// as many edge samples (with face sampling off, as many as face sampling would take).
fn sample_counts(options: &MetroOptions, default_samples: u64) -> Result<(u64, u64)> {
    let face_samples = options.face_samples.unwrap_or(default_samples);
    let edge_samples =
        options.edge_samples.unwrap_or(if face_samples > 0 { face_samples } else { default_samples });
    // The counts in use (a default too) under the one limit.
    sample_limit("face_samples", Some(face_samples))?;
    sample_limit("edge_samples", Some(edge_samples))?;
    Ok((face_samples, edge_samples))
}

impl MetroOptions {
    /// The given face and edge sample counts at most [`MAX_SAMPLES`] per direction (the
    /// fields `face_samples`, `edge_samples`).
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        sample_limit("face_samples", self.face_samples)?;
        sample_limit("edge_samples", self.edge_samples)
    }
}

/// The one rule on a sample count: None, or at most [`MAX_SAMPLES`] per direction.
fn sample_limit(field: &'static str, samples: Option<u64>) -> std::result::Result<(), OptionError> {
    match samples {
        Some(s) if s > MAX_SAMPLES => {
            Err(OptionError::value(field, s, format!(": at most {MAX_SAMPLES} per direction")))
        }
        _ => Ok(()),
    }
}

/// Metro between a mesh (a) and a point set (b, with its k-d tree): forward distances go from
/// the mesh's samples (as in [`metro`]) to the nearest point, backward ones from every point to
/// the mesh's surface. Forward figures include the point set's own spacing. The diagonal is
/// the mesh's (`FirstMesh`) or the union box as in [`metro`].
pub fn metro_points(
    a: &Mesh,
    points: &[DVec3],
    tree: &PointTree,
    options: &MetroOptions,
    progress: Option<&dyn Progress>,
) -> Result<MetroReport> {
    if points.is_empty() || tree.len() != points.len() {
        return Err(Error::InvalidArgument("metro_points needs a non-empty point set and its tree".into()));
    }
    let (face_samples, edge_samples) = sample_counts(options, default_samples(a.triangle_count()))?;
    let plan = SamplePlan::new(a, face_samples, edge_samples, options);
    if plan.total() == 0 {
        return Err(Error::InvalidArgument("no samples: enable vertex, edge or face sampling".into()));
    }
    let tracker = Tracker::new(progress, plan.total() + points.len() as u64);
    let forward =
        plan.measure_with(a, &tracker, |p, _| tree.nearest(p).map_or(f64::INFINITY, |(_, d2)| d2.sqrt()))?;
    let bvh = TriangleBvh::from_mesh(a);
    let backward = distance_stats(
        points.len() as u64,
        &tracker,
        |i| points[i as usize],
        |p, hint| {
            let q = bvh.closest_point_within(p, f64::INFINITY, *hint).expect("mesh has triangles");
            *hint = Some(q.triangle);
            q.distance()
        },
    )?;
    tracker.finish()?;
    let diagonal = match options.diagonal {
        DiagonalMode::FirstMesh => a.bbox_diagonal(),
        DiagonalMode::MetroUnionBox => {
            let (la, ha) = a.bbox();
            let lo = points.iter().fold(la, |m, &p| m.min(p));
            let hi = points.iter().fold(ha, |m, &p| m.max(p));
            let pad = DVec3::splat(0.02 * (hi - lo).length());
            ((hi + pad) - (lo - pad)).length()
        }
    };
    Ok(MetroReport { forward, backward, hausdorff: forward.max.max(backward.max), diagonal })
}

/// Distances from the samples of `sampled` to the surface in `target` (one direction).
pub fn one_sided(
    sampled: &Mesh,
    target: &TriangleBvh,
    options: &MetroOptions,
    face_samples: u64,
) -> Result<DistanceStats> {
    let plan = SamplePlan::new(sampled, face_samples, options.edge_samples.unwrap_or(face_samples), options);
    plan.measure(sampled, target, &Tracker::new(None, plan.total()))
}

/// Largest face or edge sample count per direction (keeps every count exact in f64 and u64).
pub const MAX_SAMPLES: u64 = 1 << 40;

/// The most face (and edge) samples per direction that the default takes: Metro's 10 per
/// triangle of the larger mesh up to 100,000 triangles, this many above (counts given in the
/// options are used as they are). On the 5.2 M-triangle mesh of `benches/scale` the capped
/// figures differ from those of 10 per triangle by the amounts docs/metro.md gives; every
/// vertex is still sampled.
pub const DEFAULT_SAMPLE_CAP: u64 = 1_000_000;

/// Samples per chunk: the unit of parallel work, of progress and of the ordered reduction.
const CHUNK: u64 = 4096;

/// Chunks measured in parallel before their partial sums are combined (bounds the memory of
/// the reduction: 4096 partials, whatever the sample count).
const BATCH: u64 = 4096;

/// Where every sample of one mesh comes from, indexable without materialising the samples.
struct SamplePlan {
    vertices: Vec<u32>,
    /// Unique edges (a, b), and cumulative sample counts per edge (len = edges + 1).
    edges: Vec<[u32; 2]>,
    edge_prefix: Vec<u64>,
    faces: FaceSamples,
    seed: u64,
}

impl SamplePlan {
    fn new(mesh: &Mesh, face_samples: u64, edge_samples: u64, options: &MetroOptions) -> SamplePlan {
        let seed = splitmix(options.seed);
        let vertices = if options.sample_vertices {
            let mut used = vec![false; mesh.vertex_count()];
            for t in mesh.triangles() {
                for &v in t {
                    used[v as usize] = true;
                }
            }
            (0..mesh.vertex_count() as u32).filter(|&v| used[v as usize]).collect()
        } else {
            Vec::new()
        };
        let (edges, edge_prefix) = if edge_samples > 0 {
            let edges = crate::numeric::unique_edges(mesh.triangles(), mesh.vertex_count());
            let lengths = edges.iter().map(|e| mesh.position_f64(e[0]).distance(mesh.position_f64(e[1])));
            let prefix = allocate(lengths, edge_samples, unit(splitmix(seed ^ 1)));
            (edges, prefix)
        } else {
            (Vec::new(), vec![0])
        };
        let faces = FaceSamples::new(mesh, face_samples, options.seed);
        SamplePlan { vertices, edges, edge_prefix, faces, seed }
    }

    fn total(&self) -> u64 {
        self.vertices.len() as u64 + self.edge_prefix.last().unwrap() + self.faces.len()
    }

    /// The sample with global index `i` (vertices, then edges, then faces), and the triangle it
    /// lies on when it is a face sample (a good closest-point hint for its neighbours).
    fn sample(&self, mesh: &Mesh, i: u64) -> DVec3 {
        let nv = self.vertices.len() as u64;
        if i < nv {
            return mesh.position_f64(self.vertices[i as usize]);
        }
        let i = i - nv;
        let ne = *self.edge_prefix.last().unwrap();
        if i < ne {
            let e = self.edge_prefix.partition_point(|&c| c <= i) - 1;
            let (k, count) = (i - self.edge_prefix[e], self.edge_prefix[e + 1] - self.edge_prefix[e]);
            let shift = unit(splitmix(self.seed ^ 0x4544_4745 ^ (e as u64).wrapping_mul(0x9e37)));
            let t = (k as f64 + shift) / count as f64;
            let [a, b] = self.edges[e];
            return mesh.position_f64(a).lerp(mesh.position_f64(b), t);
        }
        let (t, w) = self.faces.get(i - ne);
        let [a, b, c] = mesh.triangle_f64(t);
        a + (b - a) * w[1] + (c - a) * w[2]
    }

    fn measure(&self, mesh: &Mesh, target: &TriangleBvh, tracker: &Tracker) -> Result<DistanceStats> {
        self.measure_with(mesh, tracker, |p, hint| {
            let q = target.closest_point_within(p, f64::INFINITY, *hint).expect("target has triangles");
            *hint = Some(q.triangle);
            q.distance()
        })
    }

    /// Statistics of `distance(sample, hint)` over every sample of this plan.
    fn measure_with(
        &self,
        mesh: &Mesh,
        tracker: &Tracker,
        distance: impl Fn(DVec3, &mut Option<u32>) -> f64 + Sync,
    ) -> Result<DistanceStats> {
        distance_stats(self.total(), tracker, |i| self.sample(mesh, i), distance)
    }
}

/// Max (and where), mean and RMS of `distance(point(i), hint)` for i in 0..total, in chunks
/// of CHUNK reduced in order (deterministic for any thread count); `hint` carries state from
/// one point to the next within a chunk.
fn distance_stats(
    total: u64,
    tracker: &Tracker,
    point: impl Fn(u64) -> DVec3 + Sync,
    distance: impl Fn(DVec3, &mut Option<u32>) -> f64 + Sync,
) -> Result<DistanceStats> {
    // Chunks are measured in parallel a batch at a time and the batch's partial sums combined
    // in order, so memory does not grow with the sample count (2^41 samples per direction used
    // to collect 2^29 partials, 38 GB, and abort: issue 20).
    let chunks = total.div_ceil(CHUNK);
    let (mut max, mut at, mut sum, mut sum2) = (0.0f64, DVec3::ZERO, 0.0f64, 0.0f64);
    let mut first = 0;
    while first < chunks {
        let last = (first + BATCH).min(chunks);
        let partials: Vec<Result<(f64, DVec3, f64, f64)>> = (first..last)
            .into_par_iter()
            .map(|c| {
                tracker.check()?;
                let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(total));
                // Measured in space-filling-curve order, so that each query's hint (the previous
                // answer) is near it, and reduced in index order: a distance does not depend on
                // its hint, so the figures are those of measuring in index order.
                let points: Vec<DVec3> = (lo..hi).map(&point).collect();
                let mut distances = vec![0.0f64; points.len()];
                let mut hint = None;
                for j in curve_order(&points) {
                    distances[j as usize] = distance(points[j as usize], &mut hint);
                }
                let (mut max, mut at, mut sum, mut sum2) = (-1.0f64, DVec3::ZERO, 0.0f64, 0.0f64);
                for (&p, &d) in points.iter().zip(&distances) {
                    if d > max {
                        max = d;
                        at = p;
                    }
                    sum += d;
                    sum2 += d * d;
                }
                tracker.advance(hi - lo)?;
                Ok((max, at, sum, sum2))
            })
            .collect();
        for p in partials {
            let (m, a, s, s2) = p?;
            if m > max {
                max = m;
                at = a;
            }
            sum += s;
            sum2 += s2;
        }
        first = last;
    }
    let n = total.max(1) as f64;
    Ok(DistanceStats { max, mean: sum / n, rms: (sum2 / n).sqrt(), samples: total, max_at: at })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::mesh::topology::tests::torus;

    /// A unit-square grid of n x n quads with heights z(x, y) ([`crate::test_fixtures::grid_parts`]).
    pub(crate) fn grid(n: u32, z: impl Fn(f32, f32) -> f32) -> Mesh {
        let (p, t) = crate::test_fixtures::grid_parts(n, z);
        Mesh::new(p, t).unwrap()
    }

    #[test]
    fn metro_points_measures_to_the_points_and_back_to_the_surface() {
        let a = grid(10, |_, _| 0.0);
        // A dense lattice of points 0.25 above the square: every point is 0.25 from the surface;
        // a surface sample is 0.25 from the points plus at most half the lattice's diagonal step.
        let step = 0.01;
        let points: Vec<DVec3> = (0..=100)
            .flat_map(|j| (0..=100).map(move |i| DVec3::new(i as f64 * step, j as f64 * step, 0.25)))
            .collect();
        let tree = PointTree::new(&points);
        let options = MetroOptions { face_samples: Some(20_000), ..Default::default() };
        let r = metro_points(&a, &points, &tree, &options, None).unwrap();
        assert_eq!(r.backward.samples, points.len() as u64);
        assert!((r.backward.max - 0.25).abs() < 1e-7 && (r.backward.mean - 0.25).abs() < 1e-7);
        let bound = (0.25f64 * 0.25 + 2.0 * (0.5 * step) * (0.5 * step)).sqrt();
        assert!(r.forward.mean >= 0.25 - 1e-7 && r.forward.max <= bound + 1e-7, "{:?}", r.forward);
        assert!(metro_points(&a, &[], &PointTree::new(&[]), &options, None).is_err());
    }

    #[test]
    fn the_default_sample_count_is_capped_and_a_given_count_is_not() {
        assert_eq!(default_samples(1_000), 10_000);
        assert_eq!(default_samples(100_000), DEFAULT_SAMPLE_CAP);
        assert_eq!(default_samples(5_000_000), DEFAULT_SAMPLE_CAP);
        let given = MetroOptions { face_samples: Some(3 * DEFAULT_SAMPLE_CAP), ..Default::default() };
        let big = default_samples(5_000_000);
        assert_eq!(sample_counts(&given, big).unwrap(), (3 * DEFAULT_SAMPLE_CAP, 3 * DEFAULT_SAMPLE_CAP));
        assert_eq!(
            sample_counts(&MetroOptions::default(), big).unwrap(),
            (DEFAULT_SAMPLE_CAP, DEFAULT_SAMPLE_CAP)
        );
    }

    #[test]
    fn parallel_planes_give_the_offset_everywhere() {
        let a = grid(10, |_, _| 0.0);
        let b = grid(7, |_, _| 0.25);
        let r = metro(
            &a,
            &b,
            &MetroOptions { face_samples: Some(10_000), edge_samples: Some(0), ..Default::default() },
            None,
        )
        .unwrap();
        for s in [r.forward, r.backward] {
            assert!(
                (s.max - 0.25).abs() < 1e-7 && (s.mean - 0.25).abs() < 1e-7 && (s.rms - 0.25).abs() < 1e-7
            );
        }
        assert_eq!(r.forward.samples, 121 + 10_000);
        assert_eq!(r.backward.samples, 64 + 10_000);
        assert!((r.diagonal - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn tilted_plane_has_the_analytic_mean_and_rms() {
        // b is z = 0; a is z = x * s. Distance from a's samples to b is |z| = s x, x uniform in
        // [0,1] over a's area: mean s/2, rms s/sqrt(3), max s.
        let s = 0.1f32;
        let a = grid(20, |x, _| x * s);
        let b = grid(3, |_, _| 0.0);
        let opts = MetroOptions {
            face_samples: Some(200_000),
            edge_samples: Some(0),
            sample_vertices: false,
            ..Default::default()
        };
        let r = metro(&a, &b, &opts, None).unwrap();
        let s = s as f64;
        assert!((r.forward.mean - s / 2.0).abs() < 1e-4 * s, "{}", r.forward.mean);
        assert!((r.forward.rms - s / 3f64.sqrt()).abs() < 1e-4 * s, "{}", r.forward.rms);
        assert!(r.forward.max <= s + 1e-7 && r.forward.max > 0.999 * s);
        assert!((r.hausdorff - r.forward.max.max(r.backward.max)).abs() == 0.0);
    }

    #[test]
    fn sample_allocation_is_exact_and_area_proportional() {
        let prefix = allocate([1.0, 3.0, 0.0, 6.0].into_iter(), 1000, 0.37);
        assert_eq!(prefix, vec![0, 100, 400, 400, 1000]);
        let mesh = torus(30, 10);
        let plan = SamplePlan::new(&mesh, 12_345, 777, &MetroOptions::default());
        assert_eq!(plan.total(), 300 + 777 + 12_345);
        // Every face sample lies on its triangle's plane within the triangle's bounds.
        let nf = plan.faces.len();
        let base = plan.total() - nf;
        for i in (0..nf).step_by(97) {
            let p = plan.sample(&mesh, base + i);
            let (t, _) = plan.faces.get(i);
            let [a, b, c] = mesh.triangle_f64(t);
            let (q, _) = crate::spatial::closest_point_on_triangle(p, a, b, c);
            assert!(q.distance(p) < 1e-12);
        }
    }

    #[test]
    fn deterministic_across_thread_counts_and_seeded() {
        let a = torus(40, 16);
        let b = torus(13, 7);
        let opts =
            MetroOptions { face_samples: Some(50_000), edge_samples: Some(5_000), ..Default::default() };
        let run = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| metro(&a, &b, &opts, None).unwrap())
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(4));
        let other = metro(&a, &b, &MetroOptions { seed: 99, ..opts.clone() }, None).unwrap();
        assert_ne!(one.forward.mean, other.forward.mean);
        assert!((one.forward.mean - other.forward.mean).abs() < 0.01 * one.forward.mean);
    }

    #[test]
    fn metro_union_box_diagonal() {
        let a = grid(2, |_, _| 0.0);
        let b = grid(2, |_, _| 1.0);
        let opts = MetroOptions {
            diagonal: DiagonalMode::MetroUnionBox,
            face_samples: Some(10),
            ..Default::default()
        };
        let r = metro(&a, &b, &opts, None).unwrap();
        // Union box is the unit cube (diagonal d); each side moves out by 0.02 d.
        let d = 3f64.sqrt();
        assert!((r.diagonal - 3f64.sqrt() * (1.0 + 0.04 * d)).abs() < 1e-12);
    }

    #[test]
    fn absurd_or_empty_sampling_is_rejected() {
        let a = torus(6, 4);
        let huge = MetroOptions { face_samples: Some(MAX_SAMPLES + 1), ..Default::default() };
        let e = metro(&a, &a, &huge, None).unwrap_err();
        assert!(matches!(&e, Error::Option(o) if o.field == "face_samples"), "{e}");
        assert!(huge.validate().is_err() && MetroOptions::default().validate().is_ok());
        let none = MetroOptions {
            face_samples: Some(0),
            edge_samples: Some(0),
            sample_vertices: false,
            ..Default::default()
        };
        assert!(matches!(metro(&a, &a, &none, None), Err(Error::InvalidArgument(_))));
    }

    /// Issue 20 defects 1 and 2: at the documented maximum, Metro aborted allocating 38 GB of
    /// partial sums; at 2^32 samples the first progress call (and so a cancel) came after 77 s.
    #[test]
    fn max_samples_neither_abort_nor_delay_a_cancel() {
        let a = torus(6, 4);
        for samples in [MAX_SAMPLES, 1 << 32, 1_000_000_000] {
            let calls = std::sync::atomic::AtomicU32::new(0);
            let cancel = |_: f32| {
                calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                std::ops::ControlFlow::Break(())
            };
            let start = std::time::Instant::now();
            let options = MetroOptions { face_samples: Some(samples), ..Default::default() };
            let r = metro(&a, &a, &options, Some(&cancel));
            let took = start.elapsed();
            assert_eq!(r, Err(Error::Cancelled), "{samples} samples");
            assert_eq!(calls.into_inner(), 1, "{samples} samples");
            assert!(
                took < std::time::Duration::from_millis(200),
                "{samples} samples: cancelled after {took:?}"
            );
        }
    }

    #[test]
    fn cancel_stops_with_cancelled() {
        let a = torus(40, 16);
        let cancel = |f: f32| {
            if f > 0.2 { std::ops::ControlFlow::Break(()) } else { std::ops::ControlFlow::Continue(()) }
        };
        let r =
            metro(&a, &a, &MetroOptions { face_samples: Some(200_000), ..Default::default() }, Some(&cancel));
        assert_eq!(r, Err(Error::Cancelled));
    }
}
