//! glTF 2.0 (.gltf, .glb): skinned and morph-target animations evaluated into a point cache.
//!
//! One clip is evaluated at a fixed rate from its first to its last key: node hierarchy to world
//! matrices, morph targets, then skinning as the glTF spec defines it (the skinned mesh's own node
//! transform is ignored; a mesh without a skin follows its node). Every primitive of the scene becomes
//! one `MeshPiece` of a single `MeshAnimation`. When the meshes share one skin, the skin is returned
//! as a ground-truth `Rig` whose linear blend skinning reproduces the evaluated frames.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::path::Path;

use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;
use gltf::animation::Property;
use gltf::mesh::Mode;
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::formats::ReadOptions;
use crate::math::keyframes::{key_rate, Interpolation, KeyTrack};
use crate::model::{MeshAnimation, MeshPiece, Rig, SkinWeights, Skeleton, SkinningMethod, Topology, Transform, UpAxis};

/// One animation clip of the file.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GltfClip {
    pub name: String,
    /// Seconds from the first to the last key.
    pub duration: f64,
}

/// What reading a glTF file gives: the evaluated point cache and, for a skinned mesh, its skin as
/// ground truth (joint names and hierarchy, bind transforms, weights, per-frame joint transforms).
#[derive(Debug, Clone)]
pub struct GltfRead {
    pub animation: MeshAnimation,
    pub clips: Vec<GltfClip>,
    /// Name of the clip that was evaluated.
    pub clip: String,
    /// The skin, when every mesh is skinned by one skin (skins with the same joints and inverse
    /// bind matrices count as one) or rigidly attached below one of its joints. Its rest positions
    /// carry the meshes' default morph weights: morph weights animated by the clip (see
    /// `morph_animated`) are surface detail the skin does not hold.
    pub truth: Option<Rig>,
    /// Indices into `animation.pieces` of the primitives whose morph weights the clip animates.
    pub morph_animated: Vec<usize>,
}

/// Frame rate used when the clip's keys lie on no regular grid (or there is only one key time).
pub const FALLBACK_FPS: f64 = 30.0;

/// Most positions (frames x vertices) an evaluation may produce: 3 GiB of f32, refused before allocating.
pub const MAX_POSITIONS: usize = 1 << 28;

