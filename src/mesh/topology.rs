//! Topology report: counts, components, boundaries, manifoldness, orientation, Euler
//! characteristic and genus, bounding box and area. Nothing here is fatal: a scan with holes,
//! non-manifold bits or flipped patches is described, not rejected.

use glam::DVec3;

use super::Mesh;
use crate::numeric::{UnionFind, edge_key};

/// Per connected component (vertices connected through triangles).
#[derive(Clone, Debug, PartialEq)]
pub struct ComponentSummary {
    pub vertices: usize,
    pub triangles: usize,
    pub edges: usize,
    pub boundary_loops: usize,
    /// V - E + F of this component.
    pub euler_characteristic: i64,
    /// No non-manifold edges or vertices.
    pub manifold: bool,
    /// The faces can be oriented consistently (across manifold edges).
    pub orientable: bool,
    /// (2 - chi - boundary_loops) / 2, defined for manifold orientable components.
    pub genus: Option<i64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TopologyReport {
    pub vertices: usize,
    pub triangles: usize,
    /// Vertices that no triangle references.
    pub unreferenced_vertices: usize,
    /// Undirected edges.
    pub edges: usize,
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Connected components of the boundary-edge graph.
    pub boundary_loops: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Vertices whose incident triangles form more than one fan (joined through manifold edges).
    pub non_manifold_vertices: usize,
    /// Manifold edges whose two triangles traverse them in the same direction.
    pub inconsistent_edges: usize,
    /// Every manifold edge is traversed in opposite directions by its two triangles.
    pub consistently_oriented: bool,
    /// Every component can be oriented consistently.
    pub orientable: bool,
    /// Triangles with area below 1e-14 diagonal^2 (numerically degenerate in f32).
    pub zero_area_triangles: usize,
    /// Triangles repeating another's vertex set (any order); the first copy is not counted.
    pub duplicate_triangles: usize,
    pub components: usize,
    /// Components with no boundary edge.
    pub closed_components: usize,
    /// V - E + F over referenced vertices.
    pub euler_characteristic: i64,
    /// Sum of the components' genera, when every component is manifold and orientable.
    pub genus: Option<i64>,
    pub bbox_min: DVec3,
    pub bbox_max: DVec3,
    pub diagonal: f64,
    pub area: f64,
    pub component_summaries: Vec<ComponentSummary>,
}

/// Undirected edges, sorted, each with the triangles using it and the direction each uses.
struct EdgeTable {
    /// (lo, hi) vertex pair per edge.
    keys: Vec<(u32, u32)>,
    /// CSR offsets into `uses`.
    offsets: Vec<usize>,
    /// (triangle, forward) where forward = the triangle goes lo -> hi.
    uses: Vec<(u32, bool)>,
}

impl EdgeTable {
    fn new(triangles: &[[u32; 3]]) -> Self {
        let mut half: Vec<(u32, u32, u32, bool)> = Vec::with_capacity(triangles.len() * 3);
        for (t, tri) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                half.push((a.min(b), a.max(b), t as u32, a < b));
            }
        }
        half.sort_unstable();
        let mut keys = Vec::new();
        let mut offsets = vec![0];
        let mut uses = Vec::with_capacity(half.len());
        for (i, h) in half.iter().enumerate() {
            if i > 0 && (half[i - 1].0, half[i - 1].1) != (h.0, h.1) {
                offsets.push(uses.len());
            }
            if i == 0 || (half[i - 1].0, half[i - 1].1) != (h.0, h.1) {
                keys.push((h.0, h.1));
            }
            uses.push((h.2, h.3));
        }
        offsets.push(uses.len());
        EdgeTable { keys, offsets, uses }
    }
    fn len(&self) -> usize {
        self.keys.len()
    }
    fn uses(&self, e: usize) -> &[(u32, bool)] {
        &self.uses[self.offsets[e]..self.offsets[e + 1]]
    }
    fn find(&self, a: u32, b: u32) -> usize {
        let key = edge_key(a, b);
        self.keys.binary_search(&key).expect("edge of a mesh triangle is in the table")
    }
}

/// The triangles incident to each vertex (CSR).
struct Incidence {
    offsets: Vec<u32>,
    incident: Vec<u32>,
}

impl Incidence {
    fn new(tris: &[[u32; 3]], nv: usize) -> Self {
        let (offsets, incident) = vertex_rings(tris, nv);
        Incidence { offsets, incident }
    }

