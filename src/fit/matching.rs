//! The data term's assignment m_ij between template vertices and data points (eq 3).
//!
//! **Robust point matching** (softassign, Gold, Rangarajan et al.; the paper's ref [16]): at
//! temperature T = sigma^2 the unnormalised assignment is g_ij = exp(-|y_j - x_i|^2 / (2
//! sigma^2)); the matrix with an outlier slack row (one slack entry per data point, initial
//! value kappa = exp(-c^2 / 2), the Gaussian at c = `support` sigmas) is balanced by alternating
//! normalisation (Sinkhorn) into the paper's constraints: every data point's entries, slack
//! included, sum to 1 (sum_{i=1}^{I+1} m_ij = 1) and every vertex's entries over the data points
//! sum to 1 (sum_j m_ij = 1). The slack row absorbs data that no vertex explains (outliers, and
//! the surplus when there are more points than vertices), so a point far from the template
//! cannot drag it. The balancing makes vertices compete for points: a data point already
//! claimed by nearby vertices pulls less, an unclaimed one more, which spreads the template over
//! the data instead of letting it shrink onto the nearest blob.
//!
//! Sparse: the Gaussian is truncated at `support` sigmas (neighbour queries in a k-d tree), and
//! the data are voxel-subsampled per temperature (cubes of side sigma), so the number of pairs
//! per vertex stays bounded from the coarsest temperature to the finest and 1M-point data sets
//! cost little more than 100K ones. A subsample point stands for its cube: the points' masses
//! (column sums) are equal and add up to twice the template's (row sums), at least 1 each.
//!
//! **Closest point**: vertex i is matched to its nearest data point (on a mesh: the closest point
//! of the surface), rejected beyond `support` sigmas. **Symmetric** adds the other direction:
//! every data point (an even subsample beyond `MAX_PULLING_POINTS`) pulls its nearest vertex
//! within the same reach, with a total mass of [`DATA_PULL_MASS`] x the template's; a vertex's
//! spring then aims at the weighted mean of its own closest point and the points pulling it.
//!
//! The paper's row constraint is an equality (every vertex fully matched). Where the data have
//! a hole, that drags the vertices over it onto the hole's rim, so by default each vertex also
//! gets a slack entry (the second slack of Gold and Rangarajan's softassign), worth a tenth of
//! the median vertex's data mass: a vertex with little data in reach puts its mass there and
//! is carried by the shape term instead. `vertex_slack: false` gives the paper's equality.
//!
//! Either way, a vertex's assignment enters the solver as one spring: weight w_i = sum_j m_ij
//! (1, or 0 for a vertex with no data point in reach or excluded from data attraction) to
//! target y_i = sum_j m_ij y_j / w_i.

use glam::DVec3;
use rayon::prelude::*;

use crate::spatial::{PointTree, TriangleBvh, voxel_subsample};

/// The data as the matcher sees it.
pub(crate) struct DataSet<'a> {
    pub points: &'a [DVec3],
    pub normals: Option<&'a [DVec3]>,
    /// All points (closest-point matching, reports).
    pub tree: PointTree,
    /// The data surface, when the data are a mesh (exact closest points).
    pub surface: Option<TriangleBvh>,
}

/// A vertex's slack entry, relative to the median vertex's data mass sum_j b_j g_ij.
const VERTEX_SLACK: f64 = 0.1;

/// Subsample cube side, in sigmas.
const CELL_SIGMAS: f64 = 1.0;

/// A subsample of the data for one temperature.
pub(crate) struct Level {
    pub indices: Vec<u32>,
    pub tree: PointTree,
    /// Each subsample point's mass (its column of the assignment sums to this, slack
    /// included): the data carry twice the template's total mass, spread evenly.
    pub point_mass: f64,
}

impl Level {
    /// Voxel subsample with cubes of side sigma (about 30 points within a 3-sigma disc on a
    /// surface, whatever the temperature). `vertex_mass` is the template's total mass.
    pub fn new(data: &DataSet, sigma: f64, vertex_mass: f64) -> Level {
        let indices = voxel_subsample(data.points, CELL_SIGMAS * sigma);
        let pts: Vec<DVec3> = indices.iter().map(|&j| data.points[j as usize]).collect();
        let point_mass = (2.0 * vertex_mass / indices.len().max(1) as f64).max(1.0);
        Level { tree: PointTree::new(&pts), indices, point_mass }
    }
}

/// Matching parameters for one iteration.
pub(crate) struct MatchParams<'a> {
    pub sigma: f64,
    /// Truncation radius and slack, in sigmas.
    pub support: f64,
    pub sinkhorn_iterations: usize,
    /// Minimum dot product of vertex and data normals for a pair (None: normals unused).
    pub normal_agreement: Option<f64>,
    /// Vertices that are not attracted by the data.
    pub excluded: &'a [bool],
    /// Each vertex's share of the template's surface, relative to the mean (mean 1): its row
    /// of the assignment sums to this (slack included).
    pub vertex_mass: &'a [f64],
    /// Give every vertex a slack entry too (sum_j m_ij <= its mass instead of equal).
    pub vertex_slack: bool,
}

