//! Motion segmentation: vertices grouped into near-rigid clusters, each following one rigid motion
//! per frame. Starts from one cluster and splits the worst-fitting one (seeded at its worst vertex,
//! after Le and Deng's SSDR initialisation) until the bone count or the target error is reached;
//! after each split a few reassignment passes let boundaries settle.

use nalgebra::Vector3;
use rayon::prelude::*;

use crate::rig::rigid::{RigidFitSums, RigidMotion};
use crate::rig::{point, Samples};

#[derive(Debug, Clone)]
pub struct ClusterOptions {
    /// Number of clusters wanted (the maximum when a target error is given).
    pub max_clusters: usize,
    /// Stop splitting once the RMS vertex error (in scene units) is at or below this.
    pub target_rms: Option<f64>,
    /// Reassignment passes after each split.
    pub passes: usize,
}

#[derive(Debug, Clone)]
pub struct Segmentation {
    /// Cluster of each vertex, 0..cluster_count.
    pub labels: Vec<usize>,
    pub cluster_count: usize,
    /// Rigid motion of each cluster per frame of the samples: entry `f * cluster_count + c`.
    pub motions: Vec<RigidMotion>,
    /// RMS vertex error of the hard assignment, scene units.
    pub rms: f64,
    /// The RMS after each split (and at one cluster), as (cluster count, RMS): the segmentation
    /// with fewer clusters is this one stopped at that count.
    pub rms_by_count: Vec<(usize, f64)>,
}

/// Rigid motion of every cluster in every frame of `samples`, fitted to the cluster's members.
/// A cluster with fewer than three members keeps the identity.
pub fn fit_cluster_motions(samples: &Samples, labels: &[usize], cluster_count: usize) -> Vec<RigidMotion> {
    let mut motions = vec![RigidMotion::identity(); samples.frames.len() * cluster_count];
    refit_clusters(samples, labels, cluster_count, &vec![true; cluster_count], &mut motions);
    motions
}

/// Refits the motions (entry `f * cluster_count + c`) of the clusters marked `changed`; the others,
/// and changed clusters with fewer than three members, keep theirs. A cluster whose members did
/// not change would refit to the same motion, and after a split or a reassignment pass most
/// clusters' members did not.
fn refit_clusters(samples: &Samples, labels: &[usize], cluster_count: usize, changed: &[bool], motions: &mut [RigidMotion]) {
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); cluster_count];
    for (v, &l) in labels.iter().enumerate() {
        if changed[l] {
            members[l].push(v);
        }
    }
    let refitted: Vec<(usize, &[usize])> = members.iter().enumerate().filter(|m| m.1.len() >= 3).map(|(c, m)| (c, m.as_slice())).collect();
    fit_members(samples, &refitted, cluster_count, motions);
}

/// Fits the motion of each `(cluster, members)` in every frame to its members (entry
/// `f * cluster_count + cluster` of `motions`); a fit that fails keeps its entry.
fn fit_members(samples: &Samples, clusters: &[(usize, &[usize])], cluster_count: usize, motions: &mut [RigidMotion]) {
    motions.par_chunks_mut(cluster_count.max(1)).zip(samples.frames.par_iter()).for_each(|(frame_motions, frame)| {
        for &(c, members) in clusters {
            let mut sums = RigidFitSums::new();
            for &v in members {
                sums.add(&samples.rest[v], &point(&frame[v]), 1.0);
            }
            if let Some(motion) = sums.solve() {
                frame_motions[c] = motion;
            }
        }
    });
}

/// The clusters whose members differ between two labellings of the same vertices.
fn changed_clusters(before: &[usize], after: &[usize], cluster_count: usize) -> Vec<bool> {
    let mut changed = vec![false; cluster_count];
    for (&a, &b) in before.iter().zip(after) {
        if a != b {
            changed[a] = true;
            changed[b] = true;
        }
    }
    changed
}

