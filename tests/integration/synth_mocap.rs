//! The harder benchmark characters: the humanoid driven by real motion capture (retargeted from
//! the shared BVH files), flesh that jiggles everywhere, joint-angle muscle bulges, capture noise
//! and the quadruped. Every check recomputes what it compares against here: forward kinematics of
//! the BVH from its channels, bone angles from the truth's joint positions, skinning by hand.

use std::path::PathBuf;

use crate::rig_common;

use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, Vector3};
use skelcache::formats::bvh;
use skelcache::model::{Rig, Transform};
use skelcache::synth::{self, Flesh, MotionSource, Resolution, SynthCharacter, SynthOptions};

fn capture(name: &str) -> PathBuf {
    rig_common::shared_data(&format!("bvh/{name}")).expect("shared data present")
}

fn character(motion: MotionSource, frames: usize, flesh: Option<Flesh>, noise_mm: f64) -> SynthCharacter {
    synth::generate(&SynthOptions { frames, seed: 3, resolution: Resolution::SMALL, motion, flesh, noise_mm }).expect("the character generates")
}

fn origin(m: &Transform) -> Vector3<f64> {
    Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])
}

fn rotation(m: &Transform) -> Matrix3<f64> {
    m.fixed_view::<3, 3>(0, 0).into_owned()
}

fn joint(rig: &Rig, name: &str) -> usize {
    rig.skeleton.joint_names.iter().position(|n| n == name).unwrap_or_else(|| panic!("joint {name} is missing"))
}

