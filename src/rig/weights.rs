//! Skin weights: per vertex, non-negative, summing to one, at most K influences, least squares over
//! all frames against given bone motions, pulled towards the average of the vertex's mesh neighbours.
//! Each vertex solves a small quadratic program over its candidate bones by an active set.

use faer::linalg::matmul::matmul;
use faer::{Accum, ColRef, Mat, Par};
use nalgebra::{DMatrix, DVector, Matrix3x4, Matrix4, Vector4};
use rayon::prelude::*;
use smallvec::SmallVec;

use crate::math::skinning::JointSkinning;
use crate::model::{SkinWeights, SkinningMethod, Transform};
use crate::rig::{chunk_positions, Samples, VERTEX_CHUNK};

#[derive(Debug, Clone)]
pub struct WeightOptions {
    /// Most bones influencing one vertex.
    pub influences: usize,
    /// Most candidate bones considered per vertex (the best single-bone fits are kept).
    pub max_candidates: usize,
    /// Bones that are not near a vertex on the mesh but follow it best (a loose dress's hem and
    /// the thigh it swings with), added to its candidates: the best single-bone fits among the
    /// others, ranked on a few frames.
    pub distant_candidates: usize,
    /// Pull towards the neighbours' average weights: a weight difference of 1 costs as much as a
    /// per-frame error of sqrt(smoothness) times the rest diagonal.
    pub smoothness: f64,
}

impl Default for WeightOptions {
    fn default() -> Self {
        WeightOptions { influences: 4, max_candidates: 8, distant_candidates: 2, smoothness: 1e-6 }
    }
}

/// Each vertex's mesh neighbourhood up to a number of edges away (itself excluded), sorted, in one
/// flat list: the candidate bones of every alternation gather from the same neighbourhoods, so
/// they are found once per fit rather than ring by ring per vertex each time.
pub struct VertexRings {
    offsets: Vec<usize>,
    vertices: Vec<u32>,
}

impl VertexRings {
    /// The vertices up to `rings` edges from each vertex of `neighbours` (mesh edges).
    pub fn new(neighbours: &[Vec<u32>], rings: usize) -> Self {
        let per_vertex: Vec<Vec<u32>> = (0..neighbours.len())
            .into_par_iter()
            .map(|v| {
                let mut reached: Vec<u32> = Vec::new();
                let mut frontier = vec![v as u32];
                for _ in 0..rings {
                    let mut next: Vec<u32> = frontier.iter().flat_map(|&u| neighbours[u as usize].iter().copied()).collect();
                    next.sort_unstable();
                    next.dedup();
                    reached.extend_from_slice(&next);
                    frontier = next;
                }
                reached.sort_unstable();
                reached.dedup();
                reached.retain(|&u| u != v as u32);
                reached
            })
            .collect();
        let mut offsets = Vec::with_capacity(per_vertex.len() + 1);
        offsets.push(0);
        for ring in &per_vertex {
            offsets.push(offsets[offsets.len() - 1] + ring.len());
        }
        VertexRings { offsets, vertices: per_vertex.concat() }
    }

    /// Vertex `v`'s neighbourhood.
    pub fn of(&self, v: usize) -> &[u32] {
        &self.vertices[self.offsets[v]..self.offsets[v + 1]]
    }
}

/// Candidate bones of each vertex: its own bone(s), the bones of the vertices in its `rings`
/// neighbourhood, and the tree neighbours (parent, children) of its own bone.
pub fn candidate_bones(own: &[Vec<u32>], rings: &VertexRings, parents: &[Option<usize>]) -> Vec<Vec<u32>> {
    let mut children = vec![Vec::new(); parents.len()];
    for (j, p) in parents.iter().enumerate() {
        if let Some(p) = p {
            children[*p].push(j as u32);
        }
    }
    (0..own.len())
        .into_par_iter()
        .map(|v| {
            // Neighbouring vertices mostly share their bones: the set stays a handful long, so
            // a bone is added only when it is new rather than sorted out of dozens of repeats.
            let mut set: Vec<u32> = Vec::with_capacity(16);
            let mut add = |bones: &[u32]| bones.iter().for_each(|b| if !set.contains(b) { set.push(*b) });
            add(&own[v]);
            rings.of(v).iter().for_each(|&n| add(&own[n as usize]));
            for &b in &own[v] {
                if let Some(p) = parents.get(b as usize).copied().flatten() {
                    add(&[p as u32]);
                }
                if let Some(ch) = children.get(b as usize) {
                    add(ch);
                }
            }
            set.sort_unstable();
            set
        })
        .collect()
}

