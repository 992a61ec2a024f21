//! Small numerical building blocks shared by the stages: union-find, the undirected edge key,
//! sparse symmetric systems solved by conjugate gradients, and similarity transforms with the
//! 4x4 symmetric eigen solver behind them. Nothing here knows about meshes or the paper.

pub mod similarity;
mod sparse;
mod union_find;

pub use similarity::Similarity;
pub(crate) use similarity::symmetric_eigen;
pub(crate) use sparse::{Csr, conjugate_gradients};
pub(crate) use union_find::UnionFind;

/// The undirected edge (a, b) as the pair (smaller, larger): one key for both directions.
#[inline]
pub(crate) fn edge_key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// The undirected edges of `triangles` (over vertices 0..vertex_count), each once as
/// [smaller, larger], sorted: what sorting and deduplicating every side gives, in linear time
/// (the sides are bucketed by their smaller vertex, and each bucket sorted).
pub(crate) fn unique_edges(triangles: &[[u32; 3]], vertex_count: usize) -> Vec<[u32; 2]> {
    let sides = |t: &[u32; 3]| [edge_key(t[0], t[1]), edge_key(t[1], t[2]), edge_key(t[2], t[0])];
    let mut start = vec![0usize; vertex_count + 1];
    for t in triangles {
        for (lo, _) in sides(t) {
            start[lo as usize + 1] += 1;
        }
    }
    for v in 0..vertex_count {
        start[v + 1] += start[v];
    }
    let mut his = vec![0u32; start[vertex_count]];
    let mut fill = start.clone();
    for t in triangles {
        for (lo, hi) in sides(t) {
            his[fill[lo as usize]] = hi;
            fill[lo as usize] += 1;
        }
    }
    drop(fill);
    let mut edges = Vec::with_capacity(his.len() / 2 + 1);
    for lo in 0..vertex_count {
        let bucket = &mut his[start[lo]..start[lo + 1]];
        bucket.sort_unstable();
        let mut last = None;
        for &hi in bucket.iter() {
            if last != Some(hi) {
                edges.push([lo as u32, hi]);
                last = Some(hi);
            }
        }
    }
    edges
}

#[cfg(test)]
mod tests {
    #[test]
    fn unique_edges_are_the_sorted_deduplicated_sides() {
        let tris = [[0, 1, 2], [2, 1, 3], [3, 4, 2], [4, 0, 2], [1, 0, 4]];
        let mut expected: Vec<[u32; 2]> = tris
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        expected.sort_unstable();
        expected.dedup();
        assert_eq!(super::unique_edges(&tris, 6), expected);
    }
}
