//! Shape-constrained fitting of a generic control model to captured data (paper section 2.2,
//! eq 1-4).
//!
//! The template (fixed topology, UVs, vertex order) is deformed to minimise E = P + S (eq 1):
//! the internal energy S (eq 2, [`ShapeParam`]) keeps every vertex where the face frames around
//! it put it on the template, which preserves the local shape and parameterisation and is
//! invariant to rigid motion and uniform scale; the external energy P (eq 3) pulls the vertices
//! to the data through an assignment m_ij found by robust point matching (softassign with an
//! outlier slack, coarse-to-fine deterministic annealing) or plain closest points. The fit
//! alternates assignment and vertex updates (eq 4's gradient descent, or a linear solve of the
//! same energy), see [`fit`] for the schedule.
//!
//! Units: every length option is in data units; the defaults are derived from the data's
//! bounding-box diagonal and the template's mean edge length, so any consistent unit works.

mod frames;
mod matching;
pub mod pose;
mod refine;
mod solve;
#[cfg(test)]
mod tests;
mod validate;

use std::time::Instant;

use glam::{DVec3, Vec3};

use crate::error::{Element, Error, Result};
use crate::mesh::Mesh;
use crate::metro::{MetroOptions, MetroReport};
use crate::progress::{Progress, Tracker};
use crate::spatial::{PointTree, TriangleBvh};

pub use crate::numeric::Similarity;
pub use frames::{Drift, FrameTerm, ShapeParam};
pub use pose::{PoseOptions, PoseReport, pose_to_data};

use matching::{Assignment, DataSet, Level, MatchParams};
use solve::{LinearSolver, SolveWeights, Springs};

pub use refine::RefineReport;

/// How template vertices are matched to data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Matching {
    /// Robust point matching: softassign with outlier slack and deterministic annealing.
    #[default]
    Rpm,
    /// Nearest data point (closest surface point for mesh data), rejected beyond the support.
    ClosestPoint,
    /// Closest point both ways: each vertex is pulled to its closest data point as with
    /// `ClosestPoint`, and each data point pulls its nearest vertex (within the support), so
    /// data the template does not reach yet (feet, fingertips) still draw it. Without RPM's
    /// competition for points, the template's layout on the surface is kept: on SMPL with
    /// CesiumMan, RPM folds a strip of the chest over itself (a shelf) and leaves the fold test
    /// exactly once on 0.81 of the control, this on 0.96 (docs/fit.md).
    Symmetric,
}

/// How the vertices are moved for a fixed assignment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Solver {
    /// Sparse linear solve of the energy with the frames' normals frozen (fast).
    #[default]
    Linear,
    /// Explicit gradient descent, eq 4.
    GradientDescent,
}

/// How the template is placed before fitting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PreAlign {
    /// As given.
    None,
    /// A similarity: from the landmarks when there are at least 3 (least squares), otherwise
    /// matching centroids and RMS radii (translation and scale, no rotation).
    #[default]
    Similarity,
}