    /// The number of fans at `v`: its incident triangles joined through the manifold edges
    /// at `v` (0 for an unreferenced vertex, 1 for a manifold one).
    fn fans(&self, v: usize, tris: &[[u32; 3]], edges: &EdgeTable, local: &mut Vec<u32>) -> usize {
        let faces = &self.incident[self.offsets[v] as usize..self.offsets[v + 1] as usize];
        if faces.len() <= 1 {
            return faces.len();
        }
        local.clear();
        local.extend(0..faces.len() as u32);
        let find = |local: &mut Vec<u32>, mut i: u32| {
            while local[i as usize] != i {
                i = local[i as usize];
            }
            i
        };
        for (i, &f) in faces.iter().enumerate() {
            for &w in &tris[f as usize] {
                if w as usize == v {
                    continue;
                }
                let uses = edges.uses(edges.find(v as u32, w));
                if uses.len() != 2 {
                    continue;
                }
                let other = if uses[0].0 == f { uses[1].0 } else { uses[0].0 };
                if let Some(j) = faces.iter().position(|&g| g == other) {
                    let (ri, rj) = (find(local, i as u32), find(local, j as u32));
                    if ri != rj {
                        local[ri.max(rj) as usize] = ri.min(rj);
                    }
                }
            }
        }
        (0..faces.len() as u32).filter(|&i| find(local, i) == i).count()
    }
}

/// The first place where a mesh is not manifold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NonManifold {
    /// The edge (lo, hi) is used by more than two triangles (a fin, a duplicated triangle).
    Edge { vertices: (u32, u32), triangles: Vec<u32> },
    /// The vertex's triangles form more than one fan (surfaces touching at a point).
    Vertex { vertex: u32, fans: usize },
}

impl std::fmt::Display for NonManifold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NonManifold::Edge { vertices: (a, b), triangles } => write!(
                f,
                "edge ({a}, {b}) is not manifold: used by {} triangles ({})",
                triangles.len(),
                triangles.iter().map(|t| format!("triangles[{t}]")).collect::<Vec<_>>().join(", ")
            ),
            NonManifold::Vertex { vertex, fans } => {
                write!(f, "vertex {vertex} is not manifold: its triangles form {fans} separate fans")
            }
        }
    }
}

/// The first non-manifold edge (in (lo, hi) order), else the first non-manifold vertex, else
/// None. The same definitions as [`topology`]'s counts.
pub fn first_non_manifold(mesh: &Mesh) -> Option<NonManifold> {
    let tris = mesh.triangles();
    let edges = EdgeTable::new(tris);
    for e in 0..edges.len() {
        let uses = edges.uses(e);
        if uses.len() > 2 {
            return Some(NonManifold::Edge {
                vertices: edges.keys[e],
                triangles: uses.iter().map(|u| u.0).collect(),
            });
        }
    }
    let incidence = Incidence::new(tris, mesh.vertex_count());
    let mut local = Vec::new();
    (0..mesh.vertex_count()).find_map(|v| {
        let fans = incidence.fans(v, tris, &edges, &mut local);
        (fans > 1).then_some(NonManifold::Vertex { vertex: v as u32, fans })
    })
}

pub fn topology(mesh: &Mesh) -> TopologyReport {
    let tris = mesh.triangles();
    let nv = mesh.vertex_count();
    let edges = EdgeTable::new(tris);

    let mut referenced = vec![false; nv];
    for tri in tris {
        for &v in tri {
            referenced[v as usize] = true;
        }
    }
    let (comp_vertex, mut summaries) = components(tris, &referenced);
    let edge_classes = classify_edges(&edges, &comp_vertex, &mut summaries);
    let non_manifold_vertices = non_manifold_vertices(tris, &edges, &comp_vertex, &mut summaries);
    mark_non_orientable(tris, &edges, &comp_vertex, &mut summaries);
    let genus = component_genera(&mut summaries);

    let (bbox_min, bbox_max) = mesh.bbox();
    let diagonal = (bbox_max - bbox_min).length();
    let (area, zero_area_triangles) = area_and_zero_area_triangles(mesh, diagonal);
    let duplicate_triangles = duplicate_triangles(tris);

    let referenced_count = referenced.iter().filter(|&&r| r).count();
    TopologyReport {
        vertices: nv,
        triangles: tris.len(),
        unreferenced_vertices: nv - referenced_count,
        edges: edges.len(),
        boundary_edges: edge_classes.boundary_edges,
        boundary_loops: edge_classes.boundary_loops,
        non_manifold_edges: edge_classes.non_manifold_edges,
        non_manifold_vertices,
        inconsistent_edges: edge_classes.inconsistent_edges,
        consistently_oriented: edge_classes.inconsistent_edges == 0,
        orientable: summaries.iter().all(|s| s.orientable),
        zero_area_triangles,
        duplicate_triangles,
        components: summaries.len(),
        closed_components: summaries.iter().filter(|s| s.boundary_loops == 0).count(),
        euler_characteristic: referenced_count as i64 - edges.len() as i64 + tris.len() as i64,
        genus,
        bbox_min,
        bbox_max,
        diagonal,
        area,
        component_summaries: summaries,
    }
}

