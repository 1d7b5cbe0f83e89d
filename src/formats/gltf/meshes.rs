//! Meshes and skins: primitives, weights, and their deformation at a pose.

use super::*;

/// One mesh primitive of one node, as read: positions, morph targets, skin influences, faces.
pub(super) struct Primitive {
    pub(super) name: String,
    pub(super) node: usize,
    pub(super) base: Vec<[f64; 3]>,
    pub(super) targets: Vec<Vec<[f64; 3]>>,
    pub(super) default_weights: Vec<f64>,
    /// Skin of the node when the primitive has skinning attributes.
    pub(super) skin: Option<usize>,
    /// `influences` (joint, weight) pairs per vertex; 0 influences for an unskinned primitive.
    pub(super) influences: usize,
    pub(super) joints: Vec<u16>,
    pub(super) weights: Vec<f32>,
    pub(super) topology: Topology,
}

impl Primitive {
    /// Positions with the morph weights `w` applied.
    pub(super) fn morphed(&self, w: &[f64]) -> Vec<[f64; 3]> {
        let mut out = self.base.clone();
        for (target, &wk) in self.targets.iter().zip(w) {
            if wk != 0.0 {
                for (p, d) in out.iter_mut().zip(target) {
                    for k in 0..3 {
                        p[k] += wk * d[k];
                    }
                }
            }
        }
        out
    }
}

pub(super) fn node_name(node: &gltf::Node) -> String {
    match node.name() {
        Some(name) if !name.is_empty() => name.to_string(),
        _ => format!("node_{}", node.index()),
    }
}

pub(super) fn read_primitives(path: &Path, document: &gltf::Document, graph: &SceneGraph, buffers: &[Vec<u8>]) -> Result<Vec<Primitive>> {
    let nodes: Vec<gltf::Node> = document.nodes().collect();
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let mut out = Vec::new();
    for &n in &graph.order {
        let node = &nodes[n];
        let Some(mesh) = node.mesh() else { continue };
        let mesh_name = mesh.name().map(str::to_string).unwrap_or_else(|| format!("mesh_{}", mesh.index()));
        for primitive in mesh.primitives() {
            let name = format!("{}/{}/{}", node_name(node), mesh_name, primitive.index());
            let what = |s: &str| format!("{name} {s}");
            let positions = primitive
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| Error::format(path, None, format!("{name}: the primitive has no POSITION")))?;
            expect_accessor(path, &positions, Dimensions::Vec3, &[DataType::F32], &what("POSITION"))?;
            let base: Vec<[f64; 3]> =
                primitive.reader(get).read_positions().ok_or_else(|| missing(path, what("POSITION")))?.map(|p| p.map(f64::from)).collect();
            let v = base.len();
            let targets = read_morph_targets(path, &primitive, buffers, v, &name)?;
            let mut default_weights: Vec<f64> =
                node.weights().or(mesh.weights()).map(|w| w.iter().map(|&x| x as f64).collect()).unwrap_or_default();
            default_weights.resize(targets.len(), 0.0);
            let (skin, influences, joints, weights) = match node.skin() {
                Some(skin) => match read_skin_weights(path, &primitive, buffers, v, &name)? {
                    Some((k, joints, weights)) => (Some(skin.index()), k, joints, weights),
                    None => (None, 0, Vec::new(), Vec::new()),
                },
                None => (None, 0, Vec::new(), Vec::new()),
            };
            let triangles = read_triangles(path, &primitive, buffers, v, &name)?;
            out.push(Primitive {
                name,
                node: n,
                base,
                targets,
                default_weights,
                skin,
                influences,
                joints,
                weights,
                topology: Topology::from_triangles(&triangles),
            });
        }
    }
    Ok(out)
}

