//! Skeleton-constrained motion per frame. Each bone j has a pivot c_j (its bind translation) and a
//! world rotation S_j; a root also has a free pivot position q_j, every other bone's pivot is carried
//! by its parent: q_j = q_p + S_p d_j (d_j its bone vector, usually c_j - c_p). Its skinning matrix
//! is A_j = [S_j | q_j - S_j c_j], so bone lengths hold in every frame. A skeleton whose bones are
//! all roots is the free-bone (Dem Bones style) model.
//!
//! For linear blend skinning the vertex error of a frame is a quadratic in the skinning matrices:
//! E = sum_jk tr(A_j G_jk A_k^T) - 2 sum_j tr(A_j H_j^T) + sum |y|^2, with G_jk = sum_v w_vj w_vk
//! x_v x_v^T (x_v = [rest; 1]) the same for every frame and non-zero only for bones that share a
//! vertex, and H_j = sum_v w_vj y_v x_v^T. So a frame's Levenberg-Marquardt step touches the bone
//! pairs that share vertices, not the vertices.
//!
//! E is quadratic in the root positions for given rotations, so they are solved for exactly at
//! every rotation tried (variable projection; their system, summed over each root's bones, is
//! factorized once per rig). The step's unknowns are each bone's rotation increment theta_j and
//! pivot increment u_j, a non-root's pivot constrained to its parent's: u_j = u_p - [S_p d_j]x
//! theta_p. Expressed in the rotations alone that constraint couples every bone with all of its
//! ancestors (a dense matrix of 3B x 3B for a chain), so instead the normal equations keep the
//! pivots and eliminate them child before parent (`rig::sparse_block`): each joint costs its few
//! neighbours, a tree of B joints O(B) time and memory per step, and a joint without vertices
//! next to nothing.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Matrix4, Rotation3, Vector3, Vector4};
use rayon::prelude::*;

use crate::math::skinning::JointSkinning;
use crate::model::{SkinWeights, SkinningMethod, Transform};
use crate::rig::point;
use crate::rig::rigid::nearest_rotation;
use crate::rig::sparse_block::{BlockFactor, BlockPattern, BlockSystem, Step};

/// Joint structure the motion is constrained to: parents (before children), rest pivots, and the
/// bone vector of each child in its parent's rest frame (usually c_j - c_p; a given skeleton whose
/// animation holds its joints at other constant offsets than its bind pose carries those).
#[derive(Debug, Clone)]
pub struct PivotSkeleton {
    pub parents: Vec<Option<usize>>,
    pub pivots: Vec<Vector3<f64>>,
    pub offsets: Vec<Vector3<f64>>,
}

impl PivotSkeleton {
    /// A skeleton whose bone vectors are the differences of the rest pivots.
    pub fn new(parents: Vec<Option<usize>>, pivots: Vec<Vector3<f64>>) -> Self {
        let offsets = (0..parents.len()).map(|j| parents[j].map_or(Vector3::zeros(), |p| pivots[j] - pivots[p])).collect();
        PivotSkeleton { parents, pivots, offsets }
    }

    /// Free bones: every bone a root, so each has its own rotation and translation.
    pub fn free(bone_count: usize) -> Self {
        Self::new(vec![None; bone_count], vec![Vector3::zeros(); bone_count])
    }
}

/// A frame's data for the solve: H_j of every bone and sum_v |y_v|^2.
struct FrameTerms {
    h: Vec<Matrix3x4<f64>>,
    yy: f64,
}

/// Solves per-frame bone motion for fixed weights and rest positions.
pub struct PoseSolver {
    bones: usize,
    skeleton: PivotSkeleton,
    /// Index of each root's q in the dual-quaternion solve's parameters r (roots only): 9B
    /// rotation entries, then 3 per root.
    root_slot: Vec<Option<usize>>,
    params: usize,
    /// The roots (bones without a parent in the solve), ascending, and each bone's root as an
    /// index into them.
    roots: Vec<usize>,
    root_of: Vec<usize>,
    /// Bone pairs j <= k that share a vertex, and their G_jk.
    pairs: Vec<(usize, usize)>,
    moments: Vec<Matrix4<f64>>,
    /// The step's normal equations: bone j's pivot increment is node `pivot_node[j]`, its
    /// rotation increment the next node, in `elimination_order`.
    normal: BlockPattern,
    pivot_node: Vec<usize>,
    /// The root positions' system M = sum of the translation parts of G over each pair of roots'
    /// bones, plus the pull (root i's node `root_node[i]`), factorized once.
    root_pattern: BlockPattern,
    root_node: Vec<usize>,
    root_factor: BlockFactor,
    /// A proximal weight pulling the root positions to their starting values: 1e-10 of the
    /// translation moments' mean diagonal, so it only decides a root that no vertex is weighted
    /// to (which would otherwise jump to the origin).
    root_pull: f64,
    rest: Vec<Vector4<f64>>,
    weights: SkinWeights,
    pub max_iterations: usize,
    /// The dense Q~ of the rotation entries (9B square, root positions eliminated) the solve
    /// once factorized: the tests check the Gauss-Newton blocks against it. Only for their small
    /// rigs (at most `DENSE_REFERENCE_BONES` bones; empty beyond).
    #[cfg(test)]
    rotation_q: DMatrix<f64>,
}

#[cfg(test)]
const DENSE_REFERENCE_BONES: usize = 64;

/// The order to eliminate `parents.len()` nodes coupled by `edges` in (each node's position in
/// it): the node with the fewest neighbours left first (minimum degree, ties to the later node),
/// a node only after all its children, since a child's pivot is substituted into its parent's.
/// Eliminating a node joins its neighbours (and its parent) pairwise, as the factorization's fill
/// does. In index order a body's bones, coupled through distant weights, filled 4 times more.
fn elimination_order(parents: &[Option<usize>], edges: &[(usize, usize)]) -> Vec<usize> {
    use std::cmp::Reverse;
    use std::collections::{BTreeSet, BinaryHeap};
    let n = parents.len();
    let mut adjacent: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    let mut children = vec![0usize; n];
    let links = edges.iter().copied().chain((0..n).filter_map(|j| parents[j].map(|p| (j, p))));
    for (a, b) in links.filter(|(a, b)| a != b) {
        adjacent[a].insert(b);
        adjacent[b].insert(a);
    }
    for p in parents.iter().flatten() {
        children[*p] += 1;
    }
    let mut heap: BinaryHeap<Reverse<(usize, Reverse<usize>)>> = (0..n).filter(|&j| children[j] == 0).map(|j| Reverse((adjacent[j].len(), Reverse(j)))).collect();
    let mut done = vec![false; n];
    let mut position = vec![0usize; n];
    let mut next = 0;
    while let Some(Reverse((degree, Reverse(j)))) = heap.pop() {
        if done[j] || degree != adjacent[j].len() {
            continue;
        }
        done[j] = true;
        position[j] = next;
        next += 1;
        let neighbours: Vec<usize> = std::mem::take(&mut adjacent[j]).into_iter().collect();
        for &a in &neighbours {
            adjacent[a].remove(&j);
            for &b in &neighbours {
                if a != b {
                    adjacent[a].insert(b);
                }
            }
        }
        if let Some(p) = parents[j] {
            children[p] -= 1;
        }
        for &a in &neighbours {
            if children[a] == 0 {
                heap.push(Reverse((adjacent[a].len(), Reverse(a))));
            }
        }
        if let Some(p) = parents[j].filter(|&p| children[p] == 0 && !neighbours.contains(&p)) {
            heap.push(Reverse((adjacent[p].len(), Reverse(p))));
        }
    }
    debug_assert_eq!(next, n, "every node ordered");
    position
}