/// Components over the referenced vertices, through triangles, numbered in order of their
/// first vertex: each vertex's component (u32::MAX when unreferenced) and each component's
/// vertex and triangle counts (the rest is filled in by the later passes).
fn components(tris: &[[u32; 3]], referenced: &[bool]) -> (Vec<u32>, Vec<ComponentSummary>) {
    let nv = referenced.len();
    let mut comp_uf = UnionFind::new(nv);
    for tri in tris {
        comp_uf.union(tri[0], tri[1]);
        comp_uf.union(tri[0], tri[2]);
    }
    let mut comp_of_root = vec![u32::MAX; nv];
    let mut comp_vertex = vec![u32::MAX; nv];
    let mut ncomp = 0usize;
    for v in 0..nv {
        if referenced[v] {
            let r = comp_uf.find(v as u32) as usize;
            if comp_of_root[r] == u32::MAX {
                comp_of_root[r] = ncomp as u32;
                ncomp += 1;
            }
            comp_vertex[v] = comp_of_root[r];
        }
    }
    let mut summaries = vec![
        ComponentSummary {
            vertices: 0,
            triangles: 0,
            edges: 0,
            boundary_loops: 0,
            euler_characteristic: 0,
            manifold: true,
            orientable: true,
            genus: None,
        };
        ncomp
    ];
    for v in 0..nv {
        if referenced[v] {
            summaries[comp_vertex[v] as usize].vertices += 1;
        }
    }
    for tri in tris {
        summaries[comp_vertex[tri[0] as usize] as usize].triangles += 1;
    }
    (comp_vertex, summaries)
}

/// The counts of [`classify_edges`].
struct EdgeClasses {
    boundary_edges: usize,
    non_manifold_edges: usize,
    inconsistent_edges: usize,
    boundary_loops: usize,
}

/// Edge classes (boundary: one use; manifold: two, consistent when traversed in opposite
/// directions; non-manifold: more), and the boundary loops as components of the boundary
/// graph. Counts edges, loops and non-manifold edges per component too.
fn classify_edges(edges: &EdgeTable, comp_vertex: &[u32], summaries: &mut [ComponentSummary]) -> EdgeClasses {
    let nv = comp_vertex.len();
    let mut boundary_edges = 0;
    let mut non_manifold_edges = 0;
    let mut inconsistent_edges = 0;
    let mut boundary_uf = UnionFind::new(nv);
    let mut on_boundary = vec![false; nv];
    for e in 0..edges.len() {
        let (a, b) = edges.keys[e];
        let c = comp_vertex[a as usize] as usize;
        summaries[c].edges += 1;
        let uses = edges.uses(e);
        match uses.len() {
            1 => {
                boundary_edges += 1;
                boundary_uf.union(a, b);
                on_boundary[a as usize] = true;
                on_boundary[b as usize] = true;
            }
            2 => {
                if uses[0].1 == uses[1].1 {
                    inconsistent_edges += 1;
                }
            }
            _ => {
                non_manifold_edges += 1;
                summaries[c].manifold = false;
            }
        }
    }
    let mut boundary_loops = 0;
    for v in 0..nv {
        if on_boundary[v] && boundary_uf.find(v as u32) == v as u32 {
            boundary_loops += 1;
            summaries[comp_vertex[v] as usize].boundary_loops += 1;
        }
    }
    EdgeClasses { boundary_edges, non_manifold_edges, inconsistent_edges, boundary_loops }
}

/// Vertex fans: incident triangles joined through manifold edges at that vertex. A vertex
/// with more than one fan is non-manifold (and so is its component).
fn non_manifold_vertices(
    tris: &[[u32; 3]],
    edges: &EdgeTable,
    comp_vertex: &[u32],
    summaries: &mut [ComponentSummary],
) -> usize {
    let nv = comp_vertex.len();
    let incidence = Incidence::new(tris, nv);
    let mut non_manifold_vertices = 0;
    let mut local: Vec<u32> = Vec::new();
    for v in 0..nv {
        if incidence.fans(v, tris, edges, &mut local) > 1 {
            non_manifold_vertices += 1;
            summaries[comp_vertex[v] as usize].manifold = false;
        }
    }
    non_manifold_vertices
}

