//! `layermesh fit`: the shape-constrained fit of a template to data.

use std::path::Path;
use std::process::ExitCode;

use glam::{DVec3, Vec3};
use layermesh::fit::{FitData, FitOptions, FitReport, Landmark, Matching, PreAlign, Similarity, Solver};
use layermesh::mesh::{self, Mesh};
use serde_json::{Value, json};

use crate::args::{
    Bar, CommonArgs, NoMetroArg, check_mesh_output, load, number, points_diagonal, read_fields_file,
    read_index_file,
};
use crate::metro::{metro_json, print_metro_lines};

/// Reads a landmark file: after removing `#` comments, every non-blank line is
/// `VERTEX X Y Z`, a 0-based vertex index below `vertex_count` and its target position.
pub(crate) fn read_landmarks(path: &str, vertex_count: usize) -> Result<Vec<(usize, Landmark)>, String> {
    read_fields_file(path, |bad, fields| {
        if fields.len() != 4 {
            return Err(bad(format!(
                "expected a landmark 'VERTEX X Y Z', found {} fields '{}'",
                fields.len(),
                fields.join(" ")
            )));
        }
        let vertex = layermesh::simplify::locks::parse_vertex(fields[0], vertex_count).map_err(bad)?;
        let mut target = [0.0; 3];
        for (c, f) in target.iter_mut().zip(&fields[1..]) {
            *c = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("'{f}' is not a coordinate (a finite number)")))?;
        }
        Ok(Landmark { vertex, target: DVec3::from_array(target) })
    })
}

/// `fitted`, the fit of `template` welded with `remap`, on `template`'s own vertices: each takes
/// its welded vertex's position (and normal); the triangles and UVs are `template`'s.
pub(crate) fn unweld(template: &Mesh, fitted: &Mesh, remap: &[u32]) -> layermesh::Result<Mesh> {
    let take = |v: &[Vec3]| remap.iter().map(|&r| v[r as usize]).collect::<Vec<_>>();
    let mut mesh = Mesh::new(take(fitted.positions()), template.triangles().to_vec())?;
    if let Some(uvs) = template.uvs() {
        mesh = mesh.with_uvs(uvs.to_vec())?;
    }
    if let Some(normals) = fitted.normals() {
        mesh = mesh.with_normals(take(normals))?;
    }
    Ok(mesh)
}

pub(crate) fn similarity_json(s: &Similarity) -> Value {
    json!({
        "scale": s.scale,
        "rotation": s.rotation.to_array(),
        "translation": s.translation.to_array(),
        "angle_degrees": s.angle_degrees(),
    })
}

/// Exit status of a fit that ran but did not converge (the result is still written).
pub(crate) const EXIT_UNCONVERGED: u8 = 3;

