//! The joint hierarchy of free bones: which bones touch (mesh edges across their boundary, or
//! proximity between pieces that share no edge), a maximum spanning tree over that adjacency rooted
//! at its centre, and each joint at the point the parent's and the child's motions carry alike.

use nalgebra::{Matrix3, Vector3};

use crate::rig::rigid::RigidMotion;

/// Symmetric bone-to-bone adjacency: the number of mesh edges joining vertices of the two bones,
/// plus for bone pairs that share no edge a small weight falling with their rest-space distance, so
/// separate pieces still join the tree (at their nearest neighbour) without outranking real edges.
pub fn bone_adjacency(
    labels: &[usize],
    bone_count: usize,
    edges: &[[u32; 2]],
    rest: &[Vector3<f64>],
    seed: u64,
) -> Vec<Vec<f64>> {
    let mut adjacency = vec![vec![0.0; bone_count]; bone_count];
    for &[a, b] in edges {
        let (la, lb) = (labels[a as usize], labels[b as usize]);
        if la != lb {
            adjacency[la][lb] += 1.0;
            adjacency[lb][la] += 1.0;
        }
    }
    // A sample of each bone's vertices for the proximity term (the seed picks the stride offset).
    const SAMPLES: usize = 96;
    let mut members = vec![Vec::new(); bone_count];
    for (v, &l) in labels.iter().enumerate() {
        members[l].push(v);
    }
    let sample: Vec<Vec<Vector3<f64>>> = members
        .iter()
        .map(|m| {
            let stride = (m.len() / SAMPLES).max(1);
            let offset = if m.is_empty() { 0 } else { (seed as usize) % stride };
            m.iter().skip(offset).step_by(stride).map(|&v| rest[v]).collect()
        })
        .collect();
    let (lo, hi) = crate::rig::cluster::bounds(rest);
    let diag = (hi - lo).norm().max(f64::MIN_POSITIVE);
    for a in 0..bone_count {
        for b in a + 1..bone_count {
            if adjacency[a][b] > 0.0 {
                continue;
            }
            let mut d2 = f64::INFINITY;
            for p in &sample[a] {
                for q in &sample[b] {
                    d2 = d2.min((p - q).norm_squared());
                }
            }
            if d2.is_finite() {
                let w = 1e-6 / (1.0 + d2.sqrt() / diag);
                adjacency[a][b] = w;
                adjacency[b][a] = w;
            }
        }
    }
    adjacency
}

/// Maximum spanning tree of `adjacency` (Kruskal), as undirected neighbour lists.
pub fn maximum_spanning_tree(adjacency: &[Vec<f64>]) -> Vec<Vec<usize>> {
    let n = adjacency.len();
    let mut edges: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            if adjacency[a][b] > 0.0 {
                edges.push((adjacency[a][b], a, b));
            }
        }
    }
    edges.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut tree = vec![Vec::new(); n];
    for (_, a, b) in edges {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent[ra] = rb;
            tree[a].push(b);
            tree[b].push(a);
        }
    }
    tree
}

/// Breadth-first distances from `start` in an undirected tree (usize::MAX where unreachable).
fn distances(tree: &[Vec<usize>], start: usize) -> Vec<usize> {
    let mut dist = vec![usize::MAX; tree.len()];
    let mut queue = std::collections::VecDeque::from([start]);
    dist[start] = 0;
    while let Some(a) = queue.pop_front() {
        for &b in &tree[a] {
            if dist[b] == usize::MAX {
                dist[b] = dist[a] + 1;
                queue.push_back(b);
            }
        }
    }
    dist
}

