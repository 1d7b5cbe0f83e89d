//! Poses: every node's world matrix and morph weights at one time.

use super::*;

/// The scene at one time: world matrix of every node (identity outside the scene) and morph weights
/// of every node that has animated ones.
pub(super) struct FramePose {
    pub(super) world: Vec<Transform>,
    pub(super) weights: HashMap<usize, Vec<f64>>,
}

pub(super) fn matrix_of(m: [[f32; 4]; 4]) -> Transform {
    // glTF matrices are column-major: m[column][row].
    Transform::from_fn(|r, c| m[c][r] as f64)
}

pub(super) fn trs_matrix(t: [f64; 3], r: [f64; 4], s: [f64; 3]) -> Transform {
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2]));
    let mut m = rotation.to_homogeneous();
    for c in 0..3 {
        for row in 0..3 {
            m[(row, c)] *= s[c];
        }
    }
    m[(0, 3)] = t[0];
    m[(1, 3)] = t[1];
    m[(2, 3)] = t[2];
    m
}

/// Local transform of `node` at time `t`: its own matrix, or its TRS with the animated parts sampled.
pub(super) fn local_at(node: &gltf::Node, tracks: &ClipTracks, t: f64) -> Transform {
    let i = node.index();
    if !tracks.animates_transform(i) {
        return matrix_of(node.transform().matrix());
    }
    let (t0, r0, s0) = node.transform().decomposed();
    let mut translation = t0.map(f64::from);
    let mut scale = s0.map(f64::from);
    let rotation = match tracks.rotation.get(&i) {
        Some(track) => track.sample_rotation(t),
        None => r0.map(f64::from),
    };
    if let Some(track) = tracks.translation.get(&i) {
        track.sample(t, &mut translation);
    }
    if let Some(track) = tracks.scale.get(&i) {
        track.sample(t, &mut scale);
    }
    trs_matrix(translation, rotation, scale)
}

pub(super) fn pose_at(document: &gltf::Document, graph: &SceneGraph, tracks: &ClipTracks, t: f64) -> FramePose {
    let nodes: Vec<gltf::Node> = document.nodes().collect();
    let mut world = vec![Transform::identity(); nodes.len()];
    for &n in &graph.order {
        let local = local_at(&nodes[n], tracks, t);
        world[n] = match graph.parent[n] {
            Some(p) => world[p] * local,
            None => local,
        };
    }
    let weights = tracks
        .weights
        .iter()
        .map(|(&node, track)| {
            let mut w = vec![0.0; track.width()];
            track.sample(t, &mut w);
            (node, w)
        })
        .collect();
    FramePose { world, weights }
}
