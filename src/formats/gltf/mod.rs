//! glTF 2.0 (.gltf, .glb): skinned and morph-target animations evaluated into a point cache.
//!
//! One clip is evaluated at a fixed rate from its first to its last key: node hierarchy to world
//! matrices, morph targets, then skinning as the glTF spec defines it (the skinned mesh's own node
//! transform is ignored; a mesh without a skin follows its node). Every primitive of the scene becomes
//! one `MeshPiece` of a single `MeshAnimation`. When the meshes share one skin, the skin is returned
//! as a ground-truth `Rig` whose linear blend skinning reproduces the evaluated frames.
//!
//! `read` below is the whole flow; its steps, in order, are one file each: `container` (the .glb
//! header and chunks, buffers, every accessor checked before the gltf crate walks it), `indices`
//! (every index checked before the crate's validation follows it), `scene`
//! (parents and world matrices), `clips` (animations, key times, tracks), `pose` (every node at
//! one time), `meshes` (primitives, skins, deformation at a pose), `truth` (the shared skin as a
//! ground-truth rig).

mod container;
mod indices;
mod scene;
mod clips;
mod pose;
mod meshes;
mod render;
mod truth;

use container::*;
use indices::*;
use scene::*;
use clips::*;
use pose::*;
use meshes::*;
use truth::*;

pub use render::read_render;

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::path::{Path, PathBuf};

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

/// Most bytes an evaluation may hold over its frames (the positions, every node's pose and the
/// skin's joint transforms): 3 GiB, refused before allocating.
pub const MAX_EVALUATION_BYTES: usize = 3 << 30;

/// A clip ready to evaluate: the document read and checked, the clip's tracks, the meshes and
/// skins, and the times of the frames, whose evaluation is known to fit `MAX_EVALUATION_BYTES`.
struct Prepared {
    document: gltf::Document,
    graph: SceneGraph,
    clips: Vec<GltfClip>,
    clip_name: String,
    tracks: ClipTracks,
    primitives: Vec<Primitive>,
    skins: Vec<SkinData>,
    fps: f64,
    start_time: f64,
    times: Vec<f64>,
    vertex_count: usize,
    /// What evaluating one frame holds (see `prepare`).
    frame_bytes: usize,
}

/// The bytes evaluating `path` as `read` would hold over its frames (positions, poses, joint
/// transforms), without evaluating it: what the file's clip, rate and meshes ask for.
pub fn evaluation_bytes(path: &Path, options: &ReadOptions) -> Result<usize> {
    let prepared = prepare(path, options)?;
    Ok(prepared.times.len() * prepared.frame_bytes)
}

/// Everything `read` does before it evaluates: the document, the clip, the meshes and skins
/// read and checked, the frame times, and the size of the evaluation checked against the cap.
fn prepare(path: &Path, options: &ReadOptions) -> Result<Prepared> {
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
    // Each frame holds its positions, a world matrix per node (the pose) and one per skin joint
    // (the truth), and its time and pose bookkeeping: a mesh of a few vertices under many nodes
    // is dominated by the matrices.
    let matrices = document.nodes().len() + skins.iter().map(|s| s.joints.len()).max().unwrap_or(0);
    let frame_bytes = 12 * vertex_count + std::mem::size_of::<Transform>() * matrices + 64;
    if !(frames_f * frame_bytes as f64 <= MAX_EVALUATION_BYTES as f64) {
        return Err(Error::usage(format!(
            "{}: clip '{clip_name}' runs {:.3} s; at {fps} fps that is {frames_f} frames of {vertex_count} vertices and {matrices} transforms, more than the {} GiB this reader evaluates",
            path.display(),
            t1 - t0,
            MAX_EVALUATION_BYTES >> 30
        )));
    }
    let times: Vec<f64> = (0..frames_f as usize).map(|f| t0 + f as f64 / fps).collect();
    Ok(Prepared { document, graph, clips, clip_name, tracks, primitives, skins, fps, start_time: t0, times, vertex_count, frame_bytes })
}

/// Reads `path` and evaluates the clip `options.clip` (default: the first) at `options.fps`
/// (default: the clip's own key rate, else `FALLBACK_FPS`).
pub fn read(path: &Path, options: &ReadOptions) -> Result<GltfRead> {
    let Prepared { document, graph, clips, clip_name, tracks, primitives, skins, fps, start_time, times, vertex_count, .. } =
        prepare(path, options)?;
    let frame_count = times.len();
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
        start_frame: start_time * fps,
        // glTF is Y-up and in meters by definition.
        up_axis: Some(UpAxis::Y),
        meters_per_unit: Some(1.0),
        name: format!("{stem}_{clip_name}"),
        pieces,
        ..MeshAnimation::default()
    };
    crate::formats::check_read(&anim, path)?;

    let truth = ground_truth(path, &document, &graph, &tracks, &primitives, &skins, &poses)?;
    Ok(GltfRead { animation: anim, clips, clip: clip_name, truth, morph_animated })
}