/// [v]x: the cross product with v as a matrix.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// J_j^T Q_jk J_k of two bones' rotation increments (left-multiplied, E_c = skew(e_c)) for the
/// 3 x 3 coupling X of their rotation entries (tr(S_j dS X dS_k^T) form): with M = S_j X S_k^T
/// it is tr(M) I - M^T (from E_d^T E_c = delta_cd I - e_c e_d^T), two 3 x 3 products.
fn rotation_pair_block(s_j: &Matrix3<f64>, x: &Matrix3<f64>, s_k: &Matrix3<f64>) -> Matrix3<f64> {
    let m = s_j * x * s_k.transpose();
    Matrix3::from_diagonal_element(m.trace()) - m.transpose()
}

/// g_c = <E_c S, R> for a bone's rotation S and the 3 x 3 rotation part R of its residual: with
/// N = R S^T that is the axial vector of N^T - N.
fn rotation_gradient(r: &Matrix3<f64>, s: &Matrix3<f64>) -> Vector3<f64> {
    let n = r * s.transpose();
    Vector3::new(n[(2, 1)] - n[(1, 2)], n[(0, 2)] - n[(2, 0)], n[(1, 0)] - n[(0, 1)])
}

impl PoseSolver {
    pub fn new(rest: &[Vector3<f64>], weights: &SkinWeights, skeleton: &PivotSkeleton) -> Self {
        let b = skeleton.parents.len();
        let mut root_slot = vec![None; b];
        let mut params = 9 * b;
        let mut roots = Vec::new();
        let mut root_of = vec![0usize; b];
        for j in 0..b {
            match skeleton.parents[j] {
                None => {
                    root_slot[j] = Some(params);
                    params += 3;
                    root_of[j] = roots.len();
                    roots.push(j);
                }
                Some(p) => root_of[j] = root_of[p],
            }
        }
        let rest4: Vec<Vector4<f64>> = rest.iter().map(|x| Vector4::new(x.x, x.y, x.z, 1.0)).collect();
        let influences = |v: usize| weights.of_vertex(v).filter(move |p| p.1 != 0.0 && p.0 < b);
        // The pairs of bones that share a vertex, then their G, vertex by vertex in order (the
        // sums do not depend on threads).
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        for v in 0..rest.len() {
            for (i, _) in influences(v) {
                for (k, _) in influences(v) {
                    if i <= k {
                        pairs.push((i, k));
                    }
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut moments = vec![Matrix4::<f64>::zeros(); pairs.len()];
        for (v, xh) in rest4.iter().enumerate() {
            let outer = xh * xh.transpose();
            for (i, wi) in influences(v) {
                for (k, wk) in influences(v) {
                    if i <= k {
                        let at = pairs.binary_search(&(i, k)).expect("pair listed");
                        moments[at] += outer * (wi as f64 * wk as f64);
                    }
                }
            }
        }
        // The normal equations' pattern: every pair's rotation and pivot nodes, each bone's own
        // two, and each non-root's pivot substituted by its parent's pivot and rotation.
        let shared: Vec<(usize, usize)> = pairs.iter().copied().filter(|(j, k)| j != k).collect();
        let pivot_node: Vec<usize> = elimination_order(&skeleton.parents, &shared).into_iter().map(|position| 2 * position).collect();
        let mut steps = vec![Step::Pivot; 2 * b];
        for j in 0..b {
            if let Some(p) = skeleton.parents[j] {
                steps[pivot_node[j]] = Step::Substitute(pivot_node[p], pivot_node[p] + 1);
            }
        }
        let edges = pairs.iter().flat_map(|&(j, k)| {
            let (uj, uk) = (pivot_node[j], pivot_node[k]);
            [(uj, uk), (uj, uk + 1), (uj + 1, uk), (uj + 1, uk + 1)]
        });
        let normal = BlockPattern::new(steps, edges);
        // M: sum over the pairs of gamma_jk = G_jk[3][3] between their roots, plus the pull.
        let r = roots.len();
        let root_edges: Vec<(usize, usize)> = shared.iter().map(|&(j, k)| (root_of[j], root_of[k])).filter(|(a, c)| a != c).collect();
        let root_node = elimination_order(&vec![None; r], &root_edges);
        let node = |j: usize| root_node[root_of[j]];
        let root_pattern = BlockPattern::new(vec![Step::Pivot; r], root_edges.iter().map(|&(a, c)| (root_node[a], root_node[c])));
        let mut root_system = root_pattern.zeros();
        for (&(j, k), g) in pairs.iter().zip(&moments) {
            let gamma = Matrix3::from_diagonal_element(g[(3, 3)]);
            root_system.add(&root_pattern, node(j), node(k), &gamma);
            if j != k && node(j) == node(k) {
                // A pair within one root's tree counts in both orders.
                root_system.add(&root_pattern, node(j), node(k), &gamma);
            }
        }
        let mean_diagonal = root_system.diagonal.iter().map(|d| d[(0, 0)]).sum::<f64>() / r.max(1) as f64;
        let root_pull = if mean_diagonal > 0.0 { 1e-10 * mean_diagonal } else { 1.0 };
        for i in 0..r {
            root_system.add(&root_pattern, i, i, &Matrix3::from_diagonal_element(root_pull));
        }
        let root_factor = root_system.factorize(&root_pattern, &[]).expect("the root system is positive definite with its pull");
        #[allow(unused_mut)]
        let mut solver = PoseSolver {
            bones: b,
            skeleton: skeleton.clone(),
            root_slot,
            params,
            roots,
            root_of,
            pairs,
            moments,
            normal,
            pivot_node,
            root_pattern,
            root_node,
            root_factor,
            root_pull,
            rest: rest4,
            weights: weights.clone(),
            max_iterations: 20,
            #[cfg(test)]
            rotation_q: DMatrix::zeros(0, 0),
        };
        #[cfg(test)]
        if b <= DENSE_REFERENCE_BONES {
            solver.rotation_q = dense_reference::DenseReference::new(&solver).rotation_q;
        }
        solver
    }

    pub fn bone_count(&self) -> usize {
        self.bones
    }

    /// Off-diagonal 3 x 3 blocks a step's factorization holds, and the block updates it makes:
    /// what a step costs in memory and time.
    pub fn step_size(&self) -> (usize, usize) {
        (self.normal.block_count(), self.normal.update_count())
    }

    /// Each bone's rotation (projected onto SO(3)) and each root's pivot position, from per-bone
    /// skinning matrices.
    fn start(&self, init: &[Matrix3x4<f64>]) -> (Vec<Matrix3<f64>>, Vec<Vector3<f64>>) {
        let rotations = (0..self.bones).map(|j| nearest_rotation(&init[j].fixed_view::<3, 3>(0, 0).into_owned())).collect();
        let positions = self.roots.iter().map(|&j| init[j] * self.skeleton.pivots[j].push(1.0)).collect();
        (rotations, positions)
    }

    /// Every bone's pivot position and skinning matrix for `rotations` and the roots' positions.
    fn affines(&self, rotations: &[Matrix3<f64>], root_positions: &[Vector3<f64>]) -> (Vec<Vector3<f64>>, Vec<Matrix3x4<f64>>) {
        let mut positions: Vec<Vector3<f64>> = Vec::with_capacity(self.bones);
        for j in 0..self.bones {
            let q = match self.skeleton.parents[j] {
                None => root_positions[self.root_of[j]],
                Some(p) => positions[p] + rotations[p] * self.skeleton.offsets[j],
            };
            positions.push(q);
        }
        let affine = (0..self.bones)
            .map(|j| {
                let s = rotations[j];
                let mut a = Matrix3x4::zeros();
                a.fixed_view_mut::<3, 3>(0, 0).copy_from(&s);
                a.set_column(3, &(positions[j] - s * self.skeleton.pivots[j]));
                a
            })
            .collect();
        (positions, affine)
    }

    /// R_j = sum_k A_k G_kj - H_j: half the energy's gradient by A_j.
    fn residuals(&self, affine: &[Matrix3x4<f64>], h: &[Matrix3x4<f64>]) -> Vec<Matrix3x4<f64>> {
        let mut r: Vec<Matrix3x4<f64>> = h.iter().map(|h| -h).collect();
        for (&(j, k), g) in self.pairs.iter().zip(&self.moments) {
            r[j] += affine[k] * g.transpose();
            if j != k {
                r[k] += affine[j] * g;
            }
        }
        r
    }

    /// H_j of every bone and sum |y|^2 of a frame.
    fn frame_terms(&self, frame: &[[f32; 3]]) -> FrameTerms {
        let mut h = vec![Matrix3x4::<f64>::zeros(); self.bones];
        let mut yy = 0.0;
        for (v, xh) in self.rest.iter().enumerate() {
            let y = point(&frame[v]);
            yy += y.norm_squared();
            let outer = y * xh.transpose();
            for (j, w) in self.weights.of_vertex(v) {
                if w != 0.0 && j < self.bones {
                    h[j] += outer * w as f64;
                }
            }
        }
        FrameTerms { h, yy }
    }

    /// The root positions that minimise the frame's energy (with the pull to `start`) for
    /// `rotations`, found from `current` by one exact Newton step, and that minimum.
    fn project(&self, rotations: &[Matrix3<f64>], current: &[Vector3<f64>], start: &[Vector3<f64>], terms: &FrameTerms) -> (Vec<Vector3<f64>>, f64) {
        let (_, affine) = self.affines(rotations, current);
        let residual = self.residuals(&affine, &terms.h);
        let mut energy = terms.yy;
        for j in 0..self.bones {
            energy += (affine[j].component_mul(&(residual[j] - terms.h[j]))).sum();
        }
        // Half the gradient by each root position, then the step -M^-1 g in root-node order.
        let r = self.roots.len();
        let mut g = vec![Vector3::zeros(); r];
        for (i, (q, q0)) in current.iter().zip(start).enumerate() {
            let pull = q - q0;
            energy += self.root_pull * pull.norm_squared();
            g[self.root_node[i]] = pull * self.root_pull;
        }
        for j in 0..self.bones {
            g[self.root_node[self.root_of[j]]] += residual[j].column(3);
        }
        let mut step = g.clone();
        self.root_factor.solve(&self.root_pattern, &mut step);
        let positions = (0..r).map(|i| current[i] - step[self.root_node[i]]).collect();
        let drop: f64 = g.iter().zip(&step).map(|(a, b)| a.dot(b)).sum();
        (positions, (energy - drop).max(0.0))
    }

    /// The Levenberg-Marquardt step's normal equations at `rotations` and root positions: the
    /// system K and right-hand side -g of the rotation and pivot increments, each bone's damping
    /// scale (the diagonal of its rotations' curvature about its best pivot, its vertices alone),
    /// and each substituted pivot's D (u_j = u_p + D theta_p).
    fn normal_equations(&self, rotations: &[Matrix3<f64>], positions: &[Vector3<f64>], start: &[Vector3<f64>], terms: &FrameTerms) -> (BlockSystem, Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<Matrix3<f64>>) {
        let b = self.bones;
        let (pivots, affine) = self.affines(rotations, positions);
        let residual = self.residuals(&affine, &terms.h);
        let pattern = &self.normal;
        let mut system = pattern.zeros();
        // The translation of A_j moves by u_j + W_j theta_j, W_j = [S_j c_j]x.
        let w: Vec<Matrix3<f64>> = (0..b).map(|j| skew(&(rotations[j] * self.skeleton.pivots[j]))).collect();
        let mut scale = vec![Vector3::zeros(); b];
        for (&(j, k), g) in self.pairs.iter().zip(&self.moments) {
            let (s_j, s_k) = (&rotations[j], &rotations[k]);
            let gamma = g[(3, 3)];
            let rr = rotation_pair_block(s_j, &g.fixed_view::<3, 3>(0, 0).into_owned(), s_k);
            let rt = skew(&(s_j * g.fixed_view::<3, 1>(0, 3)));
            let tr = -skew(&(s_k * g.fixed_view::<1, 3>(3, 0).transpose()));
            let k_rr = rr + rt * w[k] + w[j].transpose() * tr + w[j].transpose() * w[k] * gamma;
            let k_ru = rt + w[j].transpose() * gamma;
            let k_ur = tr + w[k] * gamma;
            let k_uu = Matrix3::from_diagonal_element(gamma);
            let (uj, uk) = (self.pivot_node[j], self.pivot_node[k]);
            if j == k {
                system.add(pattern, uj + 1, uj + 1, &(0.5 * (k_rr + k_rr.transpose())));
                system.add(pattern, uj + 1, uj, &k_ru);
                system.add(pattern, uj, uj, &k_uu);
                let about_pivot = if gamma > 0.0 { k_rr - k_ru * k_ur / gamma } else { k_rr };
                scale[j] = about_pivot.diagonal().map(|x| x.max(0.0));
            } else {
                system.add(pattern, uj + 1, uk + 1, &k_rr);
                system.add(pattern, uj + 1, uk, &k_ru);
                system.add(pattern, uj, uk + 1, &k_ur);
                system.add(pattern, uj, uk, &k_uu);
            }
        }
        let mut rhs = vec![Vector3::zeros(); 2 * b];
        let mut substitutions = vec![Matrix3::zeros(); 2 * b];
        for j in 0..b {
            let u = self.pivot_node[j];
            let r_t = residual[j].column(3).into_owned();
            rhs[u + 1] = -(rotation_gradient(&residual[j].fixed_view::<3, 3>(0, 0).into_owned(), &rotations[j]) + w[j].transpose() * r_t);
            rhs[u] = -r_t;
            match self.skeleton.parents[j] {
                Some(p) => substitutions[u] = -skew(&(rotations[p] * self.skeleton.offsets[j])),
                None => {
                    let i = self.root_of[j];
                    system.add(pattern, u, u, &Matrix3::from_diagonal_element(self.root_pull));
                    rhs[u] -= (pivots[j] - start[i]) * self.root_pull;
                }
            }
        }
        (system, rhs, scale, substitutions)
    }

    /// Skinning matrices (world * bind^-1) of `frame`, starting from `init`, by Levenberg-Marquardt
    /// on the rotations (left-multiplied increments), the root positions solved for exactly at
    /// every rotation tried. Returns them and the frame's sum of squared vertex errors.
    fn solve_frame(&self, frame: &[[f32; 3]], init: &[Matrix3x4<f64>]) -> (Vec<Matrix3x4<f64>>, f64) {
        let b = self.bones;
        let terms = self.frame_terms(frame);
        let (mut rotations, start) = self.start(init);
        let (mut positions, mut energy) = self.project(&rotations, &start, &start, &terms);
        let mut lambda = 1e-4;
        for _ in 0..self.max_iterations {
            let (system, rhs, scale, substitutions) = self.normal_equations(&rotations, &positions, &start, &terms);
            let mean_scale = (scale.iter().map(|s| s.sum()).sum::<f64>() / (3 * b).max(1) as f64).max(f64::MIN_POSITIVE);
            let solve = |lambda: f64| {
                let mut damped = system.clone();
                for j in 0..b {
                    let d = (scale[j] + Vector3::repeat(1e-6 * mean_scale)) * lambda;
                    damped.add(&self.normal, self.pivot_node[j] + 1, self.pivot_node[j] + 1, &Matrix3::from_diagonal(&d));
                }
                let factor = damped.factorize(&self.normal, &substitutions)?;
                let mut x = rhs.clone();
                factor.solve(&self.normal, &mut x);
                Some((0..b).map(|j| x[self.pivot_node[j] + 1]).collect::<Vec<Vector3<f64>>>())
            };
            let accepted = levenberg_marquardt(&mut lambda, energy, solve, |step: &Vec<Vector3<f64>>| {
                let trial: Vec<Matrix3<f64>> = rotations.iter().zip(step).map(|(s, w)| Rotation3::new(*w).into_inner() * s).collect();
                let (trial_positions, e) = self.project(&trial, &positions, &start, &terms);
                (e, (trial, trial_positions))
            });
            let Some((e, (trial, trial_positions))) = accepted else { break };
            let gain = energy - e;
            (rotations, positions, energy) = (trial, trial_positions, e);
            if gain <= 1e-12 * (terms.yy + 1.0) {
                break;
            }
        }
        (self.affines(&rotations, &positions).1, energy)
    }

    /// `solve_frame` on every frame in parallel; `init` holds `bone_count` matrices per frame.
    pub fn solve_frames(&self, frames: &[&[[f32; 3]]], init: &[Matrix3x4<f64>]) -> (Vec<Matrix3x4<f64>>, f64) {
        let b = self.bones;
        let solved: Vec<(Vec<Matrix3x4<f64>>, f64)> =
            frames.par_iter().enumerate().map(|(f, frame)| self.solve_frame(frame, &init[f * b..(f + 1) * b])).collect();
        let energy = solved.iter().map(|s| s.1).sum();
        (solved.into_iter().flat_map(|s| s.0).collect(), energy)
    }
}

/// Dual-quaternion skinning is not linear in the bone matrices, so its pose solve works on the
/// vertices directly: Gauss-Newton / LM with a forward-difference Jacobian over the same joint
/// parameters, on a strided sample of the vertices, started from the linear-blend solution.
impl PoseSolver {
    /// r from per-bone skinning matrices: rotations projected onto SO(3), root pivots carried.
    fn params_from(&self, init: &[Matrix3x4<f64>]) -> DVector<f64> {
        let mut r = DVector::zeros(self.params);
        let (rotations, positions) = self.start(init);
        for (j, s) in rotations.iter().enumerate() {
            for a in 0..3 {
                for bb in 0..3 {
                    r[9 * j + 3 * a + bb] = s[(a, bb)];
                }
            }
        }
        for (&j, q) in self.roots.iter().zip(&positions) {
            let slot = self.root_slot[j].expect("a root has a slot");
            r.fixed_rows_mut::<3>(slot).copy_from(q);
        }
        r
    }

    fn affine_from(&self, r: &DVector<f64>) -> Vec<Matrix3x4<f64>> {
        let rotations: Vec<Matrix3<f64>> = (0..self.bones).map(|j| Self::rotation(r, j)).collect();
        let positions: Vec<Vector3<f64>> = self.roots.iter().map(|&j| r.fixed_rows::<3>(self.root_slot[j].expect("a root has a slot")).into_owned()).collect();
        self.affines(&rotations, &positions).1
    }

    fn rotation(r: &DVector<f64>, j: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|a, bb| r[9 * j + 3 * a + bb])
    }

    /// `r` moved by a Gauss-Newton step of the rotations: each bone's rotation left-multiplied by
    /// the exponential of its three step values (the step's first 3B entries).
    fn rotation_step(&self, r: &DVector<f64>, step: &DVector<f64>) -> DVector<f64> {
        let mut trial = r.clone();
        for j in 0..self.bones {
            let w = Vector3::new(step[3 * j], step[3 * j + 1], step[3 * j + 2]);
            let s = Rotation3::new(w).into_inner() * Self::rotation(r, j);
            for a in 0..3 {
                for bb in 0..3 {
                    trial[9 * j + 3 * a + bb] = s[(a, bb)];
                }
            }
        }
        trial
    }

    /// `rotation_step`, and each of the `roots` (bone, slot of its position in r) moved by its
    /// three step values after the rotations': the dual-quaternion solve keeps the root positions
    /// among its unknowns, where the linear one eliminates them.
    fn rotation_and_root_step(&self, r: &DVector<f64>, step: &DVector<f64>, roots: &[(usize, usize)]) -> DVector<f64> {
        let mut trial = self.rotation_step(r, step);
        for (i, &(_, slot)) in roots.iter().enumerate() {
            for a in 0..3 {
                trial[slot + a] += step[3 * self.bones + 3 * i + a];
            }
        }
        trial
    }

    /// Residuals (skinned - target) of the sample vertices under dual-quaternion skinning
    /// (`math::skinning`'s, on the bones of this solve).
    fn dq_residuals(&self, r: &DVector<f64>, frame: &[[f32; 3]], sample: &[usize]) -> DVector<f64> {
        let matrices: Vec<Transform> = self
            .affine_from(r)
            .iter()
            .map(|a| {
                let mut m = Transform::identity();
                m.fixed_view_mut::<3, 4>(0, 0).copy_from(a);
                m
            })
            .collect();
        let joints = JointSkinning::new(&matrices, SkinningMethod::DualQuaternion);
        let mut out = DVector::zeros(3 * sample.len());
        for (i, &v) in sample.iter().enumerate() {
            let moved = joints.blend(self.weights.of_vertex(v).filter(|&(j, _)| j < self.bones)).apply(self.rest[v].xyz());
            let y = point(&frame[v]);
            for a in 0..3 {
                out[3 * i + a] = moved[a] - y[a];
            }
        }
        out
    }

    /// Skinning matrices of one frame for dual-quaternion skinning, refined from `init`.
    pub fn solve_frame_dual_quaternion(&self, frame: &[[f32; 3]], init: &[Matrix3x4<f64>], sample: &[usize], iterations: usize) -> Vec<Matrix3x4<f64>> {
        let mut r = self.params_from(init);
        let roots: Vec<(usize, usize)> = (0..self.bones).filter_map(|j| self.root_slot[j].map(|s| (j, s))).collect();
        let nt = 3 * self.bones + 3 * roots.len();
        let mut res = self.dq_residuals(&r, frame, sample);
        let mut energy = res.norm_squared();
        let mut lambda = 1e-3;
        let h = 1e-6;
        for _ in 0..iterations {
            let mut jac = DMatrix::<f64>::zeros(res.len(), nt);
            for k in 0..nt {
                let mut step = DVector::zeros(nt);
                step[k] = h;
                let moved = self.dq_residuals(&self.rotation_and_root_step(&r, &step, &roots), frame, sample);
                jac.set_column(k, &((moved - &res) / h));
            }
            let jtj = jac.tr_mul(&jac);
            let grad = jac.tr_mul(&res);
            let accepted = levenberg_marquardt_step(&jtj, &grad, &mut lambda, energy, |step| {
                let trial = self.rotation_and_root_step(&r, step, &roots);
                let trial_res = self.dq_residuals(&trial, frame, sample);
                (trial_res.norm_squared(), (trial, trial_res))
            });
            let Some((e, (trial, trial_res))) = accepted else { break };
            let gain = energy - e;
            (r, res, energy) = (trial, trial_res, e);
            if gain <= 1e-10 * energy {
                break;
            }
        }
        self.affine_from(&r)
    }

    /// `solve_frame_dual_quaternion` on every frame in parallel, on at most `max_sample` vertices.
    pub fn solve_frames_dual_quaternion(&self, frames: &[&[[f32; 3]]], init: &[Matrix3x4<f64>], max_sample: usize) -> Vec<Matrix3x4<f64>> {
        let n = self.rest.len();
        let stride = n.div_ceil(max_sample.max(1)).max(1);
        let sample: Vec<usize> = (0..n).step_by(stride).collect();
        let b = self.bones;
        frames
            .par_iter()
            .enumerate()
            .flat_map_iter(|(f, frame)| self.solve_frame_dual_quaternion(frame, &init[f * b..(f + 1) * b], &sample, 8))
            .collect()
    }
}


/// Damped steps a Levenberg-Marquardt iteration tries before it gives up.
const LM_TRIES: usize = 8;

/// One Levenberg-Marquardt iteration: damped steps (`solve` gives the step for a damping, None
/// when its system is not positive definite), tried until one does not raise `energy`
/// (`evaluate` gives a step's energy and whatever the caller keeps of it), the damping `lambda`
/// relaxed after a success and raised after a failure. None when no step of `LM_TRIES` was
/// accepted.
fn levenberg_marquardt<S, T>(lambda: &mut f64, energy: f64, mut solve: impl FnMut(f64) -> Option<S>, mut evaluate: impl FnMut(&S) -> (f64, T)) -> Option<(f64, T)> {
    for _ in 0..LM_TRIES {
        let Some(step) = solve(*lambda) else {
            *lambda *= 10.0;
            continue;
        };
        let (e, kept) = evaluate(&step);
        if e <= energy {
            *lambda = (*lambda / 3.0).max(1e-9);
            return Some((e, kept));
        }
        *lambda *= 4.0;
    }
    None
}

/// `levenberg_marquardt` on dense normal equations `normal * step = -grad`.
fn levenberg_marquardt_step<T>(normal: &DMatrix<f64>, grad: &DVector<f64>, lambda: &mut f64, energy: f64, evaluate: impl FnMut(&DVector<f64>) -> (f64, T)) -> Option<(f64, T)> {
    let mean_diag = (normal.trace() / normal.nrows().max(1) as f64).max(f64::MIN_POSITIVE);
    levenberg_marquardt(lambda, energy, |lambda| damped_step(normal, grad, lambda, mean_diag), evaluate)
}

/// The Levenberg-Marquardt step of normal equations `normal * step = -grad`, damped by `lambda`
/// times the diagonal (plus a sliver of its mean, so zero-curvature directions stay solvable);
/// None when the damped system is not positive definite.
fn damped_step(normal: &DMatrix<f64>, grad: &DVector<f64>, lambda: f64, mean_diag: f64) -> Option<DVector<f64>> {
    let mut damped = normal.clone();
    for i in 0..normal.nrows() {
        damped[(i, i)] += lambda * (normal[(i, i)] + 1e-6 * mean_diag);
    }
    damped.cholesky().map(|c| c.solve(&(-grad)))
}

/// The dense formulation the solve replaced, rebuilt from its sparse terms, as the tests' oracle:
/// vec(A) = L r (r: every bone's rotation entries, then each root's position), Q = L^T (I_3 (x)
/// G) L, and the root positions eliminated, Q~ = Q_ss - Q_sq M^-1 Q_qs. Cubic in the bones.
#[cfg(test)]
mod dense_reference {
    use super::*;

    pub struct DenseReference {
        pub l: DMatrix<f64>,
        pub rotation_q: DMatrix<f64>,
        pub root_inverse: DMatrix<f64>,
        pub root_coupling: DMatrix<f64>,
    }

    impl DenseReference {
        pub fn new(solver: &PoseSolver) -> Self {
            let (b, params, skeleton) = (solver.bones, solver.params, &solver.skeleton);
            let n4 = 4 * b;
            let mut g = DMatrix::<f64>::zeros(n4, n4);
            for (&(j, k), m) in solver.pairs.iter().zip(&solver.moments) {
                g.fixed_view_mut::<4, 4>(4 * j, 4 * k).copy_from(m);
                g.fixed_view_mut::<4, 4>(4 * k, 4 * j).copy_from(&m.transpose());
            }
            let mut l = DMatrix::<f64>::zeros(3 * n4, params);
            let mut q_rows: Vec<[DVector<f64>; 3]> = Vec::with_capacity(b);
            for j in 0..b {
                let c = skeleton.pivots[j];
                let mut qj = [DVector::zeros(params), DVector::zeros(params), DVector::zeros(params)];
                match skeleton.parents[j] {
                    None => {
                        let s = solver.root_slot[j].unwrap_or(0);
                        for a in 0..3 {
                            qj[a][s + a] = 1.0;
                        }
                    }
                    Some(p) => {
                        let d = skeleton.offsets[j];
                        for a in 0..3 {
                            qj[a] = q_rows[p][a].clone();
                            for bb in 0..3 {
                                qj[a][9 * p + 3 * a + bb] += d[bb];
                            }
                        }
                    }
                }
                for a in 0..3 {
                    for bb in 0..3 {
                        l[(a * n4 + 4 * j + bb, 9 * j + 3 * a + bb)] = 1.0;
                    }
                    let row = a * n4 + 4 * j + 3;
                    for k in 0..params {
                        l[(row, k)] = qj[a][k];
                    }
                    for bb in 0..3 {
                        l[(row, 9 * j + 3 * a + bb)] -= c[bb];
                    }
                }
                q_rows.push(qj);
            }
            let mut q = DMatrix::<f64>::zeros(params, params);
            for a in 0..3 {
                let la = l.rows(a * n4, n4);
                q += la.transpose() * (&g * la);
            }
            let (rotations, roots) = (9 * b, params - 9 * b);
            let mut m = q.view((rotations, rotations), (roots, roots)).into_owned();
            m.iter_mut().step_by(roots + 1).for_each(|x| *x += solver.root_pull);
            let root_inverse = m.try_inverse().expect("M is positive definite");
            let root_coupling = &root_inverse * q.view((rotations, 0), (roots, rotations));
            let rotation_q = q.view((0, 0), (rotations, rotations)) - q.view((0, rotations), (rotations, roots)) * &root_coupling;
            DenseReference { l, rotation_q, root_inverse, root_coupling }
        }

        /// b~ = b_s - K^T (b_q + mu q0) of a frame whose H_j are `h`, the root positions pulled to `q0`.
        pub fn reduced_b(&self, solver: &PoseSolver, h: &[Matrix3x4<f64>], q0: &[Vector3<f64>]) -> DVector<f64> {
            let n4 = 4 * solver.bones;
            let vec_h = DVector::from_fn(3 * n4, |i, _| h[(i % n4) / 4][(i / n4, i % 4)]);
            let b = self.l.tr_mul(&vec_h);
            let rotations = 9 * solver.bones;
            let q0 = DVector::from_iterator(3 * q0.len(), q0.iter().flat_map(|q| q.iter().copied()));
            let b_q = b.rows(rotations, solver.params - rotations) + q0 * solver.root_pull;
            b.rows(0, rotations) - self.root_coupling.tr_mul(&b_q)
        }
    }

    impl PoseSolver {
        /// The dense Gauss-Newton matrix J^T Q~ J and gradient J^T (Q~ s - b~) of the rotation
        /// increments at rotations `s`, given `residual` = Q~ s - b~, J = ds/dtheta block
        /// diagonal (bone j's column c is vec(E_c S_j)). L treats the three rows of every
        /// skinning matrix alike, so Q~ = I_3 (x) Q1 over the rows; each pair of bones' block is
        /// `rotation_pair_block` of Q1's 3 x 3 block, as the sparse normal equations' are.
        pub fn gauss_newton(&self, s: &DVector<f64>, residual: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
            let (bones, nt) = (self.bones, 3 * self.bones);
            let rotations: Vec<Matrix3<f64>> = (0..bones).map(|j| Self::rotation(s, j)).collect();
            let mut hess = DMatrix::<f64>::zeros(nt, nt);
            let mut grad = DVector::<f64>::zeros(nt);
            for j in 0..bones {
                for k in j..bones {
                    let block = rotation_pair_block(&rotations[j], &self.rotation_q.fixed_view::<3, 3>(9 * j, 9 * k).into_owned(), &rotations[k]);
                    hess.fixed_view_mut::<3, 3>(3 * j, 3 * k).copy_from(&block);
                    hess.fixed_view_mut::<3, 3>(3 * k, 3 * j).copy_from(&block.transpose());
                }
                let r = Matrix3::from_fn(|a, bb| residual[9 * j + 3 * a + bb]);
                grad.fixed_rows_mut::<3>(3 * j).copy_from(&rotation_gradient(&r, &rotations[j]));
            }
            (hess, grad)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::weights::pack;

    /// Skinning matrix [S | q - S c] of a bone with pivot c at world position q.
    fn skinning(rotation: Matrix3<f64>, pivot: Vector3<f64>, position: Vector3<f64>) -> Matrix3x4<f64> {
        crate::rig::rigid::RigidMotion { rotation, translation: position - rotation * pivot }.to_affine()
    }

    /// A three-bone chain (root 0, child 1, and 2 translating: a root of the solve) skinning 60
    /// points with blended weights, posed by hand; the solve, started from a perturbed pose, must
    /// find the hand-made skinning matrices (root positions included, which it eliminates).
    #[test]
    fn the_pose_solve_recovers_a_known_pose_of_a_chain_with_a_translating_joint() {
        let pivots = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, 2.0, 0.0)];
        let skeleton = PivotSkeleton::new(vec![None, Some(0), None], pivots.clone());
        let rest: Vec<Vector3<f64>> = (0..60).map(|i| Vector3::new((i as f64 * 0.7).sin() * 0.3, i as f64 * 0.045, (i as f64 * 1.3).cos() * 0.3)).collect();
        let per_vertex: Vec<Vec<(u32, f32)>> = rest
            .iter()
            .map(|x| {
                let t = (x.y / 2.7 * 3.0).clamp(0.0, 2.999);
                let (bone, share) = (t.floor() as u32, (t.fract() * 0.8 + 0.1) as f32);
                if bone == 2 { vec![(2, 1.0)] } else { vec![(bone, 1.0 - share), (bone + 1, share)] }
            })
            .collect();
        let weights = pack(&per_vertex, 2);
        let s0 = Rotation3::from_euler_angles(0.3, -0.2, 0.5).into_inner();
        let s1 = Rotation3::from_euler_angles(-0.6, 0.1, 0.2).into_inner();
        let s2 = Rotation3::from_euler_angles(0.2, 0.4, -0.3).into_inner();
        let q0 = Vector3::new(0.5, -0.2, 0.1);
        let q1 = q0 + s0 * (pivots[1] - pivots[0]);
        let q2 = Vector3::new(0.3, 2.4, 0.2); // not where bone 1 would carry it: the joint translates
        let truth = vec![skinning(s0, pivots[0], q0), skinning(s1, pivots[1], q1), skinning(s2, pivots[2], q2)];
        let frame: Vec<[f32; 3]> = rest
            .iter()
            .enumerate()
            .map(|(v, x)| {
                let xh = Vector4::new(x.x, x.y, x.z, 1.0);
                let y: Vector3<f64> = weights.of_vertex(v).map(|(j, w)| truth[j] * xh * w as f64).sum();
                [y.x as f32, y.y as f32, y.z as f32]
            })
            .collect();
        let nudge = Rotation3::from_euler_angles(0.05, -0.04, 0.03).into_inner();
        let init: Vec<Matrix3x4<f64>> = truth.iter().map(|a| nudge * a + Matrix3x4::from_fn(|_, c| if c == 3 { 0.02 } else { 0.0 })).collect();
        let (solved, energy) = PoseSolver::new(&rest, &weights, &skeleton).solve_frames(&[&frame[..]], &init);
        // The frame is float32: the pose is exact to its rounding.
        assert!(energy < 1e-10, "energy {energy}");
        for (j, (a, b)) in solved.iter().zip(&truth).enumerate() {
            assert!((a - b).norm() < 1e-5, "bone {j}: solved {a} against {b}");
        }
    }

    /// The 3 x 3 form of the Gauss-Newton matrix against J^T Q~ J built in full, J the 9 x 3 blocks
    /// vec(skew(e_c) S_j), on a chain with a translating joint and blended weights.
    #[test]
    fn the_gauss_newton_blocks_are_j_transpose_q_j() {
        let pivots = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, 2.0, 0.0), Vector3::new(0.5, 2.0, 0.0)];
        let skeleton = PivotSkeleton::new(vec![None, Some(0), None, Some(2)], pivots);
        let rest: Vec<Vector3<f64>> = (0..80).map(|i| Vector3::new((i as f64 * 0.7).sin() * 0.3, i as f64 * 0.03, (i as f64 * 1.3).cos() * 0.3)).collect();
        let per_vertex: Vec<Vec<(u32, f32)>> = (0..rest.len()).map(|v| vec![((v % 4) as u32, 0.7), (((v / 4) % 4) as u32, 0.3)]).collect();
        let solver = PoseSolver::new(&rest, &pack(&per_vertex, 2), &skeleton);
        let bones = 4;
        let mut s = DVector::zeros(9 * bones);
        for j in 0..bones {
            let r = Rotation3::from_euler_angles(0.3 * j as f64 - 0.4, 0.2 + 0.1 * j as f64, -0.5 * j as f64).into_inner();
            for a in 0..3 {
                for bb in 0..3 {
                    s[9 * j + 3 * a + bb] = r[(a, bb)];
                }
            }
        }
        let residual = DVector::from_fn(9 * bones, |i, _| ((i * 7 % 11) as f64 - 5.0) * 0.1);
        let mut jacobian = DMatrix::<f64>::zeros(9 * bones, 3 * bones);
        for j in 0..bones {
            for c in 0..3 {
                let d = Vector3::ith(c, 1.0).cross_matrix() * PoseSolver::rotation(&s, j);
                for a in 0..3 {
                    for bb in 0..3 {
                        jacobian[(9 * j + 3 * a + bb, 3 * j + c)] = d[(a, bb)];
                    }
                }
            }
        }
        let (hess, grad) = solver.gauss_newton(&s, &residual);
        let want_hess = jacobian.transpose() * &solver.rotation_q * &jacobian;
        let want_grad = jacobian.transpose() * &residual;
        let scale = want_hess.norm();
        let off = (hess - &want_hess).norm();
        assert!(off < 1e-12 * scale, "Gauss-Newton matrix off by {off} (norm {scale})");
        assert!((grad - &want_grad).norm() < 1e-12 * want_grad.norm(), "gradient off");
    }