/// Reads `path` and evaluates the clip `options.clip` (default: the first) at `options.fps`
/// (default: the clip's own key rate, else `FALLBACK_FPS`).
pub fn read(path: &Path, options: &ReadOptions) -> Result<GltfRead> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (document, buffers) = load_document(path, &bytes)?;
    check_accessors(path, &document, &buffers)?;
    let graph = SceneGraph::of(path, &document)?;

    let clips = clip_list(path, &document, &buffers)?;
    if clips.is_empty() {
        return Err(Error::invalid(path.display().to_string(), "the file has no animation to evaluate"));
    }
    let clip_index = match &options.clip {
        None => 0,
        Some(name) => clips.iter().position(|c| &c.name == name).ok_or_else(|| {
            let names: Vec<&str> = clips.iter().map(|c| c.name.as_str()).collect();
            Error::usage(format!("{}: no clip named '{name}'; the clips are: {}", path.display(), names.join(", ")))
        })?,
    };
    let clip_name = clips[clip_index].name.clone();
    let animation = document.animations().nth(clip_index).ok_or_else(|| Error::invalid("glTF", "clip index out of range"))?;
    let tracks = ClipTracks::read(path, &animation, &buffers)?;

    let primitives = read_primitives(path, &document, &graph, &buffers)?;
    if primitives.is_empty() {
        return Err(Error::invalid(path.display().to_string(), "the scene has no mesh"));
    }
    let skins = read_skins(path, &document, &graph, &buffers)?;
    for p in &primitives {
        if let Some(s) = p.skin {
            if let Some(j) = skins[s].outside_scene {
                return Err(Error::format(path, None, format!("{}: skin {s} uses joint node {j}, which is not in the scene", p.name)));
            }
            let joints = skins[s].joints.len();
            if let Some(i) = p.joints.iter().position(|&j| j as usize >= joints) {
                return Err(Error::invalid(
                    format!("{}: {}", path.display(), p.name),
                    format!("vertex {} uses joint {} but skin {s} has {joints} joints", i / p.influences, p.joints[i]),
                ));
            }
        }
    }

    let fps = match options.fps {
        Some(fps) if fps.is_finite() && fps > 0.0 => fps,
        Some(fps) => return Err(Error::usage(format!("--fps {fps} is not a positive frame rate"))),
        None => key_rate(&tracks.all().map(|t| t.times()).collect::<Vec<_>>()).unwrap_or(FALLBACK_FPS),
    };
    let (t0, t1) = tracks.time_range();
    // Whole frames from the first key up to the last. Key times are f32 seconds: a clip that ends
    // on a frame can land a few millionths of a frame short, which the slack absorbs.
    let frames_f = ((t1 - t0) * fps + 1e-3).floor() + 1.0;
    let vertex_count: usize = primitives.iter().map(|p| p.base.len()).sum();
    if !(frames_f * vertex_count as f64 <= MAX_POSITIONS as f64) {
        return Err(Error::usage(format!(
            "{}: clip '{clip_name}' runs {:.3} s; at {fps} fps that is {frames_f} frames of {vertex_count} vertices, more than the {MAX_POSITIONS} positions this reader holds",
            path.display(),
            t1 - t0
        )));
    }
    let frame_count = frames_f as usize;
    let times: Vec<f64> = (0..frame_count).map(|f| t0 + f as f64 / fps).collect();

    let poses: Vec<FramePose> = times.par_iter().map(|&t| pose_at(&document, &graph, &tracks, t)).collect();
    // One flat allocation, filled frame by frame in parallel (BrainStem: 1310 x 34159 points).
    let mut positions = vec![[0.0f32; 3]; frame_count * vertex_count];
    positions.par_chunks_mut(vertex_count).zip(poses.par_iter()).for_each(|(out, pose)| deform(&primitives, &skins, pose, out));

    let mut topology = Topology::default();
    let mut pieces = Vec::with_capacity(primitives.len());
    let mut first = 0usize;
    for p in &primitives {
        topology.append(&p.topology.offset(first as u32));
        pieces.push(MeshPiece { name: p.name.clone(), first_vertex: first, vertex_count: p.base.len() });
        first += p.base.len();
    }
    let morph_animated: Vec<usize> =
        primitives.iter().enumerate().filter(|(_, p)| !p.targets.is_empty() && tracks.weights.contains_key(&p.node)).map(|(i, _)| i).collect();

    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let anim = MeshAnimation {
        topology: Some(topology),
        positions,
        vertex_count,
        fps,
        start_frame: t0 * fps,
        // glTF is Y-up and in meters by definition.
        up_axis: Some(UpAxis::Y),
        meters_per_unit: Some(1.0),
        name: format!("{stem}_{clip_name}"),
        pieces,
    };
    anim.check()?;

    let truth = ground_truth(&document, &graph, &tracks, &primitives, &skins, &poses)?;
    Ok(GltfRead { animation: anim, clips, clip: clip_name, truth, morph_animated })
}

// ---------------------------------------------------------------------------------------------
// Container and buffers

const GLB_MAGIC: &[u8; 4] = b"glTF";
const GLB_CHUNK_JSON: u32 = 0x4E4F_534A;