/// Solves the weights of every vertex against `motions` (skinning matrices world * bind^-1 of each
/// bone per frame, entry `f * bone_count + j`), over the `candidates` of each vertex.
/// `previous` (when given) supplies the neighbour average the smoothness term pulls towards.
pub fn solve_weights(
    samples: &Samples,
    motions: &[Matrix3x4<f64>],
    bone_count: usize,
    candidates: &[Vec<u32>],
    neighbours: &[Vec<u32>],
    previous: Option<&SkinWeights>,
    options: &WeightOptions,
) -> SkinWeights {
    let k = options.influences.max(1);
    let frames = samples.frames.len();
    let (lo, hi) = crate::rig::cluster::bounds(&samples.rest);
    let diag2 = (hi - lo).norm_squared().max(f64::MIN_POSITIVE);
    let lambda = options.smoothness * diag2 * frames as f64;
    let ridge = 1e-12 * diag2 * frames as f64;
    let dense_previous = |v: usize, out: &mut Vec<f64>, cands: &[u32]| {
        out.iter_mut().for_each(|x| *x = 0.0);
        let Some(prev) = previous else { return false };
        if neighbours[v].is_empty() {
            return false;
        }
        for &n in &neighbours[v] {
            for (j, w) in prev.of_vertex(n as usize) {
                if let Ok(i) = cands.binary_search(&(j as u32)) {
                    out[i] += w as f64 / neighbours[v].len() as f64;
                }
            }
        }
        true
    };
    // Sum_f |sum_i w_i M_fi x - y_f|^2 expands into x^T (sum_f M_fi^T M_fl) x, the same for every
    // vertex, and (sum_f M_fi^T y_f) . x: the bone pairs' 4x4 moments are summed over the frames
    // once, so a vertex costs one pass over its frames per candidate rather than per pair. Only
    // the pairs some vertex's candidates make are summed (all B^2 of them took B^2 F time and
    // 128 B^2 bytes: 2 GB at 4,000 bones); every bone's own moment ranks the distant candidates.
    let moment_of = |i: usize, l: usize| -> Matrix4<f64> { (0..frames).map(|f| motions[f * bone_count + i].transpose() * motions[f * bone_count + l]).sum() };
    let own_moments: Vec<Matrix4<f64>> = (0..bone_count).into_par_iter().map(|j| moment_of(j, j)).collect();
    // A vertex's candidates and their b_j = (sum_f M_fj^T y_f) . x, from `pulled` (that sum for
    // every bone j, 4 rows each).
    let choose_candidates = |v: usize, pulled: ColRef<f64>| -> (Vec<u32>, Vec<f64>) {
        let x = samples.rest[v];
        let xh = Vector4::new(x.x, x.y, x.z, 1.0);
        let b_of = |j: u32| (0..4).map(|r| pulled[4 * j as usize + r] * xh[r]).sum::<f64>();
        // A single bone's least-squares error over every frame, less the vertex's own
        // sum_f |y_f|^2 (the same for every bone): what candidates are ranked by.
        let single_fit = |j: u32| xh.dot(&(own_moments[j as usize] * xh)) - 2.0 * b_of(j);
        let mut cands: Vec<u32> = candidates[v].iter().copied().filter(|&j| (j as usize) < bone_count).collect();
        if cands.is_empty() {
            cands.push(0);
        }
        if options.distant_candidates > 0 && cands.len() < bone_count {
            let mut others: Vec<(f64, u32)> = (0..bone_count as u32).filter(|j| !cands.contains(j)).map(|j| (single_fit(j), j)).collect();
            others.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            cands.extend(others.iter().take(options.distant_candidates).map(|o| o.1));
            cands.sort_unstable();
        }
        // Keep the candidates whose single-bone fit is best when there are too many.
        if cands.len() > options.max_candidates.max(k) {
            let mut fit: Vec<(f64, u32)> = cands.iter().map(|&j| (single_fit(j), j)).collect();
            fit.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            cands = fit[..options.max_candidates.max(k)].iter().map(|p| p.1).collect();
            cands.sort_unstable();
        }
        let b = cands.iter().map(|&j| b_of(j)).collect();
        (cands, b)
    };
    // The pulled vectors need each vertex's frames: for a chunk of vertices and every bone they
    // are one matrix product, the motions stacked (4B x 3F) times the chunk's positions (3F x
    // chunk), rather than a loop over the frames per candidate.
    let stacked = Mat::<f64>::from_fn(4 * bone_count, 3 * frames, |row, col| motions[(col / 3) * bone_count + row / 4][(col % 3, row % 4)]);
    let vertex_count = samples.vertex_count();
    // A chunk's pulled vectors are 32 B bytes a vertex: fewer vertices a chunk for many bones
    // keep them within 1 MB a thread (8 MB at 1,000 bones, 80 MB at 10,000, otherwise).
    let chunk_size = ((1usize << 15) / bone_count.max(1)).clamp(8, VERTEX_CHUNK);
    let chosen: Vec<(Vec<u32>, Vec<f64>)> = (0..vertex_count.div_ceil(chunk_size))
        .into_par_iter()
        .flat_map_iter(|chunk| {
            let vertices = chunk * chunk_size..((chunk + 1) * chunk_size).min(vertex_count);
            let positions = chunk_positions(&samples.frames, vertices.clone());
            let mut pulled = Mat::<f64>::zeros(4 * bone_count, vertices.len());
            matmul(pulled.as_mut(), Accum::Replace, stacked.as_ref(), positions.transpose(), 1.0, Par::Seq);
            vertices.clone().map(|v| choose_candidates(v, pulled.col(v - vertices.start))).collect::<Vec<_>>()
        })
        .collect();
    drop(stacked);
    let mut used_pairs: Vec<(u32, u32)> =
        chosen.iter().flat_map(|(cands, _)| cands.iter().enumerate().flat_map(|(i, &a)| cands[i + 1..].iter().map(move |&b| (a, b)))).collect();
    used_pairs.sort_unstable();
    used_pairs.dedup();
    let pair_moments: Vec<Matrix4<f64>> = used_pairs.par_iter().map(|&(i, l)| moment_of(i as usize, l as usize)).collect();
    let moment = |i: u32, l: u32| -> &Matrix4<f64> {
        if i == l {
            &own_moments[i as usize]
        } else {
            &pair_moments[used_pairs.binary_search(&(i, l)).expect("a pair of one vertex's candidates")]
        }
    };
    let solve_vertex = |v: usize, cands: &[u32], b: &[f64]| -> Vec<(u32, f32)> {
        let x = samples.rest[v];
        let xh = Vector4::new(x.x, x.y, x.z, 1.0);
        let c = cands.len();
        let mut a = DMatrix::<f64>::zeros(c, c);
        let mut b = DVector::<f64>::from_column_slice(b);
        for i in 0..c {
            for l in i..c {
                a[(i, l)] = xh.dot(&(moment(cands[i], cands[l]) * xh));
            }
        }
        for i in 0..c {
            for l in 0..i {
                a[(i, l)] = a[(l, i)];
            }
            a[(i, i)] += ridge;
        }
        let mut prior = vec![0.0; c];
        if lambda > 0.0 && dense_previous(v, &mut prior, cands) {
            for i in 0..c {
                a[(i, i)] += lambda;
                b[i] += lambda * prior[i];
            }
        }
        let w = sparse_simplex_least_squares(&a, &b, k);
        let mut out: Vec<(u32, f32)> = w.into_iter().filter(|p| p.1 > 0.0).map(|(i, w)| (cands[i], w as f32)).collect();
        out.sort_by(|p, q| q.1.total_cmp(&p.1).then(p.0.cmp(&q.0)));
        out
    };
    let per_vertex: Vec<Vec<(u32, f32)>> = chosen.par_iter().enumerate().map(|(v, (cands, b))| solve_vertex(v, cands, b)).collect();
    pack(&per_vertex, k)
}

