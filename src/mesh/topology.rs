//! Topology report: counts, components, boundaries, manifoldness, orientation, Euler
//! characteristic and genus, bounding box and area. Nothing here is fatal: a scan with holes,
//! non-manifold bits or flipped patches is described, not rejected.

use glam::DVec3;

use super::Mesh;
use rayon::prelude::*;

use crate::numeric::UnionFind;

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
    /// The edge of each triangle side: `side_edge[3 t + k]` is side k of triangle t, from
    /// corner k to corner k + 1 (mod 3).
    side_edge: Vec<usize>,
    vertex_count: usize,
}

impl EdgeTable {
    /// In linear time: the sides are bucketed by their smaller vertex (a counting sort) and
    /// each bucket sorted by (larger vertex, triangle), which is the order of sorting all
    /// sides by (lo, hi, triangle). Buckets are sorted in parallel; the result does not
    /// depend on the thread count.
    fn new(triangles: &[[u32; 3]], vertex_count: usize) -> Self {
        let lo_hi = |tri: &[u32; 3], k: usize| {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            (a.min(b), a.max(b))
        };
        let mut start = vec![0usize; vertex_count + 1];
        for tri in triangles {
            for k in 0..3 {
                start[lo_hi(tri, k).0 as usize + 1] += 1;
            }
        }
        for v in 0..vertex_count {
            start[v + 1] += start[v];
        }
        // Per side: (hi << 32 | triangle, corner k), placed in its lo bucket.
        let mut sides: Vec<(u64, u8)> = vec![(0, 0); triangles.len() * 3];
        let mut fill = start.clone();
        for (t, tri) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (lo, hi) = lo_hi(tri, k);
                sides[fill[lo as usize]] = ((u64::from(hi) << 32) | t as u64, k as u8);
                fill[lo as usize] += 1;
            }
        }
        drop(fill);
        sort_buckets(&mut sides, &start);
        let mut keys = Vec::new();
        let mut offsets = Vec::new();
        let mut uses = Vec::with_capacity(sides.len());
        let mut side_edge = vec![0usize; sides.len()];
        for lo in 0..vertex_count {
            let mut last_hi = None;
            for &(key, k) in &sides[start[lo]..start[lo + 1]] {
                let (hi, t) = ((key >> 32) as u32, key as u32);
                if last_hi != Some(hi) {
                    offsets.push(uses.len());
                    keys.push((lo as u32, hi));
                    last_hi = Some(hi);
                }
                uses.push((t, triangles[t as usize][k as usize] == lo as u32));
                side_edge[3 * t as usize + k as usize] = keys.len() - 1;
            }
        }
        offsets.push(uses.len());
        EdgeTable { keys, offsets, uses, side_edge, vertex_count }
    }
    fn len(&self) -> usize {
        self.keys.len()
    }
    fn uses(&self, e: usize) -> &[(u32, bool)] {
        &self.uses[self.offsets[e]..self.offsets[e + 1]]
    }
    /// The edge of side k of triangle t (corner k to corner k + 1).
    fn side(&self, t: u32, k: usize) -> usize {
        self.side_edge[3 * t as usize + k]
    }
}