/// A user correspondence: template vertex `vertex` should land on `target` (a data position).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    pub vertex: u32,
    pub target: DVec3,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    pub matching: Matching,
    pub solver: Solver,
    pub prealign: PreAlign,
    /// Before every vertex update, move the whole template by the similarity that best maps it
    /// onto its current matches (S is invariant to it). Ignored when vertices are fixed.
    pub similarity_steps: bool,
    /// Weight of S (eq 2) at the last level. The paper's E = P + S is 1.
    pub shape_weight: f64,
    /// Anneal the shape weight with the temperature: shape_weight x (sigma / final_sigma)^2.
    pub anneal_shape_weight: bool,
    /// Weight of P (eq 3).
    pub data_weight: f64,
    /// Weight of each landmark spring, relative to one vertex's data weight.
    pub landmark_weight: f64,
    pub landmarks: Vec<Landmark>,
    /// Template vertices not attracted by the data ("free" regions: mouth, eye sockets); the
    /// shape term still carries them.
    pub excluded: Vec<u32>,
    /// Template vertices that keep their (pre-aligned) positions.
    pub fixed: Vec<u32>,
    /// Annealing start, as a Gaussian width in data units; None = 0.1 x the data's diagonal.
    pub initial_sigma: Option<f64>,
    /// Annealing end; None = 0.1 x the template's mean edge length after pre-alignment (small
    /// enough that the Gaussian means sit on the surface: their bias is about sigma^2 / R), or
    /// the data's point spacing (median nearest-neighbour distance) if that is larger, so
    /// that every vertex keeps points within reach.
    pub final_sigma: Option<f64>,
    /// sigma is multiplied by this at each level (0 < rate < 1).
    pub anneal_rate: f64,
    /// Most assignment/update iterations at each level before the last (a level also ends
    /// early once an iteration moves the vertices by at most `tolerance`).
    pub iterations_per_level: u32,
    /// Iteration cap at the last level; the fit converges when an iteration moves the vertices
    /// by at most `tolerance` x the data's diagonal (RMS over the vertices).
    pub final_iterations: u32,
    pub tolerance: f64,
    /// Gaussian truncation and outlier slack, in sigmas.
    pub support: f64,
    /// Give template vertices an outlier slack too, so vertices over holes in the data are not
    /// forced onto far points (see `matching`); false = the paper's constraints exactly.
    pub vertex_slack: bool,
    /// Column/row normalisation passes per assignment. Few passes balance softly: with a
    /// template whose surface differs from the data's, tight balancing forces far matches (on
    /// the horse fit at 30 degrees, 30 passes end with a Hausdorff distance of 0.12 of the
    /// diagonal against 0.010 for 3 passes).
    pub sinkhorn_iterations: u32,
    /// With data normals: pairs whose normals' dot product is below this are not matched.
    /// -1 disables the test.
    pub normal_agreement: f64,
    /// Gradient descent: steps per assignment and step length (1 = to the targets' mean).
    pub gradient_steps: u32,
    pub gradient_step: f64,
    /// Steps of the last stage, which moves the vertices along the data's normals until the
    /// data lie on the fitted surface, not only its vertices (point-to-plane; see `refine`).
    /// 0 ends with the paper's fit. Measured on the horse's 2,500-triangle control, perturbed
    /// and fitted back: Metro mean 2.3x a quadric simplification's without it, 0.9x with 10.
    pub refine_iterations: u32,
    /// The refinement's regulariser, relative to a vertex's normal stiffness: larger keeps the
    /// vertices closer to where the fit put them.
    pub refine_stiffness: f64,
    /// Metro sampling for the report; None skips it. The default takes 50,000 face and 50,000
    /// edge samples per direction plus the vertices (a mesh's own default, 10 samples per
    /// triangle of the larger mesh, would cost more than the fit on a large scan).
    pub metro: Option<MetroOptions>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            matching: Matching::Rpm,
            solver: Solver::Linear,
            prealign: PreAlign::Similarity,
            similarity_steps: true,
            shape_weight: 1.0,
            anneal_shape_weight: true,
            data_weight: 1.0,
            landmark_weight: 10.0,
            landmarks: Vec::new(),
            excluded: Vec::new(),
            fixed: Vec::new(),
            initial_sigma: None,
            final_sigma: None,
            anneal_rate: 0.7,
            iterations_per_level: 6,
            final_iterations: 80,
            tolerance: 1e-4,
            support: 3.0,
            vertex_slack: true,
            sinkhorn_iterations: 3,
            normal_agreement: 0.0,
            gradient_steps: 10,
            gradient_step: 0.5,
            refine_iterations: 10,
            refine_stiffness: 0.1,
            metro: Some(MetroOptions {
                face_samples: Some(50_000),
                edge_samples: Some(50_000),
                ..MetroOptions::default()
            }),
        }
    }
}

/// The data a template is fitted to.
#[derive(Clone, Debug)]
pub struct FitData<'a> {
    points: Vec<DVec3>,
    normals: Option<Vec<DVec3>>,
    mesh: Option<&'a Mesh>,
}

