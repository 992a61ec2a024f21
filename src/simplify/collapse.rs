//! The collapse loop: a working mesh with triangle slots that die but never move (so slot
//! order is the output's triangle order), a queue of edge collapses by quadric cost, and the
//! tests each popped collapse must pass.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use std::time::Instant;

use glam::DVec3;

use super::quadric::Quadric;
use super::remap::{Failure, Injectivity, Marks, Reads, Writes};
use super::{Rejections, SimplifyOptions, SimplifyReport, StopReason, Timings};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::metro::metro;
use crate::numeric::edge_key;
use crate::param::mapper::Corners;
use crate::param::{CheckOptions, Param, ParamOptions, PointParam};
use crate::progress::{Progress, Tracker};
use rayon::prelude::*;

/// Weight of the planes that hold open borders in place, relative to the face planes.
const BOUNDARY_WEIGHT: f64 = 100.0;

/// Quality 4 sqrt(3) area / sum of squared edges from the cross product.
fn quality(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let l = (b - a).length_squared() + (c - b).length_squared() + (a - c).length_squared();
    if l > 0.0 { 2.0 * 3f64.sqrt() * (b - a).cross(c - a).length() / l } else { 0.0 }
}

struct Work {
    pos: Vec<DVec3>,
    tris: Vec<[u32; 3]>,
    alive: Vec<bool>,
    /// Triangle slots around each vertex, ascending (the order `Mesh::vertex_normals` sums in).
    vtris: Vec<Vec<u32>>,
    normal: Vec<DVec3>,
    corners: Vec<Corners>,
    quadric: Vec<Quadric>,
    locked: Vec<bool>,
    boundary: Vec<bool>,
    stamp: Vec<u32>,
    alive_triangles: usize,
    /// The sum of the live triangles' box sides (`box_side`), kept as they change.
    size_sum: f64,
}

/// A triangle's size: the longest side of its box.
fn box_side(c: &Corners) -> f64 {
    (c.v[0].max(c.v[1]).max(c.v[2]) - c.v[0].min(c.v[1]).min(c.v[2])).max_element()
}

impl Work {
    fn cross(&self, t: u32) -> DVec3 {
        let [a, b, c] = self.tris[t as usize].map(|v| self.pos[v as usize]);
        (b - a).cross(c - a)
    }

    fn vertex_normal(&self, v: u32) -> DVec3 {
        let mut acc = DVec3::ZERO;
        for &t in &self.vtris[v as usize] {
            acc += self.cross(t);
        }
        acc.normalize_or_zero()
    }

    /// Neighbouring vertices of v, ascending.
    fn neighbours(&self, v: u32) -> Vec<u32> {
        let mut n: Vec<u32> =
            self.vtris[v as usize].iter().flat_map(|&t| self.tris[t as usize]).filter(|&w| w != v).collect();
        n.sort_unstable();
        n.dedup();
        n
    }

    /// Does v have an edge with exactly one triangle?
    fn on_boundary(&self, v: u32) -> bool {
        let all: Vec<u32> =
            self.vtris[v as usize].iter().flat_map(|&t| self.tris[t as usize]).filter(|&w| w != v).collect();
        all.iter().any(|w| all.iter().filter(|&u| u == w).count() == 1)
    }

    /// Triangles holding both a and b.
    fn edge_triangles(&self, a: u32, b: u32) -> Vec<u32> {
        self.vtris[a as usize].iter().copied().filter(|&t| self.tris[t as usize].contains(&b)).collect()
    }
}

/// A collapse of edge (keep, gone) onto `p`.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    cost: f64,
    keep: u32,
    gone: u32,
    p: DVec3,
    error: f64,
    stamps: [u32; 2],
}

/// A queue entry: the candidate's key, without its placement (recomputed when popped, from the
/// same state as the stamps show), so that the heap's sift moves 24 bytes an entry, not 56.
#[derive(Clone, Copy, Debug)]
struct Queued {
    cost: f64,
    keep: u32,
    gone: u32,
    stamps: [u32; 2],
}

impl Candidate {
    fn queued(&self) -> Queued {
        Queued { cost: self.cost, keep: self.keep, gone: self.gone, stamps: self.stamps }
    }
}

impl PartialEq for Queued {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Queued {
    /// Reversed, so the max-heap pops the cheapest (ties to the smaller vertex pair).
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost.total_cmp(&self.cost).then((o.keep, o.gone).cmp(&(self.keep, self.gone)))
    }
}

/// What the caller passed, checked.
struct Limits {
    target: usize,
    max_error: f64,
    cos_deviation: f64,
    min_quality: f64,
}

/// The options checked against `mesh` (`SimplifyOptions::validate`), as the loop uses them.
fn validate(mesh: &Mesh, o: &SimplifyOptions) -> Result<Limits> {
    o.validate(mesh)?;
    let diag = mesh.bbox_diagonal();
    let max_error =
        o.max_error.unwrap_or(f64::INFINITY).min(o.max_error_relative.map_or(f64::INFINITY, |r| r * diag));
    Ok(Limits {
        target: o.target_triangles.unwrap_or(0),
        max_error,
        cos_deviation: o.max_normal_deviation_degrees.to_radians().cos(),
        min_quality: o.min_triangle_quality,
    })
}