fn point(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Forward kinematics of a BVH frame from its raw channels, written out here: each joint is its
/// offset (plus position channels) then its rotation channels in file order, degrees.
fn bvh_world(motion: &bvh::BvhMotion, f: usize) -> Vec<Matrix4<f64>> {
    let count: usize = motion.channels.iter().map(Vec::len).sum();
    let values = &motion.values[f * count..(f + 1) * count];
    let mut at = 0;
    let mut world: Vec<Matrix4<f64>> = Vec::new();
    for (j, channels) in motion.channels.iter().enumerate() {
        let mut local = Matrix4::new_translation(&motion.offsets[j]);
        for c in channels {
            let v = values[at];
            at += 1;
            local *= match c {
                bvh::Channel::Position(axis) => Matrix4::new_translation(&(Vector3::ith(*axis, 1.0) * v)),
                bvh::Channel::Rotation(axis) => Rotation3::from_axis_angle(&Vector3::ith_axis(*axis), v.to_radians()).to_homogeneous(),
            };
        }
        world.push(match motion.skeleton.parents[j] {
            Some(p) => world[p] * local,
            None => local,
        });
    }
    world
}

/// The angle between two directions.
fn angle(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// The character's joint and the capture's joint that should drive it, per shared file.
const MOCAPBANK: [(&str, &str); 16] = [
    ("spine", "Chest"),
    ("chest", "Chest2"),
    ("neck", "Neck"),
    ("head", "Head"),
    ("l_shoulder", "LeftShoulder"),
    ("l_elbow", "LeftElbow"),
    ("l_wrist", "LeftWrist"),
    ("r_shoulder", "RightShoulder"),
    ("r_elbow", "RightElbow"),
    ("l_hip", "LeftHip"),
    ("l_knee", "LeftKnee"),
    ("r_hip", "RightHip"),
    ("r_knee", "RightKnee"),
    ("r_wrist", "RightWrist"),
    ("l_ankle", "LeftAnkle"),
    ("r_ankle", "RightAnkle"),
];
const MIXAMO: [(&str, &str); 16] = [
    ("spine", "mixamorig:Spine"),
    ("chest", "mixamorig:Spine2"),
    ("neck", "mixamorig:Neck"),
    ("head", "mixamorig:Head"),
    ("l_shoulder", "mixamorig:LeftArm"),
    ("l_elbow", "mixamorig:LeftForeArm"),
    ("l_wrist", "mixamorig:LeftHand"),
    ("r_shoulder", "mixamorig:RightArm"),
    ("r_elbow", "mixamorig:RightForeArm"),
    ("l_hip", "mixamorig:LeftUpLeg"),
    ("l_knee", "mixamorig:LeftLeg"),
    ("r_hip", "mixamorig:RightUpLeg"),
    ("r_knee", "mixamorig:RightLeg"),
    ("r_wrist", "mixamorig:RightHand"),
    ("l_ankle", "mixamorig:LeftFoot"),
    ("r_ankle", "mixamorig:RightFoot"),
];

/// Every mapped bone of the retargeted character points where the capture's bone points, on every
/// frame; the pelvis turns as the capture's hips; the root moves as the hips, scaled by leg length.
fn retargeted_bones_follow_the_capture(file: &str, pairs: &[(&str, &str)], frames: usize) {
    let path = capture(file);
    let motion = bvh::read_motion(&path).expect("the capture reads");
    let ch = character(MotionSource::Capture(path.clone()), frames, Some(Flesh::None), 0.0);
    let rig = &ch.truth;
    let expected_frames = frames.min(motion.frame_count());
    assert_eq!((ch.animation.frame_count(), rig.frame_count()), (expected_frames, expected_frames));
    assert!((ch.animation.fps - 1.0 / motion.frame_time).abs() < 0.01, "{} fps", ch.animation.fps);
    let bvh_joint = |name: &str| motion.skeleton.joint_names.iter().position(|n| n == name).unwrap_or_else(|| panic!("{name}"));
    // The capture turned about Y so that its rest thighs lie along X (the character's left).
    let rest: Vec<Vector3<f64>> = motion.skeleton.bind_transforms.iter().map(origin).collect();
    let find = |role: &str| bvh_joint(pairs.iter().find(|p| p.0 == role).expect("role").1);
    let across = rest[find("l_hip")] - rest[find("r_hip")];
    let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), across.z.atan2(across.x)).into_inner();
    assert!((turn * Vector3::new(across.x, 0.0, across.z).normalize() - Vector3::x()).norm() < 1e-12);
    let child = |j: usize| (0..rig.skeleton.joint_count()).find(|&c| rig.skeleton.parents[c] == Some(j));
    let (mut worst, mut compared) = (0.0f64, 0);
    for f in 0..expected_frames {
        let world = rig.joint_world_of_frame(f);
        let captured = bvh_world(&motion, f);
        for &(name, capture_name) in pairs {
            let (j, b) = (joint(rig, name), bvh_joint(capture_name));
            let (ours, theirs) = match child(j) {
                Some(c) => {
                    let bc = pairs.iter().find(|p| p.0 == rig.skeleton.joint_names[c]).map(|p| bvh_joint(p.1));
                    let Some(bc) = bc else { continue };
                    (origin(&world[c]) - origin(&world[j]), turn * (origin(&captured[bc]) - origin(&captured[b])))
                }
                None => {
                    // An end joint: its rest aim (head up, hands along the arm, feet forward)
                    // against the capture's first child bone or end site.
                    let aim = match name {
                        "head" => Vector3::y(),
                        "l_wrist" => Vector3::x(),
                        "r_wrist" => -Vector3::x(),
                        _ => Vector3::z(),
                    };
                    let first = (0..motion.channels.len()).find(|&c| motion.skeleton.parents[c] == Some(b));
                    let offset = first.map_or_else(|| motion.end_sites[b].expect("an end site"), |c| motion.offsets[c]);
                    (rotation(&world[j]) * aim, turn * rotation(&captured[b]) * offset)
                }
            };
            worst = worst.max(angle(&ours, &theirs));
            compared += 1;
        }
        // The pelvis turns exactly as the capture's hips.
        let hips = turn * rotation(&captured[0]) * turn.transpose();
        let pelvis = rotation(&world[joint(rig, "pelvis")]);
        worst = worst.max(((((hips.transpose() * pelvis).trace() - 1.0) / 2.0).clamp(-1.0, 1.0)).acos());
    }
    eprintln!("{file}: {compared} bones over {expected_frames} frames, worst direction error {worst:.2e} rad");
    assert!(compared >= 10 * expected_frames);
    assert!(worst < 1e-6, "{file}: a retargeted bone is {worst} rad off the capture's");

    // The root: the hips' displacement from frame 0, scaled by the ratio of leg lengths.
    let leg = |hip: &str, knee: &str| {
        let (h, k) = (bvh_joint(hip), bvh_joint(knee));
        let ankle = (0..rest.len()).find(|&c| motion.skeleton.parents[c] == Some(k)).expect("an ankle");
        (rest[k] - rest[h]).norm() + (rest[ankle] - rest[k]).norm()
    };
    let (l, r) = (pairs.iter().find(|p| p.0 == "l_hip").unwrap(), pairs.iter().find(|p| p.0 == "r_hip").unwrap());
    let (lk, rk) = (pairs.iter().find(|p| p.0 == "l_knee").unwrap(), pairs.iter().find(|p| p.0 == "r_knee").unwrap());
    let scale = 0.85 / (0.5 * (leg(l.1, lk.1) + leg(r.1, rk.1)));
    let pelvis = joint(rig, "pelvis");
    let hips0 = origin(&bvh_world(&motion, 0)[0]);
    let root0 = origin(&rig.joint_world_of_frame(0)[pelvis]);
    for f in (0..expected_frames).step_by(7) {
        let moved = (origin(&rig.joint_world_of_frame(f)[pelvis]) - root0) - turn * (origin(&bvh_world(&motion, f)[0]) - hips0) * scale;
        assert!(moved.norm() < 1e-9, "{file} frame {f}: the root is {moved:?} off the scaled hips");
    }
}