/// One vertex's assignment: total weight, target, and the spread sum_j m_ij |y_j - y_i|^2 (so P
/// = sum_i w_i |x_i - y_i|^2 + spread_i).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Assignment {
    pub weight: f64,
    pub target: DVec3,
    pub spread: f64,
}

/// What the balancing did.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SoftassignStats {
    pub pairs: usize,
}

/// Softassign at one temperature.
pub(crate) fn softassign(
    data: &DataSet,
    level: &Level,
    x: &[DVec3],
    vertex_normals: &[DVec3],
    params: &MatchParams,
) -> (Vec<Assignment>, SoftassignStats) {
    let sigma2 = params.sigma * params.sigma;
    let radius2 = (params.support * params.support) * sigma2;
    let kappa = (-0.5 * params.support * params.support).exp();
    // Rows: the vertices' pairs (subsample index, g), in index order (deterministic).
    let rows: Vec<Vec<(u32, f64)>> = x
        .par_iter()
        .enumerate()
        .map_init(Vec::new, |found, (i, &xi)| {
            if params.excluded[i] || params.vertex_mass[i] <= 0.0 {
                return Vec::new();
            }
            found.clear();
            level.tree.within(xi, radius2, found);
            found
                .iter()
                .filter(|&&(k, _)| {
                    compatible(
                        data,
                        level.indices[k as usize] as usize,
                        vertex_normals[i],
                        params.normal_agreement,
                    )
                })
                .map(|&(k, d2)| (k, (-0.5 * d2 / sigma2).exp()))
                .filter(|&(_, g)| g > 0.0)
                .collect()
        })
        .collect();
    let mut row_start = Vec::with_capacity(x.len() + 1);
    row_start.push(0usize);
    for r in &rows {
        row_start.push(row_start.last().unwrap() + r.len());
    }
    let pairs = *row_start.last().unwrap();
    let (pair_point, pair_g): (Vec<u32>, Vec<f64>) = rows.into_iter().flatten().unzip();
    // Columns: for every subsample point, its pairs (counting sort: deterministic).
    let m = level.indices.len();
    let mut col_start = vec![0usize; m + 1];
    for &k in &pair_point {
        col_start[k as usize + 1] += 1;
    }
    for k in 0..m {
        col_start[k + 1] += col_start[k];
    }
    let mut col_pairs = vec![0u32; pairs];
    let mut col_row = vec![0u32; pairs];
    let mut fill = col_start.clone();
    for i in 0..x.len() {
        for (p, &k) in pair_point.iter().enumerate().take(row_start[i + 1]).skip(row_start[i]) {
            let k = k as usize;
            col_pairs[fill[k]] = p as u32;
            col_row[fill[k]] = i as u32;
            fill[k] += 1;
        }
    }
    // Sinkhorn: m_ij = a_i b_j g_ij, slack_j = b_j kappa.
    let mut a = vec![1.0f64; x.len()];
    let mut b = vec![1.0f64; m];
    for _ in 0..params.sinkhorn_iterations.max(1) {
        let b_new: Vec<f64> = (0..m)
            .into_par_iter()
            .map(|k| {
                let mut s = kappa;
                for q in col_start[k]..col_start[k + 1] {
                    s += a[col_row[q] as usize] * pair_g[col_pairs[q] as usize];
                }
                level.point_mass / s
            })
            .collect();
        let change = b_new
            .iter()
            .zip(&b)
            .enumerate()
            .filter(|(k, _)| col_start[k + 1] > col_start[*k])
            .map(|(_, (n, o))| (n / o - 1.0).abs())
            .fold(0.0, f64::max);
        b = b_new;
        let sums: Vec<f64> = (0..x.len())
            .into_par_iter()
            .map(|i| (row_start[i]..row_start[i + 1]).map(|p| b[pair_point[p] as usize] * pair_g[p]).sum())
            .collect();
        // The vertex slack: a fixed fraction of the typical vertex's data mass, so a vertex
        // with much less data in reach than usual (over a hole) keeps most of its mass there.
        let vertex_slack = if params.vertex_slack {
            let mut positive: Vec<f64> = sums.iter().copied().filter(|&v| v > 0.0).collect();
            positive.sort_by(f64::total_cmp);
            positive.get(positive.len() / 2).map_or(0.0, |m| VERTEX_SLACK * m)
        } else {
            0.0
        };
        a = sums
            .iter()
            .zip(params.vertex_mass)
            .map(|(&s, &r)| if s > 0.0 { r / (s + vertex_slack) } else { 0.0 })
            .collect();
        if change < 1e-4 {
            break;
        }
    }
    let assignments = (0..x.len())
        .into_par_iter()
        .map(|i| {
            let range = row_start[i]..row_start[i + 1];
            if range.is_empty() || a[i] == 0.0 {
                return Assignment::default();
            }
            let mut weight = 0.0;
            let mut sum = DVec3::ZERO;
            for p in range.clone() {
                let mij = a[i] * b[pair_point[p] as usize] * pair_g[p];
                weight += mij;
                sum += mij * level.tree.point(pair_point[p]);
            }
            let target = sum / weight;
            let spread: f64 = range
                .map(|p| {
                    let mij = a[i] * b[pair_point[p] as usize] * pair_g[p];
                    mij * (level.tree.point(pair_point[p]) - target).length_squared()
                })
                .sum();
            Assignment { weight, target, spread }
        })
        .collect();
    (assignments, SoftassignStats { pairs })
}