impl<'a> FitData<'a> {
    /// Points (x, y, z); every coordinate must be finite.
    pub fn from_points(points: &[Vec3]) -> Result<FitData<'static>> {
        Ok(FitData { points: finite_points(points, Element::Point)?, normals: None, mesh: None })
    }

    /// Points with normals (used to keep front and back apart; zero normals are ignored).
    pub fn from_points_with_normals(points: &[Vec3], normals: &[Vec3]) -> Result<FitData<'static>> {
        if normals.len() != points.len() {
            return Err(Error::AttributeLength {
                element: Element::Normal,
                len: normals.len(),
                expected: points.len(),
            });
        }
        let normals =
            finite_points(normals, Element::Normal)?.into_iter().map(|n| n.normalize_or_zero()).collect();
        Ok(FitData { points: finite_points(points, Element::Point)?, normals: Some(normals), mesh: None })
    }

    /// A mesh: its referenced vertices with their normals are the points, and distances
    /// (closest-point matching, Metro) are measured to its surface.
    pub fn from_mesh(mesh: &'a Mesh) -> FitData<'a> {
        let mut used = vec![false; mesh.vertex_count()];
        for t in mesh.triangles() {
            for &v in t {
                used[v as usize] = true;
            }
        }
        let normals = mesh.vertex_normals();
        let (points, normals) = (0..mesh.vertex_count())
            .filter(|&v| used[v])
            .map(|v| (mesh.position_f64(v as u32), normals[v]))
            .unzip();
        FitData { points, normals: Some(normals), mesh: Some(mesh) }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    fn bbox_diagonal(&self) -> f64 {
        let lo = self.points.iter().fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
        let hi = self.points.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
        (hi - lo).length()
    }
}

fn finite_points(points: &[Vec3], element: Element) -> Result<Vec<DVec3>> {
    for (i, p) in points.iter().enumerate() {
        for c in 0..3 {
            if !p[c].is_finite() {
                return Err(Error::NonFinite { element, index: i, component: c });
            }
        }
    }
    Ok(points.iter().map(|p| p.as_dvec3()).collect())
}

/// What [`fit`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// Assignment/update iterations in all levels.
    pub iterations: u32,
    /// Annealing levels run (1 for closest-point matching with equal sigmas).
    pub levels: u32,
    /// The last level ended with an RMS vertex move within the tolerance. When false the
    /// fitted mesh is the last iterate.
    pub converged: bool,
    /// RMS vertex move of the last iteration, in data units.
    pub last_move: f64,
    /// The data's bounding-box diagonal (the unit of `tolerance`).
    pub diagonal: f64,
    pub initial_sigma: f64,
    pub final_sigma: f64,
    /// The pre-alignment applied to the template.
    pub prealign: Similarity,
    /// The similarity of the pre-alignment and all similarity steps together.
    pub similarity: Similarity,
    /// P (eq 3) with the last assignment, S (eq 2) and the landmark term, at the result.
    pub data_energy: f64,
    pub shape_energy: f64,
    pub landmark_energy: f64,
    /// RMS distance of the landmark vertices from their targets.
    pub landmark_rms: f64,
    /// Vertices with a data match in the last assignment.
    pub matched_vertices: usize,
    /// Data points used at the last level (after subsampling).
    pub points_used: usize,
    /// Matched pairs at the last level.
    pub pairs: usize,
    pub drift: Drift,
    /// The last stage (point-to-plane refinement); zeros when it did not run.
    pub refine: RefineReport,
    /// Metro between the fitted mesh (a) and the data (b): for point data, forward distances go
    /// from the fitted surface's samples to the nearest data point and backward ones from every
    /// data point to the fitted surface.
    pub metro: Option<MetroReport>,
    pub fallback_corners: usize,
    pub degenerate_frames: usize,
    pub cg_iterations: u64,
    pub seconds: f64,
    pub seconds_matching: f64,
    pub seconds_solving: f64,
    pub seconds_metro: f64,
}

