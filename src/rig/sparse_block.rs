//! Sparse symmetric systems of 3 x 3 blocks, eliminated node by node in a fixed order: the pose
//! solve's normal equations (`rig::pose`) and its root-position system. A node is either pivoted
//! (a positive definite block, its Schur complement passed on to its later neighbours) or
//! substituted: a constrained variable x_i = x_a + D x_b expressed by two later nodes, which is
//! how a skeleton's joint positions follow their parents without the dense ancestor coupling a
//! basis of the constraints would bring. The pattern (with its fill) is found once; each
//! factorization costs the sum over nodes of their later neighbours squared, so a tree whose
//! vertices couple nearby bones costs time and memory linear in its joints.

use nalgebra::{Matrix3, Vector3};

/// What eliminating a node does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// A positive definite pivot.
    Pivot,
    /// x_i = x_a + D x_b, with a < b both later than i (D given at factorization).
    Substitute(usize, usize),
}

/// The elimination order's structure: each node's later neighbours after fill, in ascending order,
/// and the storage slots each elimination updates (found once, so a factorization does no search).
#[derive(Debug, Clone)]
pub struct BlockPattern {
    steps: Vec<Step>,
    /// Row i's later neighbours are `cols[ptr[i]..ptr[i + 1]]`.
    ptr: Vec<usize>,
    cols: Vec<u32>,
    /// Node i's updates are `updates[update_ptr[i]..update_ptr[i + 1]]`: a pivot's slot of every
    /// pair (p < q) of its later neighbours, row-major; a substitution's slots of (c, a) and
    /// (c, b) for each other later neighbour c (`TRANSPOSED` set where the block is stored as
    /// (a, c)), then the slot of (a, b).
    update_ptr: Vec<usize>,
    updates: Vec<u32>,
}

/// The flag of an update slot whose block is stored transposed.
const TRANSPOSED: u32 = 1 << 31;

impl BlockPattern {
    /// The pattern of `steps.len()` nodes eliminated in index order, coupled initially by `edges`
    /// (unordered pairs of distinct nodes; duplicates allowed).
    pub fn new(steps: Vec<Step>, edges: impl IntoIterator<Item = (usize, usize)>) -> Self {
        let n = steps.len();
        let mut upper: Vec<Vec<u32>> = vec![Vec::new(); n];
        let insert = |upper: &mut Vec<Vec<u32>>, a: usize, b: usize| {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            if lo != hi {
                let row = &mut upper[lo];
                if let Err(at) = row.binary_search(&(hi as u32)) {
                    row.insert(at, hi as u32);
                }
            }
        };
        for (a, b) in edges {
            insert(&mut upper, a, b);
        }
        for i in 0..n {
            let later = std::mem::take(&mut upper[i]);
            match steps[i] {
                Step::Pivot => {
                    for (p, &a) in later.iter().enumerate() {
                        for &b in &later[p + 1..] {
                            insert(&mut upper, a as usize, b as usize);
                        }
                    }
                }
                Step::Substitute(a, b) => {
                    assert!(i < a && a < b && b < n, "a substitution names two later nodes in order");
                    for &c in &later {
                        insert(&mut upper, c as usize, a);
                        insert(&mut upper, c as usize, b);
                    }
                    insert(&mut upper, a, b);
                }
            }
            upper[i] = later;
        }
        let mut ptr = Vec::with_capacity(n + 1);
        ptr.push(0);
        for row in &upper {
            ptr.push(ptr[ptr.len() - 1] + row.len());
        }
        assert!(ptr[n] < TRANSPOSED as usize, "fewer than 2^31 blocks");
        let mut pattern = BlockPattern { steps, ptr, cols: upper.concat(), update_ptr: vec![0], updates: Vec::new() };
        for i in 0..n {
            let later = pattern.later(i).to_vec();
            match pattern.steps[i] {
                Step::Pivot => {
                    for (p, &a) in later.iter().enumerate() {
                        for &b in &later[p + 1..] {
                            let slot = pattern.slot(a as usize, b as usize).expect("fill found above");
                            pattern.updates.push(slot as u32);
                        }
                    }
                }
                Step::Substitute(a, b) => {
                    for &c in later.iter().filter(|&&c| c as usize != a && c as usize != b) {
                        for t in [a, b] {
                            let c = c as usize;
                            let slot = if c < t { pattern.slot(c, t).expect("fill") as u32 } else { pattern.slot(t, c).expect("fill") as u32 | TRANSPOSED };
                            pattern.updates.push(slot);
                        }
                    }
                    pattern.updates.push(pattern.slot(a, b).expect("fill") as u32);
                }
            }
            pattern.update_ptr.push(pattern.updates.len());
        }
        pattern
    }