/// Parses the document and loads its buffers (GLB binary chunk, data URIs, files beside it).
fn load_document(path: &Path, bytes: &[u8]) -> Result<(gltf::Document, Vec<Vec<u8>>)> {
    let is_glb = bytes.starts_with(GLB_MAGIC);
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if is_glb {
        check_glb_container(path, bytes)?;
    } else if ext == "glb" {
        return Err(Error::format(path, Some(0), "not a binary glTF: the file does not start with the magic \"glTF\""));
    } else if bytes.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(Error::format(path, Some(0), "not a glTF: the file is neither a JSON object nor a binary glTF"));
    }
    let gltf::Gltf { document, mut blob } = gltf::Gltf::from_slice(bytes)
        .map_err(|e| Error::format(path, None, format!("not a valid glTF 2.0 file: {e}")))?;

    let base = path.parent().unwrap_or(Path::new("."));
    let mut buffers = Vec::new();
    for buffer in document.buffers() {
        let i = buffer.index();
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| Error::format(path, None, format!("buffer {i} refers to the binary chunk, which the file does not have")))?,
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let data = gltf::buffer::Data::from_source(buffer.source(), None)
                    .map_err(|e| Error::format(path, None, format!("buffer {i}: its data URI does not decode: {e}")))?;
                data.0
            }
            gltf::buffer::Source::Uri(uri) => {
                let relative = uri.strip_prefix("file://").or_else(|| uri.strip_prefix("file:")).unwrap_or(uri);
                if relative.contains("://") {
                    return Err(Error::format(path, None, format!("buffer {i}: unsupported URI '{uri}' (only relative files and data URIs)")));
                }
                let file = base.join(percent_decode(relative));
                std::fs::read(&file).map_err(|e| {
                    Error::format(path, None, format!("buffer {i}: cannot read its file '{uri}' ({}): {e}", file.display()))
                })?
            }
        };
        if data.len() < buffer.length() {
            return Err(Error::format(
                path,
                None,
                format!("buffer {i} has {} bytes but the document declares {}", data.len(), buffer.length()),
            ));
        }
        buffers.push(data);
    }
    Ok((document, buffers))
}

/// Checks the GLB header and chunk table against the file size, naming the offset of what is cut.
fn check_glb_container(path: &Path, bytes: &[u8]) -> Result<()> {
    let len = bytes.len();
    let u32_at = |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    if len < 12 {
        return Err(Error::format(path, Some(len as u64), "truncated binary glTF: the file ends inside the 12-byte header"));
    }
    let version = u32_at(4);
    if version != 2 {
        return Err(Error::format(path, Some(4), format!("binary glTF version {version}; only version 2 is supported")));
    }
    let declared = u32_at(8) as usize;
    if declared > len {
        return Err(Error::format(
            path,
            Some(len as u64),
            format!("truncated binary glTF: the header declares {declared} bytes but the file ends after {len}"),
        ));
    }
    let mut offset = 12usize;
    let mut chunk = 0;
    while offset < declared {
        if offset + 8 > declared {
            return Err(Error::format(path, Some(offset as u64), "truncated binary glTF: the file ends inside a chunk header"));
        }
        let chunk_len = u32_at(offset) as usize;
        let chunk_type = u32_at(offset + 4);
        if chunk == 0 && chunk_type != GLB_CHUNK_JSON {
            return Err(Error::format(path, Some(offset as u64 + 4), "binary glTF: the first chunk is not JSON"));
        }
        if offset + 8 + chunk_len > declared {
            return Err(Error::format(
                path,
                Some(offset as u64),
                format!("truncated binary glTF: chunk {chunk} declares {chunk_len} bytes but the file ends after {}", declared - offset - 8),
            ));
        }
        offset += 8 + chunk_len;
        chunk += 1;
    }
    if chunk == 0 {
        return Err(Error::format(path, Some(12), "binary glTF without a JSON chunk"));
    }
    Ok(())
}