/// Simplifies `mesh` by edge collapse; returns the control mesh, the parameterisation of
/// `mesh`'s vertices over it (exactly what `Param::build` with the same envelope gives), and the
/// report. The report's counts of tried and rejected collapses count attempts: a collapse
/// rejected and retried later (its neighbourhood changed) counts each time.
pub fn injective(
    mesh: &Mesh,
    options: &SimplifyOptions,
    progress: Option<&dyn Progress>,
) -> Result<(Mesh, Param, SimplifyReport)> {
    injective_windowed(mesh, options, progress, None)
}

/// `injective` testing up to `window` queue entries side by side (None: four a thread when
/// the constraint runs on several threads, else one). The result is the same for any window.
pub(crate) fn injective_windowed(
    mesh: &Mesh,
    options: &SimplifyOptions,
    progress: Option<&dyn Progress>,
    window: Option<usize>,
) -> Result<(Mesh, Param, SimplifyReport)> {
    let start = Instant::now();
    let limits = validate(mesh, options)?;
    // Edge collapse keeps a manifold mesh manifold; it cannot repair one that is not, and a
    // non-manifold edge or vertex would survive into the control mesh (issue 20).
    if let Some(at) = crate::mesh::first_non_manifold(mesh) {
        return Err(Error::NotManifold(format!("mesh: {at}; simplification needs a manifold mesh")));
    }
    let limit = options.max_abs_d.unwrap_or(mesh.bbox_diagonal());
    if !(limit.is_finite() && limit > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "the mesh's bbox diagonal is {limit}; give max_abs_d explicitly"
        )));
    }
    let tol = options.barycentric_tolerance;
    let input_triangles = mesh.triangle_count();
    let work_units = input_triangles.saturating_sub(limits.target) as u64;
    // The check and Metro phases count as an eighth of the collapse work each.
    let phase_units = work_units / 8 + 1;
    let tracker = Tracker::new(progress, work_units + 2 * phase_units);

    let mut work = Work::new(mesh, options);
    let mut constraint = options.injective.then(|| {
        let points = mesh.positions().iter().map(|p| p.as_dvec3()).collect();
        Injectivity::new(points, mesh.triangles().to_vec(), &work.corners, limit, tol, options.fold_guard)
    });
    let initial_violations = constraint.as_ref().map_or(0, |c| c.excluded.iter().filter(|&&e| e).count());
    let setup = start.elapsed().as_secs_f64();

    let collapse_start = Instant::now();
    let stats = collapse_passes(
        &mut work,
        &limits,
        constraint.as_mut(),
        &tracker,
        input_triangles,
        mesh.vertex_count(),
        window,
    )?;
    let collapse = collapse_start.elapsed().as_secs_f64();
    // A blocked run ends short of the target: the rest of the collapse share is done.
    tracker.advance(work_units.saturating_sub(stats.reported))?;

    let (control, slot_index) = work.compact()?;
    let param = control_param(mesh, &control, &slot_index, constraint.as_ref(), limit, tol)?;
    tracker.check()?;
    let check_start = Instant::now();
    let check_progress = tracker.phase(phase_units);
    let check = param.check(
        mesh,
        &CheckOptions { fold_samples: options.fold_samples, ..Default::default() },
        Some(&check_progress),
    )?;
    let check_seconds = check_start.elapsed().as_secs_f64();
    let metro_start = Instant::now();
    let metro_report = match &options.metro {
        Some(m) => Some(metro(mesh, &control, m, Some(&tracker.phase(phase_units)))?),
        None => None,
    };
    let metro_seconds = metro_start.elapsed().as_secs_f64();
    tracker.finish()?;
    let target_reached = control.triangle_count() <= limits.target;
    let stop = if target_reached {
        StopReason::TargetReached
    } else if stats.skipped_for_error {
        StopReason::MaxError
    } else {
        StopReason::Blocked
    };
    let report = SimplifyReport {
        input_vertices: mesh.vertex_count(),
        input_triangles,
        vertices: control.vertex_count(),
        triangles: control.triangle_count(),
        target_triangles: options.target_triangles,
        target_reached,
        stop,
        collapses_tried: stats.tried,
        collapses_applied: stats.applied,
        rejected: stats.rejected,
        initial_violations,
        max_collapse_error: stats.max_collapse_error,
        metro: metro_report,
        check,
        seconds: Timings {
            setup,
            collapse,
            check: check_seconds,
            metro: metro_seconds,
            total: start.elapsed().as_secs_f64(),
        },
    };
    Ok((control, param, report))
}

/// What the collapse passes did, for the report.
#[derive(Default)]
struct CollapseStats {
    rejected: Rejections,
    tried: u64,
    applied: u64,
    max_collapse_error: f64,
    /// A candidate was skipped because its error exceeded the limit.
    skipped_for_error: bool,
    /// Collapse work units passed to the tracker so far.
    reported: u64,
}

