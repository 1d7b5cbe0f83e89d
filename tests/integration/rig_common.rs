//! Known rigs to test against: a chain of cylinders skinned by linear blend skinning with smooth
//! weights near each joint, and separate rigid boxes (a multi-piece mesh).

#![allow(dead_code)]

use nalgebra::{Matrix4, Rotation3, Translation3, Vector3};
use skelcache::math::skinning::skin;
use skelcache::model::{MeshAnimation, Rig, Skeleton, SkinWeights, SkinningMethod, Topology, Transform};

/// A tube along +x made of `segments` bones of length `length`, radius `radius`, `rings_per_segment`
/// rings of `around` vertices each; joint j sits at x = j * length. Weights blend linearly over the
/// last fifth of each segment into the next bone.
pub fn chain_rig(segments: usize, frames: usize, rings_per_segment: usize, around: usize) -> (MeshAnimation, Rig) {
    chain_rig_stretching(segments, frames, rings_per_segment, around, None)
}

/// `chain_rig` whose joint `stretch.0` slides along its parent bone: its distance to the parent
/// is the bone length times 1 + `stretch.1` sin(2t), so no constant-length skeleton reproduces it.
pub fn chain_rig_stretching(segments: usize, frames: usize, rings_per_segment: usize, around: usize, stretch: Option<(usize, f64)>) -> (MeshAnimation, Rig) {
    let length = 1.0f64;
    let radius = 0.25f64;
    let rings = segments * rings_per_segment + 1;
    let mut rest = Vec::new();
    let mut joint_indices = Vec::new();
    let mut weights = Vec::new();
    for r in 0..rings {
        let x = r as f64 * length / rings_per_segment as f64;
        for a in 0..around {
            let t = a as f64 / around as f64 * std::f64::consts::TAU;
            rest.push([x as f32, (radius * t.cos()) as f32, (radius * t.sin()) as f32]);
            let seg = ((x / length).floor() as usize).min(segments - 1);
            let local = x / length - seg as f64;
            // Blend into the next bone over the last fifth of the segment.
            let (j0, j1, w1) = if seg + 1 < segments && local > 0.8 { (seg, seg + 1, (local - 0.8) / 0.4) } else { (seg, seg, 0.0) };
            let w1 = w1.clamp(0.0, 0.5);
            joint_indices.extend_from_slice(&[j0 as u32, j1 as u32]);
            weights.extend_from_slice(&[(1.0 - w1) as f32, w1 as f32]);
        }
    }
    let mut quads = Vec::new();
    for r in 0..rings - 1 {
        for a in 0..around {
            let b = (a + 1) % around;
            let (i0, i1, i2, i3) = (r * around + a, r * around + b, (r + 1) * around + b, (r + 1) * around + a);
            quads.extend_from_slice(&[i0 as u32, i1 as u32, i2 as u32, i3 as u32]);
        }
    }
    let topology = Topology { face_vertex_counts: vec![4; quads.len() / 4], face_vertex_indices: quads };
    let bind: Vec<Transform> = (0..segments).map(|j| Matrix4::new_translation(&Vector3::new(j as f64 * length, 0.0, 0.0))).collect();
    let parents: Vec<Option<usize>> = (0..segments).map(|j| if j == 0 { None } else { Some(j - 1) }).collect();
    let skeleton = Skeleton { joint_names: (0..segments).map(|j| format!("j{j}")).collect(), parents, bind_transforms: bind.clone() };
    let skin = SkinWeights { influences: 2, joint_indices, weights };
    let mut joint_world = Vec::new();
    for f in 0..frames {
        let t = f as f64 / frames as f64 * std::f64::consts::TAU;
        let mut world: Vec<Transform> = Vec::new();
        for j in 0..segments {
            let local = if j == 0 {
                Translation3::new(0.3 * t.sin(), 0.2 * (2.0 * t).cos(), 0.1 * t).to_homogeneous()
                    * Rotation3::from_euler_angles(0.2 * t.sin(), 0.3 * t.cos(), 0.25 * (t * 0.5).sin()).to_homogeneous()
            } else {
                let phase = j as f64 * 1.3;
                let scale = match stretch {
                    Some((joint, amplitude)) if joint == j => 1.0 + amplitude * (2.0 * t).sin(),
                    _ => 1.0,
                };
                Translation3::new(length * scale, 0.0, 0.0).to_homogeneous()
                    * Rotation3::from_euler_angles(0.4 * (t + phase).sin(), 0.5 * (1.5 * t + phase).sin(), 0.6 * (t * 2.0 + phase).cos())
                        .to_homogeneous()
            };
            let w = match j {
                0 => local,
                _ => world[j - 1] * local,
            };
            world.push(w);
        }
        joint_world.extend(world);
    }
    let rig = Rig { skeleton, weights: skin, rest_positions: rest, joint_world, method: SkinningMethod::Linear };
    let anim = bake(&rig, Some(topology), "chain");
    (anim, rig)
}

/// The point cache of a rig: linear blend skinning of every frame.
pub fn bake(rig: &Rig, topology: Option<Topology>, name: &str) -> MeshAnimation {
    let frames: Vec<Vec<[f32; 3]>> =
        (0..rig.frame_count()).map(|f| skin(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear)).collect();
    MeshAnimation::new(name, topology, frames, 30.0, 0.0).expect("a valid baked cache")
}

