//! Disjoint sets over 0..n with path halving. The smaller index always becomes the root, so a
//! set's representative is its lowest member whatever the order of the unions: the callers
//! (welding, components, the heat solve's graph) rely on that for deterministic output.

pub(crate) struct UnionFind(Vec<u32>);

impl UnionFind {
    /// `n` singletons (n must fit in u32, as vertex and triangle indices do).
    pub fn new(n: usize) -> Self {
        UnionFind((0..n as u32).collect())
    }

    /// The set's representative, its lowest member.
    pub fn find(&mut self, mut i: u32) -> u32 {
        while self.0[i as usize] != i {
            let p = self.0[i as usize];
            self.0[i as usize] = self.0[p as usize];
            i = p;
        }
        i
    }

    pub fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb) as usize] = ra.min(rb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::UnionFind;

    #[test]
    fn representatives_are_the_lowest_members_whatever_the_union_order() {
        // Against a brute-force labelling: sets {0,3,5,7}, {1,6}, {2}, {4,8,9}.
        let pairs = [(7, 5), (9, 8), (6, 1), (5, 3), (8, 4), (3, 0)];
        for reverse in [false, true] {
            let mut u = UnionFind::new(10);
            let order: Vec<_> = if reverse { pairs.iter().rev().collect() } else { pairs.iter().collect() };
            for &&(a, b) in &order {
                u.union(a, b);
            }
            let roots: Vec<u32> = (0..10).map(|i| u.find(i)).collect();
            assert_eq!(roots, [0, 1, 2, 0, 4, 0, 1, 0, 4, 4]);
        }
    }
}