#[test]
fn the_mocapbank_capture_is_retargeted_bone_for_bone() {
    retargeted_bones_follow_the_capture("test_mocapbank.bvh", &MOCAPBANK, 455);
}

#[test]
fn the_mixamo_capture_is_retargeted_bone_for_bone() {
    retargeted_bones_follow_the_capture("test_freebvh.bvh", &MIXAMO, 30);
}

/// Largest distance of every vertex from pure skinning over all frames.
fn residual_per_vertex(ch: &SynthCharacter) -> Vec<f64> {
    let mut worst = vec![0.0f64; ch.animation.vertex_count];
    for f in 0..ch.animation.frame_count() {
        for (v, (p, q)) in ch.animation.frame(f).iter().zip(ch.skinning.frame(f)).enumerate() {
            worst[v] = worst[v].max((point(*p) - point(*q)).norm());
        }
    }
    worst
}

/// Off skinning exactly where the regions say: nowhere outside skirt, jiggle and bulge, and
/// visibly in each of them.
fn residual_is_in_the_regions(ch: &SynthCharacter, what: &str) {
    let worst = residual_per_vertex(ch);
    let r = &ch.regions;
    let inside: std::collections::HashSet<u32> = r.skirt.iter().chain(&r.jiggle).chain(&r.bulge).copied().collect();
    let outside = (0..worst.len() as u32).filter(|v| !inside.contains(v)).map(|v| worst[v as usize]).fold(0.0, f64::max);
    assert!(outside < 1e-6, "{what}: a vertex outside the regions moves {outside} m off skinning");
    for (name, region) in [("skirt", &r.skirt), ("jiggle", &r.jiggle), ("bulge", &r.bulge)] {
        if name == "skirt" && region.is_empty() {
            continue;
        }
        let most = region.iter().map(|&v| worst[v as usize]).fold(0.0, f64::max);
        eprintln!("{what}: {name} ({} vertices) moves up to {:.1} mm off skinning", region.len(), 1000.0 * most);
        assert!(most > 5e-4, "{what}: the {name} region moves only {most} m off skinning");
    }
    // The regions partition the mesh into body and skirt; jiggle and bulge lie in the body.
    assert_eq!(r.body.len() + r.skirt.len(), ch.animation.vertex_count);
    assert!(r.jiggle.iter().chain(&r.bulge).all(|v| r.body.binary_search(v).is_ok()));
}

#[test]
fn the_mocap_character_is_off_skinning_only_in_its_regions() {
    let ch = character(MotionSource::Capture(capture("test_mocapbank.bvh")), 90, None, 0.0);
    // Flesh everywhere: jiggle on the torso, both legs and both arms.
    let pieces_with_jiggle = ch.animation.pieces.iter().filter(|p| ch.regions.jiggle.iter().any(|&v| (v as usize) >= p.first_vertex && (v as usize) < p.first_vertex + p.vertex_count)).count();
    assert_eq!(pieces_with_jiggle, 5, "jiggle on torso, legs and arms");
    residual_is_in_the_regions(&ch, "mocap");
}