/// A collapse tested without applying it: what it would change, or why it is refused, and
/// what the test read.
struct Verdict {
    outcome: std::result::Result<Accepted, Reject>,
    reads: Reads,
}

/// An accepted collapse, ready to apply.
struct Accepted {
    c: Candidate,
    plan: Plan,
    changed: Vec<(u32, PointParam)>,
}

/// A queue entry taken ahead of its turn, with its verdict once tested.
struct Ahead {
    q: Queued,
    c: Option<Candidate>,
    /// What of the mesh its test reads, as of its test.
    footprint: Footprint,
    verdict: Option<Verdict>,
}

/// Per slot and per point, set for one applied collapse's writes and cleared after.
struct WriteMarks {
    tris: Vec<bool>,
    points: Vec<bool>,
}

/// The collapse passes: candidates cheapest first from a queue, each tried against the
/// constraints, until the target is reached or a pass applies nothing.
///
/// With several threads the next few entries of the queue are tested side by side, each
/// against the mesh as it is, and then applied one by one in queue order, exactly as one
/// thread would: an entry's verdict is kept only while no collapse applied before it changed
/// anything its test read (`Writes::conflicts`), and the entries behind a new queue entry
/// that would come first go back to the queue. The result does not depend on the thread
/// count.
fn collapse_passes(
    work: &mut Work,
    limits: &Limits,
    mut constraint: Option<&mut Injectivity>,
    tracker: &Tracker,
    input_triangles: usize,
    vertex_count: usize,
    window: Option<usize>,
) -> Result<CollapseStats> {
    let mut stats = CollapseStats::default();
    let mut grid_size = constraint.as_ref().map_or(0.0, |c| c.cell_size());
    // Per vertex, 1 + the last pass in which an applied collapse changed a triangle around it.
    let mut touched = vec![0u32; vertex_count];
    let threads = rayon::current_num_threads();
    let width = window.unwrap_or(if constraint.is_some() && threads > 1 { 4 * threads } else { 1 }).max(1);
    let mut pool: Vec<Marks> = Vec::new();
    let mut marks = WriteMarks { tris: vec![false; work.tris.len()], points: vec![false; vertex_count] };
    for pass in 0u32.. {
        // The first pass tries every edge at its optimal placement, the second every edge
        // again with the alternatives too. Later passes retry only the edges next to a
        // collapse applied in the pass before: elsewhere the patch a collapse would change is
        // as it was, and so (but for points mapped from farther away) is the verdict. This is
        // what lets a blocked run stop soon after it stops making progress.
        let mut heap = work.all_candidates((pass >= 2).then_some((&touched[..], pass)));
        let applied_before = stats.applied;
        let mut window: VecDeque<Ahead> = VecDeque::new();
        while work.alive_triangles > limits.target {
            while window.len() < width {
                let Some(q) = heap.pop() else { break };
                if !work.is_stale(&q) {
                    let c = work.candidate(q.keep, q.gone);
                    window.push_back(Ahead { q, c, footprint: Footprint::default(), verdict: None });
                }
            }
            if window.is_empty() {
                break;
            }
            let tester = Tester { work, limits, constraint: constraint.as_deref(), pass, record: width > 1 };
            test_ahead(&tester, &mut window, &mut pool, &mut marks.tris);
            // Apply in queue order while the verdicts are known.
            while work.alive_triangles > limits.target {
                let Some(front) = window.front() else { break };
                // Neither end changed since it was queued: the same candidate.
                let Some(c) = front.c.filter(|_| !work.is_stale(&front.q)) else {
                    window.pop_front();
                    continue;
                };
                if c.error > limits.max_error {
                    stats.skipped_for_error = true;
                    window.pop_front();
                    continue;
                }
                // Not tested yet: the next round of tests takes it first.
                let Some(verdict) = window.front_mut().and_then(|a| a.verdict.take()) else { break };
                window.pop_front();
                stats.tried += 1;
                match verdict.outcome {
                    Ok(accepted) => {
                        let c = accepted.c;
                        let writes = work.commit(&accepted, constraint.as_deref_mut(), width > 1);
                        stats.applied += 1;
                        stats.max_collapse_error = stats.max_collapse_error.max(c.error);
                        for v in work.two_ring(c.keep) {
                            touched[v as usize] = pass + 1;
                        }
                        let mut first: Option<Queued> = None;
                        for e in work.candidates_around(c.keep) {
                            let q = e.queued();
                            first = first.max(Some(q));
                            heap.push(q);
                        }
                        forget_stale_verdicts(&mut window, &writes, &mut marks);
                        // A new entry that comes before some taken ahead: those go back.
                        if let Some(first) = first
                            && let Some(k) = window.iter().position(|a| first > a.q)
                        {
                            window.drain(k..).for_each(|a| heap.push(a.q));
                        }
                        // Keep the grid's cells near the triangles' size as they grow.
                        if let Some(k) = constraint.as_deref_mut()
                            && stats.applied % 64 == 0
                            && work.mean_triangle_size() > 2.0 * grid_size
                        {
                            let alive = work.alive_slots();
                            k.rebuild_grid(&alive, &work.corners);
                            grid_size = k.cell_size();
                            window.iter_mut().for_each(|a| a.verdict = None);
                        }
                    }
                    Err(reason) => reason.count(&mut stats.rejected),
                }
                let done = (input_triangles - work.alive_triangles) as u64;
                if done - stats.reported >= 256 {
                    tracker.advance(done - stats.reported)?;
                    stats.reported = done;
                }
            }
        }
        // The queue ran dry (or the target is reached): another pass if this one applied
        // something (rejected collapses whose neighbourhood changed may pass now), and at
        // least one pass with the alternative placements.
        if work.alive_triangles <= limits.target || (stats.applied == applied_before && pass > 0) {
            break;
        }
    }
    Ok(stats)
}