/// Orientability: propagate a flip bit across manifold edges; a contradiction means none.
fn mark_non_orientable(
    tris: &[[u32; 3]],
    edges: &EdgeTable,
    comp_vertex: &[u32],
    summaries: &mut [ComponentSummary],
) {
    let mut flip: Vec<i8> = vec![-1; tris.len()];
    let mut stack = Vec::new();
    for seed in 0..tris.len() {
        if flip[seed] >= 0 {
            continue;
        }
        flip[seed] = 0;
        stack.push(seed as u32);
        while let Some(f) = stack.pop() {
            let tri = tris[f as usize];
            for k in 0..3 {
                let e = edges.find(tri[k], tri[(k + 1) % 3]);
                let uses = edges.uses(e);
                if uses.len() != 2 {
                    continue;
                }
                let (mine, other) = if uses[0].0 == f { (uses[0], uses[1]) } else { (uses[1], uses[0]) };
                // Same traversal direction means one of the two must be flipped.
                let want = flip[f as usize] ^ i8::from(mine.1 == other.1);
                let o = other.0 as usize;
                if flip[o] < 0 {
                    flip[o] = want;
                    stack.push(other.0);
                } else if flip[o] != want {
                    summaries[comp_vertex[tri[0] as usize] as usize].orientable = false;
                }
            }
        }
    }
}

/// Each component's Euler characteristic and, when it is an orientable manifold, its genus
/// from V - E + F = 2 - 2g - b. Returns the sum of the genera, if every component has one.
fn component_genera(summaries: &mut [ComponentSummary]) -> Option<i64> {
    let mut genus_sum = Some(0i64);
    for s in summaries {
        s.euler_characteristic = s.vertices as i64 - s.edges as i64 + s.triangles as i64;
        if s.manifold && s.orientable {
            let g2 = 2 - s.euler_characteristic - s.boundary_loops as i64;
            s.genus = (g2 >= 0 && g2 % 2 == 0).then_some(g2 / 2);
        }
        genus_sum = match (genus_sum, s.genus) {
            (Some(a), Some(b)) => Some(a + b),
            _ => None,
        };
    }
    genus_sum
}

/// The total area, summed in triangle order, and the triangles of area at most
/// 1e-14 diagonal².
fn area_and_zero_area_triangles(mesh: &Mesh, diagonal: f64) -> (f64, usize) {
    let degenerate_area = 1e-14 * diagonal * diagonal;
    let mut area = 0.0;
    let mut zero_area_triangles = 0;
    for t in 0..mesh.triangle_count() {
        let a = mesh.triangle_area(t);
        area += a;
        if a <= degenerate_area {
            zero_area_triangles += 1;
        }
    }
    (area, zero_area_triangles)
}

/// Triangles with the same three vertices as an earlier one, in any order.
fn duplicate_triangles(tris: &[[u32; 3]]) -> usize {
    let mut sorted: Vec<[u32; 3]> = tris
        .iter()
        .map(|t| {
            let mut s = *t;
            s.sort_unstable();
            s
        })
        .collect();
    sorted.sort_unstable();
    sorted.windows(2).filter(|w| w[0] == w[1]).count()
}