/// `layermesh fit`.
#[derive(clap::Args)]
pub(crate) struct FitArgs {
    /// The template mesh (its topology, vertex order and UVs are kept)
    #[arg(value_name = "TEMPLATE")]
    pub(crate) template: String,
    /// The data: a mesh, or its vertices with --as-points
    #[arg(value_name = "DATA")]
    pub(crate) data: String,
    /// The fitted mesh written (.obj or .ply)
    #[arg(short = 'o', value_name = "FITTED.obj")]
    pub(crate) out: String,
    /// Landmarks: one 'VERTEX X Y Z' per line
    #[arg(long, value_name = "FILE")]
    pub(crate) landmarks: Option<String>,
    /// Vertices the data do not attract (0-based indices)
    #[arg(long, value_name = "FILE")]
    pub(crate) exclude: Option<String>,
    /// Vertices that keep their pre-aligned place (0-based indices)
    #[arg(long, value_name = "FILE")]
    pub(crate) fix: Option<String>,
    /// Match nearest points instead of robust point matching
    #[arg(long)]
    pub(crate) closest_point: bool,
    /// Match closest points both ways: each data point also pulls its nearest vertex (the
    /// pipeline's template fit)
    #[arg(long, conflicts_with = "closest_point")]
    pub(crate) symmetric: bool,
    /// Eq 4's gradient descent instead of the linear solve
    #[arg(long)]
    pub(crate) gradient_descent: bool,
    /// Start from TEMPLATE as given (no similarity pre-alignment)
    #[arg(long)]
    pub(crate) no_prealign: bool,
    /// No similarity steps during the fit
    #[arg(long)]
    pub(crate) no_similarity_steps: bool,
    /// Template vertices must match (no outlier slack)
    #[arg(long)]
    pub(crate) no_vertex_slack: bool,
    /// Weight of the shape term S
    #[arg(long, value_name = "W", value_parser = number::<f64>)]
    pub(crate) shape_weight: Option<f64>,
    /// Weight of the data term P
    #[arg(long, value_name = "W", value_parser = number::<f64>)]
    pub(crate) data_weight: Option<f64>,
    /// Weight of each landmark
    #[arg(long, value_name = "W", value_parser = number::<f64>)]
    pub(crate) landmark_weight: Option<f64>,
    /// Gaussian width at the first level (default 0.1 x DATA's diagonal)
    #[arg(long, value_name = "S", value_parser = number::<f64>)]
    pub(crate) initial_sigma: Option<f64>,
    /// Gaussian width at the last level
    #[arg(long, value_name = "S", value_parser = number::<f64>)]
    pub(crate) final_sigma: Option<f64>,
    /// Factor of sigma per level
    #[arg(long, value_name = "R", value_parser = number::<f64>)]
    pub(crate) anneal_rate: Option<f64>,
    /// Iterations of the last level, at most (>= 1)
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) iterations: Option<u32>,
    /// Convergence: RMS vertex move at most T x DATA's diagonal
    #[arg(long, value_name = "T", value_parser = number::<f64>)]
    pub(crate) tolerance: Option<f64>,
    /// Steps of the refinement along DATA's normals (0: none)
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) refine: Option<u32>,
    /// Merge coincident template vertices for the fit
    #[arg(long)]
    pub(crate) weld_template: bool,
    /// Use DATA's vertices as points
    #[arg(long)]
    pub(crate) as_points: bool,
    #[command(flatten)]
    pub(crate) measure: NoMetroArg,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

/// TEMPLATE as read, welded with --weld-template (with the weld), and the landmarks, excluded
/// and fixed vertices of the index files, numbered as the template the fit sees.
struct Template {
    read: Mesh,
    welded: Option<(Mesh, layermesh::mesh::WeldReport)>,
    landmarks: Vec<Landmark>,
    excluded: Vec<u32>,
    fixed: Vec<u32>,
}

impl Template {
    fn mesh(&self) -> &Mesh {
        self.welded.as_ref().map_or(&self.read, |(m, _)| m)
    }
}

fn load_template(args: &FitArgs) -> Result<Template, String> {
    let pt = &args.template;
    let read = load(pt)?;
    let file_vertices = read.vertex_count();
    // Index files number TEMPLATE as read; --weld-template renumbers, so they go through the
    // weld's remap.
    let welded = match args.weld_template {
        true => Some(read.weld(0.0).map_err(|e| format!("{pt}: {e}"))?),
        false => None,
    };
    let renumber = |i: u32| welded.as_ref().map_or(i, |(_, r)| r.remap[i as usize]);
    let landmarks: Vec<Landmark> = match &args.landmarks {
        Some(path) => read_landmarks(path, file_vertices)?
            .into_iter()
            .map(|(_, l)| Landmark { vertex: renumber(l.vertex), ..l })
            .collect(),
        None => Vec::new(),
    };
    let vertex_list = |path: &Option<String>| -> Result<Vec<u32>, String> {
        let Some(path) = path else { return Ok(Vec::new()) };
        let mut list: Vec<u32> = read_index_file(path, None, file_vertices)?
            .into_iter()
            .flat_map(|(_, v)| v)
            .map(renumber)
            .collect();
        list.sort_unstable();
        list.dedup();
        Ok(list)
    };
    let (excluded, fixed) = (vertex_list(&args.exclude)?, vertex_list(&args.fix)?);
    Ok(Template { read, welded, landmarks, excluded, fixed })
}