/// The root of each connected part of `tree`: its centre (least eccentricity), ties to the bone with
/// the largest `size`, so the skeleton grows outwards from the body's middle.
pub fn tree_roots(tree: &[Vec<usize>], size: &[usize]) -> Vec<usize> {
    let n = tree.len();
    let mut done = vec![false; n];
    let mut roots = Vec::new();
    for start in 0..n {
        if done[start] {
            continue;
        }
        let part: Vec<usize> = distances(tree, start).iter().enumerate().filter(|(_, &d)| d != usize::MAX).map(|(i, _)| i).collect();
        let mut best = (usize::MAX, 0usize, start);
        for &b in &part {
            done[b] = true;
            let ecc = distances(tree, b).into_iter().filter(|&d| d != usize::MAX).max().unwrap_or(0);
            let key = (ecc, usize::MAX - size[b], b);
            if key < (best.0, usize::MAX - best.1, best.2) {
                best = (ecc, size[b], b);
            }
        }
        roots.push(best.2);
    }
    roots
}

/// Orders the bones of `tree` breadth first from `roots`: returns `order` (new index -> old bone)
/// and the parents in the new numbering, parents before children.
pub fn order_from_roots(tree: &[Vec<usize>], roots: &[usize]) -> (Vec<usize>, Vec<Option<usize>>) {
    let n = tree.len();
    let mut new_index = vec![usize::MAX; n];
    let mut order = Vec::with_capacity(n);
    let mut parents = Vec::with_capacity(n);
    for &root in roots {
        if new_index[root] != usize::MAX {
            continue;
        }
        let mut queue = std::collections::VecDeque::from([(root, None::<usize>)]);
        new_index[root] = order.len();
        order.push(root);
        parents.push(None);
        while let Some((a, _)) = queue.pop_front() {
            for &b in &tree[a] {
                if new_index[b] == usize::MAX {
                    new_index[b] = order.len();
                    order.push(b);
                    parents.push(Some(new_index[a]));
                    queue.push_back((b, Some(a)));
                }
            }
        }
    }
    (order, parents)
}

/// The point p minimising sum_f |T_parent(f) p - T_child(f) p|^2: where the two bones pivot
/// together. Directions the motion leaves undetermined (a hinge's axis, or no relative motion at
/// all) are filled from `fallback` (the middle of the bones' shared boundary) by a weak pull.
pub fn joint_pivot(pairs: impl Iterator<Item = (RigidMotion, RigidMotion)>, fallback: Vector3<f64>, scale: f64) -> Vector3<f64> {
    let mut m = Matrix3::<f64>::zeros();
    let mut rhs = Vector3::<f64>::zeros();
    let mut frames = 0usize;
    for (p, c) in pairs {
        let dr = p.rotation - c.rotation;
        let dt = p.translation - c.translation;
        m += dr.transpose() * dr;
        rhs -= dr.transpose() * dt;
        frames += 1;
    }
    // The pull is a small fraction of the motion's own strength (its mean eigenvalue), with an
    // absolute floor so that a static pair lands on the fallback.
    let mu = 1e-7 * m.trace() / 3.0 + 1e-12 * frames.max(1) as f64 * scale.max(1e-30);
    let a = m + Matrix3::identity() * mu;
    let b = rhs + fallback * mu;
    a.lu().solve(&b).filter(|p| p.iter().all(|x| x.is_finite())).unwrap_or(fallback)
}

/// Where a parent carries its child's joint: the point x fixed in the parent's rest frame that the
/// parent's motion takes closest to the child's joint (the child's motion applied to its pivot
/// `c`), over the frames. Returns x and the RMS distance left, which is zero when the joint keeps a
/// constant offset from its parent and grows when the joint translates.
pub fn carried_joint(pairs: impl Iterator<Item = (RigidMotion, Vector3<f64>)>) -> (Vector3<f64>, f64) {
    // The parent motion is rigid, so x_f = R^T (y_f - t) exactly and the best x is their mean.
    let xs: Vec<Vector3<f64>> = pairs.map(|(p, y)| p.rotation.transpose() * (y - p.translation)).collect();
    if xs.is_empty() {
        return (Vector3::zeros(), 0.0);
    }
    let mean = xs.iter().sum::<Vector3<f64>>() / xs.len() as f64;
    let spread = (xs.iter().map(|x| (x - mean).norm_squared()).sum::<f64>() / xs.len() as f64).sqrt();
    (mean, spread)
}
