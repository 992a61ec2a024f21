//! Test fixtures written once for the library's unit tests and the integration tests: this
//! file is `tests/common/mod.rs`'s `fixtures` module and, through `#[path]`, the library's
//! `test_fixtures` (see src/lib.rs). It uses only std and glam, so it compiles in both.

use std::path::PathBuf;

use glam::Vec3;

/// The developer test-data directory: `$LAYERMESH_DATA`, else `<manifest>/../shared/data`.
/// Missing: panics when `$CI` is set (the data must be there), otherwise prints a note and
/// returns `None` (the caller skips its test).
pub fn data_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("LAYERMESH_DATA") {
        Some(d) => PathBuf::from(d),
        None => std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("shared").join("data"),
    };
    if dir.is_dir() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!("test data directory {} is missing (set LAYERMESH_DATA)", dir.display());
    } else {
        eprintln!("note: test data directory {} not found; skipping", dir.display());
        None
    }
}

/// The positions and triangles of a unit-square grid of n x n quads with heights z(x, y)
/// (vertex (i, j) at index j (n + 1) + i; each quad split along its (i, j)-(i + 1, j + 1)
/// diagonal).
pub fn grid_parts(n: u32, z: impl Fn(f32, f32) -> f32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut p = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (i as f32 / n as f32, j as f32 / n as f32);
            p.push(Vec3::new(x, y, z(x, y)));
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    let mut t = Vec::new();
    for j in 0..n {
        for i in 0..n {
            t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    (p, t)
}

/// The positions and triangles of a unit icosphere: the icosahedron with `levels` midpoint
/// subdivisions (20 * 4^levels triangles), each new vertex the normalised midpoint of its edge.
pub fn icosphere_parts(levels: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let g = (1.0 + 5f32.sqrt()) / 2.0;
    let mut p: Vec<Vec3> = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .iter()
    .map(|&v| Vec3::from(v).normalize())
    .collect();
    let mut t: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut split = |a: u32, b: u32, p: &mut Vec<Vec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                p.push(((p[a as usize] + p[b as usize]) / 2.0).normalize());
                p.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(4 * t.len());
        for &[a, b, c] in &t {
            let (ab, bc, ca) = (split(a, b, &mut p), split(b, c, &mut p), split(c, a, &mut p));
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        t = next;
    }
    (p, t)
}