/// URI percent-decoding of a relative buffer path ("my%20mesh.bin").
fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let Some(v) = s.get(i + 1..i + 3).and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Checks that every accessor lies inside its buffer view and every view inside its buffer, so
/// that reading them later cannot run off the data (the `gltf` crate assumes it).
fn check_accessors(path: &Path, document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<()> {
    let view_range = |view: &gltf::buffer::View, offset: usize, count: usize, elem: usize, what: &str| -> Result<()> {
        let fail = |msg: String| Err(Error::format(path, None, format!("{what}: {msg}")));
        let buffer_len = buffers.get(view.buffer().index()).map_or(0, |b| b.len());
        match view.offset().checked_add(view.length()) {
            Some(end) if end <= buffer_len => {}
            _ => return fail(format!("buffer view {} runs past the end of buffer {}", view.index(), view.buffer().index())),
        }
        let stride = view.stride().unwrap_or(elem);
        if stride < elem {
            return fail(format!("buffer view {} has stride {stride}, smaller than an element ({elem} bytes)", view.index()));
        }
        if count == 0 {
            return fail("count is 0".into());
        }
        let end = stride.checked_mul(count - 1).and_then(|x| x.checked_add(elem)).and_then(|x| x.checked_add(offset));
        match end {
            Some(end) if end <= view.length() => Ok(()),
            _ => fail(format!("{count} elements of {elem} bytes run past the end of buffer view {}", view.index())),
        }
    };
    for accessor in document.accessors() {
        let what = format!("accessor {}", accessor.index());
        if accessor.count() == 0 {
            return Err(Error::format(path, None, format!("{what}: count is 0")));
        }
        if let Some(view) = accessor.view() {
            view_range(&view, accessor.offset(), accessor.count(), accessor.size(), &what)?;
        }
        if let Some(sparse) = accessor.sparse() {
            let indices = sparse.indices();
            view_range(&indices.view(), indices.offset(), sparse.count(), indices.index_type().size(), &format!("{what} sparse indices"))?;
            let values = sparse.values();
            view_range(&values.view(), values.offset(), sparse.count(), accessor.size(), &format!("{what} sparse values"))?;
        }
    }
    Ok(())
}

/// Refuses an accessor of the wrong shape for its role before the `gltf` crate reads it.
fn expect_accessor(
    path: &Path,
    accessor: &gltf::Accessor,
    dimensions: Dimensions,
    types: &[DataType],
    role: &str,
) -> Result<()> {
    if accessor.dimensions() != dimensions || !types.contains(&accessor.data_type()) {
        return Err(Error::format(
            path,
            None,
            format!(
                "accessor {} ({role}) is {:?} of {:?}; expected {dimensions:?} of one of {types:?}",
                accessor.index(),
                accessor.dimensions(),
                accessor.data_type()
            ),
        ));
    }
    if accessor.view().is_none() && accessor.sparse().is_none() {
        return Err(Error::format(path, None, format!("accessor {} ({role}) has no data", accessor.index())));
    }
    Ok(())
}

fn missing(path: &Path, what: String) -> Error {
    Error::format(path, None, format!("{what}: the data cannot be read"))
}

// ---------------------------------------------------------------------------------------------
// Scene graph

/// The nodes of the scene in an order where a parent comes before its children, and each node's parent.
struct SceneGraph {
    order: Vec<usize>,
    parent: Vec<Option<usize>>,
    in_scene: Vec<bool>,
}

impl SceneGraph {
    fn of(path: &Path, document: &gltf::Document) -> Result<SceneGraph> {
        let n = document.nodes().len();
        let roots: Vec<usize> = match document.default_scene().or_else(|| document.scenes().next()) {
            Some(scene) => scene.nodes().map(|node| node.index()).collect(),
            None => {
                // No scene: every node that is nobody's child.
                let mut is_child = vec![false; n];
                for node in document.nodes() {
                    for child in node.children() {
                        is_child[child.index()] = true;
                    }
                }
                (0..n).filter(|&i| !is_child[i]).collect()
            }
        };
        let mut graph = SceneGraph { order: Vec::with_capacity(n), parent: vec![None; n], in_scene: vec![false; n] };
        let mut stack: Vec<(usize, Option<usize>)> = roots.iter().rev().map(|&r| (r, None)).collect();
        while let Some((node, parent)) = stack.pop() {
            if graph.in_scene[node] {
                return Err(Error::format(
                    path,
                    None,
                    format!("node {node} is reached twice in the scene (a cycle, or a node with two parents)"),
                ));
            }
            graph.in_scene[node] = true;
            graph.parent[node] = parent;
            graph.order.push(node);
            let gnode = document.nodes().nth(node).ok_or_else(|| Error::format(path, None, format!("node {node} does not exist")))?;
            let children: Vec<usize> = gnode.children().map(|c| c.index()).collect();
            for &c in children.iter().rev() {
                stack.push((c, Some(node)));
            }
        }
        Ok(graph)
    }
}

// ---------------------------------------------------------------------------------------------
// Clips

fn clip_name(animation: &gltf::Animation) -> String {
    match animation.name() {
        Some(name) if !name.is_empty() => name.to_string(),
        _ => format!("animation_{}", animation.index()),
    }
}

fn read_times(path: &Path, buffers: &[Vec<u8>], channel: &gltf::animation::Channel) -> Result<Vec<f64>> {
    let input = channel.sampler().input();
    let what = format!("clip '{}' channel {} input", clip_name(&channel.animation()), channel.index());
    expect_accessor(path, &input, Dimensions::Scalar, &[DataType::F32], &what)?;
    let reader = channel.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    Ok(reader.read_inputs().ok_or_else(|| missing(path, what))?.map(|t| t as f64).collect())
}

/// Every clip with its duration (first to last key over all its channels).
fn clip_list(path: &Path, document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<Vec<GltfClip>> {
    let mut clips = Vec::new();
    for animation in document.animations() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for channel in animation.channels() {
            for t in read_times(path, buffers, &channel)? {
                lo = lo.min(t);
                hi = hi.max(t);
            }
        }
        let duration = if hi >= lo { hi - lo } else { 0.0 };
        clips.push(GltfClip { name: clip_name(&animation), duration });
    }
    Ok(clips)
}

/// The sampled tracks of one clip, by target node.
struct ClipTracks {
    translation: HashMap<usize, KeyTrack>,
    rotation: HashMap<usize, KeyTrack>,
    scale: HashMap<usize, KeyTrack>,
    weights: HashMap<usize, KeyTrack>,
}

impl ClipTracks {
    fn read(path: &Path, animation: &gltf::Animation, buffers: &[Vec<u8>]) -> Result<ClipTracks> {
        let mut tracks =
            ClipTracks { translation: HashMap::new(), rotation: HashMap::new(), scale: HashMap::new(), weights: HashMap::new() };
        let clip = clip_name(animation);
        for channel in animation.channels() {
            let what = format!("clip '{clip}' channel {}", channel.index());
            let node = channel.target().node();
            let times = read_times(path, buffers, &channel)?;
            let interpolation = match channel.sampler().interpolation() {
                gltf::animation::Interpolation::Step => Interpolation::Step,
                gltf::animation::Interpolation::Linear => Interpolation::Linear,
                gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
            };
            let output = channel.sampler().output();
            let property = channel.target().property();
            let (dims, types): (Dimensions, &[DataType]) = match property {
                Property::Translation | Property::Scale => (Dimensions::Vec3, &[DataType::F32]),
                Property::Rotation => (Dimensions::Vec4, &[DataType::F32, DataType::I8, DataType::U8, DataType::I16, DataType::U16]),
                Property::MorphTargetWeights => {
                    (Dimensions::Scalar, &[DataType::F32, DataType::I8, DataType::U8, DataType::I16, DataType::U16])
                }
            };
            expect_accessor(path, &output, dims, types, &format!("{what} output"))?;
            let reader = channel.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
            let outputs = reader.read_outputs().ok_or_else(|| missing(path, format!("{what} output")))?;
            let (values, width): (Vec<f64>, usize) = match outputs {
                ReadOutputs::Translations(it) => (it.flatten().map(f64::from).collect(), 3),
                ReadOutputs::Scales(it) => (it.flatten().map(f64::from).collect(), 3),
                ReadOutputs::Rotations(it) => (it.into_f32().flatten().map(f64::from).collect(), 4),
                ReadOutputs::MorphTargetWeights(it) => {
                    let values: Vec<f64> = it.into_f32().map(f64::from).collect();
                    let per_key = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
                    let width = values.len() / (times.len() * per_key).max(1);
                    let Some(mesh) = node.mesh() else {
                        // Weights on a node without a mesh animate nothing.
                        continue;
                    };
                    let targets = mesh.primitives().map(|p| p.morph_targets().len()).max().unwrap_or(0);
                    if width != targets {
                        return Err(Error::format(
                            path,
                            None,
                            format!("{what}: animates {width} morph weights but node {}'s mesh has {targets} targets", node.index()),
                        ));
                    }
                    (values, width)
                }
            };
            let track =
                KeyTrack::new(times, values, width, interpolation).map_err(|m| Error::format(path, None, format!("{what}: {m}")))?;
            let map = match property {
                Property::Translation => &mut tracks.translation,
                Property::Rotation => &mut tracks.rotation,
                Property::Scale => &mut tracks.scale,
                Property::MorphTargetWeights => &mut tracks.weights,
            };
            map.insert(node.index(), track);
        }
        Ok(tracks)
    }

    fn all(&self) -> impl Iterator<Item = &KeyTrack> {
        self.translation.values().chain(self.rotation.values()).chain(self.scale.values()).chain(self.weights.values())
    }

    /// First and last key time over every channel; (0, 0) for a clip without channels.
    fn time_range(&self) -> (f64, f64) {
        let lo = self.all().map(|t| t.first_time()).fold(f64::INFINITY, f64::min);
        let hi = self.all().map(|t| t.last_time()).fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (0.0, 0.0)
        }
    }

    fn animates_transform(&self, node: usize) -> bool {
        self.translation.contains_key(&node) || self.rotation.contains_key(&node) || self.scale.contains_key(&node)
    }
}