/// A primitive's morph targets: the position displacement of each of its `v` vertices.
fn read_morph_targets(path: &Path, primitive: &gltf::Primitive, buffers: &[Vec<u8>], v: usize, name: &str) -> Result<Vec<Vec<[f64; 3]>>> {
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let what = |s: &str| format!("{name} {s}");
    let mut targets = Vec::new();
    for (k, target) in primitive.morph_targets().enumerate() {
        let mut displacement = vec![[0.0f64; 3]; v];
        if let Some(acc) = target.positions() {
            expect_accessor(path, &acc, Dimensions::Vec3, &[DataType::F32], &what(&format!("morph target {k}")))?;
            if acc.count() != v {
                return Err(Error::format(path, None, format!("{name}: morph target {k} has {} positions for {v} vertices", acc.count())));
            }
            // Only the position displacements: the target's normals and tangents are not read
            // (the crate's morph-target reader would also open those, unchecked).
            let read = gltf::accessor::Iter::<[f32; 3]>::new(acc, get).ok_or_else(|| missing(path, what(&format!("morph target {k}"))))?;
            for (d, p) in displacement.iter_mut().zip(read) {
                *d = p.map(f64::from);
            }
        }
        targets.push(displacement);
    }
    Ok(targets)
}

/// A skinned primitive's influences per vertex, joint indices and normalised weights (every
/// JOINTS_n / WEIGHTS_n pair); None when it has none.
fn read_skin_weights(path: &Path, primitive: &gltf::Primitive, buffers: &[Vec<u8>], v: usize, name: &str) -> Result<Option<(usize, Vec<u16>, Vec<f32>)>> {
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let what = |s: &str| format!("{name} {s}");
    let reader = primitive.reader(get);
    let mut sets = 0;
    while primitive.get(&gltf::Semantic::Joints(sets)).is_some() && primitive.get(&gltf::Semantic::Weights(sets)).is_some() {
        sets += 1;
    }
    if sets == 0 {
        return Ok(None);
    }
    let k = 4 * sets as usize;
    let mut joints = vec![0u16; v * k];
    let mut weights = vec![0f32; v * k];
    for set in 0..sets {
        let ja = primitive.get(&gltf::Semantic::Joints(set)).ok_or_else(|| missing(path, what("JOINTS")))?;
        let wa = primitive.get(&gltf::Semantic::Weights(set)).ok_or_else(|| missing(path, what("WEIGHTS")))?;
        expect_accessor(path, &ja, Dimensions::Vec4, &[DataType::U8, DataType::U16], &what(&format!("JOINTS_{set}")))?;
        expect_accessor(path, &wa, Dimensions::Vec4, &[DataType::F32, DataType::U8, DataType::U16], &what(&format!("WEIGHTS_{set}")))?;
        if ja.count() != v || wa.count() != v {
            return Err(Error::format(path, None, format!("{name}: JOINTS_{set} / WEIGHTS_{set} do not have one entry per vertex ({v})")));
        }
        let js = reader.read_joints(set).ok_or_else(|| missing(path, what("JOINTS")))?.into_u16();
        let ws = reader.read_weights(set).ok_or_else(|| missing(path, what("WEIGHTS")))?.into_f32();
        let s = 4 * set as usize;
        for (i, (j, w)) in js.zip(ws).enumerate() {
            joints[i * k + s..i * k + s + 4].copy_from_slice(&j);
            weights[i * k + s..i * k + s + 4].copy_from_slice(&w);
        }
    }
    if let Some(i) = weights.iter().position(|w| !w.is_finite() || *w < 0.0) {
        return Err(Error::invalid(format!("{}: {name}", path.display()), format!("vertex {} has a negative or non-finite skin weight {}", i / k, weights[i])));
    }
    normalize_weights(&mut weights, k);
    Ok(Some((k, joints, weights)))
}

/// A primitive's faces as triangles (strips and fans unrolled, one winding), checked against its
/// `v` vertices; points and lines give none.
fn read_triangles(path: &Path, primitive: &gltf::Primitive, buffers: &[Vec<u8>], v: usize, name: &str) -> Result<Vec<[u32; 3]>> {
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let what = |s: &str| format!("{name} {s}");
    let indices: Vec<u32> = match primitive.indices() {
        Some(acc) => {
            expect_accessor(path, &acc, Dimensions::Scalar, &[DataType::U8, DataType::U16, DataType::U32], &what("indices"))?;
            primitive.reader(get).read_indices().ok_or_else(|| missing(path, what("indices")))?.into_u32().collect()
        }
        // No indices: the vertices in order are the corners.
        None => (0..v as u32).collect(),
    };
    let triangles: Vec<[u32; 3]> = match primitive.mode() {
        Mode::Triangles => indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        Mode::TriangleStrip => (0..indices.len().saturating_sub(2))
            .map(|i| {
                // Every other triangle of a strip is flipped to keep one winding.
                if i % 2 == 0 {
                    [indices[i], indices[i + 1], indices[i + 2]]
                } else {
                    [indices[i + 1], indices[i], indices[i + 2]]
                }
            })
            .collect(),
        Mode::TriangleFan => (1..indices.len().saturating_sub(1)).map(|i| [indices[0], indices[i], indices[i + 1]]).collect(),
        // Points and lines have no faces; their vertices still move with the animation.
        _ => Vec::new(),
    };
    if let Some(i) = triangles.iter().flatten().find(|&&i| i as usize >= v) {
        return Err(Error::invalid(format!("{}: {name}", path.display()), format!("index {i} refers past the {v} vertices")));
    }
    Ok(triangles)
}

