//! Skeleton-constrained motion per frame. Each bone j has a pivot c_j (its bind translation) and a
//! world rotation S_j; a root also has a free pivot position q_j, every other bone's pivot is carried
//! by its parent: q_j = q_p + S_p (c_j - c_p). Its skinning matrix is A_j = [S_j | q_j - S_j c_j], so
//! bone lengths |q_j - q_p| = |c_j - c_p| hold in every frame. A skeleton whose bones are all roots
//! is the free-bone (Dem Bones style) model.
//!
//! For linear blend skinning the vertex error of a frame is a quadratic in the 3 x 4B matrix A:
//! E = tr(A G A^T) - 2 tr(A H^T) + sum |y|^2, with G = sum_v z_v z_v^T (z_v stacks w_vj [x_v; 1])
//! the same for every frame, and A is linear in r = (entries of every S_j, every root's q). So
//! E = r^T Q r - 2 b_f^T r + c_f with Q built once per rig: a frame's Gauss-Newton / LM step costs
//! O(B^2), independent of the vertex count. Only H (hence b_f) touches the vertices.
//!
//! E is quadratic in the root positions q for given rotations s, so they are solved for exactly
//! and eliminated once per rig (variable projection): E(s) = s^T Q~ s - 2 b~_f^T s + c~_f with
//! Q~ = Q_ss - Q_sq Q_qq^-1 Q_qs. The Levenberg-Marquardt steps then work on the 3B rotation
//! increments alone (a free-bone solve's normal equations are 60 x 60 for 20 bones, not 120 x 120).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Rotation3, Vector3, Vector4};
use rayon::prelude::*;

use crate::math::skinning::JointSkinning;
use crate::model::{SkinWeights, SkinningMethod, Transform};
use crate::rig::rigid::nearest_rotation;
use crate::rig::{chunk_positions, point, VERTEX_CHUNK};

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

/// Solves per-frame bone motion for fixed weights and rest positions.
pub struct PoseSolver {
    bones: usize,
    skeleton: PivotSkeleton,
    /// Index of each root's q in r (roots only).
    root_slot: Vec<Option<usize>>,
    params: usize,
    /// vec(A) = l * r; rows ordered (coordinate a, bone j, column) = a * 4B + 4j + col.
    l: DMatrix<f64>,
    /// Q~ = Q_ss - Q_sq M^-1 Q_qs (9B square), Q = L^T (I_3 (x) G) L partitioned into rotation
    /// entries s and root positions q, M = Q_qq + mu I.
    rotation_q: DMatrix<f64>,
    /// M^-1 (3R square) and K = M^-1 Q_qs (3R x 9B): the root positions q = M^-1 (b_q + mu q0) - K s.
    root_inverse: DMatrix<f64>,
    root_coupling: DMatrix<f64>,
    /// A proximal weight pulling the root positions to their starting values: 1e-10 of Q_qq's mean
    /// diagonal, so it only decides a root that no vertex is weighted to (which would otherwise
    /// jump to the origin).
    root_pull: f64,
    rest: Vec<Vector4<f64>>,
    weights: SkinWeights,
    pub max_iterations: usize,
}