#[test]
fn the_quadruped_is_off_skinning_only_in_its_regions() {
    let ch = character(MotionSource::Quadruped, 90, None, 0.0);
    residual_is_in_the_regions(&ch, "quadruped");
}

#[test]
fn the_biceps_swells_with_the_elbow_angle() {
    let ch = character(MotionSource::Capture(capture("test_mocapbank.bvh")), 455, Some(Flesh::Full), 0.0);
    let rig = &ch.truth;
    let (shoulder, elbow, wrist) = (joint(rig, "l_shoulder"), joint(rig, "l_elbow"), joint(rig, "l_wrist"));
    // Left-arm vertices that bulge and do not jiggle: the biceps.
    let arm = ch.animation.pieces.iter().find(|p| p.name == "l_arm").expect("l_arm");
    let biceps: Vec<usize> = ch
        .regions
        .bulge
        .iter()
        .map(|&v| v as usize)
        .filter(|&v| v >= arm.first_vertex && v < arm.first_vertex + arm.vertex_count && ch.regions.jiggle.binary_search(&(v as u32)).is_err())
        .collect();
    assert!(!biceps.is_empty());
    // The displacement in rest space: the residual un-skinned by the vertex's blended rotation.
    let rest_offset = |f: usize, v: usize| -> Vector3<f64> {
        let world = rig.joint_world_of_frame(f);
        let mut blend = Matrix3::zeros();
        for (j, w) in rig.weights.of_vertex(v) {
            blend += rotation(&world[j]) * rotation(&rig.skeleton.bind_transforms[j]).transpose() * w as f64;
        }
        blend.try_inverse().expect("invertible") * (point(ch.animation.frame(f)[v]) - point(ch.skinning.frame(f)[v]))
    };
    // The elbow's bend from the joint positions: (1 - cos) / 2 of the angle between upper arm and forearm.
    let bend = |f: usize| {
        let w = rig.joint_world_of_frame(f);
        (1.0 - angle(&(origin(&w[elbow]) - origin(&w[shoulder])), &(origin(&w[wrist]) - origin(&w[elbow]))).cos()) / 2.0
    };
    let frames = ch.animation.frame_count();
    let bends: Vec<f64> = (0..frames).map(bend).collect();
    let v = *biceps.iter().max_by(|&&a, &&b| rest_offset(frames / 2, a).norm().total_cmp(&rest_offset(frames / 2, b).norm())).expect("a vertex");
    let rest = point(rig.rest_positions[v]);
    let axis = Vector3::new(rest.x, 1.44, 0.0);
    let (lo, hi) = bends.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &b| (lo.min(b), hi.max(b)));
    eprintln!("elbow bend (1 - cos) / 2 from {lo:.3} to {hi:.3} over {frames} frames; vertex {v}");
    assert!(hi - lo > 0.2, "the capture hardly bends the elbow");
    // Proportional to the bend, along a fixed outward direction: offset = bend x constant vector.
    let strongest = (0..frames).max_by(|&a, &b| bends[a].total_cmp(&bends[b])).expect("a frame");
    let per_bend = rest_offset(strongest, v) / bends[strongest];
    assert!(per_bend.norm() > 0.002 && per_bend.dot(&(rest - axis)) > 0.0, "the biceps moves {per_bend:?} per unit bend, not outwards");
    for (f, bend) in bends.iter().enumerate() {
        let off = rest_offset(f, v) - per_bend * *bend;
        assert!(off.norm() < 1e-5, "frame {f}: the biceps is {off:?} off bend x {per_bend:?}");
    }
}