// ---------------------------------------------------------------------------------------------
// Poses

/// The scene at one time: world matrix of every node (identity outside the scene) and morph weights
/// of every node that has animated ones.
struct FramePose {
    world: Vec<Transform>,
    weights: HashMap<usize, Vec<f64>>,
}

fn matrix_of(m: [[f32; 4]; 4]) -> Transform {
    // glTF matrices are column-major: m[column][row].
    Transform::from_fn(|r, c| m[c][r] as f64)
}

fn trs_matrix(t: [f64; 3], r: [f64; 4], s: [f64; 3]) -> Transform {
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
fn local_at(node: &gltf::Node, tracks: &ClipTracks, t: f64) -> Transform {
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

fn pose_at(document: &gltf::Document, graph: &SceneGraph, tracks: &ClipTracks, t: f64) -> FramePose {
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

// ---------------------------------------------------------------------------------------------
// Meshes and skins

/// One mesh primitive of one node, as read: positions, morph targets, skin influences, faces.
struct Primitive {
    name: String,
    node: usize,
    base: Vec<[f64; 3]>,
    targets: Vec<Vec<[f64; 3]>>,
    default_weights: Vec<f64>,
    /// Skin of the node when the primitive has skinning attributes.
    skin: Option<usize>,
    /// `influences` (joint, weight) pairs per vertex; 0 influences for an unskinned primitive.
    influences: usize,
    joints: Vec<u16>,
    weights: Vec<f32>,
    topology: Topology,
}

impl Primitive {
    /// Positions with the morph weights `w` applied.
    fn morphed(&self, w: &[f64]) -> Vec<[f64; 3]> {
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

fn node_name(node: &gltf::Node) -> String {
    match node.name() {
        Some(name) if !name.is_empty() => name.to_string(),
        _ => format!("node_{}", node.index()),
    }
}

fn read_primitives(path: &Path, document: &gltf::Document, graph: &SceneGraph, buffers: &[Vec<u8>]) -> Result<Vec<Primitive>> {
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
            let reader = primitive.reader(get);
            let positions = primitive
                .get(&gltf::Semantic::Positions)
                .ok_or_else(|| Error::format(path, None, format!("{name}: the primitive has no POSITION")))?;
            expect_accessor(path, &positions, Dimensions::Vec3, &[DataType::F32], &what("POSITION"))?;
            let base: Vec<[f64; 3]> =
                reader.read_positions().ok_or_else(|| missing(path, what("POSITION")))?.map(|p| p.map(f64::from)).collect();
            let v = base.len();

            let mut targets: Vec<Vec<[f64; 3]>> = Vec::new();
            for (k, target) in primitive.morph_targets().enumerate() {
                let mut displacement = vec![[0.0f64; 3]; v];
                if let Some(acc) = target.positions() {
                    expect_accessor(path, &acc, Dimensions::Vec3, &[DataType::F32], &what(&format!("morph target {k}")))?;
                    if acc.count() != v {
                        return Err(Error::format(path, None, format!("{name}: morph target {k} has {} positions for {v} vertices", acc.count())));
                    }
                    // Only the position displacements: the target's normals and tangents are not read
                    // (the crate's morph-target reader would also open those, unchecked).
                    let read = gltf::accessor::Iter::<[f32; 3]>::new(acc, get)
                        .ok_or_else(|| missing(path, what(&format!("morph target {k}"))))?;
                    for (d, p) in displacement.iter_mut().zip(read) {
                        *d = p.map(f64::from);
                    }
                }
                targets.push(displacement);
            }
            let mut default_weights: Vec<f64> =
                node.weights().or(mesh.weights()).map(|w| w.iter().map(|&x| x as f64).collect()).unwrap_or_default();
            default_weights.resize(targets.len(), 0.0);

            let skin = node.skin().map(|s| s.index());
            let mut sets = 0;
            while primitive.get(&gltf::Semantic::Joints(sets)).is_some() && primitive.get(&gltf::Semantic::Weights(sets)).is_some() {
                sets += 1;
            }
            let (skin, influences, joints, weights) = if skin.is_some() && sets > 0 {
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
                    return Err(Error::invalid(
                        format!("{}: {name}", path.display()),
                        format!("vertex {} has a negative or non-finite skin weight {}", i / k, weights[i]),
                    ));
                }
                normalize_weights(&mut weights, k);
                (skin, k, joints, weights)
            } else {
                (None, 0, Vec::new(), Vec::new())
            };

            let indices: Vec<u32> = match primitive.indices() {
                Some(acc) => {
                    expect_accessor(path, &acc, Dimensions::Scalar, &[DataType::U8, DataType::U16, DataType::U32], &what("indices"))?;
                    reader.read_indices().ok_or_else(|| missing(path, what("indices")))?.into_u32().collect()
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

/// Scales each vertex's `k` weights to sum to one, as viewers do (the spec requires it, yet files such
/// as CesiumMan ship sums from 0.18 to 1); a vertex with no weight at all goes to its first joint.
fn normalize_weights(weights: &mut [f32], k: usize) {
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

struct SkinData {
    joints: Vec<usize>,
    inverse_bind: Vec<Transform>,
    /// A joint node the scene does not reach (it has no world transform): an error for a skin in use.
    outside_scene: Option<usize>,
}

fn read_skins(path: &Path, document: &gltf::Document, graph: &SceneGraph, buffers: &[Vec<u8>]) -> Result<Vec<SkinData>> {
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
fn deform(primitives: &[Primitive], skins: &[SkinData], pose: &FramePose, out: &mut [[f32; 3]]) {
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

// ---------------------------------------------------------------------------------------------
// Ground truth

fn same_skin(a: &SkinData, b: &SkinData) -> bool {
    a.joints == b.joints
        && a.inverse_bind.iter().zip(&b.inverse_bind).all(|(x, y)| (x - y).amax() <= 1e-6 * (1.0 + x.amax()))
}

/// The skin as a `Rig`, or None when the meshes are not all driven by one skin.
fn ground_truth(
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
            Error::invalid(format!("joint {}", node_name(&nodes[skin.joints[old]])), "its inverse bind matrix is not invertible")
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