/// Scales each vertex's `k` weights to sum to one, as viewers do (the spec requires it, yet files such
/// as CesiumMan ship sums from 0.18 to 1); a vertex with no weight at all goes to its first joint.
pub(super) fn normalize_weights(weights: &mut [f32], k: usize) {
    for w in weights.chunks_exact_mut(k) {
        let sum: f64 = w.iter().map(|&x| x as f64).sum();
        if sum > 0.0 {
            if (sum - 1.0).abs() > 1e-6 {
                w.iter_mut().for_each(|x| *x = (*x as f64 / sum) as f32);
            }
        } else {
            w[0] = 1.0;
        }
    }
}

pub(super) struct SkinData {
    pub(super) joints: Vec<usize>,
    pub(super) inverse_bind: Vec<Transform>,
    /// A joint node the scene does not reach (it has no world transform): an error for a skin in use.
    pub(super) outside_scene: Option<usize>,
}

pub(super) fn read_skins(path: &Path, document: &gltf::Document, graph: &SceneGraph, buffers: &[Vec<u8>]) -> Result<Vec<SkinData>> {
    let mut skins = Vec::new();
    for skin in document.skins() {
        let what = format!("skin {}", skin.index());
        let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
        let outside_scene = joints.iter().copied().find(|&j| !graph.in_scene[j]);
        let inverse_bind = match skin.inverse_bind_matrices() {
            Some(acc) => {
                expect_accessor(path, &acc, Dimensions::Mat4, &[DataType::F32], &format!("{what} inverse bind matrices"))?;
                if acc.count() < joints.len() {
                    return Err(Error::format(path, None, format!("{what}: {} inverse bind matrices for {} joints", acc.count(), joints.len())));
                }
                let reader = skin.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
                let it = reader.read_inverse_bind_matrices().ok_or_else(|| missing(path, what.clone()))?;
                it.take(joints.len()).map(matrix_of).collect()
            }
            // Absent inverse bind matrices are identities (spec).
            None => vec![Transform::identity(); joints.len()],
        };
        skins.push(SkinData { joints, inverse_bind, outside_scene });
    }
    Ok(skins)
}

/// The mesh of every primitive at one pose, concatenated into `out`.
pub(super) fn deform(primitives: &[Primitive], skins: &[SkinData], pose: &FramePose, out: &mut [[f32; 3]]) {
    let skin_matrices: Vec<Vec<Transform>> = skins
        .iter()
        .map(|s| s.joints.iter().zip(&s.inverse_bind).map(|(&j, ibm)| pose.world[j] * ibm).collect())
        .collect();
    let mut first = 0usize;
    for p in primitives {
        let out = &mut out[first..first + p.base.len()];
        first += p.base.len();
        let positions = p.morphed(pose.weights.get(&p.node).unwrap_or(&p.default_weights));
        match p.skin {
            Some(s) => {
                let matrices = &skin_matrices[s];
                let k = p.influences;
                for (v, x) in positions.iter().enumerate() {
                    let x = Point3::new(x[0], x[1], x[2]);
                    let mut sum = Vector3::zeros();
                    for i in v * k..(v + 1) * k {
                        let w = p.weights[i] as f64;
                        if w != 0.0 {
                            sum += matrices[p.joints[i] as usize].transform_point(&x).coords * w;
                        }
                    }
                    out[v] = [sum.x as f32, sum.y as f32, sum.z as f32];
                }
            }
            None => {
                let m = pose.world[p.node];
                for (o, x) in out.iter_mut().zip(&positions) {
                    let y = m.transform_point(&Point3::new(x[0], x[1], x[2]));
                    *o = [y.x as f32, y.y as f32, y.z as f32];
                }
            }
        }
    }
}