/// The weights on `support` minimising w^T a w - 2 b^T w subject to sum w = 1 (signs free): the
/// KKT system with one Lagrange multiplier. None when it is singular. The local search of
/// `sparse_simplex_least_squares` solves some hundred of these per vertex, so a small system is
/// eliminated on the stack rather than in an allocated matrix.
pub fn sum_to_one_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, support: &[usize]) -> Option<Vec<f64>> {
    const STACK: usize = 8;
    let m = support.len() + 1;
    let mut stack = [0.0f64; STACK * (STACK + 1)];
    let mut heap = Vec::new();
    let system: &mut [f64] = if m <= STACK {
        &mut stack[..m * (m + 1)]
    } else {
        heap.resize(m * (m + 1), 0.0);
        &mut heap
    };
    // Row i of the augmented system [KKT | rhs] at system[i * (m + 1)..].
    for (i, row) in system.chunks_exact_mut(m + 1).enumerate() {
        for (l, x) in row[..m].iter_mut().enumerate() {
            *x = kkt_entry(a, support, i, l);
        }
        row[m] = kkt_rhs(b, support, i);
    }
    solve_augmented(system, m)?;
    let w: Vec<f64> = (0..support.len()).map(|i| system[i * (m + 1) + m]).collect();
    w.iter().all(|x| x.is_finite()).then_some(w)
}

/// Entry (i, l) of the KKT matrix [[A_SS, 1], [1^T, 0]] of the sum-to-one problem on `support`
/// (index `support.len()` is the multiplier's).
fn kkt_entry(a: &DMatrix<f64>, support: &[usize], i: usize, l: usize) -> f64 {
    let n = support.len();
    match (i < n, l < n) {
        (true, true) => a[(support[i], support[l])],
        (false, false) => 0.0,
        _ => 1.0,
    }
}

/// Entry i of that problem's right-hand side [b_S; 1].
fn kkt_rhs(b: &DVector<f64>, support: &[usize], i: usize) -> f64 {
    support.get(i).map_or(1.0, |&p| b[p])
}

/// Gaussian elimination with partial pivoting of the `m x (m + 1)` augmented system (row-major):
/// the solution is left in the last column. None on a zero pivot.
fn solve_augmented(system: &mut [f64], m: usize) -> Option<()> {
    let width = m + 1;
    for col in 0..m {
        let pivot = (col..m).max_by(|&r, &q| system[r * width + col].abs().total_cmp(&system[q * width + col].abs()))?;
        if system[pivot * width + col] == 0.0 {
            return None;
        }
        if pivot != col {
            for c in 0..width {
                system.swap(pivot * width + c, col * width + c);
            }
        }
        let diagonal = system[col * width + col];
        for r in col + 1..m {
            let factor = system[r * width + col] / diagonal;
            if factor != 0.0 {
                for c in col..width {
                    system[r * width + c] -= factor * system[col * width + c];
                }
            }
        }
    }
    for col in (0..m).rev() {
        let mut value = system[col * width + m];
        for c in col + 1..m {
            value -= system[col * width + c] * system[c * width + m];
        }
        system[col * width + m] = value / system[col * width + col];
    }
    Some(())
}

/// Weights `w` minimising w^T a w - 2 b^T w subject to w >= 0, sum w = 1 and at most `k` non-zeros:
/// equality-constrained solves on a shrinking active set, dropping the most negative weight, then
/// the smallest while more than `k` remain. Returns (index, weight) pairs of the active set.
///
/// The drops from the full candidate set pin weights of its KKT solution at zero one by one
/// (`Pins`: a rank-one correction of its inverse each, instead of a fresh solve of the smaller
/// system); the support they leave is solved afresh, so its weights are exact and a negative one
/// the corrections missed is still dropped.
pub fn simplex_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, k: usize) -> Vec<(usize, f64)> {
    let all: Vec<usize> = (0..a.nrows()).collect();
    let Some(kkt) = ActiveKkt::new(a, b, &all) else { return simplex_least_squares_from(a, b, all, k) };
    let mut solution = kkt.solution.clone();
    let mut pins = Pins::new(kkt.size());
    let mut remaining: Indices = all.iter().copied().collect();
    let mut column = Entries::new();
    while remaining.len() > 1 {
        let Some((at, &worst)) = remaining.iter().enumerate().min_by(|p, q| solution[*p.1].total_cmp(&solution[*q.1])) else { break };
        if !(solution[worst] < 0.0) && remaining.len() <= k {
            break;
        }
        kkt.column(worst, &mut column);
        if pins.pin(&mut column, worst, &mut solution).is_none() {
            break;
        }
        remaining.remove(at);
    }
    simplex_least_squares_from(a, b, remaining.to_vec(), k)
}

/// Numbers per candidate (or per row of a candidate set's KKT system): on the stack up to 16 (a
/// fit with 4 influences weighs 12 candidates, whose KKT systems have 13 rows), on the heap
/// beyond. A vertex's quadratic program solves hundreds of these small systems.
type Entries = SmallVec<[f64; 16]>;
/// A square matrix of such a system, row-major.
type Square = SmallVec<[f64; 256]>;
type Indices = SmallVec<[usize; 16]>;

/// The inverse of the symmetric positive definite `n x n` matrix `m` (row-major), in place: the
/// Cholesky factor L (m = L L^T), L^-1 by forward substitution, then m^-1 = L^-T L^-1, a third
/// of the work of solving for every column of the identity. False (and `m` overwritten) when a
/// pivot is not positive: `m` is not numerically positive definite.
fn invert_positive_definite(m: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let row_j = j * n;
        let pivot = m[row_j + j] - (0..j).map(|k| m[row_j + k] * m[row_j + k]).sum::<f64>();
        if !(pivot > 0.0) {
            return false;
        }
        let diagonal = pivot.sqrt();
        m[row_j + j] = diagonal;
        for i in j + 1..n {
            let row_i = i * n;
            let dot: f64 = (0..j).map(|k| m[row_i + k] * m[row_j + k]).sum();
            m[row_i + j] = (m[row_i + j] - dot) / diagonal;
        }
    }
    let mut l_inverse = Square::from_elem(0.0, n * n);
    for j in 0..n {
        l_inverse[j * n + j] = 1.0 / m[j * n + j];
        for i in j + 1..n {
            let dot: f64 = (j..i).map(|k| m[i * n + k] * l_inverse[k * n + j]).sum();
            l_inverse[i * n + j] = -dot / m[i * n + i];
        }
    }
    for i in 0..n {
        for l in 0..=i {
            let x: f64 = (i..n).map(|k| l_inverse[k * n + i] * l_inverse[k * n + l]).sum();
            m[i * n + l] = x;
            m[l * n + i] = x;
        }
    }
    true
}

/// Weights of a sum-to-one KKT solution pinned at zero one by one: pinning entry d adds the
/// constraint w_d = 0, a rank-one correction P - P e_d e_d^T P / P_dd of the system's inverse P,
/// so a drop costs O(m) per earlier pin instead of a fresh solve.
struct Pins {
    /// Rows of the system.
    size: usize,
    /// The corrected column of the inverse each pin so far used (`size` entries each, one after
    /// another), and its pivot.
    columns: Square,
    pivots: Entries,
}