/// Tests the window's untested entries whose footprints meet none of an earlier entry that
/// may still change the mesh (untested or accepted), side by side. The first untested entry
/// is always among them. `busy` is all false, and left so.
fn test_ahead(tester: &Tester, window: &mut VecDeque<Ahead>, pool: &mut Vec<Marks>, busy: &mut [bool]) {
    let Tester { work, limits, constraint, .. } = *tester;
    let mut jobs = Vec::new();
    let mut marked = Vec::new();
    for (i, a) in window.iter_mut().enumerate() {
        let Some(c) = a.c.filter(|c| !work.is_stale(&a.q) && c.error <= limits.max_error) else {
            continue;
        };
        if a.verdict.is_none() {
            a.footprint = work.footprint(c.keep, c.gone);
            if a.footprint.old.iter().all(|&t| !busy[t as usize]) {
                jobs.push((i, c));
            }
        }
        if a.verdict.as_ref().is_none_or(|v| v.outcome.is_ok()) {
            for &t in &a.footprint.old {
                busy[t as usize] = true;
            }
            marked.extend_from_slice(&a.footprint.old);
        }
    }
    for t in marked {
        busy[t as usize] = false;
    }
    let new_marks = || constraint.map_or_else(Marks::default, |k| k.marks());
    let verdicts: Vec<Verdict> = if jobs.len() == 1 {
        let mut m = pool.pop().unwrap_or_else(new_marks);
        let (i, c) = &jobs[0];
        let v = tester.speculate(c, &window[*i].footprint, &mut m);
        pool.push(m);
        vec![v]
    } else {
        let shared = std::sync::Mutex::new(std::mem::take(pool));
        let take = || shared.lock().ok().and_then(|mut p| p.pop()).unwrap_or_else(new_marks);
        let verdicts = jobs
            .par_iter()
            .map(|(i, c)| {
                let mut m = take();
                let v = tester.speculate(c, &window[*i].footprint, &mut m);
                if let Ok(mut p) = shared.lock() {
                    p.push(m);
                }
                v
            })
            .collect();
        *pool = shared.into_inner().unwrap_or_default();
        verdicts
    };
    for ((i, _), v) in jobs.into_iter().zip(verdicts) {
        window[i].verdict = Some(v);
    }
}

/// What testing a collapse needs besides the collapse; read-only, shared by the tests that
/// run side by side.
#[derive(Clone, Copy)]
struct Tester<'a> {
    work: &'a Work,
    limits: &'a Limits,
    constraint: Option<&'a Injectivity>,
    pass: u32,
    /// List what each test reads (`Reads`): needed only when verdicts wait for their turn.
    record: bool,
}

impl Tester<'_> {
    /// Tests collapse `c` against the topology, flip and quality tests and the constraint,
    /// and in later passes its alternative placements when the optimal one is refused.
    /// Read-only but for `marks`.
    fn speculate(&self, c: &Candidate, footprint: &Footprint, marks: &mut Marks) -> Verdict {
        let mut reads = if self.record { Reads::recording(&footprint.old) } else { Reads::default() };
        let mut outcome = self.test(c, footprint, marks, &mut reads);
        // Once the optimal placements are exhausted (later passes), a placement the
        // constraints refuse may have an acceptable alternative: the ends and the midpoint,
        // cheapest first, within the error limit.
        if self.pass > 0 && matches!(outcome, Err(Reject::Flip | Reject::Quality | Reject::Injectivity(_))) {
            for alt in self.work.alternatives(c, self.limits.max_error) {
                if let Ok(a) = self.test(&alt, footprint, marks, &mut reads) {
                    outcome = Ok(a);
                    break;
                }
            }
        }
        Verdict { outcome, reads }
    }

    fn test(
        &self,
        c: &Candidate,
        footprint: &Footprint,
        marks: &mut Marks,
        reads: &mut Reads,
    ) -> std::result::Result<Accepted, Reject> {
        self.work.pre_test(c, self.limits)?;
        let plan = self.work.plan(c, footprint);
        let changed = match self.constraint {
            Some(k) => k
                .evaluate(
                    marks,
                    &plan.old,
                    &plan.new,
                    &self.work.corners,
                    &plan.corners,
                    &plan.corner_ids,
                    c.p,
                    reads,
                )
                .map_err(Reject::Injectivity)?,
            None => Vec::new(),
        };
        Ok(Accepted { c: *c, plan, changed })
    }
}

