//! `layermesh info`: a mesh's topology report.

use std::path::Path;

use layermesh::mesh::{self};
use serde_json::json;

use crate::args::JsonArg;

/// `layermesh info`.
#[derive(clap::Args)]
pub(crate) struct InfoArgs {
    /// The mesh (.obj, .ply, .gltf, .glb)
    #[arg(value_name = "MESH")]
    pub(crate) mesh: String,
    /// Weld vertices at identical positions first
    #[arg(long)]
    pub(crate) weld: bool,
    #[command(flatten)]
    pub(crate) output: JsonArg,
}

pub(crate) fn info(args: &InfoArgs) -> Result<(), String> {
    let path = &args.mesh;
    let (mut m, load_report) = mesh::io::load(Path::new(path)).map_err(|e| e.to_string())?;
    let mut merged = 0;
    if args.weld {
        let (w, r) = m.weld(0.0).map_err(|e| e.to_string())?;
        merged = r.merged_vertices;
        m = w;
    }
    let t = mesh::topology(&m);
    if args.output.json {
        let v = json!({
            "path": path,
            "vertices": t.vertices,
            "triangles": t.triangles,
            "unreferenced_vertices": t.unreferenced_vertices,
            "edges": t.edges,
            "boundary_edges": t.boundary_edges,
            "boundary_loops": t.boundary_loops,
            "non_manifold_edges": t.non_manifold_edges,
            "non_manifold_vertices": t.non_manifold_vertices,
            "inconsistent_edges": t.inconsistent_edges,
            "consistently_oriented": t.consistently_oriented,
            "orientable": t.orientable,
            "zero_area_triangles": t.zero_area_triangles,
            "duplicate_triangles": t.duplicate_triangles,
            "components": t.components,
            "closed_components": t.closed_components,
            "euler_characteristic": t.euler_characteristic,
            "genus": t.genus,
            "bbox_min": t.bbox_min.to_array(),
            "bbox_max": t.bbox_max.to_array(),
            "diagonal": t.diagonal,
            "area": t.area,
            "has_uvs": m.uvs().is_some(),
            "has_normals": m.normals().is_some(),
            "dropped_triangles": load_report.dropped_triangles,
            "triangulated_polygons": load_report.triangulated_polygons,
            "welded_vertices": merged,
        });
        println!("{v}");
    } else {
        println!("{path}");
        println!("  vertices            {} ({} unreferenced)", t.vertices, t.unreferenced_vertices);
        println!(
            "  triangles           {} ({} zero-area, {} duplicate)",
            t.triangles, t.zero_area_triangles, t.duplicate_triangles
        );
        println!(
            "  edges               {} ({} boundary, {} non-manifold)",
            t.edges, t.boundary_edges, t.non_manifold_edges
        );
        println!("  boundary loops      {}", t.boundary_loops);
        println!("  non-manifold verts  {}", t.non_manifold_vertices);
        println!("  components          {} ({} closed)", t.components, t.closed_components);
        println!(
            "  orientation         {}",
            if t.consistently_oriented {
                "consistent"
            } else if t.orientable {
                "inconsistent but orientable"
            } else {
                "non-orientable"
            }
        );
        println!(
            "  euler / genus       {} / {}",
            t.euler_characteristic,
            t.genus.map_or("undefined".into(), |g| g.to_string())
        );
        println!("  bbox diagonal       {:.6}", t.diagonal);
        println!("  area                {:.6}", t.area);
        if load_report.dropped_triangles + load_report.triangulated_polygons > 0 {
            println!(
                "  loader              {} triangles dropped, {} polygons triangulated",
                load_report.dropped_triangles, load_report.triangulated_polygons
            );
        }
        if merged > 0 {
            println!("  welded              {merged} vertices merged");
        }
    }
    Ok(())
}