/// The sampled positions of every vertex side by side (vertex-major): the segmentation measures
/// one vertex's trajectory against many motions, which then reads contiguous memory rather than
/// one cache line per frame.
struct Trajectories {
    frames: usize,
    positions: Vec<[f32; 3]>,
}

impl Trajectories {
    fn new(samples: &Samples) -> Self {
        let frames = samples.frames.len();
        let positions = (0..samples.vertex_count()).into_par_iter().flat_map_iter(|v| samples.frames.iter().map(move |frame| frame[v])).collect();
        Trajectories { frames, positions }
    }

    fn of(&self, v: usize) -> &[[f32; 3]] {
        &self.positions[v * self.frames..(v + 1) * self.frames]
    }
}

/// Per-frame motions (entry `f * count + c`) regrouped per cluster (entry `c * frames + f`), so
/// that one cluster's motions over the frames are contiguous.
fn by_cluster(motions: &[RigidMotion], count: usize) -> Vec<RigidMotion> {
    let frames = motions.len() / count.max(1);
    (0..count).flat_map(|c| (0..frames).map(move |f| motions[f * count + c])).collect()
}

/// Per-frame motions of `count - 1` clusters (entry `f * (count - 1) + c`) with an identity motion
/// for a new last cluster on every frame.
fn by_frame_with_new_cluster(motions: &[RigidMotion], count: usize) -> Vec<RigidMotion> {
    motions.chunks(count - 1).flat_map(|frame| frame.iter().copied().chain([RigidMotion::identity()])).collect()
}

/// Squared error of the vertex at rest position `x` with trajectory `trajectory` under one
/// cluster's `motions` (one per frame), summed over the frames.
#[inline]
fn vertex_error(x: &Vector3<f64>, trajectory: &[[f32; 3]], motions: &[RigidMotion]) -> f64 {
    motions.iter().zip(trajectory).map(|(m, y)| (m.apply(x) - point(y)).norm_squared()).sum()
}

/// Segments the vertices of `samples` into near-rigid clusters. `neighbours` (mesh edges) limits
/// where a boundary can move in one pass; vertices without neighbours may join any cluster.
pub fn segment(samples: &Samples, neighbours: &[Vec<u32>], options: &ClusterOptions) -> Segmentation {
    let n = samples.vertex_count();
    let frames = samples.frames.len().max(1);
    let mut labels = vec![0usize; n];
    let mut count = 1usize;
    let trajectories = Trajectories::new(samples);
    let error_of = |grouped: &[RigidMotion], v: usize, c: usize| {
        let per = trajectories.frames;
        vertex_error(&samples.rest[v], trajectories.of(v), &grouped[c * per..(c + 1) * per])
    };
    let mut motions = fit_cluster_motions(samples, &labels, count);
    let mut errors: Vec<f64> = {
        let grouped = by_cluster(&motions, count);
        (0..n).into_par_iter().map(|v| error_of(&grouped, v, 0)).collect()
    };
    let mut unsplittable = vec![false; 1];
    let total = |errors: &[f64]| errors.iter().sum::<f64>();
    let rms_of = |sum: f64| (sum / (n * frames) as f64).sqrt();
    // Splitting stops when the worst cluster's error is a negligible fraction of the motion's
    // scale: a static or rigid animation needs no more bones.
    let scale: f64 = {
        let (lo, hi) = bounds(&samples.rest);
        (hi - lo).norm_squared().max(f64::MIN_POSITIVE)
    };
    let negligible = 1e-14 * scale * (n * frames) as f64;
    let mut rms_by_count = vec![(count, rms_of(total(&errors)))];
    let mut attempts = 0;
    while count < options.max_clusters && attempts < 4 * options.max_clusters {
        attempts += 1;
        if let Some(target) = options.target_rms {
            if rms_of(total(&errors)) <= target {
                break;
            }
        }
        let mut cluster_error = vec![0.0; count];
        for v in 0..n {
            cluster_error[labels[v]] += errors[v];
        }
        let Some(worst) = (0..count)
            .filter(|&c| !unsplittable[c])
            .max_by(|&a, &b| cluster_error[a].total_cmp(&cluster_error[b]).then(b.cmp(&a)))
        else {
            break;
        };
        if cluster_error[worst] <= negligible {
            break;
        }
        match split(samples, &trajectories, &labels, &errors, count, &motions, worst) {
            Some(new_labels) => {
                count += 1;
                unsplittable.push(false);
                unsplittable.iter_mut().for_each(|u| *u = false);
                // The split cluster and the new one change; every other keeps its motion.
                motions = by_frame_with_new_cluster(&motions, count);
                refit_clusters(samples, &new_labels, count, &changed_clusters(&labels, &new_labels, count), &mut motions);
                labels = new_labels;
                for _ in 0..options.passes {
                    let before = labels.clone();
                    let moved = reassign(&by_cluster(&motions, count), &error_of, neighbours, &mut labels, count);
                    let (l, c) = compact(&labels, count);
                    if c != count {
                        labels = l;
                        count = c;
                        unsplittable.truncate(count);
                        motions = fit_cluster_motions(samples, &labels, count);
                    } else {
                        refit_clusters(samples, &labels, count, &changed_clusters(&before, &labels, count), &mut motions);
                    }
                    if moved == 0 {
                        break;
                    }
                }
                let grouped = by_cluster(&motions, count);
                errors = (0..n).into_par_iter().map(|v| error_of(&grouped, v, labels[v])).collect();
                rms_by_count.push((count, rms_of(total(&errors))));
            }
            None => unsplittable[worst] = true,
        }
    }
    let rms = rms_of(total(&errors));
    Segmentation { labels, cluster_count: count, motions, rms, rms_by_count }
}