/// Whether data point `j` (an index into all points) may match a vertex with `vertex_normal`:
/// always without data normals or with the test off; zero normals never veto.
fn compatible(data: &DataSet, j: usize, vertex_normal: DVec3, agreement: Option<f64>) -> bool {
    match (agreement, data.normals) {
        (Some(min_dot), Some(normals)) => {
            let n = normals[j];
            n == DVec3::ZERO || vertex_normal == DVec3::ZERO || n.dot(vertex_normal) >= min_dot
        }
        _ => true,
    }
}

/// Closest-point matching, rejecting matches beyond `support` sigmas or with disagreeing
/// normals (point data only: a mesh's closest point has no single normal to compare).
pub(crate) fn closest_points(
    data: &DataSet,
    x: &[DVec3],
    vertex_normals: &[DVec3],
    params: &MatchParams,
) -> Vec<Assignment> {
    let reach2 = (params.support * params.sigma).powi(2);
    x.par_iter()
        .enumerate()
        .map(|(i, &xi)| {
            if params.excluded[i] {
                return Assignment::default();
            }
            let target = match &data.surface {
                Some(bvh) => bvh.closest_point_within(xi, reach2.sqrt(), None).map(|c| c.point),
                None => data.tree.nearest_within(xi, reach2).and_then(|(j, _)| {
                    compatible(data, j as usize, vertex_normals[i], params.normal_agreement)
                        .then(|| data.points[j as usize])
                }),
            };
            match target {
                Some(target) => Assignment { weight: params.vertex_mass[i], target, spread: 0.0 },
                None => Assignment::default(),
            }
        })
        .collect()
}

/// The data's total pull in symmetric matching, relative to the template's total mass. Measured
/// by the pipeline on SMPL with CesiumMan at 0.25 / 0.5 / 1 / 2: violations beyond the scan's
/// 500 / 451 / 458 / 469, fold test exactly once 0.962 / 0.958 / 0.951 / 0.936, model.glb's
/// detail / control stretch 1.87 / 1.73 / 2.26 / 1.83.
pub(crate) const DATA_PULL_MASS: f64 = 0.5;
/// Most data points pulling per iteration (an even stride over the data beyond it).
const MAX_PULLING_POINTS: usize = 200_000;

/// Symmetric matching's second direction (see the module): each data point pulls its nearest
/// vertex within `support` sigmas, merged into that vertex's assignment. The nearest vertices
/// are found in parallel and summed in data order, so the result does not depend on threads.
pub(crate) fn add_data_pulls(
    data: &DataSet,
    x: &[DVec3],
    params: &MatchParams,
    assignments: &mut [Assignment],
) {
    let reach2 = (params.support * params.sigma).powi(2);
    let stride = data.points.len().div_ceil(MAX_PULLING_POINTS).max(1);
    let pulling = data.points.len().div_ceil(stride);
    let total_mass: f64 = params.vertex_mass.iter().sum();
    let w = DATA_PULL_MASS * total_mass / pulling.max(1) as f64;
    let vertices = PointTree::new(x);
    let nearest: Vec<Option<u32>> = (0..pulling)
        .into_par_iter()
        .map(|k| {
            let p = data.points[k * stride];
            vertices.nearest_within(p, reach2).map(|(i, _)| i).filter(|&i| !params.excluded[i as usize])
        })
        .collect();
    let mut pulls = vec![(0.0f64, DVec3::ZERO, 0.0f64); x.len()];
    for (k, i) in nearest.iter().enumerate() {
        if let Some(i) = *i {
            let p = data.points[k * stride];
            let e = &mut pulls[i as usize];
            e.0 += w;
            e.1 += p * w;
            e.2 += w * p.length_squared();
        }
    }
    for (a, (weight, sum, sum_sq)) in assignments.iter_mut().zip(pulls) {
        if weight == 0.0 {
            continue;
        }
        let total = a.weight + weight;
        let target = (a.target * a.weight + sum) / total;
        // The energy's spread term, sum_j m_ij |y_j - target|^2, over both directions.
        let pulled = sum_sq - 2.0 * sum.dot(target) + weight * target.length_squared();
        let spread = a.spread + a.weight * a.target.distance_squared(target) + pulled.max(0.0);
        *a = Assignment { weight: total, target, spread };
    }
}