impl Pins {
    fn new(size: usize) -> Self {
        Pins { size, columns: Square::new(), pivots: Entries::new() }
    }

    /// Pins entry `drop` of `solution` at zero, given `column`, column `drop` of the unpinned
    /// inverse (corrected in place). None on a vanishing pivot (the pins so far already fix that
    /// weight).
    fn pin(&mut self, column: &mut [f64], drop: usize, solution: &mut [f64]) -> Option<()> {
        for (previous, pivot) in self.columns.chunks_exact(self.size).zip(&self.pivots) {
            let factor = previous[drop] / pivot;
            column.iter_mut().zip(previous).for_each(|(x, p)| *x -= p * factor);
        }
        let pivot = column[drop];
        if !(pivot.abs() > 0.0) {
            return None;
        }
        let ratio = solution[drop] / pivot;
        solution.iter_mut().zip(column.iter()).for_each(|(z, q)| *z -= q * ratio);
        self.columns.extend_from_slice(column);
        self.pivots.push(pivot);
        Some(())
    }
}

/// `simplex_least_squares` with the candidates `active` (indices into `a` and `b`) only.
fn simplex_least_squares_from(a: &DMatrix<f64>, b: &DVector<f64>, mut active: Vec<usize>, k: usize) -> Vec<(usize, f64)> {
    loop {
        let n = active.len();
        if n == 1 {
            return vec![(active[0], 1.0)];
        }
        let Some(w) = sum_to_one_least_squares(a, b, &active) else {
            // Singular system: keep the best single bone.
            let best = active
                .iter()
                .copied()
                .min_by(|&p, &q| (a[(p, p)] - 2.0 * b[p]).total_cmp(&(a[(q, q)] - 2.0 * b[q])))
                .unwrap_or(0);
            return vec![(best, 1.0)];
        };
        let (worst, worst_w) = (0..n).map(|i| (i, w[i])).min_by(|p, q| p.1.total_cmp(&q.1)).unwrap_or((0, 0.0));
        if worst_w < 0.0 || n > k {
            active.remove(worst);
            continue;
        }
        return active.iter().enumerate().map(|(i, &p)| (p, w[i])).collect();
    }
}

/// w^T a w - 2 b^T w for the sparse weights `w`: the least-squares error up to a constant.
pub fn quadratic_objective(a: &DMatrix<f64>, b: &DVector<f64>, w: &[(usize, f64)]) -> f64 {
    w.iter().map(|&(p, wp)| wp * (w.iter().map(|&(q, wq)| a[(p, q)] * wq).sum::<f64>() - 2.0 * b[p])).sum()
}

/// Whether the weights `w` (positive, summing to one) minimise w^T a w - 2 b^T w over the whole
/// simplex of the candidates, not only on their support: the KKT conditions of that convex
/// problem, r = a w - b equal on the support (it is the support's sum-to-one solution) and no
/// smaller off it (adding any other candidate would not lower the objective). Then no swap of
/// the sparse problem can do better, since its feasible set lies inside the simplex, and the
/// swap search is skipped. Exact in exact arithmetic; where candidates move almost alike, the
/// support's solves round at about 3e-11 of the objective's scale, and a swap the search would
/// take for such a gain is skipped too (35 vertex solves in one fit of Fox, whose 1,728 vertices
/// are solved once per alternation).
fn minimises_over_the_simplex(a: &DMatrix<f64>, b: &DVector<f64>, w: &[(usize, f64)]) -> bool {
    let r = |i: usize| w.iter().map(|&(j, wj)| a[(i, j)] * wj).sum::<f64>() - b[i];
    let Some(&(first, _)) = w.first() else { return false };
    let on_support = r(first);
    w.iter().all(|&(_, wj)| wj > 0.0) && (0..a.nrows()).filter(|i| !w.iter().any(|p| p.0 == *i)).all(|i| r(i) >= on_support)
}

/// `simplex_least_squares`, then a local search over which `k` candidates are active: dropping
/// the smallest weight first is greedy and can keep a bone that only stands in for a better one
/// (a 1 % influence of the wrong joint), so every swap of an active bone for an inactive one is
/// tried, the best improvement taken, until none improves. Weights that already minimise over
/// the whole simplex of the candidates (`minimises_over_the_simplex`) need no search.
///
/// A swap's support is the active set less one bone plus one candidate, so each round inverts
/// the active set's KKT matrix once, borders it with each candidate (`Bordered`) and reads every
/// swap off the bordered inverse: its sum-to-one solution, and each drop of a negative weight
/// after it, is a rank-one correction (O(k)). Only a singular system or a vanishing pivot is
/// solved afresh (`simplex_least_squares_from`, which the corrections reproduce).
pub fn sparse_simplex_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, k: usize) -> Vec<(usize, f64)> {
    let c = a.nrows();
    let mut best = simplex_least_squares(a, b, k);
    if c <= k || best.len() < k || minimises_over_the_simplex(a, b, &best) {
        return best;
    }
    let mut best_value = quadratic_objective(a, b, &best);
    let scale = (0..c).map(|i| a[(i, i)].abs()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let (tolerance, rounding) = (1e-12 * scale, 1e-13 * scale);
    for _round in 0..k {
        let active: Vec<usize> = best.iter().map(|p| p.0).collect();
        let kkt = ActiveKkt::new(a, b, &active);
        let mut improved: Option<(Vec<(usize, f64)>, f64)> = None;
        for incoming in (0..c).filter(|i| !active.contains(i)) {
            let bordered = kkt.as_ref().and_then(|kkt| kkt.border(incoming, scale));
            // Every swap bringing `incoming` in has its support inside active + incoming, so the
            // sum-to-one optimum there with signs free bounds them all from below: where that
            // bound cannot beat the bar, the k swaps are skipped.
            let bar = improved.as_ref().map_or(best_value, |x| x.1);
            if bordered.as_ref().is_some_and(|x| x.value >= bar - tolerance + rounding) {
                continue;
            }
            for out in 0..active.len() {
                let bar = improved.as_ref().map_or(best_value, |x| x.1);
                let swapped = bordered.as_ref().map_or(Swap::VanishingPivot, |x| x.swap(out, bar - tolerance + rounding));
                let (w, value) = match swapped {
                    Swap::Solved(w, value) => (w, value),
                    Swap::CannotBeat => continue,
                    Swap::VanishingPivot => {
                        let mut subset = active.clone();
                        subset[out] = incoming;
                        let w = simplex_least_squares_from(a, b, subset, k);
                        let value = quadratic_objective(a, b, &w);
                        (w, value)
                    }
                };
                if value < bar - tolerance {
                    improved = Some((w, value));
                }
            }
        }
        match improved {
            Some((w, value)) => {
                best = w;
                best_value = value;
            }
            None => break,
        }
    }
    best
}

/// The sum-to-one problem on an active support S (n bones): the inverse P of its KKT matrix
/// (`kkt_entry`; n + 1 square, symmetric, index n the multiplier's) and its solution.
struct ActiveKkt<'s> {
    a: &'s DMatrix<f64>,
    b: &'s DVector<f64>,
    support: &'s [usize],
    /// P, row-major.
    inverse: Square,
    /// [w_S; lambda] = P [b_S; 1].
    solution: Entries,
}