/// Per vertex, the triangles around it (CSR: `start[v]..start[v + 1]` indexes `ids`).
pub(crate) fn vertex_rings(triangles: &[[u32; 3]], vertices: usize) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; vertices + 1];
    for t in triangles {
        for &v in t {
            start[v as usize + 1] += 1;
        }
    }
    for i in 0..vertices {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut ids = vec![0u32; start[vertices] as usize];
    for (t, tri) in triangles.iter().enumerate() {
        for &v in tri {
            ids[fill[v as usize] as usize] = t as u32;
            fill[v as usize] += 1;
        }
    }
    (start, ids)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use glam::Vec3;

    /// A closed octahedron (genus 0), outward-facing.
    pub(crate) fn octahedron() -> Mesh {
        let p = vec![Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
        let t = vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
        Mesh::new(p, t).unwrap()
    }

    /// A torus of `n` x `m` quads (genus 1).
    pub(crate) fn torus(n: u32, m: u32) -> Mesh {
        let mut p = Vec::new();
        for i in 0..n {
            for j in 0..m {
                let (u, v) = (
                    i as f32 / n as f32 * std::f32::consts::TAU,
                    j as f32 / m as f32 * std::f32::consts::TAU,
                );
                let r = 2.0 + 0.5 * v.cos();
                p.push(Vec3::new(r * u.cos(), r * u.sin(), 0.5 * v.sin()));
            }
        }
        let id = |i: u32, j: u32| (i % n) * m + (j % m);
        let mut t = Vec::new();
        for i in 0..n {
            for j in 0..m {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        Mesh::new(p, t).unwrap()
    }

    #[test]
    fn closed_sphere_and_torus() {
        let r = topology(&octahedron());
        assert_eq!((r.vertices, r.triangles, r.edges), (6, 8, 12));
        assert_eq!((r.boundary_edges, r.boundary_loops, r.non_manifold_edges), (0, 0, 0));
        assert_eq!((r.euler_characteristic, r.genus, r.components), (2, Some(0), 1));
        assert!(r.consistently_oriented && r.orientable);
        assert_eq!(r.closed_components, 1);
        assert!((r.diagonal - 12f64.sqrt()).abs() < 1e-12);
        assert!((r.area - 8.0 * 3f64.sqrt() / 2.0).abs() < 1e-6);
        let r = topology(&torus(12, 8));
        assert_eq!((r.euler_characteristic, r.genus), (0, Some(1)));
    }

    #[test]
    fn open_and_broken_meshes_are_described() {
        let oct = octahedron();
        // Remove one face: one hole of 3 boundary edges, genus still 0.
        let m = Mesh::new(oct.positions().to_vec(), oct.triangles()[1..].to_vec()).unwrap();
        let r = topology(&m);
        assert_eq!((r.boundary_edges, r.boundary_loops, r.genus), (3, 1, Some(0)));
        assert_eq!(r.closed_components, 0);
        // Flip one face: 3 inconsistent edges, still orientable.
        let mut t = oct.triangles().to_vec();
        t[0].swap(1, 2);
        let r = topology(&Mesh::new(oct.positions().to_vec(), t.clone()).unwrap());
        assert_eq!(r.inconsistent_edges, 3);
        assert!(!r.consistently_oriented && r.orientable);
        // A fin on edge (0,2): non-manifold edge; plus a duplicate face and an unreferenced vertex.
        let mut p = oct.positions().to_vec();
        p.push(Vec3::new(2.0, 2.0, 0.0));
        p.push(Vec3::splat(9.0));
        let mut t = oct.triangles().to_vec();
        t.push([0, 2, 6]);
        t.push([4, 0, 2]);
        let r = topology(&Mesh::new(p, t).unwrap());
        // Edge (0,2) now has 4 faces; the duplicate puts edges (2,4) and (4,0) at 3.
        assert_eq!(r.non_manifold_edges, 3);
        assert_eq!(r.duplicate_triangles, 1);
        assert_eq!(r.unreferenced_vertices, 1);
        assert_eq!(r.genus, None);
    }

    #[test]
    fn bowtie_vertex_and_moebius_strip() {
        // Two triangles touching at one vertex: a non-manifold vertex, two fans.
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::NEG_X, Vec3::NEG_Y];
        let r = topology(&Mesh::new(p, vec![[0, 1, 2], [0, 3, 4]]).unwrap());
        assert_eq!((r.non_manifold_vertices, r.non_manifold_edges, r.components), (1, 0, 1));
        assert_eq!(r.boundary_loops, 1);
        // A Moebius strip of 5 quads is not orientable.
        let n = 5u32;
        let mut p = Vec::new();
        for i in 0..n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            for s in [-0.3f32, 0.3] {
                let w = s * (a / 2.0).cos();
                let h = s * (a / 2.0).sin();
                p.push(Vec3::new((1.0 + w) * a.cos(), (1.0 + w) * a.sin(), h));
            }
        }
        let mut t = Vec::new();
        for i in 0..n {
            let (a0, a1) = (2 * i, 2 * i + 1);
            let (b0, b1) = if i + 1 < n { (2 * i + 2, 2 * i + 3) } else { (1, 0) };
            t.push([a0, b0, b1]);
            t.push([a0, b1, a1]);
        }
        let r = topology(&Mesh::new(p, t).unwrap());
        assert!(!r.orientable);
        assert_eq!((r.boundary_loops, r.genus), (1, None));
    }
}