/// DATA (`data_mesh`) as the fit sees it, and the diagonal its tolerance is relative to.
fn fit_data<'m>(args: &FitArgs, data_mesh: &'m Mesh) -> Result<(FitData<'m>, f64), String> {
    let pd = &args.data;
    let (data, data_diagonal) = if args.as_points {
        let data = match data_mesh.normals() {
            Some(normals) => FitData::from_points_with_normals(data_mesh.positions(), normals),
            None => FitData::from_points(data_mesh.positions()),
        }
        .map_err(|e| format!("{pd}: {e}"))?;
        (data, data_mesh.bbox_diagonal())
    } else {
        let mut used = vec![false; data_mesh.vertex_count()];
        data_mesh.triangles().iter().flatten().for_each(|&v| used[v as usize] = true);
        let referenced = data_mesh.positions().iter().zip(&used).filter(|(_, u)| **u).map(|(p, _)| *p);
        (FitData::from_mesh(data_mesh), points_diagonal(referenced))
    };
    Ok((data, data_diagonal))
}

/// The fit's options from the command line and `template`'s index files.
fn fit_options(args: &FitArgs, template: &mut Template) -> FitOptions {
    let d = FitOptions::default();
    FitOptions {
        matching: match (args.closest_point, args.symmetric) {
            (true, _) => Matching::ClosestPoint,
            (_, true) => Matching::Symmetric,
            _ => Matching::Rpm,
        },
        solver: if args.gradient_descent { Solver::GradientDescent } else { Solver::Linear },
        prealign: if args.no_prealign { PreAlign::None } else { PreAlign::Similarity },
        similarity_steps: !args.no_similarity_steps,
        vertex_slack: !args.no_vertex_slack,
        shape_weight: args.shape_weight.unwrap_or(d.shape_weight),
        data_weight: args.data_weight.unwrap_or(d.data_weight),
        landmark_weight: args.landmark_weight.unwrap_or(d.landmark_weight),
        landmarks: std::mem::take(&mut template.landmarks),
        excluded: std::mem::take(&mut template.excluded),
        fixed: std::mem::take(&mut template.fixed),
        initial_sigma: args.initial_sigma,
        final_sigma: args.final_sigma,
        anneal_rate: args.anneal_rate.unwrap_or(d.anneal_rate),
        final_iterations: args.iterations.unwrap_or(d.final_iterations),
        tolerance: args.tolerance.unwrap_or(d.tolerance),
        refine_iterations: args.refine.unwrap_or(d.refine_iterations),
        metro: if args.measure.no_metro { None } else { d.metro.clone() },
        ..d
    }
}

/// A finished fit, for its report.
struct Run<'a> {
    args: &'a FitArgs,
    template: &'a Template,
    data_mesh: &'a Mesh,
    data: &'a FitData<'a>,
    data_diagonal: f64,
    options: &'a FitOptions,
    output: &'a Mesh,
    report: &'a FitReport,
}