/// `ActiveKkt` bordered with one more candidate: the sum-to-one solution on S + incoming (signs
/// free) and what is needed to drop any bone of S from it.
struct Bordered<'k, 's> {
    kkt: &'k ActiveKkt<'s>,
    incoming: usize,
    /// P u, u = [A_S,incoming; 1] the new column; s = a_ii - u^T P u its Schur complement.
    pu: Entries,
    schur: f64,
    /// [w_S; lambda; w_incoming].
    solution: Entries,
    /// -lambda - b^T w: the objective w^T a w - 2 b^T w of a sum-to-one KKT solution.
    value: f64,
}

/// The product of the row-major `m x m` matrix `p` with `x`.
fn product(p: &[f64], x: &[f64]) -> Entries {
    p.chunks_exact(x.len()).map(|row| row.iter().zip(x).map(|(r, y)| r * y).sum()).collect()
}

impl<'s> ActiveKkt<'s> {
    fn new(a: &'s DMatrix<f64>, b: &'s DVector<f64>, support: &'s [usize]) -> Option<Self> {
        let m = support.len() + 1;
        let inverse = Self::kkt_inverse(a, support).or_else(|| {
            let general = DMatrix::from_fn(m, m, |i, l| kkt_entry(a, support, i, l)).try_inverse()?;
            Some((0..m * m).map(|x| general[(x / m, x % m)]).collect())
        })?;
        let rhs: Entries = (0..m).map(|i| kkt_rhs(b, support, i)).collect();
        let solution = product(&inverse, &rhs);
        Some(ActiveKkt { a, b, support, inverse, solution })
    }

    /// Rows (and columns) of the KKT system: the support's bones and the multiplier.
    fn size(&self) -> usize {
        self.support.len() + 1
    }

    /// Column `i` of P into `out`.
    fn column(&self, i: usize, out: &mut Entries) {
        let m = self.size();
        out.clear();
        out.extend((0..m).map(|r| self.inverse[r * m + i]));
    }

    /// The KKT inverse from the Cholesky factor of A_SS (positive definite with the solve's ridge,
    /// half the work of a general inverse): with g = A^-1 1 and s = 1^T g, it is
    /// [[A^-1 - g g^T / s, g / s], [g^T / s, -1 / s]]. None when A_SS is not numerically positive
    /// definite (the caller inverts the KKT matrix itself then).
    fn kkt_inverse(a: &DMatrix<f64>, support: &[usize]) -> Option<Square> {
        let n = support.len();
        let mut a_inverse: Square = (0..n * n).map(|x| a[(support[x / n], support[x % n])]).collect();
        if !invert_positive_definite(&mut a_inverse, n) {
            return None;
        }
        let g: Entries = a_inverse.chunks_exact(n.max(1)).take(n).map(|row| row.iter().sum()).collect();
        let s: f64 = g.iter().sum();
        if !(s.abs() > 0.0) || !s.is_finite() {
            return None;
        }
        let m = n + 1;
        Some(
            (0..m * m)
                .map(|x| match (x / m, x % m) {
                    (i, l) if i < n && l < n => a_inverse[i * n + l] - g[i] * g[l] / s,
                    (i, _) if i < n => g[i] / s,
                    (_, l) if l < n => g[l] / s,
                    _ => -1.0 / s,
                })
                .collect(),
        )
    }

    /// The problem on S + `incoming` by block elimination of the new row and column; None where
    /// the candidate adds (numerically) nothing to S, i.e. its Schur complement vanishes.
    fn border(&self, incoming: usize, scale: f64) -> Option<Bordered<'_, 's>> {
        let (a, b, n) = (self.a, self.b, self.support.len());
        let u: Entries = (0..=n).map(|i| if i < n { a[(self.support[i], incoming)] } else { 1.0 }).collect();
        let pu = product(&self.inverse, &u);
        let schur = a[(incoming, incoming)] - u.iter().zip(&pu).map(|(x, y)| x * y).sum::<f64>();
        if !(schur.abs() > 1e-13 * scale) {
            return None;
        }
        let t = (b[incoming] - u.iter().zip(&self.solution).map(|(x, z)| x * z).sum::<f64>()) / schur;
        let mut solution: Entries = self.solution.iter().zip(&pu).map(|(z, q)| z - q * t).collect();
        solution.push(t);
        let on_support: f64 = self.support.iter().zip(&solution).map(|(&p, w)| b[p] * w).sum();
        let value = -solution[n] - on_support - b[incoming] * t;
        Some(Bordered { kkt: self, incoming, pu, schur, solution, value }).filter(|x| x.value.is_finite())
    }
}

impl Bordered<'_, '_> {
    /// Column `i` of the bordered inverse (i < n a bone of S, n + 1 the incoming one) into `out`.
    fn column(&self, i: usize, out: &mut Entries) {
        let m = self.kkt.size();
        out.clear();
        if i == m {
            out.extend(self.pu.iter().map(|q| -q / self.schur));
            out.push(1.0 / self.schur);
            return;
        }
        out.extend((0..m).map(|r| self.kkt.inverse[r * m + i] + self.pu[r] * self.pu[i] / self.schur));
        out.push(-self.pu[i] / self.schur);
    }

