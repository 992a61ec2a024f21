//! Shapes the CLI integration tests share (`mod common;` in each test crate).

use layermesh::Mesh;

// Not every test crate uses every fixture.
#[allow(dead_code)]
pub mod fixtures;

/// A unit icosphere: the icosahedron with `levels` midpoint subdivisions (20 * 4^levels triangles).
pub fn icosphere(levels: u32) -> Mesh {
    let (p, t) = fixtures::icosphere_parts(levels);
    Mesh::new(p, t).unwrap()
}