/// Fits `template` to `data`. The result has the template's topology, vertex order and UVs;
/// normals, if the template had them, are recomputed.
///
/// Schedule: sigma goes from `initial_sigma` to `final_sigma` geometrically (`anneal_rate`);
/// at each level the data are subsampled for it and `iterations_per_level` iterations run
/// (`final_iterations` at the last), each one: match, similarity step, vertex update. Closest-
/// point matching follows the same schedule (sigma then only sets the rejection distance).
/// Not converging is reported in [`FitReport::converged`], not as an error.
pub fn fit(
    template: &Mesh,
    data: &FitData,
    options: &FitOptions,
    progress: Option<&dyn Progress>,
) -> Result<(Mesh, FitReport)> {
    let start = Instant::now();
    let n = template.vertex_count();
    options.validate(n)?;
    if data.is_empty() {
        return Err(Error::InvalidArgument("no data points".into()));
    }
    if options.matching == Matching::Rpm && data.len() < n {
        return Err(Error::InvalidArgument(format!(
            "robust point matching needs at least as many data points as template vertices ({} < {n}); use closest-point matching",
            data.len()
        )));
    }
    let diag = data.bbox_diagonal();
    if diag.is_nan() || diag <= 0.0 {
        return Err(Error::InvalidArgument("the data points all coincide".into()));
    }
    let flags = |list: &[u32]| {
        let mut f = vec![false; n];
        for &v in list {
            f[v as usize] = true;
        }
        f
    };
    let (excluded, fixed) = (flags(&options.excluded), flags(&options.fixed));

    let param = ShapeParam::new(template);
    let linear = (options.solver == Solver::Linear).then(|| LinearSolver::new(&param));
    let moments = data_moments(data, diag);
    let vertex_mass = vertex_masses(template);
    let total_mass: f64 = vertex_mass.iter().sum();

    let prealign = match options.prealign {
        PreAlign::None => Similarity::IDENTITY,
        PreAlign::Similarity => prealignment(template, moments, &options.landmarks),
    };
    let x: Vec<DVec3> = template.positions().iter().map(|p| prealign.apply(p.as_dvec3())).collect();

    let dataset = DataSet {
        points: &data.points,
        normals: data.normals.as_deref(),
        tree: PointTree::new(&data.points),
        surface: data.mesh.map(TriangleBvh::from_mesh),
    };
    let mean_edge = mean_edge_length(template.triangles(), &x);
    let final_sigma = options
        .final_sigma
        .unwrap_or((FINAL_SIGMA_EDGES * mean_edge).max(data_spacing(&data.points, &dataset.tree)));
    let initial_sigma = options.initial_sigma.unwrap_or(0.1 * diag).max(final_sigma);
    let sigmas = annealing_schedule(initial_sigma, final_sigma, options.anneal_rate);
    let planned: u64 = (sigmas.len() as u64 - 1) * options.iterations_per_level as u64
        + options.final_iterations as u64
        + options.refine_iterations as u64
        + 1;
    let tracker = Tracker::new(progress, planned);

    let annealing = Annealing {
        template,
        data,
        options,
        dataset: &dataset,
        param: &param,
        linear: linear.as_ref(),
        excluded: &excluded,
        fixed: &fixed,
        any_fixed: fixed.iter().any(|&f| f),
        vertex_mass: &vertex_mass,
        total_mass,
        moments,
        normal_agreement: (options.normal_agreement > -1.0).then_some(options.normal_agreement),
        proximal: linear.as_ref().map_or(0.0, |l| 1e-3 * l.mean_diagonal()),
        final_sigma,
        diag,
        tracker: &tracker,
    };
    let mut state = FitState {
        x,
        similarity: prealign,
        iterations: 0,
        converged: false,
        last_move: f64::INFINITY,
        assignments: Vec::new(),
        last_stats: (0, 0),
        cg_iterations: 0,
        seconds_matching: 0.0,
        seconds_solving: 0.0,
    };
    for (level_index, &sigma) in sigmas.iter().enumerate() {
        annealing.level(&mut state, sigma, level_index + 1 == sigmas.len())?;
    }
    let refine = annealing.refine(&mut state)?;
    annealing.report(state, refine, start, sigmas.len() as u32, initial_sigma, prealign)
}

/// The temperatures of the deterministic annealing: from `initial_sigma` down by `rate` while
/// above `final_sigma`, ending at `final_sigma` exactly.
fn annealing_schedule(initial_sigma: f64, final_sigma: f64, rate: f64) -> Vec<f64> {
    let mut sigmas = vec![initial_sigma];
    while *sigmas.last().unwrap() * rate > final_sigma {
        let s = *sigmas.last().unwrap() * rate;
        sigmas.push(s);
    }
    if *sigmas.last().unwrap() > final_sigma {
        sigmas.push(final_sigma);
    }
    sigmas
}

/// What the fit's iterations read and never change: the template, its shape parameterisation,
/// the data and the per-vertex flags.
struct Annealing<'a> {
    template: &'a Mesh,
    data: &'a FitData<'a>,
    options: &'a FitOptions,
    dataset: &'a DataSet<'a>,
    param: &'a ShapeParam,
    linear: Option<&'a LinearSolver>,
    excluded: &'a [bool],
    fixed: &'a [bool],
    any_fixed: bool,
    vertex_mass: &'a [f64],
    total_mass: f64,
    moments: (DVec3, f64),
    normal_agreement: Option<f64>,
    proximal: f64,
    final_sigma: f64,
    diag: f64,
    tracker: &'a Tracker<'a>,
}

/// What the fit's iterations change: the positions, the similarity applied so far, the last
/// assignment and the counters and clocks for the report.
struct FitState {
    x: Vec<DVec3>,
    similarity: Similarity,
    iterations: u32,
    converged: bool,
    last_move: f64,
    assignments: Vec<Assignment>,
    /// Points used and pairs formed by the last matching.
    last_stats: (usize, usize),
    cg_iterations: u64,
    seconds_matching: f64,
    seconds_solving: f64,
}