    /// The swap of the bone at `out` of S for the incoming one, as `simplex_least_squares_from`
    /// solves it: the sum-to-one solution on its support, then while a weight is negative the
    /// most negative dropped and the rest solved again. Each drop pins a weight at zero by a
    /// rank-one correction of the bordered inverse. A drop only raises the objective, so once
    /// the signs-free value reaches `cannot_beat` the swap is given up (`Swap::CannotBeat`).
    fn swap(&self, out: usize, cannot_beat: f64) -> Swap {
        let n = self.kkt.support.len();
        let bone = |i: usize| if i == n + 1 { self.incoming } else { self.kkt.support[i] };
        let b = self.kkt.b;
        let mut solution = self.solution.clone();
        let mut pins = Pins::new(n + 2);
        let mut remaining: Indices = (0..n).filter(|&i| i != out).chain([n + 1]).collect();
        let mut column = Entries::new();
        let mut drop = out;
        loop {
            self.column(drop, &mut column);
            if pins.pin(&mut column, drop, &mut solution).is_none() {
                return Swap::VanishingPivot;
            }
            let value = -solution[n] - remaining.iter().map(|&i| b[bone(i)] * solution[i]).sum::<f64>();
            if value >= cannot_beat {
                return Swap::CannotBeat;
            }
            if remaining.len() == 1 {
                let p = bone(remaining[0]);
                return Swap::Solved(vec![(p, 1.0)], quadratic_objective(self.kkt.a, b, &[(p, 1.0)]));
            }
            let Some(&most_negative) = remaining.iter().min_by(|&&p, &&q| solution[p].total_cmp(&solution[q])) else {
                return Swap::VanishingPivot;
            };
            if !(solution[most_negative] < 0.0) {
                let pairs: Vec<(usize, f64)> = remaining.iter().map(|&i| (bone(i), solution[i])).collect();
                return if value.is_finite() && pairs.iter().all(|p| p.1.is_finite()) { Swap::Solved(pairs, value) } else { Swap::VanishingPivot };
            }
            remaining.retain(|i| *i != most_negative);
            drop = most_negative;
        }
    }
}

/// What `Bordered::swap` found.
enum Swap {
    /// The swap's weights and objective.
    Solved(Vec<(usize, f64)>, f64),
    /// Its objective would not beat the bar it was given.
    CannotBeat,
    /// A pivot vanished: the swap's support is solved afresh instead.
    VanishingPivot,
}

/// Dense `influences` slots per vertex, heaviest first, renormalised to sum to one in f32.
pub fn pack(per_vertex: &[Vec<(u32, f32)>], influences: usize) -> SkinWeights {
    let mut joint_indices = vec![0u32; per_vertex.len() * influences];
    let mut weights = vec![0f32; per_vertex.len() * influences];
    for (v, pairs) in per_vertex.iter().enumerate() {
        let sum: f32 = pairs.iter().take(influences).map(|p| p.1).sum();
        for (s, &(j, w)) in pairs.iter().take(influences).enumerate() {
            joint_indices[v * influences + s] = j;
            weights[v * influences + s] = if sum > 0.0 { w / sum } else { 0.0 };
        }
        if sum <= 0.0 {
            // A vertex must be skinned by something: its first candidate at full weight.
            joint_indices[v * influences] = pairs.first().map_or(0, |p| p.0);
            weights[v * influences] = 1.0;
        }
    }
    SkinWeights { influences, joint_indices, weights }
}

/// The bones with non-zero weight on each vertex.
pub fn bones_of(weights: &SkinWeights) -> Vec<Vec<u32>> {
    (0..weights.vertex_count())
        .map(|v| weights.of_vertex(v).filter(|p| p.1 > 0.0).map(|p| p.0 as u32).collect())
        .collect()
}

/// The heaviest bone of each vertex.
pub fn dominant_bone(weights: &SkinWeights) -> Vec<usize> {
    (0..weights.vertex_count())
        .map(|v| weights.of_vertex(v).max_by(|p, q| p.1.total_cmp(&q.1).then(q.0.cmp(&p.0))).map_or(0, |p| p.0))
        .collect()
}

/// Frames the dual-quaternion weight refit looks at (evenly spaced over the fitted frames).
const DQ_REFIT_FRAMES: usize = 96;

