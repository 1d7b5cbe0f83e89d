//! Skin weights: per vertex, non-negative, summing to one, at most K influences, least squares over
//! all frames against given bone motions, pulled towards the average of the vertex's mesh neighbours.
//! Each vertex solves a small quadratic program over its candidate bones by an active set.

use nalgebra::{DMatrix, DVector, Matrix3x4, Matrix4, Vector4};
use rayon::prelude::*;

use crate::math::skinning::JointSkinning;
use crate::model::{SkinWeights, SkinningMethod, Transform};
use crate::rig::{point, Samples};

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

/// Candidate bones of each vertex: its own bone(s), the bones of vertices up to `rings` edges away,
/// and the tree neighbours (parent, children) of its own bone.
pub fn candidate_bones(
    own: &[Vec<u32>],
    neighbours: &[Vec<u32>],
    parents: &[Option<usize>],
    rings: usize,
) -> Vec<Vec<u32>> {
    let mut children = vec![Vec::new(); parents.len()];
    for (j, p) in parents.iter().enumerate() {
        if let Some(p) = p {
            children[*p].push(j as u32);
        }
    }
    (0..own.len())
        .into_par_iter()
        .map(|v| {
            let mut set: Vec<u32> = own[v].clone();
            let mut frontier = vec![v as u32];
            let mut visited = vec![v as u32];
            for _ in 0..rings {
                let mut next = Vec::new();
                for &u in &frontier {
                    for &n in &neighbours[u as usize] {
                        if !visited.contains(&n) {
                            visited.push(n);
                            next.push(n);
                            set.extend_from_slice(&own[n as usize]);
                        }
                    }
                }
                frontier = next;
            }
            for &b in &own[v] {
                if let Some(p) = parents.get(b as usize).copied().flatten() {
                    set.push(p as u32);
                }
                if let Some(ch) = children.get(b as usize) {
                    set.extend_from_slice(ch);
                }
            }
            set.sort_unstable();
            set.dedup();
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
    // once, so a vertex costs one pass over its frames per candidate rather than per pair.
    let moments: Vec<Matrix4<f64>> = (0..bone_count * bone_count)
        .into_par_iter()
        .map(|pair| {
            let (i, l) = (pair / bone_count, pair % bone_count);
            (0..frames).map(|f| motions[f * bone_count + i].transpose() * motions[f * bone_count + l]).sum()
        })
        .collect();
    let moment = |i: u32, l: u32| &moments[i as usize * bone_count + l as usize];
    const RANKING_FRAMES: usize = 24;
    let ranking_frames: Vec<usize> = (0..frames.min(RANKING_FRAMES)).map(|i| i * frames / frames.min(RANKING_FRAMES).max(1)).collect();
    let per_vertex: Vec<Vec<(u32, f32)>> = (0..samples.vertex_count())
        .into_par_iter()
        .map(|v| {
            let mut cands: Vec<u32> = candidates[v].iter().copied().filter(|&j| (j as usize) < bone_count).collect();
            if cands.is_empty() {
                cands.push(0);
            }
            let x = samples.rest[v];
            let xh = Vector4::new(x.x, x.y, x.z, 1.0);
            if options.distant_candidates > 0 && cands.len() < bone_count {
                let frame_of = |f: usize| point(&samples.frames[f][v]);
                let single_fit = |j: usize| ranking_frames.iter().map(|&f| (motions[f * bone_count + j] * xh - frame_of(f)).norm_squared()).sum::<f64>();
                let mut others: Vec<(f64, u32)> =
                    (0..bone_count as u32).filter(|j| !cands.contains(j)).map(|j| (single_fit(j as usize), j)).collect();
                others.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                cands.extend(others.iter().take(options.distant_candidates).map(|o| o.1));
                cands.sort_unstable();
            }
            // sum_f M_fj^T y_f for each candidate j: b_j = its dot with x.
            let pulled: Vec<Vector4<f64>> = cands
                .iter()
                .map(|&j| samples.frames.iter().enumerate().map(|(f, fr)| motions[f * bone_count + j as usize].transpose() * point(&fr[v])).sum())
                .collect();
            let mut b_all: Vec<f64> = pulled.iter().map(|g| g.dot(&xh)).collect();
            // Keep the candidates whose single-bone fit is best when there are too many (the
            // fit's error less the vertex's own sum_f |y_f|^2, the same for every candidate).
            if cands.len() > options.max_candidates.max(k) {
                let mut fit: Vec<(f64, usize)> =
                    (0..cands.len()).map(|i| (xh.dot(&(moment(cands[i], cands[i]) * xh)) - 2.0 * b_all[i], i)).collect();
                fit.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let mut keep: Vec<usize> = fit[..options.max_candidates.max(k)].iter().map(|p| p.1).collect();
                keep.sort_unstable();
                b_all = keep.iter().map(|&i| b_all[i]).collect();
                cands = keep.iter().map(|&i| cands[i]).collect();
            }
            let c = cands.len();
            let mut a = DMatrix::<f64>::zeros(c, c);
            let mut b = DVector::<f64>::from_vec(b_all);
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
            if lambda > 0.0 && dense_previous(v, &mut prior, &cands) {
                for i in 0..c {
                    a[(i, i)] += lambda;
                    b[i] += lambda * prior[i];
                }
            }
            let w = sparse_simplex_least_squares(&a, &b, k);
            let mut out: Vec<(u32, f32)> = w.into_iter().filter(|p| p.1 > 0.0).map(|(i, w)| (cands[i], w as f32)).collect();
            out.sort_by(|p, q| q.1.total_cmp(&p.1).then(p.0.cmp(&q.0)));
            out
        })
        .collect();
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
    let n = support.len();
    for (i, &p) in support.iter().enumerate() {
        let row = &mut system[i * (m + 1)..(i + 1) * (m + 1)];
        for (l, &q) in support.iter().enumerate() {
            row[l] = a[(p, q)];
        }
        row[n] = 1.0;
        row[m] = b[p];
    }
    let last = &mut system[n * (m + 1)..];
    last[..n].iter_mut().for_each(|x| *x = 1.0);
    last[n] = 0.0;
    last[m] = 1.0;
    solve_augmented(system, m)?;
    let w: Vec<f64> = (0..n).map(|i| system[i * (m + 1) + m]).collect();
    w.iter().all(|x| x.is_finite()).then_some(w)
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
pub fn simplex_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, k: usize) -> Vec<(usize, f64)> {
    simplex_least_squares_from(a, b, (0..a.nrows()).collect(), k)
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

/// `simplex_least_squares`, then a local search over which `k` candidates are active: dropping
/// the smallest weight first is greedy and can keep a bone that only stands in for a better one
/// (a 1 % influence of the wrong joint), so every swap of an active bone for an inactive one is
/// tried, the best improvement taken, until none improves.
pub fn sparse_simplex_least_squares(a: &DMatrix<f64>, b: &DVector<f64>, k: usize) -> Vec<(usize, f64)> {
    let c = a.nrows();
    let mut best = simplex_least_squares(a, b, k);
    if c <= k || best.len() < k {
        return best;
    }
    let mut best_value = quadratic_objective(a, b, &best);
    let scale = (0..c).map(|i| a[(i, i)].abs()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    for _round in 0..k {
        let active: Vec<usize> = best.iter().map(|p| p.0).collect();
        let mut improved: Option<(Vec<(usize, f64)>, f64)> = None;
        for incoming in (0..c).filter(|i| !active.contains(i)) {
            for out in 0..active.len() {
                let mut subset = active.clone();
                subset[out] = incoming;
                let w = simplex_least_squares_from(a, b, subset, k);
                let value = quadratic_objective(a, b, &w);
                let bar = improved.as_ref().map_or(best_value, |x| x.1);
                if value < bar - 1e-12 * scale {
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
