//! Validated triangle meshes: f32 positions, u32 triangles, optional per-vertex UVs and normals.
//!
//! A [`Mesh`] is immutable once built and always valid: at least one triangle, every index in
//! range, no triangle repeating a vertex, every coordinate finite. Zero-area and duplicate
//! triangles and unreferenced vertices are allowed; [`topology`] reports them.

pub mod io;
pub(crate) mod screen;
pub mod topology;

use glam::{DVec3, Vec2, Vec3};

use crate::error::{Element, Error, Result};
use crate::numeric::UnionFind;

pub(crate) use topology::vertex_rings;
pub use topology::{NonManifold, TopologyReport, first_non_manifold, topology};

#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    uvs: Option<Vec<Vec2>>,
    normals: Option<Vec<Vec3>>,
}

impl Mesh {
    /// Builds a mesh, validating it. Errors name the first offending element.
    pub fn new(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<Mesh> {
        if positions.len() > u32::MAX as usize {
            return Err(Error::TooLarge { what: "vertex", count: positions.len() });
        }
        if triangles.len() > u32::MAX as usize {
            return Err(Error::TooLarge { what: "triangle", count: triangles.len() });
        }
        if positions.is_empty() || triangles.is_empty() {
            return Err(Error::EmptyMesh { vertices: positions.len(), triangles: triangles.len() });
        }
        check_finite3(&positions, Element::Position)?;
        let n = positions.len();
        for (t, tri) in triangles.iter().enumerate() {
            for (corner, &index) in tri.iter().enumerate() {
                if index as usize >= n {
                    return Err(Error::IndexOutOfRange { triangle: t, corner, index, vertex_count: n });
                }
            }
            if tri[0] == tri[1] || tri[0] == tri[2] {
                return Err(Error::RepeatedIndex { triangle: t, index: tri[0] });
            }
            if tri[1] == tri[2] {
                return Err(Error::RepeatedIndex { triangle: t, index: tri[1] });
            }
        }
        Ok(Mesh { positions, triangles, uvs: None, normals: None })
    }

    /// Whether `Mesh::new` accepts position `p` (every coordinate finite). With
    /// [`Mesh::accepts_triangles`], for readers that screen records as they copy them and then
    /// call [`Mesh::from_screened_parts`]: one pass per array instead of a copy and a check.
    #[inline(always)]
    pub(crate) fn accepts_position(p: Vec3) -> bool {
        // `&`, not `&&`: no branch per coordinate, so the copy loop stays a straight line.
        p.x.is_finite() & p.y.is_finite() & p.z.is_finite()
    }

    /// Whether `Mesh::new` accepts every position of `ps` ([`Mesh::accepts_position`] for
    /// each), branch-free over the slice, for readers that screen each block they have just
    /// copied.
    pub(crate) fn accepts_positions(ps: &[Vec3]) -> bool {
        ps.iter().fold(true, |all, &p| all & Mesh::accepts_position(p))
    }

    /// [`Mesh::accepts_triangles`] for one triangle whose indices a reader has widened to u64
    /// (a negative one wraps far above any count), for arrays of wider index types.
    pub(crate) fn accepts_wide_triangle([a, b, c]: [u64; 3], vertex_count: usize) -> bool {
        let n = vertex_count as u64;
        (a < n) & (b < n) & (c < n) & (a != b) & (a != c) & (b != c)
    }

    /// Whether `Mesh::new` accepts every triangle of `ts` for `vertex_count` vertices (every
    /// index in range, no index repeated). Branch-free over the slice, so that it vectorises: a
    /// reader calls it on each block it has just copied, while the block is in cache.
    pub(crate) fn accepts_triangles(ts: &[[u32; 3]], vertex_count: usize) -> bool {
        let repeats =
            |acc: u32, &[a, b, c]: &[u32; 3]| acc | u32::from(a == b) | u32::from(a == c) | u32::from(b == c);
        match u32::try_from(vertex_count) {
            Ok(n) => {
                let out = |acc: u32, t: &[u32; 3]| {
                    repeats(acc, t) | u32::from(t[0] >= n) | u32::from(t[1] >= n) | u32::from(t[2] >= n)
                };
                ts.iter().fold(0, out) == 0
            }
            // More vertices than a u32 can index: every index is in range.
            Err(_) => ts.iter().fold(0, repeats) == 0,
        }
    }

    /// `Mesh::new` for arrays whose reader found every record accepted by
    /// [`Mesh::accepts_position`] and [`Mesh::accepts_triangles`] as it copied them
    /// (`all_accepted`): only the counts are left to check. When a record was refused, this is
    /// `Mesh::new` itself, which names the first offending element: the same rules, errors and
    /// messages either way.
    pub(crate) fn from_screened_parts(
        positions: Vec<Vec3>,
        triangles: Vec<[u32; 3]>,
        all_accepted: bool,
    ) -> Result<Mesh> {
        let counts_ok = !positions.is_empty()
            && !triangles.is_empty()
            && positions.len() <= u32::MAX as usize
            && triangles.len() <= u32::MAX as usize;
        if !(all_accepted && counts_ok) {
            return Mesh::new(positions, triangles);
        }
        debug_assert!(Mesh::new(positions.clone(), triangles.clone()).is_ok());
        Ok(Mesh { positions, triangles, uvs: None, normals: None })
    }

    /// A mesh whose validity its builder guarantees (indices in range and distinct, positions
    /// finite): checked in debug builds only.
    pub(crate) fn from_valid_parts(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Mesh {
        debug_assert!(Mesh::new(positions.clone(), triangles.clone()).is_ok());
        Mesh { positions, triangles, uvs: None, normals: None }
    }

    /// Attaches per-vertex texture coordinates (one per vertex, finite).
    pub fn with_uvs(mut self, uvs: Vec<Vec2>) -> Result<Mesh> {
        if uvs.len() != self.positions.len() {
            return Err(Error::AttributeLength {
                element: Element::Uv,
                len: uvs.len(),
                expected: self.positions.len(),
            });
        }
        for (i, uv) in uvs.iter().enumerate() {
            for c in 0..2 {
                if !uv[c].is_finite() {
                    return Err(Error::NonFinite { element: Element::Uv, index: i, component: c });
                }
            }
        }
        self.uvs = Some(uvs);
        Ok(self)
    }

    /// Attaches per-vertex normals as given (one per vertex, finite; not renormalised).
    pub fn with_normals(mut self, normals: Vec<Vec3>) -> Result<Mesh> {
        if normals.len() != self.positions.len() {
            return Err(Error::AttributeLength {
                element: Element::Normal,
                len: normals.len(),
                expected: self.positions.len(),
            });
        }
        check_finite3(&normals, Element::Normal)?;
        self.normals = Some(normals);
        Ok(self)
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    pub fn uvs(&self) -> Option<&[Vec2]> {
        self.uvs.as_deref()
    }
    /// The normals stored with the mesh (from a file or `with_normals`), if any.
    pub fn normals(&self) -> Option<&[Vec3]> {
        self.normals.as_deref()
    }

    /// Position of vertex `i` in f64.
    #[inline]
    pub fn position_f64(&self, i: u32) -> DVec3 {
        self.positions[i as usize].as_dvec3()
    }

    /// The three corners of triangle `t` in f64.
    #[inline]
    pub fn triangle_f64(&self, t: usize) -> [DVec3; 3] {
        let [a, b, c] = self.triangles[t];
        [self.position_f64(a), self.position_f64(b), self.position_f64(c)]
    }

    /// Twice-area vector (unnormalised normal) of triangle `t`, in f64.
    #[inline]
    pub fn triangle_cross(&self, t: usize) -> DVec3 {
        let [a, b, c] = self.triangle_f64(t);
        (b - a).cross(c - a)
    }

    pub fn triangle_area(&self, t: usize) -> f64 {
        0.5 * self.triangle_cross(t).length()
    }

    /// Total surface area and the area-weighted centroid of the surface (NaN when the area is
    /// zero).
    pub fn area_centroid(&self) -> (f64, DVec3) {
        let (mut area, mut first) = (0.0, DVec3::ZERO);
        for t in 0..self.triangle_count() {
            let [a, b, c] = self.triangle_f64(t);
            let w = self.triangle_area(t);
            area += w;
            first += w * (a + b + c) / 3.0;
        }
        (area, first / area)
    }

    /// Axis-aligned bounding box of all vertices (referenced or not), in f64.
    pub fn bbox(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in &self.positions {
            let p = p.as_dvec3();
            lo = lo.min(p);
            hi = hi.max(p);
        }
        (lo, hi)
    }

    /// Length of the bounding-box diagonal.
    pub fn bbox_diagonal(&self) -> f64 {
        let (lo, hi) = self.bbox();
        (hi - lo).length()
    }

    /// Unit vertex normals: the area-weighted average of the incident face normals (the sum of
    /// the faces' cross products), normalised. This is the library's normal-volume convention.
    /// A vertex with no incident area (unreferenced, or only zero-area faces) gets (0, 0, 0).
    pub fn vertex_normals(&self) -> Vec<DVec3> {
        let mut acc = vec![DVec3::ZERO; self.positions.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let n = self.triangle_cross(t);
            for &v in tri {
                acc[v as usize] += n;
            }
        }
        acc.into_iter().map(|n| n.normalize_or_zero()).collect()
    }

    /// Merges vertices whose positions are within `tolerance` of each other (0 = bit-identical
    /// positions). Each merged vertex keeps the position and attributes of its lowest-index
    /// member; triangles that collapse (repeat a vertex) are dropped. Returns the welded mesh and
    /// a report. glTF and OBJ meshes arrive split at UV seams: weld before topology queries.
    pub fn weld(&self, tolerance: f64) -> Result<(Mesh, WeldReport)> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "weld tolerance must be finite and >= 0, got {tolerance}"
            )));
        }
        let rep = weld_representatives(&self.positions, tolerance);
        // Compact: new index per representative, in order of first appearance.
        let mut new_index = vec![u32::MAX; self.positions.len()];
        let mut kept = Vec::new();
        for (i, &r) in rep.iter().enumerate() {
            if r as usize == i {
                new_index[i] = kept.len() as u32;
                kept.push(i);
            }
        }
        let remap: Vec<u32> = rep.iter().map(|&r| new_index[r as usize]).collect();
        let mut triangles = Vec::with_capacity(self.triangles.len());
        let mut dropped = 0usize;
        for tri in &self.triangles {
            let t = [remap[tri[0] as usize], remap[tri[1] as usize], remap[tri[2] as usize]];
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                dropped += 1;
            } else {
                triangles.push(t);
            }
        }
        let positions = kept.iter().map(|&i| self.positions[i]).collect();
        let merged = self.positions.len() - kept.len();
        let mut mesh = Mesh::new(positions, triangles)?;
        if let Some(uvs) = &self.uvs {
            mesh.uvs = Some(kept.iter().map(|&i| uvs[i]).collect());
        }
        if let Some(normals) = &self.normals {
            mesh.normals = Some(kept.iter().map(|&i| normals[i]).collect());
        }
        Ok((mesh, WeldReport { merged_vertices: merged, dropped_triangles: dropped, remap }))
    }
}

