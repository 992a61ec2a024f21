//! The template path's control stage on its own (pose, then the shape-constrained fit, as
//! `layermesh pipeline --template` runs them): the injectivity of the scan's map over the posed
//! and the fitted template, the crease edges of each, and the failing control triangles grouped
//! by the template joint that dominates them; pictures of where they fail go to target/probe/.
//!
//! cargo run --release --example template_injectivity -- SCAN TEMPLATE.glb
use glam::DVec3;
use layermesh::fit::{FitData, FitOptions, PreAlign};
use layermesh::mesh::Mesh;
use layermesh::param::{CheckOptions, Param, ParamOptions};

fn injectivity(control: &Mesh, scan: &Mesh, label: &str, dominant: &[usize], names: &[String]) {
    let (first, pr) = Param::build(control, scan, &ParamOptions::default(), None).unwrap();
    let tight = ParamOptions { max_abs_d: Some(1.5 * pr.max_abs_d), ..Default::default() };
    let param = match Param::build(control, scan, &tight, None).unwrap() {
        (p, r) if r.mapped == pr.mapped => p,
        _ => first,
    };
    let c = param.check(scan, &CheckOptions::default(), None).unwrap();
    let m = layermesh::metro::metro(scan, control, &Default::default(), None).unwrap();
    println!(
        "{label}: violations {} (eq10 {}, flipped {}), fold once {:.5} none {:.5} multiple {:.5}, max|d| {:.4}, metro fwd mean {:.3e} bwd {:.3e}",
        c.violations,
        c.eq10_violations,
        c.flipped,
        c.fold.exactly_once_fraction(),
        c.fold.none_fraction(),
        c.fold.multiple_fraction(),
        param.report().max_abs_d,
        m.forward.mean / m.diagonal,
        m.backward.mean / m.diagonal
    );
    // Creases: edges whose two triangles' normals differ by more than 60 / 90 degrees.
    let normal = |t: &[u32; 3]| {
        let [a, b, c] = t.map(|v| control.position_f64(v));
        (b - a).cross(c - a).normalize_or_zero()
    };
    let mut edges = std::collections::HashMap::new();
    for (i, t) in control.triangles().iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
            edges.entry((a, b)).or_insert_with(Vec::new).push(i);
        }
    }
    let (mut c60, mut c90) = (0, 0);
    for f in edges.values().filter(|f| f.len() == 2) {
        let d = normal(&control.triangles()[f[0]]).dot(normal(&control.triangles()[f[1]]));
        c60 += (d < 0.5) as usize;
        c90 += (d < 0.0) as usize;
    }
    println!("  crease edges: {c60} over 60 degrees, {c90} over 90");
    let mut by_joint = std::collections::BTreeMap::new();
    for &t in &c.fold_failures {
        let v = control.triangles()[t as usize][0] as usize;
        *by_joint.entry(dominant[v]).or_insert(0usize) += 1;
    }
    let mut list: Vec<_> = by_joint.into_iter().collect();
    list.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    let text: Vec<String> = list.iter().take(8).map(|(j, n)| format!("{}:{n}", names[*j])).collect();
    println!("  {} failing control triangles; by joint {}", c.fold_failures.len(), text.join(" "));
    let mut value = vec![0.0; control.vertex_count()];
    for &t in &c.fold_failures {
        for &v in &control.triangles()[t as usize] {
            value[v as usize] = 1.0;
        }
    }
    let colours = layermesh::render::heat_colours(&value, 0.0, 1.0);
    let view = layermesh::render::View::default();
    let image = layermesh::render::render(control, Some(&colours), &view, 900, 900).unwrap();
    std::fs::create_dir_all("target/probe").unwrap();
    image.save_png(std::path::Path::new(&format!("target/probe/{label}.png"))).unwrap();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (scan, _) = layermesh::mesh::io::load(std::path::Path::new(&args[1])).unwrap();
    let t = layermesh::pipeline::load_template(std::path::Path::new(&args[2])).unwrap();
    let (welded, weld) = t.mesh.weld(0.0).unwrap();
    let mesh = Mesh::new(welded.positions().to_vec(), welded.triangles().to_vec()).unwrap();
    let weights = t.weights.select(&weld.first_members());
    let dominant: Vec<usize> = weights
        .influences()
        .iter()
        .map(|i| i.iter().fold((0, 0.0), |a, (j, w)| if w > a.1 { (j, w) } else { a }).0)
        .collect();
    let names: Vec<String> = t
        .skeleton
        .joints()
        .iter()
        .enumerate()
        .map(|(i, j)| if j.name.is_empty() { format!("j{i}") } else { j.name.clone() })
        .collect();
    let data: Vec<DVec3> = scan.positions().iter().map(|v| v.as_dvec3()).collect();
    let (posed, _, _) =
        layermesh::fit::pose_to_data(&mesh, &t.skeleton, &weights, &data, &Default::default()).unwrap();
    injectivity(&posed, &scan, "posed", &dominant, &names);
    let o = FitOptions {
        prealign: PreAlign::None,
        initial_sigma: Some(0.03 * scan.bbox_diagonal()),
        metro: None,
        ..Default::default()
    };
    let (fitted, _) = layermesh::fit::fit(&posed, &FitData::from_mesh(&scan), &o, None).unwrap();
    injectivity(&fitted, &scan, "fitted", &dominant, &names);
}