/// Sorts each bucket `items[start[v]..start[v + 1]]` by its key (keys are distinct within a
/// bucket, so the result is unique), in parallel over ranges of buckets.
fn sort_buckets(items: &mut [(u64, u8)], start: &[usize]) {
    let buckets = start.len() - 1;
    let parts = 64.min(buckets.max(1));
    let mut slices = Vec::with_capacity(parts);
    let mut rest = items;
    let mut done = 0;
    for p in 1..=parts {
        let (lo, hi) = (start[buckets * (p - 1) / parts], start[buckets * p / parts]);
        let (head, tail) = rest.split_at_mut(hi - done);
        slices.push((head, buckets * (p - 1) / parts, buckets * p / parts, lo));
        rest = tail;
        done = hi;
    }
    slices.into_par_iter().for_each(|(slice, first, last, base)| {
        for v in first..last {
            slice[start[v] - base..start[v + 1] - base].sort_unstable_by_key(|s| s.0);
        }
    });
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
            let tri = &tris[f as usize];
            for (k, &w) in tri.iter().enumerate() {
                if w as usize == v {
                    continue;
                }
                // The side joining v and w: side k starts at w and side k - 1 ends there.
                let side = if tri[(k + 1) % 3] as usize == v { k } else { (k + 2) % 3 };
                let uses = edges.uses(edges.side(f, side));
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
    let edges = EdgeTable::new(tris, mesh.vertex_count());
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
    let edges = EdgeTable::new(tris, nv);

    let mut referenced = vec![false; nv];
    for tri in tris {
        for &v in tri {
            referenced[v as usize] = true;
        }
    }
    let (comp_vertex, mut summaries) = components(tris, &referenced);
    let edge_classes = classify_edges(&edges, &comp_vertex, &mut summaries);
    let (bbox_min, bbox_max) = mesh.bbox();
    let diagonal = (bbox_max - bbox_min).length();
    // Independent passes side by side (the orientation walk is sequential); each gives the
    // same result whatever the thread count, applied below in a fixed order.
    let ((non_orientable, (area, zero_area_triangles)), (duplicate_triangles, non_manifold)) = rayon::join(
        || {
            rayon::join(
                || {
                    // With every manifold edge traversed both ways, no flip is wanted anywhere and
                    // the walk could find no contradiction.
                    if edge_classes.inconsistent_edges == 0 {
                        vec![false; summaries.len()]
                    } else {
                        non_orientable_components(tris, &edges, &comp_vertex, summaries.len())
                    }
                },
                || area_and_zero_area_triangles(mesh, diagonal),
            )
        },
        || rayon::join(|| duplicate_triangles(tris, &edges), || non_manifold_vertices(tris, &edges)),
    );
    for &v in &non_manifold {
        summaries[comp_vertex[v as usize] as usize].manifold = false;
    }
    let non_manifold_vertices = non_manifold.len();
    for (s, bad) in summaries.iter_mut().zip(non_orientable) {
        s.orientable &= !bad;
    }
    let genus = component_genera(&mut summaries);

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

/// Vertex fans: incident triangles joined through manifold edges at that vertex. The vertices
/// with more than one fan (non-manifold ones), ascending.
fn non_manifold_vertices(tris: &[[u32; 3]], edges: &EdgeTable) -> Vec<u32> {
    let nv = edges.vertex_count;
    let incidence = Incidence::new(tris, nv);
    // Per vertex in parallel; the list comes out in vertex order.
    (0..nv as u32)
        .into_par_iter()
        .with_min_len(4096)
        .map_init(Vec::new, |local, v| (incidence.fans(v as usize, tris, edges, local) > 1).then_some(v))
        .flatten_iter()
        .collect()
}

/// Orientability: propagate a flip bit across manifold edges; a contradiction means none.
/// The components (by index) that cannot be oriented.
fn non_orientable_components(
    tris: &[[u32; 3]],
    edges: &EdgeTable,
    comp_vertex: &[u32],
    components: usize,
) -> Vec<bool> {
    let mut bad = vec![false; components];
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
                let e = edges.side(f, k);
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
                    bad[comp_vertex[tri[0] as usize] as usize] = true;
                }
            }
        }
    }
    bad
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

/// Triangles with the same three vertices as an earlier one, in any order. Such a copy shares
/// its sides with the earlier triangle, so only the other users of its first side are looked
/// at.
fn duplicate_triangles(tris: &[[u32; 3]], edges: &EdgeTable) -> usize {
    let sorted = |t: &[u32; 3]| {
        let mut s = *t;
        s.sort_unstable();
        s
    };
    (0..tris.len() as u32)
        .into_par_iter()
        .with_min_len(4096)
        .filter(|&t| {
            let me = sorted(&tris[t as usize]);
            edges.uses(edges.side(t, 0)).iter().any(|&(u, _)| u < t && sorted(&tris[u as usize]) == me)
        })
        .count()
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