impl Annealing<'_> {
    /// One temperature of the annealing: up to its iteration budget of match, similarity step
    /// and vertex update, stopping early when the vertices stop moving (convergence when that
    /// happens at the last temperature).
    fn level(&self, state: &mut FitState, sigma: f64, last_level: bool) -> Result<()> {
        let (options, data, n) = (self.options, self.data, self.template.vertex_count());
        let t0 = Instant::now();
        let level =
            (options.matching == Matching::Rpm).then(|| Level::new(self.dataset, sigma, self.total_mass));
        state.seconds_matching += t0.elapsed().as_secs_f64();
        let budget = if last_level { options.final_iterations } else { options.iterations_per_level };
        let params = MatchParams {
            sigma,
            support: options.support,
            sinkhorn_iterations: options.sinkhorn_iterations as usize,
            normal_agreement: self.normal_agreement,
            excluded: self.excluded,
            vertex_mass: self.vertex_mass,
            vertex_slack: options.vertex_slack,
        };
        // Stiffness annealed with the temperature (as TPS-RPM anneals its regulariser): nearly
        // rigid while the assignment is blurred, the paper's E = P + S at the end.
        let shape_weight = if options.anneal_shape_weight {
            options.shape_weight * (sigma / self.final_sigma).powi(2)
        } else {
            options.shape_weight
        };
        // A wide Gaussian's weighted means lie inside the surface (by about sigma^2 / R), which
        // would shrink the template: scale is fitted only once sigma is small against the data.
        let with_scale = sigma <= SCALE_SIGMA * self.moments.1;
        for _ in 0..budget {
            self.tracker.advance(1)?;
            let t0 = Instant::now();
            let x = &state.x;
            let normals = vertex_normals(self.template.triangles(), x);
            state.assignments = match &level {
                Some(level) => {
                    let (a, stats) = matching::softassign(self.dataset, level, x, &normals, &params);
                    state.last_stats = (level.indices.len(), stats.pairs);
                    a
                }
                None => {
                    state.last_stats = (data.len(), 0);
                    let mut a = matching::closest_points(self.dataset, x, &normals, &params);
                    if options.matching == Matching::Symmetric {
                        matching::add_data_pulls(self.dataset, x, &params, &mut a);
                    }
                    a
                }
            };
            state.seconds_matching += t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let before = state.x.clone();
            if options.similarity_steps && !self.any_fixed {
                let step = similarity_step(&state.x, &state.assignments, options, with_scale);
                if let Some(step) = step {
                    for p in &mut state.x {
                        *p = step.apply(*p);
                    }
                    state.similarity = step.compose(&state.similarity);
                }
            }
            let springs = springs(&state.assignments, options, n);
            state.x = self.update_vertices(state, &springs, shape_weight);
            state.seconds_solving += t0.elapsed().as_secs_f64();
            state.iterations += 1;
            state.last_move = (state.x.iter().zip(&before).map(|(a, b)| a.distance_squared(*b)).sum::<f64>()
                / n as f64)
                .sqrt();
            if !state.last_move.is_finite() {
                return Err(Error::InvalidArgument(
                    "the fit diverged (non-finite positions); lower the weights or the step".into(),
                ));
            }
            if state.last_move <= options.tolerance * self.diag {
                if last_level {
                    state.converged = true;
                }
                break;
            }
        }
        Ok(())
    }

    /// The vertex update for fixed springs: the sparse linear solve, or explicit gradient steps
    /// (eq 4).
    fn update_vertices(&self, state: &mut FitState, springs: &Springs, shape_weight: f64) -> Vec<DVec3> {
        let x = &state.x;
        match self.linear {
            Some(solver) => {
                let weights = SolveWeights {
                    shape_weight,
                    proximal: self.proximal * shape_weight,
                    tolerance: FIT_CG_TOLERANCE,
                };
                let (next, used_iterations) = solver.solve(self.param, springs, self.fixed, x, &weights);
                state.cg_iterations += used_iterations as u64;
                next
            }
            None => {
                let mut y = x.clone();
                for _ in 0..self.options.gradient_steps {
                    y = solve::gradient_step(
                        self.param,
                        shape_weight,
                        springs,
                        self.fixed,
                        self.options.gradient_step,
                        &y,
                    );
                }
                y
            }
        }
    }

    /// The final refinement to the data's tangent planes (landmarked, fixed and excluded
    /// vertices stay put).
    fn refine(&self, state: &mut FitState) -> Result<RefineReport> {
        let (options, data) = (self.options, self.data);
        // Landmarked vertices stay where their springs put them: the user placed them.
        let mut frozen: Vec<bool> = self.fixed.iter().zip(self.excluded).map(|(f, e)| *f || *e).collect();
        for l in &options.landmarks {
            frozen[l.vertex as usize] = true;
        }
        let refine_params = refine::RefineParams {
            triangles: self.template.triangles(),
            points: &data.points,
            normals: data.normals.as_deref(),
            frozen: &frozen,
            iterations: options.refine_iterations,
            reach: options.support * self.final_sigma,
            stiffness: options.refine_stiffness,
            max_step: self.final_sigma,
        };
        let t0 = Instant::now();
        let refine = if options.refine_iterations > 0 {
            refine::refine_to_data_planes(&mut state.x, &refine_params, &|| self.tracker.advance(1))?
        } else {
            RefineReport::default()
        };
        state.seconds_solving += t0.elapsed().as_secs_f64();
        Ok(refine)
    }

    /// The fitted mesh and its report: the energies at the end, Metro to the data, the
    /// counters and the clocks (`start` is when the fit began).
    fn report(
        &self,
        state: FitState,
        refine: RefineReport,
        start: Instant,
        levels: u32,
        initial_sigma: f64,
        prealign: Similarity,
    ) -> Result<(Mesh, FitReport)> {
        let (options, data, param) = (self.options, self.data, self.param);
        let FitState { x, assignments, .. } = &state;
        let data_energy: f64 = assignments
            .iter()
            .zip(x)
            .map(|(a, &xi)| a.weight * xi.distance_squared(a.target) + a.spread)
            .sum();
        let landmark_sq: Vec<f64> =
            options.landmarks.iter().map(|l| x[l.vertex as usize].distance_squared(l.target)).collect();
        let landmark_energy = options.landmark_weight * landmark_sq.iter().fold(0.0, |a, b| a + b);
        let landmark_rms = if landmark_sq.is_empty() {
            0.0
        } else {
            (landmark_sq.iter().sum::<f64>() / landmark_sq.len() as f64).sqrt()
        };
        let shape_energy = param.energy(x);
        let drift = param.drift(x);
        let fitted = fitted_mesh(self.template, x)?;
        let t0 = Instant::now();
        let metro = match &options.metro {
            Some(metro_options) => Some(match data.mesh {
                Some(mesh) => crate::metro::metro(&fitted, mesh, metro_options, None)?,
                None => crate::metro::metro_points(
                    &fitted,
                    &data.points,
                    &self.dataset.tree,
                    metro_options,
                    None,
                )?,
            }),
            None => None,
        };
        let seconds_metro = t0.elapsed().as_secs_f64();
        self.tracker.finish()?;
        let report = FitReport {
            iterations: state.iterations,
            levels,
            converged: state.converged,
            last_move: state.last_move,
            diagonal: self.diag,
            initial_sigma,
            final_sigma: self.final_sigma,
            prealign,
            similarity: state.similarity,
            data_energy,
            shape_energy,
            landmark_energy,
            landmark_rms,
            matched_vertices: assignments.iter().filter(|a| a.weight > 0.0).count(),
            points_used: state.last_stats.0,
            pairs: state.last_stats.1,
            drift,
            refine,
            metro,
            fallback_corners: param.fallback_corners,
            degenerate_frames: param.degenerate_frames,
            cg_iterations: state.cg_iterations,
            seconds: start.elapsed().as_secs_f64(),
            seconds_matching: state.seconds_matching,
            seconds_solving: state.seconds_solving,
            seconds_metro,
        };
        Ok((fitted, report))
    }
}