    pub fn node_count(&self) -> usize {
        self.steps.len()
    }

    /// Off-diagonal blocks stored after fill: what one factorization holds besides the diagonal.
    pub fn block_count(&self) -> usize {
        self.cols.len()
    }

    /// Block updates one factorization makes (pivots' pairs of later neighbours, substitutions'
    /// neighbours): its cost, in 3 x 3 products.
    pub fn update_count(&self) -> usize {
        self.updates.len() + self.block_count()
    }

    fn later(&self, i: usize) -> &[u32] {
        &self.cols[self.ptr[i]..self.ptr[i + 1]]
    }

    /// Storage slot of block (i, k), i < k, when the pattern has it.
    fn slot(&self, i: usize, k: usize) -> Option<usize> {
        self.later(i).binary_search(&(k as u32)).ok().map(|at| self.ptr[i] + at)
    }

    /// An all-zero system of this pattern.
    pub fn zeros(&self) -> BlockSystem {
        BlockSystem { diagonal: vec![Matrix3::zeros(); self.node_count()], blocks: vec![Matrix3::zeros(); self.block_count()] }
    }
}

/// The blocks of a symmetric system on a `BlockPattern`: K_ii, and K_ik for i < k (K_ki = K_ik^T).
#[derive(Debug, Clone)]
pub struct BlockSystem {
    pub diagonal: Vec<Matrix3<f64>>,
    blocks: Vec<Matrix3<f64>>,
}

impl BlockSystem {
    /// K_ik += m (so K_ki += m^T); on the diagonal (i == k) m must be symmetric. Panics when the
    /// pattern has no block (i, k): the caller's edges named every coupling it adds.
    pub fn add(&mut self, pattern: &BlockPattern, i: usize, k: usize, m: &Matrix3<f64>) {
        match i.cmp(&k) {
            std::cmp::Ordering::Equal => self.diagonal[i] += m,
            std::cmp::Ordering::Less => self.blocks[pattern.slot(i, k).expect("block in the pattern")] += m,
            std::cmp::Ordering::Greater => self.blocks[pattern.slot(k, i).expect("block in the pattern")] += m.transpose(),
        }
    }