/// What [`Mesh::weld`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct WeldReport {
    /// Vertices removed by merging into another.
    pub merged_vertices: usize,
    /// Triangles dropped because two of their corners merged.
    pub dropped_triangles: usize,
    /// For every input vertex, its index in the welded mesh.
    pub remap: Vec<u32>,
}

impl WeldReport {
    /// For every welded vertex, its lowest-index input vertex (the one whose attributes it
    /// kept): what per-vertex data such as skin weights follows through the weld.
    pub fn first_members(&self) -> Vec<u32> {
        let n = self.remap.iter().map(|&w| w as usize + 1).max().unwrap_or(0);
        let mut first = vec![u32::MAX; n];
        for (v, &w) in self.remap.iter().enumerate().rev() {
            first[w as usize] = v as u32;
        }
        first
    }
}

fn check_finite3(values: &[Vec3], element: Element) -> Result<()> {
    for (i, v) in values.iter().enumerate() {
        for c in 0..3 {
            if !v[c].is_finite() {
                return Err(Error::NonFinite { element, index: i, component: c });
            }
        }
    }
    Ok(())
}

/// For every vertex, the lowest index of a vertex within `tolerance` of it (transitively through
/// a grid of cell size `tolerance`; exact-position hashing when tolerance is 0). Deterministic.
fn weld_representatives(positions: &[Vec3], tolerance: f64) -> Vec<u32> {
    let n = positions.len();
    // The smaller index becomes the root, so the representative is the lowest index.
    let mut sets = UnionFind::new(n);
    // A tolerance below 1e-15 of the coordinates cannot separate f32 positions from exact
    // equality, and would overflow the grid's cell indices: weld exactly then.
    let extent = positions.iter().fold(0.0f64, |m, p| m.max(p.abs().max_element() as f64));
    if tolerance == 0.0 || extent / tolerance > 1e15 {
        // Sort indices by bit pattern (with -0.0 folded to 0.0) and union equal runs.
        let key = |p: &Vec3| {
            let k = |x: f32| if x == 0.0 { 0u32 } else { x.to_bits() };
            (k(p.x), k(p.y), k(p.z))
        };
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by_key(|&i| (key(&positions[i as usize]), i));
        for w in order.windows(2) {
            if key(&positions[w[0] as usize]) == key(&positions[w[1] as usize]) {
                sets.union(w[0], w[1]);
            }
        }
    } else {
        // Grid hashing: a point's neighbours within tolerance lie in its cell or the 26 around it.
        let cell = |p: &Vec3| {
            let q = p.as_dvec3() / tolerance;
            (q.x.floor() as i64, q.y.floor() as i64, q.z.floor() as i64)
        };
        let mut order: Vec<(i64, i64, i64, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let c = cell(p);
                (c.0, c.1, c.2, i as u32)
            })
            .collect();
        order.sort_unstable();
        let lookup = |c: (i64, i64, i64)| {
            let start = order.partition_point(|e| (e.0, e.1, e.2) < c);
            let end = order.partition_point(|e| (e.0, e.1, e.2) <= c);
            start..end
        };
        let tol2 = tolerance * tolerance;
        for i in 0..n {
            let p = positions[i].as_dvec3();
            let c = cell(&positions[i]);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        for e in &order[lookup((c.0 + dx, c.1 + dy, c.2 + dz))] {
                            let j = e.3 as usize;
                            if j < i && positions[j].as_dvec3().distance_squared(p) <= tol2 {
                                sets.union(i as u32, j as u32);
                            }
                        }
                    }
                }
            }
        }
    }
    (0..n as u32).map(|i| sets.find(i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        ];
        (p, vec![[0, 1, 2], [0, 2, 3]])
    }

    #[test]
    fn screening_accepts_exactly_what_new_accepts() {
        let (p, _) = quad();
        let n = p.len();
        let specials = [
            0.0,
            -0.0,
            1.0,
            f32::MIN_POSITIVE / 2.0,
            f32::MAX,
            f32::MIN,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        for c in 0..3 {
            for &x in &specials {
                let mut q = p.clone();
                q[1][c] = x;
                let accepted = Mesh::accepts_positions(&q);
                assert_eq!(accepted, q.iter().all(|&v| Mesh::accepts_position(v)));
                assert_eq!(accepted, Mesh::new(q.clone(), vec![[0, 1, 2]]).is_ok(), "{c} {x}");
                assert_eq!(
                    Mesh::from_screened_parts(q.clone(), vec![[0, 1, 2]], accepted),
                    Mesh::new(q, vec![[0, 1, 2]])
                );
            }
        }
        let idx = [0, 1, 3, 4, 5, u32::MAX];
        for &a in &idx {
            for &b in &idx {
                for &c in &idx {
                    let t = vec![[0, 1, 2], [a, b, c]];
                    let accepted = Mesh::accepts_triangles(&t, n);
                    assert_eq!(accepted, t.iter().all(|t| Mesh::accepts_triangles(&[*t], n)));
                    let wide = t.iter().all(|t| Mesh::accepts_wide_triangle(t.map(u64::from), n));
                    assert_eq!(accepted, wide, "{a} {b} {c}");
                    assert_eq!(accepted, Mesh::new(p.clone(), t.clone()).is_ok(), "{a} {b} {c}");
                    assert_eq!(
                        Mesh::from_screened_parts(p.clone(), t.clone(), accepted),
                        Mesh::new(p.clone(), t)
                    );
                }
            }
        }
        assert!(matches!(Mesh::from_screened_parts(p, vec![], true), Err(Error::EmptyMesh { .. })));
        assert!(matches!(
            Mesh::from_screened_parts(vec![], vec![[0, 1, 2]], true),
            Err(Error::EmptyMesh { .. })
        ));
    }

    #[test]
    fn validation_names_the_element() {
        let (p, _) = quad();
        assert_eq!(
            Mesh::new(p.clone(), vec![[0, 1, 7]]),
            Err(Error::IndexOutOfRange { triangle: 0, corner: 2, index: 7, vertex_count: 4 })
        );
        assert_eq!(
            Mesh::new(p.clone(), vec![[0, 1, 2], [3, 1, 3]]),
            Err(Error::RepeatedIndex { triangle: 1, index: 3 })
        );
        let mut bad = p.clone();
        bad[2].y = f32::NAN;
        let e = Mesh::new(bad, vec![[0, 1, 2]]).unwrap_err();
        assert_eq!(e, Error::NonFinite { element: Element::Position, index: 2, component: 1 });
        assert_eq!(e.to_string(), "positions[2].y is not finite (NaN or Inf)");
        assert!(matches!(Mesh::new(p, vec![]), Err(Error::EmptyMesh { .. })));
        assert!(matches!(Mesh::new(vec![], vec![[0, 1, 2]]), Err(Error::EmptyMesh { .. })));
    }

    #[test]
    fn attributes_are_checked() {
        let (p, t) = quad();
        let m = Mesh::new(p, t).unwrap();
        assert!(matches!(m.clone().with_uvs(vec![Vec2::ZERO; 3]), Err(Error::AttributeLength { .. })));
        let mut uv = vec![Vec2::ZERO; 4];
        uv[1].x = f32::INFINITY;
        assert_eq!(
            m.clone().with_uvs(uv),
            Err(Error::NonFinite { element: Element::Uv, index: 1, component: 0 })
        );
        assert!(m.with_normals(vec![Vec3::Z; 4]).unwrap().normals().is_some());
    }

    #[test]
    fn vertex_normals_are_area_weighted_units() {
        // A tent: two faces with different areas and tilts meet at the ridge vertices 0 and 1.
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(0.0, -2.0, 2.0),
        ];
        let m = Mesh::new(p, vec![[0, 1, 2], [1, 0, 3]]).unwrap();
        let n = m.vertex_normals();
        let expected = (m.triangle_cross(0) + m.triangle_cross(1)).normalize();
        assert!((n[0] - expected).length() < 1e-12);
        assert!((n[2] - DVec3::Z).length() < 1e-12);
        assert!((n[0].length() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn weld_merges_seams_and_drops_collapsed_triangles() {
        // Two triangles sharing an edge, stored split (as at a UV seam), plus a near-duplicate.
        let p = vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(1.0, 1.0, 1e-4),
        ];
        let m = Mesh::new(p, vec![[0, 1, 2], [3, 5, 4], [5, 6, 4]]).unwrap();
        let (w, r) = m.weld(0.0).unwrap();
        assert_eq!(w.vertex_count(), 5);
        assert_eq!(r.merged_vertices, 2);
        assert_eq!(w.triangles(), &[[0, 1, 2], [1, 3, 2], [3, 4, 2]]);
        // A tolerance far below the coordinates' precision welds exactly (no grid overflow).
        assert_eq!(m.weld(1e-30).unwrap().0.vertex_count(), 5);
        let (w, r) = m.weld(1e-3).unwrap();
        assert_eq!(w.vertex_count(), 4);
        assert_eq!(r.dropped_triangles, 1);
        assert_eq!(r.remap, vec![0, 1, 2, 1, 2, 3, 3]);
        assert!(m.weld(-1.0).is_err());
    }
}