/// Default final sigma, in template mean edge lengths.
const FINAL_SIGMA_EDGES: f64 = 0.1;

/// Scale enters the similarity steps once sigma is below this fraction of the data's RMS radius.
const SCALE_SIGMA: f64 = 0.1;

/// What [`relax`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelaxReport {
    pub iterations: u32,
    /// The last iteration moved no vertex by more than the tolerance.
    pub converged: bool,
    /// S (eq 2) at the start and at the end.
    pub initial_energy: f64,
    pub final_energy: f64,
}

/// Minimises the internal energy S alone (Figure 4): from `start` (positions of `template`'s
/// vertices, e.g. a distorted copy), the template's local shape is restored up to a
/// similarity. The RMS radius about the centroid is held at the start's after every step (S
/// alone would also fall by shrinking the mesh to a point). Stops when an iteration moves no vertex by more than `tolerance` x the bounding
/// diagonal of `start`, or after `max_iterations`.
pub fn relax(
    template: &Mesh,
    start: &[DVec3],
    solver: Solver,
    max_iterations: u32,
    tolerance: f64,
) -> Result<(Vec<DVec3>, RelaxReport)> {
    let n = template.vertex_count();
    if start.len() != n {
        return Err(Error::AttributeLength { element: Element::Position, len: start.len(), expected: n });
    }
    if let Some(i) = start.iter().position(|p| !p.is_finite()) {
        return Err(Error::NonFinite { element: Element::Position, index: i, component: 0 });
    }
    if !(tolerance.is_finite() && tolerance >= 0.0) {
        return Err(Error::InvalidArgument(format!("tolerance must be finite and >= 0, got {tolerance}")));
    }
    let param = ShapeParam::new(template);
    let lo = start.iter().fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
    let hi = start.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
    let limit = tolerance * (hi - lo).length();
    let springs = Springs::new(n);
    let fixed = vec![false; n];
    let linear = (solver == Solver::Linear).then(|| LinearSolver::new(&param));
    let mu = linear.as_ref().map_or(0.0, |l| RELAX_PROXIMAL * l.mean_diagonal());
    let mut x = start.to_vec();
    let start_radius = centroid_radius(&x).1;
    let initial_energy = param.energy(&x);
    let (mut iterations, mut converged) = (0, false);
    while iterations < max_iterations {
        let next = match &linear {
            Some(l) => {
                let weights = SolveWeights { shape_weight: 1.0, proximal: mu, tolerance: RELAX_CG_TOLERANCE };
                l.solve(&param, &springs, &fixed, &x, &weights).0
            }
            None => solve::gradient_step(&param, 1.0, &springs, &fixed, RELAX_STEP, &x),
        };
        // S(k x) = k^2 S(x): shrinking lowers S without changing the shape, and explicit steps
        // drift that way (to the trivial minimum, a point). Shape is what is restored, so the
        // size is held at the start's RMS radius.
        let (centre, radius) = centroid_radius(&next);
        let next: Vec<DVec3> = if radius > 0.0 {
            next.iter().map(|&p| centre + (p - centre) * (start_radius / radius)).collect()
        } else {
            next
        };
        let moved = next.iter().zip(&x).map(|(a, b)| a.distance(*b)).fold(0.0, f64::max);
        x = next;
        iterations += 1;
        if moved <= limit {
            converged = true;
            break;
        }
    }
    let final_energy = param.energy(&x);
    Ok((x, RelaxReport { iterations, converged, initial_energy, final_energy }))
}