/// Weights refitted under dual-quaternion skinning: the linear-blend solve's weights are optimal
/// for blended matrices, not for blended rigid motions. Per vertex, on its own support, a few
/// damped Gauss-Newton steps on the weights against the frames (numerical derivatives), kept
/// only where they lower the vertex's error. Dual-quaternion blending normalises the blend, so
/// the weights' scale is free: they are clamped at 0 and renormalised to sum to one after each
/// step. `motions` holds `bones` skinning matrices per frame.
pub fn refit_dual_quaternion(samples: &Samples, weights: &SkinWeights, motions: &[Matrix3x4<f64>], bones: usize) -> SkinWeights {
    let stride = samples.frames.len().div_ceil(DQ_REFIT_FRAMES).max(1);
    let frames: Vec<usize> = (0..samples.frames.len()).step_by(stride).collect();
    let joints: Vec<JointSkinning> = frames
        .iter()
        .map(|&f| {
            let matrices: Vec<Transform> = motions[f * bones..(f + 1) * bones]
                .iter()
                .map(|m| {
                    let mut t = Transform::identity();
                    t.fixed_view_mut::<3, 4>(0, 0).copy_from(m);
                    t
                })
                .collect();
            JointSkinning::new(&matrices, SkinningMethod::DualQuaternion)
        })
        .collect();
    let per_vertex: Vec<Vec<(u32, f32)>> = (0..samples.vertex_count())
        .into_par_iter()
        .map(|v| {
            let support: Vec<(usize, f32)> = weights.of_vertex(v).filter(|&(_, w)| w > 0.0).collect();
            let mut w: Vec<f64> = support.iter().map(|&(_, x)| x as f64).collect();
            if support.len() > 1 {
                let ids: Vec<usize> = support.iter().map(|&(j, _)| j).collect();
                let residuals = |w: &[f64]| -> Vec<f64> {
                    let influences = ids.iter().zip(w).map(|(&j, &x)| (j, x as f32));
                    frames
                        .iter()
                        .zip(&joints)
                        .flat_map(|(&f, joint)| {
                            let x = joint.blend(influences.clone()).apply(samples.rest[v]);
                            let target = samples.frames[f][v];
                            [x.x - target[0] as f64, x.y - target[1] as f64, x.z - target[2] as f64]
                        })
                        .collect()
                };
                let mut r = residuals(&w);
                let mut energy: f64 = r.iter().map(|x| x * x).sum();
                let mut lambda: f64 = 1e-3;
                for _ in 0..4 {
                    let h = 1e-4;
                    let columns: Vec<Vec<f64>> = (0..w.len())
                        .map(|k| {
                            let mut moved = w.clone();
                            moved[k] += h;
                            residuals(&moved).iter().zip(&r).map(|(a, b)| (a - b) / h).collect()
                        })
                        .collect();
                    let k = w.len();
                    let normal = DMatrix::from_fn(k, k, |a, b| columns[a].iter().zip(&columns[b]).map(|(x, y)| x * y).sum());
                    let grad = DVector::from_fn(k, |a, _| columns[a].iter().zip(&r).map(|(x, y)| x * y).sum());
                    let mut improved = false;
                    for _ in 0..4 {
                        let mut damped = normal.clone();
                        for i in 0..k {
                            damped[(i, i)] += lambda * (normal[(i, i)] + 1e-12);
                        }
                        let Some(step): Option<DVector<f64>> = damped.cholesky().map(|c| c.solve(&(-&grad))) else {
                            lambda *= 10.0;
                            continue;
                        };
                        let mut trial: Vec<f64> = w.iter().zip(step.iter()).map(|(a, d)| (a + d).max(0.0f64)).collect();
                        let sum: f64 = trial.iter().sum();
                        if !(sum > 0.0) {
                            lambda *= 10.0;
                            continue;
                        }
                        trial.iter_mut().for_each(|x| *x /= sum);
                        let trial_r = residuals(&trial);
                        let e: f64 = trial_r.iter().map(|x| x * x).sum();
                        if e < energy {
                            (w, r, energy) = (trial, trial_r, e);
                            lambda = (lambda / 3.0).max(1e-9);
                            improved = true;
                            break;
                        }
                        lambda *= 4.0;
                    }
                    if !improved {
                        break;
                    }
                }
            }
            support.iter().zip(&w).map(|(&(j, _), &x)| (j as u32, x as f32)).collect()
        })
        .collect();
    pack(&per_vertex, weights.influences)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed-seed stream of uniform numbers in [-0.5, 0.5) (a 64-bit LCG's top 53 bits).
    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        }
    }

    /// Normal equations (a, b) of `c` candidate bones moving much alike (a shared motion over
    /// `rows` coordinates plus a little of their own) and a target mixing them by `mix(i, next)`
    /// plus noise.
    fn alike_bones(next: &mut dyn FnMut() -> f64, rows: usize, c: usize, mix: impl Fn(usize, &mut dyn FnMut() -> f64) -> f64) -> (DMatrix<f64>, DVector<f64>) {
        let shared: Vec<f64> = (0..rows).map(|_| next()).collect();
        let m = DMatrix::from_fn(rows, c, |r, _| shared[r] + 0.3 * next());
        let mix: Vec<f64> = (0..c).map(|i| mix(i, &mut *next)).collect();
        let y = DVector::from_fn(rows, |r, _| (0..c).map(|i| mix[i] * m[(r, i)]).sum::<f64>() + 0.05 * next());
        (m.transpose() * &m, m.transpose() * y)
    }

    #[test]
    fn candidates_gather_the_bones_of_the_two_ring_and_the_tree_neighbours() {
        // A path of six vertices 0 - 1 - 2 - 3 - 4 - 5, vertex v on bone v; bones 0 -> 1 -> ... -> 5.
        let neighbours: Vec<Vec<u32>> = (0..6u32).map(|v| [v.checked_sub(1), (v < 5).then_some(v + 1)].into_iter().flatten().collect()).collect();
        let rings = VertexRings::new(&neighbours, 2);
        assert_eq!(rings.of(2), &[0, 1, 3, 4]);
        assert_eq!(rings.of(0), &[1, 2]);
        let own: Vec<Vec<u32>> = (0..6u32).map(|v| vec![v]).collect();
        let parents: Vec<Option<usize>> = (0..6).map(|j: usize| j.checked_sub(1)).collect();
        let candidates = candidate_bones(&own, &rings, &parents);
        assert_eq!(candidates[2], vec![0, 1, 2, 3, 4]);
        // Vertex 0's ring reaches bones 1 and 2; its bone's child (1) adds nothing new.
        assert_eq!(candidates[0], vec![0, 1, 2]);
        // A far tree neighbour joins: vertex 5 on bone 0 has bone 0's child 1 beyond its ring.
        let mut own = own;
        own[5] = vec![0];
        assert_eq!(candidate_bones(&own, &rings, &parents)[5], vec![0, 1, 3, 4]);
    }

    #[test]
    fn the_cholesky_inverse_is_the_inverse_and_refuses_what_is_not_positive_definite() {
        let mut next = uniform(3);
        for n in 1..=6 {
            let g = DMatrix::from_fn(n, n + 2, |_, _| next());
            let m = &g * g.transpose() + DMatrix::identity(n, n) * 1e-3;
            let mut inverse: Vec<f64> = (0..n * n).map(|x| m[(x / n, x % n)]).collect();
            assert!(invert_positive_definite(&mut inverse, n));
            let want = m.clone().try_inverse().expect("invertible");
            let off = (0..n * n).map(|x| (inverse[x] - want[(x / n, x % n)]).abs()).fold(0.0, f64::max);
            assert!(off < 1e-9 * want.norm(), "n {n}: off by {off}");
            // A negative diagonal entry: not positive definite, whatever the rest.
            let mut entries: Vec<f64> = (0..n * n).map(|x| m[(x / n, x % n)]).collect();
            entries[n * n - 1] = -1.0;
            assert!(!invert_positive_definite(&mut entries, n), "n {n}: an indefinite matrix inverted");
        }
    }

    #[test]
    fn a_support_whose_block_is_singular_is_solved_through_the_general_inverse() {
        // Bone 1 has no moment at the vertex (a zero row and column of A, without the solve's
        // ridge): A_SS on {0, 1} is singular, so it has no Cholesky factor, but the sum-to-one
        // KKT system is regular. That is the fallback's case.
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.0]);
        let b = DVector::from_row_slice(&[1.5, 0.0]);
        let support = [0usize, 1];
        assert!(ActiveKkt::kkt_inverse(&a, &support).is_none(), "A_SS has a zero pivot: no Cholesky inverse");
        let kkt = ActiveKkt::new(&a, &b, &support).expect("the KKT system is regular");
        let fresh = sum_to_one_least_squares(&a, &b, &support).expect("regular");
        for (i, w) in fresh.iter().enumerate() {
            assert!((kkt.solution[i] - w).abs() < 1e-12, "weight {i}: {} against {w}", kkt.solution[i]);
        }
        // min 2 w0^2 - 3 w0 with w0 + w1 = 1 (bone 1 costs nothing): w0 = 3/4.
        assert!((fresh[0] - 0.75).abs() < 1e-12 && (fresh[1] - 0.25).abs() < 1e-12, "{fresh:?}");
    }

    #[test]
    fn every_swap_read_off_the_bordered_inverse_is_the_fresh_solve_of_its_support() {
        // Normal equations of 9 candidate bones moving much alike (a shared motion plus a little
        // of their own) and a target they cannot reach with non-negative weights, so that swaps
        // often leave negative weights to drop: each swap of the bordered inverse against
        // `simplex_least_squares_from` on the same support.
        let mut next = uniform(7);
        let (c, rows, k) = (9usize, 30usize, 4usize);
        let (mut compared, mut with_drops) = (0, 0);
        for _ in 0..60 {
            // A target outside the cone of the bones (a negative share of two of them).
            let mix = [0.5, 0.4, -0.3, 0.3, 0.5, -0.4, 0.0, 0.0, 0.0];
            let (a, b) = alike_bones(&mut next, rows, c, |i, _| mix[i]);
            let scale = (0..c).map(|i| a[(i, i)]).fold(0.0, f64::max);
            let active: Vec<usize> = (0..k).collect();
            let kkt = ActiveKkt::new(&a, &b, &active).expect("a positive definite system");
            for incoming in k..c {
                let Some(bordered) = kkt.border(incoming, scale) else { continue };
                for out in 0..k {
                    let Swap::Solved(got, value) = bordered.swap(out, f64::INFINITY) else { panic!("no vanishing pivot, and no bar to beat") };
                    let mut subset = active.clone();
                    subset[out] = incoming;
                    let mut want = simplex_least_squares_from(&a, &b, subset, k);
                    let mut got_sorted = got.clone();
                    got_sorted.sort_by_key(|p| p.0);
                    want.sort_by_key(|p| p.0);
                    assert_eq!(got_sorted.iter().map(|p| p.0).collect::<Vec<_>>(), want.iter().map(|p| p.0).collect::<Vec<_>>());
                    for (g, w) in got_sorted.iter().zip(&want) {
                        assert!((g.1 - w.1).abs() < 1e-9, "weight of bone {}: {} against {}", g.0, g.1, w.1);
                    }
                    let objective = quadratic_objective(&a, &b, &want);
                    assert!((value - objective).abs() < 1e-9 * scale, "objective {value} against {objective}");
                    // Given up exactly when the swap cannot beat the bar: below its objective it
                    // is, above it the same swap comes back.
                    let margin = 1e-6 * scale;
                    assert!(matches!(bordered.swap(out, objective - margin), Swap::CannotBeat), "a bar below the swap's objective {objective}");
                    let Swap::Solved(_, above) = bordered.swap(out, objective + margin) else { panic!("a bar above the swap's objective {objective}") };
                    assert!((above - value).abs() < 1e-12 * scale);
                    compared += 1;
                    with_drops += usize::from(want.len() < k);
                }
            }
        }
        // 1,200 swaps, 1,079 of them with drops, when written.
        assert!(compared > 1000 && with_drops > 500, "{compared} swaps compared, {with_drops} with drops");
    }

    #[test]
    fn the_pinned_greedy_pass_drops_what_fresh_solves_drop() {
        // 12 candidates of bones moving much alike, targets inside and outside their cone: the
        // greedy pass by pinned corrections against the one solving every smaller system afresh.
        let mut next = uniform(11);
        let (c, rows, k) = (12usize, 40usize, 4usize);
        let mut below_k = 0;
        for case in 0..300 {
            let (a, b) = alike_bones(&mut next, rows, c, |_, next| next() * 1.5);
            let mut got = simplex_least_squares(&a, &b, k);
            let mut want = simplex_least_squares_from(&a, &b, (0..c).collect(), k);
            got.sort_by_key(|p| p.0);
            want.sort_by_key(|p| p.0);
            assert_eq!(got.iter().map(|p| p.0).collect::<Vec<_>>(), want.iter().map(|p| p.0).collect::<Vec<_>>(), "case {case}");
            for (g, w) in got.iter().zip(&want) {
                assert!((g.1 - w.1).abs() < 1e-12, "case {case}, bone {}: {} against {}", g.0, g.1, w.1);
                assert!(g.1 >= 0.0);
            }
            below_k += usize::from(want.len() < k);
        }
        assert!(below_k > 10, "only {below_k} cases end below {k} bones: the cases do not test the negative drops");
    }

    #[test]
    fn weights_minimising_over_the_simplex_are_the_sparse_problems_global_optimum() {
        // 8 candidates, k = 4, targets mostly inside the cone of a few bones (the certificate's
        // case) and some outside it: wherever the certificate holds, no support of at most k
        // bones does better (every support enumerated), and where the search improves on the
        // greedy pass the certificate never held.
        let mut next = uniform(5);
        let (c, rows, k) = (8usize, 30usize, 4usize);
        let (mut certified, mut improved) = (0, 0);
        for case in 0..200 {
            let (a, b) = alike_bones(&mut next, rows, c, |i, next| if i < 4 { 0.25 + 0.2 * next() } else { 0.6 * next() });
            let scale = (0..c).map(|i| a[(i, i)]).fold(0.0, f64::max);
            let greedy = simplex_least_squares(&a, &b, k);
            let mut optimum = f64::INFINITY;
            for mask in 1u32..(1 << c) {
                let support: Vec<usize> = (0..c).filter(|i| mask & (1 << i) != 0).collect();
                if support.len() > k {
                    continue;
                }
                let Some(w) = sum_to_one_least_squares(&a, &b, &support) else { continue };
                if w.iter().all(|&x| x >= 0.0) {
                    let pairs: Vec<(usize, f64)> = support.iter().copied().zip(w).collect();
                    optimum = optimum.min(quadratic_objective(&a, &b, &pairs));
                }
            }
            let greedy_value = quadratic_objective(&a, &b, &greedy);
            if greedy.len() == k && minimises_over_the_simplex(&a, &b, &greedy) {
                certified += 1;
                assert!(greedy_value <= optimum + 1e-12 * scale, "case {case}: certified at {greedy_value}, a support reaches {optimum}");
            }
            let searched = quadratic_objective(&a, &b, &sparse_simplex_least_squares(&a, &b, k));
            if searched < greedy_value - 1e-12 * scale {
                improved += 1;
                assert!(!minimises_over_the_simplex(&a, &b, &greedy), "case {case}: certified, yet the search improved it");
            }
        }
        assert!(certified > 20 && improved > 0, "{certified} certified, {improved} improved by the search: the cases test too little");
    }
}