    /// Factorizes in place; `substitutions[i]` is node i's D when it is substituted. None when a
    /// pivot is not positive definite.
    pub fn factorize(mut self, pattern: &BlockPattern, substitutions: &[Matrix3<f64>]) -> Option<BlockFactor> {
        let mut scratch: Vec<Matrix3<f64>> = Vec::new();
        for i in 0..pattern.node_count() {
            let later = pattern.later(i);
            let row = pattern.ptr[i]..pattern.ptr[i + 1];
            let mut updates = pattern.updates[pattern.update_ptr[i]..pattern.update_ptr[i + 1]].iter();
            match pattern.steps[i] {
                Step::Pivot => {
                    let p = self.diagonal[i];
                    let inverse = (0.5 * (p + p.transpose())).cholesky()?.inverse();
                    // X_a = P^-1 K_ia; the Schur complement K_ab -= K_ia^T X_b.
                    scratch.clear();
                    scratch.extend(self.blocks[row.clone()].iter().map(|k| inverse * k));
                    for (p, &a) in later.iter().enumerate() {
                        let k_a = self.blocks[row.start + p].transpose();
                        self.diagonal[a as usize] -= k_a * scratch[p];
                        for x in &scratch[p + 1..] {
                            let slot = *updates.next().expect("an update per pair") as usize;
                            self.blocks[slot] -= k_a * x;
                        }
                    }
                    self.blocks[row].copy_from_slice(&scratch);
                    self.diagonal[i] = inverse;
                }
                Step::Substitute(a, b) => {
                    // x_i = x_a + D x_b in x^T K x (derivation in the module's tests).
                    let d = substitutions[i];
                    let k_ii = self.diagonal[i];
                    let mut k_ia = Matrix3::zeros();
                    let mut k_ib = Matrix3::zeros();
                    let add = |blocks: &mut [Matrix3<f64>], slot: u32, m: Matrix3<f64>| {
                        if slot & TRANSPOSED != 0 {
                            blocks[(slot & !TRANSPOSED) as usize] += m.transpose();
                        } else {
                            blocks[slot as usize] += m;
                        }
                    };
                    for (p, &c) in later.iter().enumerate() {
                        let k_ic = self.blocks[row.start + p];
                        match c as usize {
                            c if c == a => k_ia = k_ic,
                            c if c == b => k_ib = k_ic,
                            _ => {
                                let k_ci = k_ic.transpose();
                                add(&mut self.blocks, *updates.next().expect("(c, a)"), k_ci);
                                add(&mut self.blocks, *updates.next().expect("(c, b)"), k_ci * d);
                            }
                        }
                    }
                    let k_ai = k_ia.transpose();
                    let k_bi = k_ib.transpose();
                    self.diagonal[a] += k_ii + k_ai + k_ia;
                    add(&mut self.blocks, *updates.next().expect("(a, b)"), k_ai * d + k_ib + k_ii * d);
                    let bb = d.transpose() * k_ii * d + k_bi * d + d.transpose() * k_ib;
                    self.diagonal[b] += 0.5 * (bb + bb.transpose());
                    self.diagonal[i] = d;
                }
            }
        }
        Some(BlockFactor { diagonal: self.diagonal, blocks: self.blocks })
    }
}

/// A factorized `BlockSystem` (of the pattern it was factorized on): pivots' inverses and
/// P^-1 K_ia, substitutions' D.
#[derive(Debug, Clone)]
pub struct BlockFactor {
    diagonal: Vec<Matrix3<f64>>,
    blocks: Vec<Matrix3<f64>>,
}