/// `pieces` separate cubes (8 vertices, 6 quads each, no shared edges) in a row, each moving rigidly
/// on its own; the last `still` of them never move.
pub fn rigid_pieces(pieces: usize, still: usize, frames: usize) -> (MeshAnimation, Vec<usize>) {
    let mut rest = Vec::new();
    let mut faces = Vec::new();
    let mut piece_of = Vec::new();
    let cube_faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
    for p in 0..pieces {
        let base = rest.len() as u32;
        for c in 0..8 {
            let (x, y, z) = ((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64);
            rest.push(Vector3::new(p as f64 * 2.0 + x * 0.8, y * 0.6, z * 0.4));
            piece_of.push(p);
        }
        for f in cube_faces {
            faces.extend(f.iter().map(|&i| base + i as u32));
        }
    }
    let topology = Topology { face_vertex_counts: vec![4; faces.len() / 4], face_vertex_indices: faces };
    // Articulated: piece p turns about a hinge in the gap before it, carried by piece p - 1; the
    // still pieces never move.
    let frames: Vec<Vec<[f32; 3]>> = (0..frames)
        .map(|f| {
            let t = f as f64 * 0.1;
            let mut world = vec![Matrix4::<f64>::identity(); pieces];
            for p in 0..pieces - still {
                let k = p as f64 + 1.0;
                let r = Rotation3::from_euler_angles(0.5 * (t * k).sin(), 0.4 * (t + k).cos(), 0.3 * (t * k).sin()).to_homogeneous();
                let hinge = Vector3::new(p as f64 * 2.0 - 0.6, 0.3, 0.2);
                let local = Matrix4::new_translation(&hinge) * r * Matrix4::new_translation(&-hinge);
                world[p] = if p == 0 { Matrix4::new_translation(&Vector3::new(0.0, 0.5 * t.sin(), 0.2 * t)) * local } else { world[p - 1] * local };
            }
            rest.iter()
                .zip(&piece_of)
                .map(|(x, &p)| {
                    let y = world[p].transform_point(&nalgebra::Point3::from(*x));
                    [y.x as f32, y.y as f32, y.z as f32]
                })
                .collect()
        })
        .collect();
    (MeshAnimation::new("pieces", Some(topology), frames, 30.0, 0.0).expect("valid"), piece_of)
}

/// A file of the shared test data (`../shared/data` from the project root; one level further up
/// from a worktree under /work/wt), when present.
pub fn shared_data(relative: &str) -> Option<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    ["../shared/data", "../../shared/data"].iter().map(|d| root.join(d).join(relative)).find(|p| p.exists())
}

/// An elastic body with no skeleton in it: an ellipsoid (`rings` x `around` vertices and two poles)
/// that squashes and stretches at constant volume, bends, twists and swells in two moving bumps,
/// while it hops forward and turns. No rigid clusters fit it closely; blended bones do better.
pub fn elastic_blob(rings: usize, around: usize, frames: usize) -> MeshAnimation {
    use std::f64::consts::{PI, TAU};
    let mut rest: Vec<Vector3<f64>> = Vec::new();
    for r in 0..rings {
        let theta = PI * (r + 1) as f64 / (rings + 1) as f64;
        for a in 0..around {
            let phi = TAU * a as f64 / around as f64;
            rest.push(Vector3::new(0.6 * theta.sin() * phi.cos(), theta.cos(), 0.5 * theta.sin() * phi.sin()));
        }
    }
    let (top, bottom) = (rest.len() as u32, rest.len() as u32 + 1);
    rest.extend([Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, -1.0, 0.0)]);
    let (mut counts, mut indices) = (Vec::new(), Vec::new());
    let at = |r: usize, a: usize| (r * around + a % around) as u32;
    for r in 0..rings - 1 {
        for a in 0..around {
            counts.push(4);
            indices.extend([at(r, a), at(r, a + 1), at(r + 1, a + 1), at(r + 1, a)]);
        }
    }
    for a in 0..around {
        counts.extend([3, 3]);
        indices.extend([top, at(0, a + 1), at(0, a), bottom, at(rings - 1, a), at(rings - 1, a + 1)]);
    }
    let bumps = [(Vector3::new(0.4, 0.5, 0.0), Vector3::new(1.0, 0.3, 0.0), 1.1, 0.0), (Vector3::new(-0.2, -0.6, 0.3), Vector3::new(0.0, -0.4, 1.0), 1.7, 2.0)];
    let frames: Vec<Vec<[f32; 3]>> = (0..frames)
        .map(|f| {
            let t = f as f64 / 30.0;
            let stretch = 1.0 + 0.35 * (TAU * 0.7 * t).sin();
            let (bend, twist, yaw) = (0.4 * (TAU * 0.4 * t).sin(), 0.8 * (TAU * 0.3 * t).sin(), 0.5 * t);
            let hop = Vector3::new(0.3 * t, 0.3 * (TAU * 0.7 * t).sin().abs(), 0.0);
            rest.iter()
                .map(|x| {
                    let mut p = Vector3::new(x.x / stretch.sqrt(), x.y * stretch, x.z / stretch.sqrt());
                    p.x += bend * p.y * p.y;
                    let (s, c) = (twist * p.y).sin_cos();
                    p = Vector3::new(c * p.x - s * p.z, p.y, s * p.x + c * p.z);
                    for (centre, direction, frequency, phase) in &bumps {
                        let fall = (-(x - centre).norm_squared() / 0.15).exp();
                        p += direction.normalize() * (0.15 * (TAU * frequency * t + phase).sin() * fall);
                    }
                    let p = Rotation3::from_euler_angles(0.0, yaw, 0.0) * p + hop;
                    [p.x as f32, p.y as f32, p.z as f32]
                })
                .collect()
        })
        .collect();
    MeshAnimation::new("blob", Some(Topology { face_vertex_counts: counts, face_vertex_indices: indices }), frames, 30.0, 0.0).expect("valid")
}