/// Splits cluster `c`: a new cluster grows from the worst-fitting member's rest-space neighbourhood,
/// then two-way Lloyd passes share the members between the old and the new motion. None when the
/// cluster is too small or the split does not hold (one side ends with fewer than three vertices).
fn split(
    samples: &Samples,
    trajectories: &Trajectories,
    labels: &[usize],
    errors: &[f64],
    count: usize,
    motions: &[RigidMotion],
    c: usize,
) -> Option<Vec<usize>> {
    let members: Vec<usize> = (0..labels.len()).filter(|&v| labels[v] == c).collect();
    if members.len() < 6 {
        return None;
    }
    let seed = *members.iter().max_by(|&&a, &&b| errors[a].total_cmp(&errors[b]).then(b.cmp(&a)))?;
    let mut by_distance: Vec<(f64, usize)> =
        members.iter().map(|&v| ((samples.rest[v] - samples.rest[seed]).norm_squared(), v)).collect();
    by_distance.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let grow = (members.len() / 4).max(3);
    let mut side: Vec<bool> = vec![false; members.len()]; // true: the new cluster
    let index_of = |v: usize| members.binary_search(&v).unwrap_or(0);
    for &(_, v) in &by_distance[..grow] {
        side[index_of(v)] = true;
    }
    let frames = samples.frames.len();
    // The two sides' motions per frame (entry 2f + side, side 1 the new cluster), from the old one.
    let mut by_frame: Vec<RigidMotion> = (0..frames).flat_map(|f| [motions[f * count + c]; 2]).collect();
    for _ in 0..6 {
        let sides: [Vec<usize>; 2] = [false, true].map(|s| members.iter().zip(&side).filter(|m| *m.1 == s).map(|m| *m.0).collect());
        fit_members(samples, &[(0, &sides[0]), (1, &sides[1])], 2, &mut by_frame);
        let grouped = by_cluster(&by_frame, 2);
        let pair = [&grouped[..frames], &grouped[frames..]];
        let new_side: Vec<bool> = members
            .par_iter()
            .map(|&v| {
                let (x, trajectory) = (&samples.rest[v], trajectories.of(v));
                vertex_error(x, trajectory, pair[1]) < vertex_error(x, trajectory, pair[0])
            })
            .collect();
        let changed = new_side != side;
        side = new_side;
        let grown = side.iter().filter(|&&s| s).count();
        if grown < 3 || members.len() - grown < 3 {
            return None;
        }
        if !changed {
            break;
        }
    }
    let mut labels = labels.to_vec();
    for (i, &v) in members.iter().enumerate() {
        if side[i] {
            labels[v] = count;
        }
    }
    Some(labels)
}