#[test]
fn noise_has_the_asked_deviation_and_spares_the_truth() {
    let motion = MotionSource::Capture(capture("test_mocapbank.bvh"));
    let clean = character(motion.clone(), 30, Some(Flesh::Full), 0.0);
    let noisy = character(motion, 30, Some(Flesh::Full), 4.0);
    assert_eq!(clean.skinning.positions, noisy.skinning.positions, "noise reached skinning.pc2");
    assert_eq!(clean.truth, noisy.truth);
    let d: Vec<f64> = clean
        .animation
        .positions
        .iter()
        .zip(&noisy.animation.positions)
        .flat_map(|(p, q)| (0..3).map(move |k| (q[k] - p[k]) as f64))
        .collect();
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
    eprintln!("{} samples: mean {mean:.2e} m, std {std:.5} m for 4 mm asked", d.len());
    assert!((std / 0.004 - 1.0).abs() < 0.1, "noise std {std} m for 4 mm");
    assert!(mean.abs() < 0.004 * 0.05);
    assert!(synth::generate(&SynthOptions { noise_mm: -1.0, resolution: Resolution::SMALL, frames: 10, ..SynthOptions::default() }).is_err());
}

/// Linear blend skinning written out here, independently of the crate's.
fn skin_by_hand(rig: &Rig, f: usize, v: usize) -> Vector3<f64> {
    let p = Point3::from(point(rig.rest_positions[v]));
    let world = rig.joint_world_of_frame(f);
    let mut out = Vector3::zeros();
    for (j, w) in rig.weights.of_vertex(v) {
        let bind_inverse = rig.skeleton.bind_transforms[j].try_inverse().expect("invertible bind");
        out += (world[j] * bind_inverse).transform_point(&p).coords * w as f64;
    }
    out
}

#[test]
fn the_quadruped_truth_skins_its_skinning_cache() {
    let ch = character(MotionSource::Quadruped, 120, None, 0.0);
    let rig = &ch.truth;
    assert_eq!(rig.skeleton.joint_count(), 19);
    rig.skeleton.check().expect("parents before children");
    // Four legs of three joints, each chain hanging from the chest or the hips.
    for leg in ["lf", "rf", "lh", "rh"] {
        let top = rig.skeleton.joint_names.iter().position(|n| n.starts_with(leg)).expect("a leg");
        assert_eq!(rig.skeleton.parents[top + 1], Some(top));
        assert_eq!(rig.skeleton.parents[top + 2], Some(top + 1));
        let carrier = rig.skeleton.joint_names[rig.skeleton.parents[top].unwrap()].as_str();
        assert!(carrier == "chest" || carrier == "hips");
    }
    for v in 0..ch.animation.vertex_count {
        let sum: f32 = rig.weights.of_vertex(v).map(|(_, w)| w).sum();
        assert!((sum - 1.0).abs() < 1e-5, "vertex {v}: weights sum to {sum}");
    }
    for f in (0..rig.frame_count()).step_by(11) {
        for v in (0..ch.animation.vertex_count).step_by(7) {
            let d = (skin_by_hand(rig, f, v) - point(ch.skinning.frame(f)[v])).norm();
            assert!(d < 1e-5, "frame {f} vertex {v}: skinning.pc2 is {d} from the truth's skinning");
        }
    }
    // It walks, trots and gallops: the body travels, faster in the middle.
    let hips = joint(rig, "hips");
    let speed = |a: usize, b: usize| (origin(&rig.joint_world_of_frame(b)[hips]) - origin(&rig.joint_world_of_frame(a)[hips])).norm() * 30.0 / (b - a) as f64;
    assert!(speed(0, 10) < 0.5 && speed(50, 70) > 1.5, "speeds {} and {}", speed(0, 10), speed(50, 70));
}

#[test]
fn the_skirt_stays_bounded_on_real_motion() {
    let ch = character(MotionSource::Capture(capture("test_mocapbank.bvh")), 455, Some(Flesh::None), 0.0);
    let pelvis = joint(&ch.truth, "pelvis");
    let mut far = 0.0f64;
    for f in 0..ch.animation.frame_count() {
        let root = origin(&ch.truth.joint_world_of_frame(f)[pelvis]);
        for &v in &ch.regions.skirt {
            far = far.max((point(ch.animation.frame(f)[v as usize]) - root).norm());
        }
    }
    // The hem hangs 0.5 m below the pelvis and 0.21 m out: a stable skirt stays within reach.
    assert!(far < 0.75, "a skirt vertex gets {far} m from the pelvis");
}