/// Drops the verdicts in `window` that an applied collapse's `writes` may have changed.
fn forget_stale_verdicts(window: &mut VecDeque<Ahead>, writes: &Writes, marks: &mut WriteMarks) {
    if window.iter().all(|a| a.verdict.is_none()) {
        return;
    }
    for &t in &writes.tris {
        marks.tris[t as usize] = true;
    }
    for &(i, ..) in &writes.points {
        marks.points[i as usize] = true;
    }
    for a in window.iter_mut() {
        if a.verdict.as_ref().is_some_and(|v| writes.conflicts(&v.reads, &marks.tris, &marks.points)) {
            a.verdict = None;
        }
    }
    for &t in &writes.tris {
        marks.tris[t as usize] = false;
    }
    for &(i, ..) in &writes.points {
        marks.points[i as usize] = false;
    }
}

/// The input's points on the control mesh: the constraint's own assignment when it ran
/// (renumbered to the compacted triangles), else built by closest point.
fn control_param(
    mesh: &Mesh,
    control: &Mesh,
    slot_index: &[u32],
    constraint: Option<&Injectivity>,
    limit: f64,
    tol: f64,
) -> Result<Param> {
    let param_options = ParamOptions { max_abs_d: Some(limit), barycentric_tolerance: tol };
    Ok(match constraint {
        Some(k) => {
            let mut points: Vec<PointParam> = k
                .assign
                .iter()
                .map(|p| PointParam { triangle: slot_index[p.triangle as usize], ..*p })
                .collect();
            // Unconstrained points (unreferenced, or unmapped on the input) get the definition.
            let loose: Vec<usize> = (0..points.len()).filter(|&i| !k.is_constrained(i)).collect();
            if !loose.is_empty() {
                let xs: Vec<DVec3> = loose.iter().map(|&i| mesh.position_f64(i as u32)).collect();
                let (p, _) = Param::build_points(control, &xs, &param_options, None)?;
                for (&i, q) in loose.iter().zip(p.points()) {
                    points[i] = *q;
                }
            }
            Param::from_parts(control.clone(), limit, tol, points)
        }
        None => Param::build(control, mesh, &param_options, None)?.0,
    })
}

/// Why a collapse was not applied.
enum Reject {
    Topology,
    Flip,
    Quality,
    Lock,
    Injectivity(Failure),
}

impl Reject {
    fn count(self, r: &mut Rejections) {
        match self {
            Reject::Topology => r.topology += 1,
            Reject::Flip => r.flip += 1,
            Reject::Quality => r.quality += 1,
            Reject::Lock => r.lock += 1,
            Reject::Injectivity(Failure::Unmappable) => r.unmappable += 1,
            Reject::Injectivity(Failure::Eq10) => r.eq10 += 1,
            Reject::Injectivity(Failure::MappedFlip) => r.mapped_flip += 1,
            Reject::Injectivity(Failure::Fold) => r.fold += 1,
        }
    }
}

/// What a collapse changes (`Work::footprint`).
#[derive(Clone, Debug, Default)]
struct Footprint {
    /// Vertices whose normals change: the ends' rings and `keep`, ascending.
    ring: Vec<u32>,
    /// Slots whose normal-volumes change or vanish: those touching the ring or `gone`,
    /// ascending.
    old: Vec<u32>,
}

/// A collapse worked out without applying it (`Work::plan`).
struct Plan {
    /// Vertices whose normals change, ascending, and their normals afterwards.
    ring: Vec<u32>,
    normals: Vec<DVec3>,
    /// Slots whose normal-volumes change or vanish, ascending; the surviving ones and their
    /// corners afterwards.
    old: Vec<u32>,
    new: Vec<u32>,
    corners: Vec<Corners>,
    /// The surviving slots' corners, numbered within the patch (for the fold guard's bands).
    corner_ids: Vec<[u32; 3]>,
}