    /// The four-bone rig of the Gauss-Newton test (a chain with a translating joint, blended
    /// weights), a frame of it posed by hand, and rotations to linearise at.
    fn four_bone_rig() -> (PoseSolver, Vec<[f32; 3]>, Vec<Matrix3<f64>>) {
        let pivots = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, 2.0, 0.0), Vector3::new(0.5, 2.0, 0.0)];
        let skeleton = PivotSkeleton::new(vec![None, Some(0), None, Some(2)], pivots);
        let rest: Vec<Vector3<f64>> = (0..80).map(|i| Vector3::new((i as f64 * 0.7).sin() * 0.3, i as f64 * 0.03, (i as f64 * 1.3).cos() * 0.3)).collect();
        let per_vertex: Vec<Vec<(u32, f32)>> = (0..rest.len()).map(|v| vec![((v % 4) as u32, 0.7), (((v / 4) % 4) as u32, 0.3)]).collect();
        let solver = PoseSolver::new(&rest, &pack(&per_vertex, 2), &skeleton);
        let frame: Vec<[f32; 3]> = rest.iter().map(|x| [(x.x + 0.2 * x.y) as f32, (x.y * 1.1 - 0.1) as f32, (x.z + 0.3 * x.x) as f32]).collect();
        let rotations = (0..4).map(|j| Rotation3::from_euler_angles(0.3 * j as f64 - 0.4, 0.2 + 0.1 * j as f64, -0.5 * j as f64).into_inner()).collect();
        (solver, frame, rotations)
    }

    /// The sparse normal equations (pivots kept, then eliminated child before parent) give the
    /// step of the dense reduced system J^T Q~ J theta = -J^T (Q~ s - b~) the solve used to
    /// factorize, and `project` the root positions and energy of the dense elimination.
    #[test]
    fn the_sparse_step_is_the_dense_reduced_step() {
        let (solver, frame, rotations) = four_bone_rig();
        let terms = solver.frame_terms(&frame);
        let q0 = vec![Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.4, 2.1, -0.1)];
        let (positions, energy) = solver.project(&rotations, &q0, &q0, &terms);
        let (system, rhs, _, substitutions) = solver.normal_equations(&rotations, &positions, &q0, &terms);
        let mut x = rhs.clone();
        system.factorize(&solver.normal, &substitutions).expect("positive definite").solve(&solver.normal, &mut x);
        let dense = dense_reference::DenseReference::new(&solver);
        let s = DVector::from_iterator(36, rotations.iter().flat_map(|r| r.transpose().iter().copied().collect::<Vec<_>>()));
        let b = dense.reduced_b(&solver, &terms.h, &q0);
        let residual = &dense.rotation_q * &s - &b;
        let (hess, grad) = solver.gauss_newton(&s, &residual);
        let want = hess.cholesky().expect("positive definite").solve(&(-grad));
        for j in 0..4 {
            let got = x[solver.pivot_node[j] + 1];
            assert!((got - want.fixed_rows::<3>(3 * j)).norm() < 1e-8 * want.norm(), "bone {j}: {got} against {}", want.fixed_rows::<3>(3 * j));
        }
        // The root positions the dense elimination recovers, and the frame's energy at them.
        let mut r = DVector::zeros(solver.params);
        r.rows_mut(0, 36).copy_from(&s);
        for (i, q) in q0.iter().enumerate() {
            r.fixed_rows_mut::<3>(36 + 3 * i).copy_from(q);
        }
        let n4 = 16;
        let vec_h = DVector::from_fn(3 * n4, |i, _| terms.h[(i % n4) / 4][(i / n4, i % 4)]);
        let b_q = dense.l.tr_mul(&vec_h).rows(36, 6) + r.rows(36, 6) * solver.root_pull;
        let q = &dense.root_inverse * &b_q - &dense.root_coupling * &s;
        for (i, p) in positions.iter().enumerate() {
            assert!((p - q.fixed_rows::<3>(3 * i)).norm() < 1e-9, "root {i}: {p} against {}", q.fixed_rows::<3>(3 * i));
        }
        let skinned = solver.affine_from(&{
            let mut at = r.clone();
            at.rows_mut(36, 6).copy_from(&q);
            at
        });
        let brute: f64 = frame
            .iter()
            .enumerate()
            .map(|(v, y)| {
                let moved: Vector3<f64> = solver.weights.of_vertex(v).map(|(j, w)| skinned[j] * solver.rest[v] * w as f64).sum();
                (moved - point(y)).norm_squared()
            })
            .sum::<f64>()
            + solver.root_pull * positions.iter().zip(&q0).map(|(p, q)| (p - q).norm_squared()).sum::<f64>();
        assert!((energy - brute).abs() < 1e-9 * terms.yy, "energy {energy} against {brute}");
    }

    /// A chain of `bones` bones up the y axis (0.1 apart), 4 vertices around each bone blended
    /// with the next one near the joint, posed by small bends; returns the rest points, weights,
    /// skeleton and the pose's skinning matrices.
    fn chain(bones: usize, with_vertices: impl Fn(usize) -> bool) -> (Vec<Vector3<f64>>, SkinWeights, PivotSkeleton, Vec<Matrix3x4<f64>>) {
        let pivots: Vec<Vector3<f64>> = (0..bones).map(|j| Vector3::new(0.0, 0.1 * j as f64, 0.0)).collect();
        let parents: Vec<Option<usize>> = (0..bones).map(|j| j.checked_sub(1)).collect();
        let skeleton = PivotSkeleton::new(parents, pivots.clone());
        let mut rest = Vec::new();
        let mut per_vertex = Vec::new();
        for j in (0..bones).filter(|&j| with_vertices(j)) {
            for i in 0..4 {
                let angle = i as f64 * 1.57 + j as f64 * 0.3;
                rest.push(Vector3::new(0.05 * angle.cos(), 0.1 * j as f64 + 0.025 * (i as f64 + 0.5), 0.05 * angle.sin()));
                let share = 0.2 * i as f32;
                per_vertex.push(if j + 1 < bones { vec![(j as u32, 1.0 - share), (j as u32 + 1, share)] } else { vec![(j as u32, 1.0)] });
            }
        }
        let mut world: Vec<(Matrix3<f64>, Vector3<f64>)> = Vec::new();
        for j in 0..bones {
            let bend = Rotation3::from_euler_angles(0.02 * (j as f64 * 0.7).sin(), 0.01, 0.03 * (j as f64 * 0.3).cos()).into_inner();
            world.push(match j.checked_sub(1) {
                None => (bend, Vector3::new(0.1, 0.0, -0.2)),
                Some(p) => (bend * world[p].0, world[p].1 + world[p].0 * (pivots[j] - pivots[p])),
            });
        }
        let truth = (0..bones).map(|j| skinning(world[j].0, pivots[j], world[j].1)).collect();
        (rest, pack(&per_vertex, 2), skeleton, truth)
    }

    /// A 500-joint chain: the step's factorization holds and updates a few blocks per joint (the
    /// dense solve held (9B)^2 numbers and was cubic in the bones), and the solve recovers the pose.
    #[test]
    fn a_long_chain_costs_a_few_blocks_a_joint_and_is_solved() {
        let bones = 500;
        let (rest, weights, skeleton, truth) = chain(bones, |_| true);
        let frame: Vec<[f32; 3]> = rest
            .iter()
            .enumerate()
            .map(|(v, x)| {
                let y: Vector3<f64> = weights.of_vertex(v).map(|(j, w)| truth[j] * x.push(1.0) * w as f64).sum();
                [y.x as f32, y.y as f32, y.z as f32]
            })
            .collect();
        let solver = PoseSolver::new(&rest, &weights, &skeleton);
        let (blocks, updates) = solver.step_size();
        assert!(blocks <= 8 * bones && updates <= 20 * bones, "{blocks} blocks, {updates} updates for {bones} joints");
        assert_eq!(solver.rotation_q.len(), 0, "no dense matrix beyond the tests' small rigs");
        let nudge = Rotation3::from_euler_angles(0.02, -0.01, 0.015).into_inner();
        let init: Vec<Matrix3x4<f64>> = truth.iter().map(|a| nudge * a).collect();
        let (solved, energy) = solver.solve_frames(&[&frame[..]], &init);
        assert!(energy < 1e-8, "energy {energy}");
        // Pivots up to 50 units from the origin: the translation column carries the rotation's
        // error times that lever, so rotations and pivot positions are compared. The frame is
        // float32 (4e-6 at 50 units) on a chain 0.05 thick: a rotation holds to about 1e-4.
        for (j, (a, b)) in solved.iter().zip(&truth).enumerate() {
            let pivot = skeleton.pivots[j].push(1.0);
            let (rotation, position) = ((a - b).fixed_view::<3, 3>(0, 0).norm(), (a * pivot - b * pivot).norm());
            assert!(rotation < 2e-4 && position < 1e-5, "bone {j}: rotation off by {rotation}, pivot by {position}");
        }
    }

    /// Joints without vertices add no coupling: a 2,000-joint chain with vertices on every 50th
    /// bone's stretch costs about what its 40 weighted joints and their chain do.
    #[test]
    fn joints_without_vertices_cost_next_to_nothing() {
        let bones = 2000;
        let (rest, weights, skeleton, _) = chain(bones, |j| j % 50 == 0);
        let solver = PoseSolver::new(&rest, &weights, &skeleton);
        let (blocks, updates) = solver.step_size();
        assert!(blocks <= 4 * bones && updates <= 8 * bones, "{blocks} blocks, {updates} updates for {bones} joints");
    }

    /// A root no vertex is weighted to keeps the position it starts from rather than jumping to
    /// the origin (its exported joint would): only the pull decides it.
    #[test]
    fn a_root_without_vertices_keeps_its_starting_position() {
        let pivots = vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(5.0, 0.0, 0.0)];
        let skeleton = PivotSkeleton::new(vec![None, None], pivots.clone());
        let rest: Vec<Vector3<f64>> = (0..20).map(|i| Vector3::new((i as f64).sin(), (i as f64 * 0.3).cos(), i as f64 * 0.1)).collect();
        let weights = pack(&vec![vec![(0u32, 1.0f32)]; rest.len()], 1);
        let shift = Vector3::new(0.1, 0.2, -0.3);
        let frame: Vec<[f32; 3]> = rest.iter().map(|x| [(x.x + shift.x) as f32, (x.y + shift.y) as f32, (x.z + shift.z) as f32]).collect();
        let held = skinning(Rotation3::from_euler_angles(0.1, 0.0, 0.2).into_inner(), pivots[1], Vector3::new(7.0, 1.0, 2.0));
        let init = vec![skinning(Matrix3::identity(), pivots[0], pivots[0]), held];
        let (solved, _) = PoseSolver::new(&rest, &weights, &skeleton).solve_frames(&[&frame[..]], &init);
        assert!((solved[0].column(3) - shift).norm() < 1e-5, "bone 0 moved by {}", solved[0].column(3));
        let position = solved[1] * Vector4::new(pivots[1].x, pivots[1].y, pivots[1].z, 1.0);
        assert!((position - Vector3::new(7.0, 1.0, 2.0)).norm() < 1e-6, "the vertex-less root moved to {position}");
    }
}
