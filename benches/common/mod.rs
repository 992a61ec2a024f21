//! Helpers shared by the benches (each takes them with `mod common;`).
#![allow(dead_code)] // each bench uses some of them

use std::path::{Path, PathBuf};

use layermesh::Mesh;
use layermesh::displacement::Subdivision;
use layermesh::simplify::{SimplifyOptions, injective};

/// The shared data: $LAYERMESH_DATA, else ../shared/data beside the repository.
pub fn data_dir() -> PathBuf {
    std::env::var_os("LAYERMESH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"))
}

/// The word after `name` on the command line.
pub fn flag<'a>(raw: &'a [String], name: &str) -> Option<&'a str> {
    raw.iter().position(|a| a == name).and_then(|i| raw.get(i + 1)).map(String::as_str)
}

/// The number after `name`, or `default` when `name` is absent; a word that is not a number
/// stops the bench with a message.
pub fn number_flag(raw: &[String], name: &str, default: usize) -> usize {
    flag(raw, name).map_or(default, |v| v.parse().unwrap_or_else(|_| panic!("{name} needs a number")))
}

/// The flat level-k subdivision of a mesh (no displacement).
pub fn subdivided(mesh: &Mesh, level: u32) -> Mesh {
    let sub = Subdivision::new(mesh, level).expect("subdivide");
    let positions = sub
        .samples
        .iter()
        .enumerate()
        .map(|(v, s)| {
            if s.triangle == u32::MAX {
                return mesh.positions()[v];
            }
            let c = mesh.triangle_f64(s.triangle as usize);
            (c[0] * s.alpha() + c[1] * s.beta() + c[2] * (1.0 - s.alpha() - s.beta())).as_vec3()
        })
        .collect();
    Mesh::new(positions, sub.triangles).expect("subdivided mesh")
}

/// `scan` simplified by plain QEM (no injectivity, no Metro, no fold test) to `faces`.
pub fn plain_qem(scan: &Mesh, faces: usize) -> Mesh {
    let options = SimplifyOptions {
        target_triangles: Some(faces),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    injective(scan, &options, None).expect("control mesh").0
}