pub(crate) fn fit_cmd(args: &FitArgs) -> Result<ExitCode, String> {
    let out = &args.out;
    check_mesh_output("-o", out)?;
    let mut template = load_template(args)?;
    let data_mesh = load(&args.data)?;
    let (data, data_diagonal) = fit_data(args, &data_mesh)?;
    let options = fit_options(args, &mut template);
    let bar = Bar::with_lines("fit");
    let progress = |f: f32| bar.report(f);
    let (fitted, report): (Mesh, FitReport) = layermesh::parallel::with_threads(args.common.threads, || {
        layermesh::fit::fit(template.mesh(), &data, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(crate::option_flags::message)?;
    let output = match &template.welded {
        Some((_, w)) => unweld(&template.read, &fitted, &w.remap).map_err(|e| e.to_string())?,
        None => fitted,
    };
    mesh::io::save(&output, Path::new(out)).map_err(|e| e.to_string())?;
    let run = Run {
        args,
        template: &template,
        data_mesh: &data_mesh,
        data: &data,
        data_diagonal,
        options: &options,
        output: &output,
        report: &report,
    };
    if args.common.output.json {
        println!("{}", fit_json(&run));
    } else {
        print_fit(&run);
    }
    let r = &report;
    if r.converged {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "layermesh fit: warning: the fit did not converge: the last of {} iterations moved the vertices by {:.3e} (RMS), more than the tolerance {:.3e} ({:e} x the data's diagonal); {out} holds the last iterate (raise --iterations or --tolerance)",
        r.iterations,
        r.last_move,
        options.tolerance * data_diagonal,
        options.tolerance
    );
    Ok(ExitCode::from(EXIT_UNCONVERGED))
}

/// The object `fit --json` prints.
fn fit_json(run: &Run) -> Value {
    let Run { args, template, data, data_diagonal, options, output, report: r, .. } = *run;
    let (pt, pd, out, as_points) = (&args.template, &args.data, &args.out, args.as_points);
    let (template_read, file_vertices) = (&template.read, template.read.vertex_count());
    let template_mesh = template.mesh();
    // An empty f64 sum is -0.0: no landmarks print as 0.
    let landmark_energy = r.landmark_energy + 0.0;
    let welded_vertices = template.welded.as_ref().map_or(0, |(_, w)| w.merged_vertices);
    let matching = match options.matching {
        Matching::Rpm => "rpm",
        Matching::ClosestPoint => "closest_point",
        Matching::Symmetric => "symmetric",
    };
    let solver = match options.solver {
        Solver::Linear => "linear",
        Solver::GradientDescent => "gradient_descent",
    };
    let v = json!({
        "template": pt, "data": pd, "output": out,
        "template_vertices": file_vertices,
        "template_triangles": template_read.triangle_count(),
        "welded_vertices": welded_vertices,
        "fitted_vertices": template_mesh.vertex_count(),
        "output_vertices": output.vertex_count(),
        "output_triangles": output.triangle_count(),
        "data_points": data.len(),
        "data_as": if as_points { "points" } else { "mesh" },
        "data_diagonal": data_diagonal,
        "matching": matching,
        "solver": solver,
        "landmarks": options.landmarks.len(),
        "excluded_vertices": options.excluded.len(),
        "fixed_vertices": options.fixed.len(),
        "iterations": r.iterations,
        "levels": r.levels,
        "converged": r.converged,
        "last_move": r.last_move,
        "last_move_relative": r.last_move / data_diagonal,
        "tolerance": options.tolerance,
        "initial_sigma": r.initial_sigma,
        "final_sigma": r.final_sigma,
    });
    // Two literals: one would exceed serde_json's macro recursion limit.
    let result = json!({
        "data_energy": r.data_energy,
        "shape_energy": r.shape_energy,
        "landmark_energy": landmark_energy,
        "landmark_rms": r.landmark_rms,
        "matched_vertices": r.matched_vertices,
        "points_used": r.points_used,
        "pairs": r.pairs,
        "drift_rms": r.drift.rms,
        "drift": {
            "rms": r.drift.rms, "alpha_rms": r.drift.alpha_rms, "beta_rms": r.drift.beta_rms,
            "h_rms": r.drift.h_rms, "median": r.drift.median, "max": r.drift.max,
        },
        "prealign": similarity_json(&r.prealign),
        "similarity": similarity_json(&r.similarity),
        "fallback_corners": r.fallback_corners,
        "degenerate_frames": r.degenerate_frames,
        "cg_iterations": r.cg_iterations,
        "refine": {
            "iterations": r.refine.iterations, "points_used": r.refine.points_used,
            "plane_rms_before": r.refine.plane_rms_before, "plane_rms_after": r.refine.plane_rms_after,
        },
        "metro": r.metro.as_ref().map(|m| metro_json(out, pd, m, r.seconds_metro)),
        "seconds": r.seconds,
        "seconds_by_phase": {
            "matching": r.seconds_matching, "solving": r.seconds_solving, "metro": r.seconds_metro,
            "total": r.seconds,
        },
    });
    let (Value::Object(mut v), Value::Object(result)) = (v, result) else { unreachable!() };
    v.extend(result);
    Value::Object(v)
}

/// The text report of `fit`.
fn print_fit(run: &Run) {
    let Run { args, template, data_mesh, data, data_diagonal, options, report: r, .. } = *run;
    let (pt, pd, out, as_points) = (&args.template, &args.data, &args.out, args.as_points);
    let (template_read, file_vertices) = (&template.read, template.read.vertex_count());
    let landmark_energy = r.landmark_energy + 0.0;
    let welded_vertices = template.welded.as_ref().map_or(0, |(_, w)| w.merged_vertices);
    println!("fit {pt} to {pd} -> {out}  ({:.3} s)", r.seconds);
    let outcome = if r.converged { "converged" } else { "NOT converged" };
    println!(
        "  result      {outcome} after {} iterations in {} levels (last move {:.3e}, {:.2e} of the diagonal)",
        r.iterations,
        r.levels,
        r.last_move,
        r.last_move / data_diagonal
    );
    let weld_note = match welded_vertices {
        0 => String::new(),
        w => format!(", {w} coincident vertices welded for the fit"),
    };
    println!(
        "  template    {} vertices, {} triangles{weld_note}",
        file_vertices,
        template_read.triangle_count()
    );
    let kind = match (as_points, data_mesh.normals().is_some()) {
        (false, _) => "mesh surface",
        (true, true) => "points with normals",
        (true, false) => "points",
    };
    println!("  data        {} points ({kind}), {} used at the last level", data.len(), r.points_used);
    println!(
        "  matching    {}, {} solve; sigma {:.4e} -> {:.4e}",
        match options.matching {
            Matching::Rpm => "robust point matching",
            Matching::ClosestPoint => "closest point",
            Matching::Symmetric => "symmetric closest point",
        },
        if options.solver == Solver::Linear { "linear" } else { "gradient-descent" },
        r.initial_sigma,
        r.final_sigma
    );
    let marks = match options.landmarks.len() {
        0 => "no landmarks".to_string(),
        k => format!("{k} landmarks (rms {:.4e})", r.landmark_rms),
    };
    println!(
        "  vertices    {} of {} matched; {marks}, {} excluded, {} fixed",
        r.matched_vertices,
        template.mesh().vertex_count(),
        options.excluded.len(),
        options.fixed.len()
    );
    let t = r.similarity.translation;
    println!(
        "  similarity  scale {:.6}, rotation {:.3} degrees, translation ({:.6e}, {:.6e}, {:.6e})",
        r.similarity.scale,
        r.similarity.angle_degrees(),
        t.x,
        t.y,
        t.z
    );
    println!(
        "  energy      data {:.6e}, shape {:.6e}, landmarks {:.6e}",
        r.data_energy, r.shape_energy, landmark_energy
    );
    println!(
        "  drift       rms {:.4e} (alpha {:.4e}, beta {:.4e}, h {:.4e}), median {:.4e}, max {:.4e}",
        r.drift.rms, r.drift.alpha_rms, r.drift.beta_rms, r.drift.h_rms, r.drift.median, r.drift.max
    );
    if let Some(m) = &r.metro {
        println!("  metro       {out} -> {pd}  (diagonal {:.6})", m.diagonal);
        print_metro_lines(m, "  ");
    }
    println!("  saved       {out}");
}