impl PoseSolver {
    pub fn new(rest: &[Vector3<f64>], weights: &SkinWeights, skeleton: &PivotSkeleton) -> Self {
        let b = skeleton.parents.len();
        let mut root_slot = vec![None; b];
        let mut params = 9 * b;
        for j in 0..b {
            if skeleton.parents[j].is_none() {
                root_slot[j] = Some(params);
                params += 3;
            }
        }
        // G = sum_v z_v z_v^T, accumulated blockwise over the vertex's influences.
        let n4 = 4 * b;
        let rest4: Vec<Vector4<f64>> = rest.iter().map(|x| Vector4::new(x.x, x.y, x.z, 1.0)).collect();
        // Fixed chunks summed in order, so the result does not depend on how rayon splits the work.
        let chunk_sums: Vec<DMatrix<f64>> = (0..rest.len().div_ceil(1024))
            .into_par_iter()
            .map(|c| {
                let mut g = DMatrix::<f64>::zeros(n4, n4);
                for v in c * 1024..((c + 1) * 1024).min(rest.len()) {
                    let xh = rest4[v];
                    let outer = xh * xh.transpose();
                    let infl: Vec<(usize, f32)> = weights.of_vertex(v).filter(|p| p.1 != 0.0 && p.0 < b).collect();
                    for &(i, wi) in &infl {
                        for &(k, wk) in &infl {
                            let mut block = g.view_mut((4 * i, 4 * k), (4, 4));
                            block += outer * (wi as f64 * wk as f64);
                        }
                    }
                }
                g
            })
            .collect();
        let mut g = DMatrix::<f64>::zeros(n4, n4);
        for c in chunk_sums {
            g += c;
        }
        // L: rotation entries copy through; translation column tau_j = q_j - S_j c_j with q_j
        // expanded along the chain to the root.
        let mut l = DMatrix::<f64>::zeros(3 * n4, params);
        let mut q_rows: Vec<[DVector<f64>; 3]> = Vec::with_capacity(b);
        for j in 0..b {
            let c = skeleton.pivots[j];
            let mut qj = [DVector::zeros(params), DVector::zeros(params), DVector::zeros(params)];
            match skeleton.parents[j] {
                None => {
                    let s = root_slot[j].unwrap_or(0);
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
            let gl = &g * la;
            q += la.transpose() * gl;
        }
        let (rotations, roots) = (9 * b, params - 9 * b);
        let q_qq = q.view((rotations, rotations), (roots, roots));
        let mean_diagonal = q_qq.trace() / roots.max(1) as f64;
        let root_pull = if mean_diagonal > 0.0 { 1e-10 * mean_diagonal } else { 1.0 };
        let mut m = q_qq.into_owned();
        m.iter_mut().step_by(roots + 1).for_each(|x| *x += root_pull);
        let root_inverse = m.clone().cholesky().map(|c| c.inverse()).or_else(|| m.try_inverse()).unwrap_or_else(|| DMatrix::zeros(roots, roots));
        let root_coupling = &root_inverse * q.view((rotations, 0), (roots, rotations));
        let rotation_q = q.view((0, 0), (rotations, rotations)) - q.view((0, rotations), (rotations, roots)) * &root_coupling;
        PoseSolver {
            bones: b,
            skeleton: skeleton.clone(),
            root_slot,
            params,
            l,
            rotation_q,
            root_inverse,
            root_coupling,
            root_pull,
            rest: rest4,
            weights: weights.clone(),
            max_iterations: 20,
        }
    }

    pub fn bone_count(&self) -> usize {
        self.bones
    }

    /// r from per-bone skinning matrices: rotations projected onto SO(3), root pivots carried.
    fn params_from(&self, init: &[Matrix3x4<f64>]) -> DVector<f64> {
        let mut r = DVector::zeros(self.params);
        for j in 0..self.bones {
            let s = nearest_rotation(&init[j].fixed_view::<3, 3>(0, 0).into_owned());
            for a in 0..3 {
                for bb in 0..3 {
                    r[9 * j + 3 * a + bb] = s[(a, bb)];
                }
            }
            if let Some(slot) = self.root_slot[j] {
                let c = self.skeleton.pivots[j];
                let q = init[j] * Vector4::new(c.x, c.y, c.z, 1.0);
                for a in 0..3 {
                    r[slot + a] = q[a];
                }
            }
        }
        r
    }

    fn affine_from(&self, r: &DVector<f64>) -> Vec<Matrix3x4<f64>> {
        let a = &self.l * r;
        let n4 = 4 * self.bones;
        (0..self.bones)
            .map(|j| Matrix3x4::from_fn(|row, col| a[row * n4 + 4 * j + col]))
            .collect()
    }

    fn rotation(r: &DVector<f64>, j: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|a, bb| r[9 * j + 3 * a + bb])
    }

    /// Every frame's b_f = L^T vec(H_f), H_f = sum_v y_v z_v^T, and sum_v |y_v|^2. For a chunk of
    /// vertices the H of all frames is one matrix product, the chunk's positions (3F x chunk)
    /// times its z (chunk x 4B); the chunks are summed within a fixed number of vertex groups,
    /// then the groups in order, so the sums do not depend on how rayon splits the work.
    fn frame_terms(&self, frames: &[&[[f32; 3]]]) -> Vec<(DVector<f64>, f64)> {
        const GROUPS: usize = 16;
        let (n4, frame_count, vertex_count) = (4 * self.bones, frames.len(), self.rest.len());
        let group_size = vertex_count.div_ceil(GROUPS).max(1);
        let groups: Vec<(Mat<f64>, Vec<f64>)> = (0..vertex_count.div_ceil(group_size))
            .into_par_iter()
            .map(|g| {
                let mut h = Mat::<f64>::zeros(3 * frame_count, n4);
                let mut yy = vec![0.0; frame_count];
                let group = g * group_size..((g + 1) * group_size).min(vertex_count);
                for start in group.clone().step_by(VERTEX_CHUNK) {
                    let vertices = start..(start + VERTEX_CHUNK).min(group.end);
                    let positions = chunk_positions(frames, vertices.clone());
                    let mut z = Mat::<f64>::zeros(vertices.len(), n4);
                    for (row, v) in vertices.clone().enumerate() {
                        let xh = self.rest[v];
                        for (j, w) in self.weights.of_vertex(v) {
                            if w != 0.0 && j < self.bones {
                                (0..4).for_each(|col| z[(row, 4 * j + col)] += w as f64 * xh[col]);
                            }
                        }
                    }
                    matmul(h.as_mut(), Accum::Add, positions.transpose(), z.as_ref(), 1.0, Par::Seq);
                    for (f, sum) in yy.iter_mut().enumerate() {
                        *sum += (0..3).map(|axis| positions.col(3 * f + axis).squared_norm_l2()).sum::<f64>();
                    }
                }
                (h, yy)
            })
            .collect();
        let mut iter = groups.into_iter();
        let (mut h, mut yy) = iter.next().unwrap_or_else(|| (Mat::zeros(3 * frame_count, n4), vec![0.0; frame_count]));
        for (part, part_yy) in iter {
            h += part;
            yy.iter_mut().zip(part_yy).for_each(|(x, y)| *x += y);
        }
        (0..frame_count)
            .into_par_iter()
            .map(|f| {
                let vec_h = DVector::from_fn(3 * n4, |i, _| h[(3 * f + i / n4, i % n4)]);
                (self.l.tr_mul(&vec_h), yy[f])
            })
            .collect()
    }

    /// The frame's terms with the root positions eliminated, for the rotations `r` starts from:
    /// b~ = b_s - K^T b'_q and c~ = yy + mu |q0|^2 - b'_q^T M^-1 b'_q, with b'_q = b_q + mu q0 (q0
    /// the root positions of `r`); and b'_q, from which the root positions are recovered.
    fn reduced_terms(&self, r: &DVector<f64>, b: &DVector<f64>, yy: f64) -> (DVector<f64>, f64, DVector<f64>) {
        let rotations = 9 * self.bones;
        let roots = self.params - rotations;
        let q0 = r.rows(rotations, roots);
        let b_q = b.rows(rotations, roots) + q0 * self.root_pull;
        let b_s = b.rows(0, rotations) - self.root_coupling.tr_mul(&b_q);
        let constant = yy + self.root_pull * q0.norm_squared() - b_q.dot(&(&self.root_inverse * &b_q));
        (b_s, constant, b_q)
    }

    /// Sum of squared vertex errors of a frame whose reduced terms are (b~, c~) at rotations s
    /// (root positions solved for), and Q~ s (the next Gauss-Newton step's gradient is Q~ s - b~).
    fn energy(&self, s: &DVector<f64>, b: &DVector<f64>, constant: f64) -> (f64, DVector<f64>) {
        let qs = &self.rotation_q * s;
        ((s.dot(&qs) - 2.0 * b.dot(s) + constant).max(0.0), qs)
    }

    /// Skinning matrices (world * bind^-1) of the frame whose `frame_terms` are `terms`, starting
    /// from `init`, by Levenberg-Marquardt on the rotations (left-multiplied increments), the root
    /// positions solved for exactly at every step. Returns them and the frame's sum of squared
    /// vertex errors.
    fn solve_frame(&self, terms: &(DVector<f64>, f64), init: &[Matrix3x4<f64>]) -> (Vec<Matrix3x4<f64>>, f64) {
        let start = self.params_from(init);
        let (b, constant, b_q) = self.reduced_terms(&start, &terms.0, terms.1);
        let rotations = 9 * self.bones;
        let mut s = start.rows(0, rotations).into_owned();
        let (mut energy, mut qs) = self.energy(&s, &b, constant);
        let mut lambda = 1e-4;
        for _ in 0..self.max_iterations {
            let (hess, grad) = self.gauss_newton(&s, &(&qs - &b));
            let accepted = levenberg_marquardt_step(&hess, &grad, &mut lambda, energy, |step| {
                let trial = self.rotation_step(&s, step);
                let (e, q_trial) = self.energy(&trial, &b, constant);
                (e, (trial, q_trial))
            });
            let Some((e, (trial, q_trial))) = accepted else { break };
            let gain = energy - e;
            (s, qs, energy) = (trial, q_trial, e);
            if gain <= 1e-12 * (terms.1 + 1.0) {
                break;
            }
        }
        let mut r = start;
        r.rows_mut(0, rotations).copy_from(&s);
        let q = &self.root_inverse * &b_q - &self.root_coupling * &s;
        r.rows_mut(rotations, self.params - rotations).copy_from(&q);
        (self.affine_from(&r), energy)
    }

    /// The Gauss-Newton matrix J^T Q~ J and gradient J^T (Q~ s - b~) of the rotation increments at
    /// rotations `s`, given `residual` = Q~ s - b~. J = ds/dtheta is block diagonal: bone j's
    /// column c is vec(E_c S_j), E_c = skew(e_c) (left-multiplied increments).
    ///
    /// L treats the three rows of every skinning matrix alike, so Q~ = I_3 (x) Q1 over the rows:
    /// entry (9j + 3a + b, 9k + 3a' + b') is delta_aa' Q1_jk[b][b'], Q1_jk the 3 x 3 block of row 0.
    /// Then J_j^T Q~_jk J_k = tr(M) I - M^T with M = S_j Q1_jk S_k^T (from E_d^T E_c = delta_cd I -
    /// e_c e_d^T): two 3 x 3 products per pair of bones instead of a 3 x 9 x 9 x 3 chain.
    fn gauss_newton(&self, s: &DVector<f64>, residual: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let (bones, nt) = (self.bones, 3 * self.bones);
        let rotations: Vec<Matrix3<f64>> = (0..bones).map(|j| Self::rotation(s, j)).collect();
        let mut hess = DMatrix::<f64>::zeros(nt, nt);
        let mut grad = DVector::<f64>::zeros(nt);
        for j in 0..bones {
            for k in j..bones {
                let m = rotations[j] * self.rotation_q.fixed_view::<3, 3>(9 * j, 9 * k) * rotations[k].transpose();
                let block = Matrix3::from_diagonal_element(m.trace()) - m.transpose();
                hess.fixed_view_mut::<3, 3>(3 * j, 3 * k).copy_from(&block);
                hess.fixed_view_mut::<3, 3>(3 * k, 3 * j).copy_from(&block.transpose());
            }
            // g_c = <E_c S_j, R_j>, R_j bone j's 3 x 3 block of the residual: with N = R_j S_j^T
            // that is the axial vector of N^T - N.
            let r = Matrix3::from_fn(|a, bb| residual[9 * j + 3 * a + bb]);
            let n = r * rotations[j].transpose();
            grad.fixed_rows_mut::<3>(3 * j).copy_from(&Vector3::new(n[(2, 1)] - n[(1, 2)], n[(0, 2)] - n[(2, 0)], n[(1, 0)] - n[(0, 1)]));
        }
        (hess, grad)
    }

    /// `solve_frame` on every frame in parallel; `init` holds `bone_count` matrices per frame.
    pub fn solve_frames(&self, frames: &[&[[f32; 3]]], init: &[Matrix3x4<f64>]) -> (Vec<Matrix3x4<f64>>, f64) {
        let b = self.bones;
        let terms = self.frame_terms(frames);
        let solved: Vec<(Vec<Matrix3x4<f64>>, f64)> =
            terms.par_iter().enumerate().map(|(f, terms)| self.solve_frame(terms, &init[f * b..(f + 1) * b])).collect();
        let energy = solved.iter().map(|s| s.1).sum();
        (solved.into_iter().flat_map(|s| s.0).collect(), energy)
    }
}

/// Dual-quaternion skinning is not linear in the bone matrices, so its pose solve works on the
/// vertices directly: Gauss-Newton / LM with a forward-difference Jacobian over the same joint
/// parameters, on a strided sample of the vertices, started from the linear-blend solution.
impl PoseSolver {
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

/// One Levenberg-Marquardt iteration: damped steps of the normal equations, tried until one does
/// not raise `energy` (`evaluate` gives a step's energy and whatever the caller keeps of it),
/// the damping `lambda` relaxed after a success and raised after a failure. None when no step
/// of `LM_TRIES` was accepted.
fn levenberg_marquardt_step<T>(normal: &DMatrix<f64>, grad: &DVector<f64>, lambda: &mut f64, energy: f64, mut evaluate: impl FnMut(&DVector<f64>) -> (f64, T)) -> Option<(f64, T)> {
    let mean_diag = (normal.trace() / normal.nrows().max(1) as f64).max(f64::MIN_POSITIVE);
    for _ in 0..LM_TRIES {
        let Some(step) = damped_step(normal, grad, *lambda, mean_diag) else {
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