#[test]
fn a_capture_without_arms_is_refused_by_name_and_nothing_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  JOINT Chest\n  {\n   OFFSET 0 10 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   JOINT Neck\n   {\n    OFFSET 0 10 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT Head\n    {\n     OFFSET 0 5 0\n     CHANNELS 3 Zrotation Xrotation Yrotation\n     End Site\n     {\n      OFFSET 0 5 0\n     }\n    }\n   }\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.04\n0 90 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n0 90 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n";
    let path = dir.path().join("armless.bvh");
    std::fs::write(&path, text).expect("write");
    let Err(err) = synth::generate(&SynthOptions { motion: MotionSource::Capture(path.clone()), resolution: Resolution::SMALL, ..SynthOptions::default() }) else {
        panic!("a capture without arms or legs was retargeted");
    };
    let err = err.to_string();
    for role in ["l_shoulder", "r_elbow", "l_wrist", "l_hip", "r_knee", "r_ankle"] {
        assert!(err.contains(role), "{err}");
    }
    assert!(err.contains("armless.bvh") && !err.contains("pelvis ("), "{err}");
    let out = dir.path().join("out");
    let code = skelcache::cli::run(["skelcache", "--quiet", "synth", "--motion", path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(!out.exists());
    // Malformed files: each a clear error, never a panic.
    let mocap = std::fs::read_to_string(capture("test_mocapbank.bvh")).expect("read");
    for (what, text, expected) in [
        ("channel", mocap.replacen("Zrotation", "\u{e9}rotation", 1), "unknown channel"),
        ("count", mocap.replacen("Frames:\t455", "Frames: many", 1), "Frames: expects a count"),
        ("rate", mocap.replacen("Frame Time:\t0.033333", "Frame Time: 0", 1), "positive number of seconds"),
        ("value", mocap.replacen("-44.0003", "-44.0OO3", 1), "frame 0: expected a number"),
        ("bone", mocap.replacen("OFFSET 2.6153 -25.4187 1.7231", "OFFSET 0 0 0", 1), "zero length"),
    ] {
        let bad = dir.path().join(format!("{what}.bvh"));
        std::fs::write(&bad, text).expect("write");
        let result = synth::generate(&SynthOptions { motion: MotionSource::Capture(bad), resolution: Resolution::SMALL, frames: 5, ..SynthOptions::default() });
        let Err(err) = result else { panic!("{what}: a malformed capture was accepted") };
        assert!(err.to_string().contains(expected), "{what}: {err}");
    }
    // A MOTION section cut short names the frame it ends in.
    let cut = dir.path().join("cut.bvh");
    std::fs::write(&cut, &mocap[..mocap.len() * 3 / 4]).expect("write");
    let err = bvh::read_motion(&cut).expect_err("truncated").to_string();
    assert!(err.contains("cut.bvh") && err.contains("frame "), "{err}");
}

#[test]
fn the_bvh_reader_returns_every_channel_of_every_frame() {
    let path = capture("test_mocapbank.bvh");
    let motion = bvh::read_motion(&path).expect("reads");
    assert_eq!((motion.skeleton.joint_count(), motion.frame_count()), (19, 455));
    assert!((motion.frame_time - 0.033333).abs() < 1e-12);
    assert_eq!(motion.channels[0], [0, 1, 2].map(bvh::Channel::Position).into_iter().chain([2, 0, 1].map(bvh::Channel::Rotation)).collect::<Vec<_>>());
    // The first and last frames, read here from the text: the lines after "Frame Time".
    let text = std::fs::read_to_string(&path).expect("text");
    let lines: Vec<&str> = text.lines().skip_while(|l| !l.starts_with("Frame Time")).skip(1).filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 455);
    let count = motion.channel_count();
    assert_eq!(count, 6 + 18 * 3);
    for (f, line) in [(0, lines[0]), (454, lines[454])] {
        let values: Vec<f64> = line.split_whitespace().map(|x| x.parse().expect("number")).collect();
        assert_eq!(&motion.values[f * count..(f + 1) * count], values.as_slice(), "frame {f}");
    }
    // The End Sites hold the head's, hands' and feet's tips.
    assert_eq!(motion.end_sites.iter().filter(|e| e.is_some()).count(), 5);
}