impl BlockFactor {
    /// Solves K x = b in place (`b` one 3-vector per node).
    pub fn solve(&self, pattern: &BlockPattern, b: &mut [Vector3<f64>]) {
        let n = pattern.node_count();
        for i in 0..n {
            let bi = b[i];
            match pattern.steps[i] {
                Step::Pivot => {
                    for (p, &a) in pattern.later(i).iter().enumerate() {
                        b[a as usize] -= self.blocks[pattern.ptr[i] + p].transpose() * bi;
                    }
                }
                Step::Substitute(a, c) => {
                    b[a] += bi;
                    b[c] += self.diagonal[i].transpose() * bi;
                }
            }
        }
        for i in (0..n).rev() {
            b[i] = match pattern.steps[i] {
                Step::Pivot => {
                    let mut x = self.diagonal[i] * b[i];
                    for (p, &a) in pattern.later(i).iter().enumerate() {
                        x -= self.blocks[pattern.ptr[i] + p] * b[a as usize];
                    }
                    x
                }
                Step::Substitute(a, c) => b[a] + self.diagonal[i] * b[c],
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn matrix(seed: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| (((seed * 31 + r * 7 + c * 3) % 17) as f64 - 8.0) * 0.1)
    }

    /// A positive definite system on `pattern` (`n` nodes, coupled along `edges`) and the same
    /// matrix dense: off-diagonal blocks matrix(first_edge_seed + e), diagonal ones `shift` I plus
    /// a Gram block from matrix(diagonal_seed + i).
    fn random_system(pattern: &BlockPattern, n: usize, edges: &[(usize, usize)], first_edge_seed: usize, shift: f64, diagonal_seed: usize) -> (BlockSystem, DMatrix<f64>) {
        let mut system = pattern.zeros();
        let mut dense = DMatrix::<f64>::zeros(3 * n, 3 * n);
        for (e, &(i, k)) in edges.iter().enumerate() {
            let m = matrix(first_edge_seed + e);
            system.add(pattern, i, k, &m);
            dense.view_mut((3 * i, 3 * k), (3, 3)).copy_from(&m);
            dense.view_mut((3 * k, 3 * i), (3, 3)).copy_from(&m.transpose());
        }
        for i in 0..n {
            let d = Matrix3::identity() * shift + matrix(diagonal_seed + i) * matrix(diagonal_seed + i).transpose();
            system.add(pattern, i, i, &d);
            dense.view_mut((3 * i, 3 * i), (3, 3)).copy_from(&d);
        }
        (system, dense)
    }

    /// A random-looking positive definite system over 7 nodes with every kind of coupling, solved
    /// by the block elimination and densely.
    #[test]
    fn pivots_alone_solve_like_a_dense_cholesky() {
        let n = 7;
        let edges = vec![(0, 3), (1, 3), (2, 6), (4, 5), (0, 6), (3, 5)];
        let pattern = BlockPattern::new(vec![Step::Pivot; n], edges.clone());
        let (system, dense) = random_system(&pattern, n, &edges, 0, 6.0, 40);
        let rhs: Vec<Vector3<f64>> = (0..n).map(|i| Vector3::new(i as f64, 1.0 - i as f64, 0.5)).collect();
        let want = dense.cholesky().expect("positive definite").solve(&DVector::from_iterator(3 * n, rhs.iter().flat_map(|v| v.iter().copied())));
        let factor = system.factorize(&pattern, &[]).expect("positive definite");
        let mut x = rhs.clone();
        factor.solve(&pattern, &mut x);
        for i in 0..n {
            assert!((x[i] - want.fixed_rows::<3>(3 * i)).norm() < 1e-10, "node {i}: {} against {}", x[i], want.fixed_rows::<3>(3 * i));
        }
    }

    /// Node 0 constrained to x_0 = x_1 + D x_2: the elimination minimises the quadratic over the
    /// constrained space, as a dense solve of T^T K T (T the substitution) does.
    #[test]
    fn a_substitution_is_the_constrained_minimum() {
        let n = 4;
        let edges = vec![(0, 1), (0, 3), (1, 2), (2, 3), (0, 2)];
        let steps = vec![Step::Substitute(1, 2), Step::Pivot, Step::Pivot, Step::Pivot];
        let pattern = BlockPattern::new(steps, edges.clone());
        let (system, dense) = random_system(&pattern, n, &edges, 3, 5.0, 20);
        let d = matrix(99);
        let mut t = DMatrix::<f64>::zeros(3 * n, 3 * (n - 1));
        t.view_mut((0, 0), (3, 3)).copy_from(&Matrix3::identity());
        t.view_mut((0, 3), (3, 3)).copy_from(&d);
        for i in 1..n {
            t.view_mut((3 * i, 3 * (i - 1)), (3, 3)).copy_from(&Matrix3::identity());
        }
        let rhs: Vec<Vector3<f64>> = (0..n).map(|i| Vector3::new(1.0, i as f64, -0.3 * i as f64)).collect();
        let b = DVector::from_iterator(3 * n, rhs.iter().flat_map(|v| v.iter().copied()));
        let reduced = t.transpose() * &dense * &t;
        let y = reduced.cholesky().expect("positive definite").solve(&(t.transpose() * b));
        let want = &t * y;
        let mut substitutions = vec![Matrix3::zeros(); n];
        substitutions[0] = d;
        let factor = system.factorize(&pattern, &substitutions).expect("positive definite");
        let mut x = rhs;
        factor.solve(&pattern, &mut x);
        for i in 0..n {
            assert!((x[i] - want.fixed_rows::<3>(3 * i)).norm() < 1e-10, "node {i}: {} against {}", x[i], want.fixed_rows::<3>(3 * i));
        }
    }
}