impl Work {
    fn new(mesh: &Mesh, options: &SimplifyOptions) -> Work {
        let n = mesh.vertex_count();
        let pos: Vec<DVec3> = mesh.positions().iter().map(|p| p.as_dvec3()).collect();
        let tris = mesh.triangles().to_vec();
        let mut vtris = vec![Vec::new(); n];
        for (t, tri) in tris.iter().enumerate() {
            for &v in tri {
                vtris[v as usize].push(t as u32);
            }
        }
        let mut w = Work {
            pos,
            alive: vec![true; tris.len()],
            alive_triangles: tris.len(),
            size_sum: 0.0,
            tris,
            vtris,
            normal: mesh.vertex_normals(),
            corners: Vec::new(),
            quadric: vec![Quadric::default(); n],
            locked: vec![false; n],
            boundary: vec![false; n],
            stamp: vec![0; n],
        };
        w.corners = (0..w.tris.len() as u32)
            .map(|t| {
                let tri = w.tris[t as usize];
                Corners { v: tri.map(|v| w.pos[v as usize]), n: tri.map(|v| w.normal[v as usize]) }
            })
            .collect();
        w.size_sum = w.corners.iter().map(box_side).sum();
        for v in 0..n as u32 {
            w.boundary[v as usize] = w.on_boundary(v);
        }
        for t in 0..w.tris.len() as u32 {
            let cross = w.cross(t);
            let area = 0.5 * cross.length();
            if area > 0.0 {
                let tri = w.tris[t as usize];
                let q = Quadric::plane(cross / (2.0 * area), w.pos[tri[0] as usize], area);
                for v in tri {
                    w.quadric[v as usize] = w.quadric[v as usize].add(&q);
                }
                // Open borders: a plane through the edge, perpendicular to the face.
                for k in 0..3 {
                    let (a, b) = (tri[k], tri[(k + 1) % 3]);
                    if w.edge_triangles(a, b).len() == 1 {
                        let e = w.pos[b as usize] - w.pos[a as usize];
                        let m = e.cross(cross).normalize_or_zero();
                        if m != DVec3::ZERO {
                            let q =
                                Quadric::plane(m, w.pos[a as usize], BOUNDARY_WEIGHT * e.length_squared());
                            w.quadric[a as usize] = w.quadric[a as usize].add(&q);
                            w.quadric[b as usize] = w.quadric[b as usize].add(&q);
                        }
                    }
                }
            }
        }
        for &v in &options.locked_vertices {
            w.locked[v as usize] = true;
        }
        for &[a, b] in &options.locked_edges {
            w.locked[a as usize] = true;
            w.locked[b as usize] = true;
        }
        if options.preserve_boundary {
            for v in 0..n {
                w.locked[v] |= w.boundary[v];
            }
        }
        w
    }

    fn alive_slots(&self) -> Vec<u32> {
        (0..self.tris.len() as u32).filter(|&t| self.alive[t as usize]).collect()
    }

    fn mean_triangle_size(&self) -> f64 {
        if self.alive_triangles == 0 { 0.0 } else { self.size_sum / self.alive_triangles as f64 }
    }

    /// The collapse of edge (a, b) (with both ends locked it is queued only to be counted as
    /// rejected), or None when no finite position exists.
    fn candidate(&self, a: u32, b: u32) -> Option<Candidate> {
        let (la, lb) = (self.locked[a as usize], self.locked[b as usize]);
        let q = self.quadric[a as usize].add(&self.quadric[b as usize]);
        let (keep, gone, p) = match (la, lb) {
            (true, _) => (a, b, self.pos[a as usize]),
            (false, true) => (b, a, self.pos[b as usize]),
            (false, false) => {
                let (pa, pb) = (self.pos[a as usize], self.pos[b as usize]);
                let p = q.minimiser().unwrap_or_else(|| {
                    let mid = (pa + pb) * 0.5;
                    [pa, pb, mid].into_iter().min_by(|x, y| q.eval(*x).total_cmp(&q.eval(*y))).unwrap_or(mid)
                });
                // Tested and returned in f32: round before costing.
                (a.min(b), a.max(b), p.as_vec3().as_dvec3())
            }
        };
        if !p.is_finite() {
            return None;
        }
        Some(Candidate {
            cost: q.eval(p),
            keep,
            gone,
            p,
            error: q.distance(p),
            stamps: [self.stamp[keep as usize], self.stamp[gone as usize]],
        })
    }

    /// The other placements of a collapse (ends and midpoint), cheapest first.
    fn alternatives(&self, c: &Candidate, max_error: f64) -> Vec<Candidate> {
        if self.locked[c.keep as usize] || self.locked[c.gone as usize] {
            return Vec::new();
        }
        let q = self.quadric[c.keep as usize].add(&self.quadric[c.gone as usize]);
        let (pk, pg) = (self.pos[c.keep as usize], self.pos[c.gone as usize]);
        let mid = ((pk + pg) * 0.5).as_vec3().as_dvec3();
        let mut alts: Vec<Candidate> = [pk, pg, mid]
            .into_iter()
            .filter(|&p| p != c.p)
            .map(|p| Candidate { cost: q.eval(p), error: q.distance(p), p, ..*c })
            .filter(|a| a.error <= max_error)
            .collect();
        alts.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        alts
    }

