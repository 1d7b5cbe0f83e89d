//! Ground truth: the skin as a `Rig` when every mesh shares it.

use super::*;

pub(super) fn same_skin(a: &SkinData, b: &SkinData) -> bool {
    a.joints == b.joints
        && a.inverse_bind.iter().zip(&b.inverse_bind).all(|(x, y)| (x - y).amax() <= 1e-6 * (1.0 + x.amax()))
}

/// The skin as a `Rig`, or None when the meshes are not all driven by one skin.
pub(super) fn ground_truth(
    path: &Path,
    document: &gltf::Document,
    graph: &SceneGraph,
    tracks: &ClipTracks,
    primitives: &[Primitive],
    skins: &[SkinData],
    poses: &[FramePose],
) -> Result<Option<Rig>> {
    let Some(skin_index) = primitives.iter().find_map(|p| p.skin) else { return Ok(None) };
    let skin = &skins[skin_index];
    if primitives.iter().filter_map(|p| p.skin).any(|s| !same_skin(&skins[s], skin)) {
        return Ok(None);
    }
    let nodes: Vec<gltf::Node> = document.nodes().collect();
    let joint_of_node: HashMap<usize, usize> = skin.joints.iter().enumerate().map(|(j, &n)| (n, j)).collect();

    // Parents before children, keeping the file's order where it already is one.
    let skin_parent: Vec<Option<usize>> =
        skin.joints.iter().map(|&n| graph.parent[n].and_then(|p| joint_of_node.get(&p).copied())).collect();
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); skin.joints.len()];
    let mut heap = BinaryHeap::new();
    for (j, p) in skin_parent.iter().enumerate() {
        match p {
            Some(p) => children[*p].push(j),
            None => heap.push(Reverse(j)),
        }
    }
    let mut order = Vec::with_capacity(skin.joints.len());
    while let Some(Reverse(j)) = heap.pop() {
        order.push(j);
        for &c in &children[j] {
            heap.push(Reverse(c));
        }
    }
    let mut new_index = vec![0usize; skin.joints.len()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new;
    }

    let mut bind_transforms = Vec::with_capacity(order.len());
    for &old in &order {
        let ibm = skin.inverse_bind[old];
        let bind = ibm.try_inverse().ok_or_else(|| {
            let joint = node_name(&nodes[skin.joints[old]]);
            Error::invalid(format!("{}: joint {joint}", path.display()), "its inverse bind matrix is not invertible")
        })?;
        bind_transforms.push(bind);
    }
    let mut names: Vec<String> = order.iter().map(|&old| node_name(&nodes[skin.joints[old]])).collect();
    // UsdSkel joint paths must be unique; a repeated name gets its node index.
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (j, name) in names.iter_mut().enumerate() {
        if seen.insert(name.clone(), j).is_some() {
            name.push_str(&format!("_{}", skin.joints[order[j]]));
        }
    }
    let parents: Vec<Option<usize>> = order.iter().map(|&old| skin_parent[old].map(|p| new_index[p])).collect();

    let influences = primitives.iter().map(|p| p.influences).max().unwrap_or(4).max(4);
    let mut rest = Vec::new();
    let mut joint_indices = Vec::new();
    let mut weights = Vec::new();
    for p in primitives {
        let positions = p.morphed(&p.default_weights);
        if p.skin.is_some() {
            rest.extend(positions.iter().map(|x| x.map(|c| c as f32)));
            for v in 0..positions.len() {
                for i in 0..influences {
                    if i < p.influences {
                        joint_indices.push(new_index[p.joints[v * p.influences + i] as usize] as u32);
                        weights.push(p.weights[v * p.influences + i]);
                    } else {
                        joint_indices.push(0);
                        weights.push(0.0);
                    }
                }
            }
        } else {
            // A rigid mesh rides on the nearest joint above it, through nodes the clip leaves still.
            let mut local = Transform::identity();
            let mut n = p.node;
            let joint = loop {
                if let Some(&j) = joint_of_node.get(&n) {
                    break j;
                }
                if tracks.animates_transform(n) {
                    return Ok(None);
                }
                local = matrix_of(nodes[n].transform().matrix()) * local;
                match graph.parent[n] {
                    Some(parent) => n = parent,
                    None => return Ok(None),
                }
            };
            let to_bind = skin.inverse_bind[joint].try_inverse().unwrap_or_else(Transform::identity) * local;
            for x in &positions {
                let y = to_bind.transform_point(&Point3::new(x[0], x[1], x[2]));
                rest.push([y.x as f32, y.y as f32, y.z as f32]);
                for i in 0..influences {
                    joint_indices.push(if i == 0 { new_index[joint] as u32 } else { 0 });
                    weights.push(if i == 0 { 1.0 } else { 0.0 });
                }
            }
        }
    }

    let joint_world: Vec<Transform> = poses.iter().flat_map(|pose| order.iter().map(|&old| pose.world[skin.joints[old]])).collect();
    let skeleton = Skeleton { joint_names: names, parents, bind_transforms };
    skeleton.check()?;
    Ok(Some(Rig {
        skeleton,
        weights: SkinWeights { influences, joint_indices, weights },
        rest_positions: rest,
        joint_world,
        method: SkinningMethod::Linear,
    }))
}