/// Relative CG residual of a fitting iteration's solve and of a relaxation step's.
const FIT_CG_TOLERANCE: f64 = 1e-4;
const RELAX_CG_TOLERANCE: f64 = 1e-7;

/// Gradient-descent step of [`relax`] (1 = to the frames' mean reconstruction, which
/// overshoots and oscillates on a torus).
const RELAX_STEP: f64 = 0.5;

/// Proximal weight of a relaxation step, relative to the shape matrix's mean diagonal.
const RELAX_PROXIMAL: f64 = 1e-3;

/// Landmarks (>= 3, not collinear) give a least-squares similarity; otherwise the centroids
/// and RMS radii of the two surfaces are matched (area-weighted on meshes, voxel-uniform on
/// points, so vertex density does not bias them).
fn prealignment(template: &Mesh, data_moments: (DVec3, f64), landmarks: &[Landmark]) -> Similarity {
    if landmarks.len() >= 3
        && let Some(s) =
            Similarity::fit(landmarks.iter().map(|l| (template.position_f64(l.vertex), l.target, 1.0)), true)
    {
        return s;
    }
    let (ct, rt) = surface_moments(template);
    let (cd, rd) = data_moments;
    let scale = if rt > 0.0 && rd > 0.0 { rd / rt } else { 1.0 };
    Similarity { scale, rotation: glam::DQuat::IDENTITY, translation: cd - scale * ct }
}

/// Area-weighted centroid and RMS distance from it of a mesh's surface.
fn surface_moments(mesh: &Mesh) -> (DVec3, f64) {
    let (area, centre) = mesh.area_centroid();
    if area.is_nan() || area <= 0.0 {
        return (DVec3::ZERO, 0.0);
    }
    let mut second = 0.0;
    for t in 0..mesh.triangle_count() {
        let [a, b, c] = mesh.triangle_f64(t);
        let g = (a + b + c) / 3.0;
        // A triangle's own second moment about its centroid is the sum of its corners' / 12.
        let own = (a.distance_squared(g) + b.distance_squared(g) + c.distance_squared(g)) / 12.0;
        second += mesh.triangle_area(t) * (g.distance_squared(centre) + own);
    }
    (centre, (second / area).sqrt())
}