    /// The vertices of the triangles around v's ring: those whose triangles a collapse onto v
    /// changed.
    fn two_ring(&self, v: u32) -> Vec<u32> {
        let mut out: Vec<u32> = self
            .neighbours(v)
            .into_iter()
            .chain([v])
            .flat_map(|w| self.vtris[w as usize].iter().flat_map(|&t| self.tris[t as usize]))
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Every edge's candidate, or with `recent = Some((touched, pass))` only the edges with a
    /// vertex in whose closed 1-ring some vertex was touched in pass `pass - 1`.
    fn all_candidates(&self, recent: Option<(&[u32], u32)>) -> BinaryHeap<Queued> {
        let dirty: Option<Vec<bool>> = recent.map(|(touched, pass)| {
            (0..self.pos.len() as u32)
                .map(|v| {
                    touched[v as usize] >= pass
                        || self.vtris[v as usize]
                            .iter()
                            .any(|&t| self.tris[t as usize].iter().any(|&w| touched[w as usize] >= pass))
                })
                .collect()
        });
        let mut edges = Vec::new();
        for t in 0..self.tris.len() {
            if self.alive[t] {
                let tri = self.tris[t];
                for k in 0..3 {
                    let (a, b) = (tri[k], tri[(k + 1) % 3]);
                    if dirty.as_ref().is_none_or(|d| d[a as usize] || d[b as usize]) {
                        edges.push(edge_key(a, b));
                    }
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        edges.into_iter().filter_map(|(a, b)| self.candidate(a, b)).map(|c| c.queued()).collect()
    }

    fn candidates_around(&self, v: u32) -> Vec<Candidate> {
        self.neighbours(v).into_iter().filter_map(|w| self.candidate(v, w)).collect()
    }

    /// Topology, flip and quality tests (read-only).
    fn pre_test(&self, c: &Candidate, limits: &Limits) -> std::result::Result<(), Reject> {
        let (keep, gone) = (c.keep, c.gone);
        if self.locked[gone as usize] {
            return Err(Reject::Lock);
        }
        let edge = self.edge_triangles(keep, gone);
        if edge.is_empty() || edge.len() > 2 {
            return Err(Reject::Topology);
        }
        let opposite: Vec<u32> = edge
            .iter()
            .map(|&t| *self.tris[t as usize].iter().find(|&&w| w != keep && w != gone).unwrap_or(&keep))
            .collect();
        // Link condition: the ends share exactly the edge's opposite vertices.
        let (nk, ng) = (self.neighbours(keep), self.neighbours(gone));
        let common = nk.iter().filter(|w| ng.binary_search(w).is_ok()).count();
        let mut opp = opposite.clone();
        opp.sort_unstable();
        opp.dedup();
        if common != opp.len() || opp.len() != edge.len() || opp.iter().any(|w| nk.binary_search(w).is_err())
        {
            return Err(Reject::Topology);
        }
        // An interior edge joining two border vertices would pinch the surface.
        if edge.len() == 2 && self.boundary[keep as usize] && self.boundary[gone as usize] {
            return Err(Reject::Topology);
        }
        for &w in &opposite {
            let left = self.vtris[w as usize].len() - 1;
            if left < if self.boundary[w as usize] { 1 } else { 3 } {
                return Err(Reject::Topology);
            }
        }
        let merged = self.vtris[keep as usize].len() + self.vtris[gone as usize].len() - 2 * edge.len();
        let interior = !self.boundary[keep as usize] && !self.boundary[gone as usize];
        if merged < if interior { 3 } else { 1 } {
            return Err(Reject::Topology);
        }
        // Surviving triangles around the ends: no flips, no slivers.
        let (mut worst_before, mut worst_after) = (f64::INFINITY, f64::INFINITY);
        let mut flip = false;
        for v in [keep, gone] {
            for &t in &self.vtris[v as usize] {
                let tri = self.tris[t as usize];
                let old = tri.map(|u| self.pos[u as usize]);
                worst_before = worst_before.min(quality(old[0], old[1], old[2]));
                if edge.contains(&t) {
                    continue;
                }
                let new = tri.map(|u| if u == keep || u == gone { c.p } else { self.pos[u as usize] });
                let (n0, n1) =
                    ((old[1] - old[0]).cross(old[2] - old[0]), (new[1] - new[0]).cross(new[2] - new[0]));
                let l = n0.length() * n1.length();
                if n1 == DVec3::ZERO || (n0 != DVec3::ZERO && n0.dot(n1) <= limits.cos_deviation * l) {
                    flip = true;
                }
                worst_after = worst_after.min(quality(new[0], new[1], new[2]));
            }
        }
        if flip {
            return Err(Reject::Flip);
        }
        if worst_after < limits.min_quality && worst_after < worst_before {
            return Err(Reject::Quality);
        }
        Ok(())
    }

    fn is_stale(&self, q: &Queued) -> bool {
        self.stamp[q.keep as usize] != q.stamps[0] || self.stamp[q.gone as usize] != q.stamps[1]
    }

    /// What a collapse of (keep, gone) changes, and so everything of the mesh its tests read.
    fn footprint(&self, keep: u32, gone: u32) -> Footprint {
        let mut ring = self.neighbours(keep);
        ring.extend(self.neighbours(gone));
        ring.push(keep);
        ring.sort_unstable();
        ring.dedup();
        ring.retain(|&v| v != gone);
        let mut old: Vec<u32> =
            ring.iter().chain([&gone]).flat_map(|&v| self.vtris[v as usize].iter().copied()).collect();
        old.sort_unstable();
        old.dedup();
        Footprint { ring, old }
    }

    /// The collapse worked out on the side: its patch's normals and corners afterwards, as
    /// `commit` will leave them (the same sums in the same order).
    fn plan(&self, c: &Candidate, footprint: &Footprint) -> Plan {
        let (keep, gone) = (c.keep, c.gone);
        let Footprint { ring, old } = footprint.clone();
        // A slot's vertices afterwards (None: it dies with the edge).
        let after = |t: u32| {
            let tri = self.tris[t as usize];
            match (tri.contains(&gone), tri.contains(&keep)) {
                (true, true) => None,
                (true, false) => Some(tri.map(|v| if v == gone { keep } else { v })),
                _ => Some(tri),
            }
        };
        let at = |v: u32| if v == keep { c.p } else { self.pos[v as usize] };
        let normals: Vec<DVec3> = ring
            .iter()
            .map(|&v| {
                let mut around = self.vtris[v as usize].clone();
                if v == keep {
                    around.extend_from_slice(&self.vtris[gone as usize]);
                    around.sort_unstable();
                    around.dedup();
                }
                let mut acc = DVec3::ZERO;
                for tri in around.into_iter().filter_map(after) {
                    let [a, b, c] = tri.map(at);
                    acc += (b - a).cross(c - a);
                }
                acc.normalize_or_zero()
            })
            .collect();
        let normal = |v: u32| ring.binary_search(&v).map_or(self.normal[v as usize], |k| normals[k]);
        let (new, tris): (Vec<u32>, Vec<[u32; 3]>) =
            old.iter().filter_map(|&t| after(t).map(|tri| (t, tri))).unzip();
        let corners = tris.iter().map(|tri| Corners { v: tri.map(at), n: tri.map(normal) }).collect();
        let mut vertices: Vec<u32> = tris.iter().flatten().copied().collect();
        vertices.sort_unstable();
        vertices.dedup();
        let corner_ids = tris
            .iter()
            .map(|tri| tri.map(|v| vertices.binary_search(&v).expect("a patch corner") as u32))
            .collect();
        Plan { ring, normals, old, new, corners, corner_ids }
    }

    /// Applies an accepted collapse to the mesh and the constraint; returns what changed.
    fn commit(&mut self, a: &Accepted, constraint: Option<&mut Injectivity>, record: bool) -> Writes {
        let (c, plan) = (&a.c, &a.plan);
        self.apply_collapse(c);
        for (&v, &n) in plan.ring.iter().zip(&plan.normals) {
            // The plan summed what the applied mesh sums, in the same order.
            debug_assert_eq!(self.vertex_normal(v), n);
            self.normal[v as usize] = n;
        }
        self.size_sum -= plan.old.iter().map(|&t| box_side(&self.corners[t as usize])).sum::<f64>();
        for (&t, &k) in plan.new.iter().zip(&plan.corners) {
            self.corners[t as usize] = k;
        }
        self.size_sum += plan.corners.iter().map(box_side).sum::<f64>();
        let writes = match constraint {
            Some(k) => k.apply(&plan.old, &plan.new, &self.corners, &a.changed, record),
            None if record => Writes::of_slots(&plan.old),
            None => Writes::default(),
        };
        for &v in &plan.ring {
            self.boundary[v as usize] = self.on_boundary(v);
        }
        self.stamp[c.keep as usize] += 1;
        self.stamp[c.gone as usize] += 1;
        writes
    }

    /// Moves `keep` to p and hands it `gone`'s triangles; the edge's triangles die.
    fn apply_collapse(&mut self, c: &Candidate) {
        let (keep, gone) = (c.keep, c.gone);
        let gone_tris = std::mem::take(&mut self.vtris[gone as usize]);
        for t in gone_tris {
            let tri = &mut self.tris[t as usize];
            if tri.contains(&keep) {
                self.alive[t as usize] = false;
                self.alive_triangles -= 1;
                let tri = *tri;
                for v in tri {
                    if v != gone {
                        self.vtris[v as usize].retain(|&u| u != t);
                    }
                }
            } else {
                for v in tri.iter_mut() {
                    if *v == gone {
                        *v = keep;
                    }
                }
                let list = &mut self.vtris[keep as usize];
                let at = list.partition_point(|&u| u < t);
                list.insert(at, t);
            }
        }
        self.pos[keep as usize] = c.p;
        self.quadric[keep as usize] = self.quadric[keep as usize].add(&self.quadric[gone as usize]);
    }

    /// The live mesh in slot order, vertices in index order; and each slot's output index.
    fn compact(&self) -> Result<(Mesh, Vec<u32>)> {
        let mut used = vec![false; self.pos.len()];
        let mut slot_index = vec![u32::MAX; self.tris.len()];
        let mut tris = Vec::with_capacity(self.alive_triangles);
        for (t, tri) in self.tris.iter().enumerate() {
            if self.alive[t] {
                slot_index[t] = tris.len() as u32;
                tris.push(*tri);
                for &v in tri {
                    used[v as usize] = true;
                }
            }
        }
        let mut vertex_index = vec![u32::MAX; self.pos.len()];
        let mut positions = Vec::new();
        for v in 0..self.pos.len() {
            if used[v] {
                vertex_index[v] = positions.len() as u32;
                positions.push(self.pos[v].as_vec3());
            }
        }
        let tris = tris.into_iter().map(|t| t.map(|v| vertex_index[v as usize])).collect();
        Ok((Mesh::new(positions, tris)?, slot_index))
    }
}