/// One reassignment pass: each vertex moves to the cluster, among its own and its neighbours'
/// (any cluster when it has no neighbours), whose motion reproduces its trajectory best
/// (`error_of(grouped, v, c)`, `grouped` the motions per cluster). Returns how many vertices moved.
fn reassign(
    grouped: &[RigidMotion],
    error_of: &(impl Fn(&[RigidMotion], usize, usize) -> f64 + Sync),
    neighbours: &[Vec<u32>],
    labels: &mut [usize],
    count: usize,
) -> usize {
    let current = labels.to_vec();
    let best: Vec<usize> = (0..labels.len())
        .into_par_iter()
        .map(|v| {
            let own = current[v];
            let mut best = (error_of(grouped, v, own), own);
            let mut consider = |c: usize| {
                if c != own {
                    let e = error_of(grouped, v, c);
                    if e < best.0 * (1.0 - 1e-9) {
                        best = (e, c);
                    }
                }
            };
            if neighbours[v].is_empty() {
                (0..count).for_each(&mut consider);
            } else {
                let mut seen: Vec<usize> = neighbours[v].iter().map(|&n| current[n as usize]).collect();
                seen.sort_unstable();
                seen.dedup();
                seen.into_iter().for_each(consider);
            }
            best.1
        })
        .collect();
    let moved = best.iter().zip(labels.iter()).filter(|(a, b)| a != b).count();
    labels.copy_from_slice(&best);
    moved
}

/// Renumbers labels so that empty clusters disappear; returns the labels and the new count.
fn compact(labels: &[usize], count: usize) -> (Vec<usize>, usize) {
    let mut used = vec![false; count];
    labels.iter().for_each(|&l| used[l] = true);
    let mut map = vec![0usize; count];
    let mut next = 0;
    for c in 0..count {
        if used[c] {
            map[c] = next;
            next += 1;
        }
    }
    (labels.iter().map(|&l| map[l]).collect(), next)
}

pub(crate) fn bounds(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if points.is_empty() {
        (Vector3::zeros(), Vector3::zeros())
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Refitting only the clusters whose members changed gives every motion a fit of all of
    /// them would, to the bit: the others' members, hence their sums, are the same.
    #[test]
    fn refitting_the_changed_clusters_equals_refitting_all() {
        let (vertices, count) = (300usize, 6usize);
        let mut state = 7u64;
        let mut uniform = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let rest: Vec<Vector3<f64>> = (0..vertices).map(|_| Vector3::new(uniform(), uniform(), uniform())).collect();
        let frames: Vec<Vec<[f32; 3]>> =
            (0..5).map(|_| rest.iter().map(|x| [(x.x + 0.1 * uniform()) as f32, (x.y + 0.2 * uniform()) as f32, (x.z + 0.1 * uniform()) as f32]).collect()).collect();
        let samples = Samples { rest, frames: frames.iter().map(|f| f.as_slice()).collect() };
        let before: Vec<usize> = (0..vertices).map(|v| v * count / vertices).collect();
        let mut after = before.clone();
        // Vertices move between clusters 1 and 2, and from 5 into 4; clusters 0 and 3 keep theirs.
        for v in [55, 60, 101, 140, 260] {
            after[v] = if v < 100 { 2 } else if v < 150 { 1 } else { 4 };
        }
        let changed = changed_clusters(&before, &after, count);
        assert_eq!(changed, [false, true, true, false, true, true]);
        let mut motions = fit_cluster_motions(&samples, &before, count);
        refit_clusters(&samples, &after, count, &changed, &mut motions);
        assert_eq!(motions, fit_cluster_motions(&samples, &after, count));
    }
}