/// Centroid and RMS radius of the data: the mesh's surface, or the points voxel-subsampled at
/// 1 % of their diagonal (uniform in space, whatever the scanner's density).
fn data_moments(data: &FitData, diag: f64) -> (DVec3, f64) {
    if let Some(mesh) = data.mesh {
        return surface_moments(mesh);
    }
    let kept = crate::spatial::voxel_subsample(&data.points, 0.01 * diag);
    let pts: Vec<DVec3> = kept.iter().map(|&j| data.points[j as usize]).collect();
    centroid_radius(&pts)
}

/// Centroid and RMS distance from it.
fn centroid_radius(points: &[DVec3]) -> (DVec3, f64) {
    let c = points.iter().sum::<DVec3>() / points.len().max(1) as f64;
    let r = (points.iter().map(|p| p.distance_squared(c)).sum::<f64>() / points.len().max(1) as f64).sqrt();
    (c, r)
}

fn similarity_step(
    x: &[DVec3],
    assignments: &[Assignment],
    options: &FitOptions,
    with_scale: bool,
) -> Option<Similarity> {
    let data = x.iter().zip(assignments).map(|(&xi, a)| (xi, a.target, options.data_weight * a.weight));
    let marks = options.landmarks.iter().map(|l| (x[l.vertex as usize], l.target, options.landmark_weight));
    Similarity::fit(data.chain(marks), with_scale)
}

fn springs(assignments: &[Assignment], options: &FitOptions, n: usize) -> Springs {
    let mut s = Springs::new(n);
    for (i, a) in assignments.iter().enumerate() {
        if a.weight > 0.0 {
            s.add(i, options.data_weight * a.weight, a.target);
        }
    }
    for l in &options.landmarks {
        s.add(l.vertex as usize, options.landmark_weight, l.target);
    }
    s
}

/// The median distance from a data point to its nearest neighbour (over at most 1,000 points
/// taken at an even stride).
fn data_spacing(points: &[DVec3], tree: &PointTree) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let stride = points.len().div_ceil(1000);
    let sample: Vec<DVec3> = points.iter().step_by(stride).copied().collect();
    let mut found = Vec::new();
    let mut d: Vec<f64> = sample
        .iter()
        .map(|&p| {
            tree.k_nearest(p, 2, &mut found);
            found.get(1).map_or(0.0, |&(_, d2)| d2.sqrt())
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// Each vertex's share of the surface (a third of its triangles' areas) over the mean share:
/// P sums the data error across the model surface, so a vertex weighs what it covers.
fn vertex_masses(mesh: &Mesh) -> Vec<f64> {
    let mut area = vec![0.0; mesh.vertex_count()];
    for (t, tri) in mesh.triangles().iter().enumerate() {
        let a = mesh.triangle_area(t) / 3.0;
        for &v in tri {
            area[v as usize] += a;
        }
    }
    let used = area.iter().filter(|&&a| a > 0.0).count().max(1);
    let mean = area.iter().sum::<f64>() / used as f64;
    if mean > 0.0 {
        area.iter_mut().for_each(|a| *a /= mean);
    }
    area
}

fn mean_edge_length(triangles: &[[u32; 3]], x: &[DVec3]) -> f64 {
    let mut sum = 0.0;
    for t in triangles {
        for k in 0..3 {
            sum += x[t[k] as usize].distance(x[t[(k + 1) % 3] as usize]);
        }
    }
    sum / (3 * triangles.len()).max(1) as f64
}

fn vertex_normals(triangles: &[[u32; 3]], x: &[DVec3]) -> Vec<DVec3> {
    let mut acc = vec![DVec3::ZERO; x.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| x[v as usize]);
        let n = (b - a).cross(c - a);
        for &v in t {
            acc[v as usize] += n;
        }
    }
    acc.into_iter().map(|n| n.normalize_or_zero()).collect()
}

fn fitted_mesh(template: &Mesh, x: &[DVec3]) -> Result<Mesh> {
    let positions: Vec<Vec3> = x.iter().map(|p| p.as_vec3()).collect();
    if positions.iter().any(|p| !p.is_finite()) {
        return Err(Error::InvalidArgument("the fit produced positions outside the f32 range".into()));
    }
    let mut mesh = Mesh::new(positions, template.triangles().to_vec())?;
    if let Some(uvs) = template.uvs() {
        mesh = mesh.with_uvs(uvs.to_vec())?;
    }
    if template.normals().is_some() {
        let normals = mesh.vertex_normals().into_iter().map(|n| n.as_vec3()).collect();
        mesh = mesh.with_normals(normals)?;
    }
    Ok(mesh)
}
