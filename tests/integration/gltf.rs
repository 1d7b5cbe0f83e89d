//! glTF reader: counts and clips of the sample files, the ground-truth skin against the evaluated
//! animation, a hand-built file whose every frame is known in closed form, and bad inputs.

#[path = "../fuzz/glb.rs"]
mod glb;

use std::path::{Path, PathBuf};

use serde_json::json;
use skelcache::formats::gltf::{read, GltfRead};
use skelcache::formats::ReadOptions;
use skelcache::math::skinning::skin_frame;
use skelcache::Error;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/gltf").join(name)
}

fn data_path(name: &str) -> PathBuf {
    // The worktree lives at /work/wt/NAME, the main checkout at /work/main: both see /work/shared.
    let p = data(name);
    if p.exists() {
        p
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/gltf").join(name)
    }
}

fn read_clip(name: &str, clip: Option<&str>, fps: Option<f64>) -> GltfRead {
    let options = ReadOptions { clip: clip.map(str::to_string), fps, ..Default::default() };
    read(&data_path(name), &options).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Largest distance between skinning the truth and the evaluated frame, over the vertices not in
/// `skip` (pieces whose morph weights are animated), relative to the diagonal.
fn truth_error(read: &GltfRead, frames: impl Iterator<Item = usize>) -> f64 {
    let rig = read.truth.as_ref().expect("a ground-truth skin");
    let anim = &read.animation;
    let mut skip = vec![false; anim.vertex_count];
    for &p in &read.morph_animated {
        let piece = &anim.pieces[p];
        skip[piece.first_vertex..piece.first_vertex + piece.vertex_count].iter_mut().for_each(|s| *s = true);
    }
    let mut worst = 0.0f64;
    for f in frames {
        let skinned = skin_frame(rig, f);
        for (v, (a, b)) in skinned.iter().zip(anim.frame(f)).enumerate() {
            if !skip[v] {
                let d = (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>().sqrt();
                worst = worst.max(d);
            }
        }
    }
    worst / anim.diagonal()
}

#[test]
fn fox_clips_counts_and_rate() {
    let fox = read_clip("Fox.glb", None, None);
    let names: Vec<&str> = fox.clips.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["Survey", "Walk", "Run"]);
    assert_eq!(fox.clip, "Survey");
    assert_eq!(fox.animation.vertex_count, 1728);
    assert_eq!(fox.animation.topology.as_ref().unwrap().face_count(), 576);
    // Survey: 83 keys at 1/24 s from 0 to 3.4167 s.
    assert_eq!(fox.animation.fps, 24.0);
    assert_eq!(fox.animation.frame_count(), 83);
    assert!((fox.clips[0].duration - 3.4166667).abs() < 1e-5);

    // Walk: 18 keys, 0 to 0.7083 s; at 10 fps Survey has frames 0, 0.1, ..., 3.4 s.
    let walk = read_clip("Fox.glb", Some("Walk"), None);
    assert_eq!(walk.clip, "Walk");
    assert_eq!(walk.animation.frame_count(), 18);
    let slow = read_clip("Fox.glb", None, Some(10.0));
    assert_eq!(slow.animation.frame_count(), 35);
    assert_eq!(slow.animation.fps, 10.0);
    // Same pose at t = 0.5 s: frame 12 at 24 fps, frame 5 at 10 fps.
    let (a, b) = (fox.animation.frame(12), slow.animation.frame(5));
    let d = a.iter().zip(b).map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f32::max)).fold(0.0, f32::max);
    assert!(d < 1e-3, "{d}");
    // Different clips really move differently.
    let moved = fox.animation.frame(5).iter().zip(walk.animation.frame(5)).any(|(p, q)| (p[0] - q[0]).abs() > 1.0);
    assert!(moved);
}

#[test]
fn other_samples_counts() {
    let cesium = read_clip("CesiumMan.gltf", None, None);
    assert_eq!(cesium.animation.vertex_count, 3273);
    // 49 keys at 1/24 s from 0 to 2 s.
    assert_eq!((cesium.animation.fps, cesium.animation.frame_count()), (24.0, 49));
    assert_eq!(cesium.truth.as_ref().unwrap().skeleton.joint_count(), 19);

    let brain = read_clip("BrainStem/BrainStem.gltf", None, Some(5.0));
    assert_eq!(brain.animation.pieces.len(), 59);
    assert_eq!(brain.animation.pieces.iter().map(|p| p.vertex_count).sum::<usize>(), brain.animation.vertex_count);
    assert_eq!(brain.truth.as_ref().unwrap().skeleton.joint_count(), 18);

    let robot = read_clip("RobotExpressive.glb", Some("Wave"), None);
    assert_eq!(robot.clips.len(), 14);
    assert_eq!(robot.truth.as_ref().unwrap().skeleton.joint_count(), 43);
    // The three head pieces carry the animated morph targets.
    assert_eq!(robot.morph_animated.len(), 3);
}

#[test]
fn skinning_the_truth_reproduces_the_animation() {
    for (name, clip, fps) in [
        ("Fox.glb", Some("Run"), None),
        ("CesiumMan.gltf", None, None),
        ("BrainStem/BrainStem.gltf", None, Some(3.0)),
        ("RobotExpressive.glb", Some("Dance"), None),
    ] {
        let r = read_clip(name, clip, fps);
        let frames = r.animation.frame_count();
        assert_eq!(r.truth.as_ref().unwrap().frame_count(), frames);
        let err = truth_error(&r, 0..frames);
        assert!(err < 1e-5, "{name}: {err}");
    }
}

#[test]
fn fox_hierarchy_is_parent_first_and_matches_the_file() {
    let fox = read_clip("Fox.glb", None, None);
    let skeleton = &fox.truth.as_ref().unwrap().skeleton;
    assert_eq!(skeleton.joint_count(), 24);
    for (j, p) in skeleton.parents.iter().enumerate() {
        if let Some(p) = p {
            assert!(*p < j);
        }
    }
    let parent_name = |name: &str| {
        let j = skeleton.joint_names.iter().position(|n| n == name).unwrap();
        skeleton.parents[j].map(|p| skeleton.joint_names[p].as_str())
    };
    // From the file's node tree: _rootJoint hangs under the non-joint node "root".
    assert_eq!(parent_name("_rootJoint"), None);
    assert_eq!(parent_name("b_Root_00"), Some("_rootJoint"));
    assert_eq!(parent_name("b_Hip_01"), Some("b_Root_00"));
    assert_eq!(parent_name("b_Neck_04"), Some("b_Spine02_03"));
}

#[test]
fn weights_are_convex() {
    for name in ["Fox.glb", "CesiumMan.gltf", "RobotExpressive.glb"] {
        let r = read_clip(name, None, Some(2.0));
        let w = &r.truth.as_ref().unwrap().weights;
        assert!(w.influences == 4 || w.influences == 8);
        assert_eq!(w.vertex_count(), r.animation.vertex_count);
        for v in 0..w.vertex_count() {
            let sum: f32 = w.of_vertex(v).map(|(_, x)| x).sum();
            assert!(w.of_vertex(v).all(|(_, x)| x >= 0.0), "{name} vertex {v}");
            assert!((sum - 1.0).abs() < 2e-3, "{name} vertex {v}: weights sum to {sum}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// A hand-built file with a closed-form answer.

/// Buffer and accessors of a glTF under construction: one buffer view per accessor.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<serde_json::Value>,
    accessors: Vec<serde_json::Value>,
}

impl Builder {
    fn add(&mut self, bytes: &[u8], component: u32, kind: &str, count: usize) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()}));
        self.bin.extend_from_slice(bytes);
        self.accessors.push(json!({"bufferView": self.views.len() - 1, "componentType": component, "type": kind, "count": count}));
        self.accessors.len() - 1
    }
    fn f32s(&mut self, values: &[f32], kind: &str, width: usize) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = self.add(&bytes, 5126, kind, values.len() / width);
        // glTF requires bounds on POSITION accessors; give them to every float accessor.
        let lo: Vec<f32> = (0..width).map(|c| values.iter().skip(c).step_by(width).copied().fold(f32::INFINITY, f32::min)).collect();
        let hi: Vec<f32> = (0..width).map(|c| values.iter().skip(c).step_by(width).copied().fold(f32::NEG_INFINITY, f32::max)).collect();
        self.accessors[a]["min"] = json!(lo);
        self.accessors[a]["max"] = json!(hi);
        a
    }
    fn u16s(&mut self, values: &[u16], kind: &str, width: usize) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.add(&bytes, 5123, kind, values.len() / width)
    }
}

/// Two joints, listed child first: "root" at the origin (rotating 0 to 90 degrees about z, LINEAR,
/// and scaled 1 then 2 at t = 0.5, STEP) and "tip" at x = 1 (sliding to x = 2, CUBICSPLINE with flat
/// tangents). A skinned triangle (node translated by 100, which skinning ignores) and, under "tip",
/// a rigid triangle at z = 2 whose morph target lifts its vertex 0 by the animated weight s.
/// With `meshes` false, the same nodes without any mesh.
fn write_bend(dir: &Path, meshes: bool) -> PathBuf {
    let mut b = Builder::default();
    let skinned = b.f32s(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 1.0, 0.0], "VEC3", 3);
    let joints = b.u16s(&[0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0], "VEC4", 4);
    let weights = b.f32s(&[0.0, 1.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "VEC4", 4);
    let rigid = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3", 3);
    let lift = b.f32s(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "VEC3", 3);
    let indices = b.u16s(&[0, 1, 2], "SCALAR", 1);
    // Inverse bind matrices (column-major) in skin order [tip, root]: translate(-1, 0, 0), identity.
    let mut ibm = vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 1.0];
    ibm.extend_from_slice(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    let ibm = b.f32s(&ibm, "MAT4", 16);
    let t01 = b.f32s(&[0.0, 1.0], "SCALAR", 1);
    let t0h = b.f32s(&[0.0, 0.5], "SCALAR", 1);
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let rot = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h], "VEC4", 4);
    let scale = b.f32s(&[1.0, 1.0, 1.0, 2.0, 2.0, 2.0], "VEC3", 3);
    // CUBICSPLINE: (in-tangent, value, out-tangent) per key.
    let slide = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0], "VEC3", 3);
    let morph = b.f32s(&[0.0, 1.0], "SCALAR", 1);

    let mut nodes = vec![
        json!({"name": "root", "children": [1]}),
        json!({"name": "tip", "translation": [1.0, 0.0, 0.0], "children": if meshes { json!([3]) } else { json!([]) }}),
    ];
    let mut channels = vec![
        json!({"sampler": 0, "target": {"node": 0, "path": "rotation"}}),
        json!({"sampler": 1, "target": {"node": 0, "path": "scale"}}),
        json!({"sampler": 2, "target": {"node": 1, "path": "translation"}}),
    ];
    if meshes {
        nodes.push(json!({"name": "skinned", "mesh": 0, "skin": 0, "translation": [100.0, 0.0, 0.0]}));
        nodes.push(json!({"name": "rigid", "mesh": 1, "translation": [0.0, 0.0, 2.0]}));
        channels.push(json!({"sampler": 3, "target": {"node": 3, "path": "weights"}}));
    }
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": if meshes { json!([0, 2]) } else { json!([0]) }}],
        "nodes": nodes,
        "animations": [{
            "name": "Bend",
            "channels": channels,
            "samplers": [
                {"input": t01, "output": rot, "interpolation": "LINEAR"},
                {"input": t0h, "output": scale, "interpolation": "STEP"},
                {"input": t01, "output": slide, "interpolation": "CUBICSPLINE"},
                {"input": t01, "output": morph, "interpolation": "LINEAR"}
            ]
        }],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"uri": "bend.bin", "byteLength": b.bin.len()}]
    });
    if meshes {
        doc["meshes"] = json!([
            {"name": "skin", "primitives": [{"attributes": {"POSITION": skinned, "JOINTS_0": joints, "WEIGHTS_0": weights}}]},
            {"name": "lid", "weights": [0.0], "primitives": [{"attributes": {"POSITION": rigid}, "indices": indices, "targets": [{"POSITION": lift}]}]}
        ]);
        doc["skins"] = json!([{"joints": [1, 0], "inverseBindMatrices": ibm}]);
    }
    std::fs::write(dir.join("bend.bin"), &b.bin).unwrap();
    let path = dir.join("bend.gltf");
    std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    path
}

fn rot_z(theta: f64, p: [f64; 3]) -> [f64; 3] {
    let (s, c) = theta.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]
}

#[test]
fn hand_built_file_matches_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_bend(dir.path(), true);
    let r = read(&path, &ReadOptions { fps: Some(4.0), ..Default::default() }).unwrap();
    assert_eq!(r.clip, "Bend");
    assert_eq!(r.animation.frame_count(), 5);
    assert_eq!(r.animation.vertex_count, 6);
    // The skinned triangle has no indices: implicit faces.
    let topo = r.animation.topology.as_ref().unwrap();
    assert_eq!(topo.face_vertex_indices, [0, 1, 2, 3, 4, 5]);
    let pieces: Vec<(&str, usize, usize)> =
        r.animation.pieces.iter().map(|p| (p.name.as_str(), p.first_vertex, p.vertex_count)).collect();
    assert_eq!(pieces, [("rigid/lid/0", 0, 3), ("skinned/skin/0", 3, 3)]);
    for f in 0..5 {
        let s = f as f64 / 4.0;
        let theta = s * std::f64::consts::FRAC_PI_2; // slerp: constant angular speed
        let sigma = if s < 0.5 { 1.0 } else { 2.0 }; // STEP
        let hh = 3.0 * s * s - 2.0 * s * s * s; // Hermite with flat tangents, 1 -> 2
        let world = |p: [f64; 3]| rot_z(theta, p.map(|c| c * sigma));
        // Scene order (depth first from root): the lid under "tip" comes before the skinned node.
        let expected = [
            // Rigid lid: tip world (root * translate(1 + h)) * translate(0, 0, 2), vertex 0 lifted by s.
            world([1.0 + hh, 0.0, 2.0 + s]),
            world([2.0 + hh, 0.0, 2.0]),
            world([1.0 + hh, 1.0, 2.0]),
            world([1.0, 0.0, 0.0]),
            world([2.0 + hh / 2.0, 0.0, 0.0]),
            world([2.0 + hh, 1.0, 0.0]),
        ];
        for (v, (e, got)) in expected.iter().zip(r.animation.frame(f)).enumerate() {
            for k in 0..3 {
                assert!((e[k] - got[k] as f64).abs() < 1e-5, "frame {f} vertex {v}: expected {e:?}, got {got:?}");
            }
        }
    }

    // Truth: parent first ("root", then "tip"), weights remapped to that order, the lid bound rigidly to "tip".
    let rig = r.truth.as_ref().unwrap();
    assert_eq!(rig.skeleton.joint_names, ["root", "tip"]);
    assert_eq!(rig.skeleton.parents, [None, Some(0)]);
    let tip_bind = rig.skeleton.bind_transforms[1];
    assert!((tip_bind[(0, 3)] - 1.0).abs() < 1e-12 && (rig.skeleton.bind_transforms[0] - nalgebra::Matrix4::identity()).amax() < 1e-12);
    let on = |v: usize| -> Vec<(usize, f32)> { rig.weights.of_vertex(v).filter(|(_, w)| *w > 0.0).collect() };
    assert_eq!(on(5), [(1, 1.0)]);
    assert_eq!(on(3), [(0, 1.0)]);
    assert_eq!(on(4), [(1, 0.5), (0, 0.5)]);
    assert_eq!(on(0), [(1, 1.0)]);
    assert_eq!(r.morph_animated, [0]);
    assert!(truth_error(&r, 0..5) < 1e-6);
    // At t = 0 the morph weight is 0, so the lid matches too.
    let skinned = skin_frame(rig, 0);
    for (a, b) in skinned.iter().zip(r.animation.frame(0)) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-5));
    }
}

// ---------------------------------------------------------------------------------------------
// Bad inputs

fn message(e: Error) -> String {
    e.to_string()
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    // Not a glTF at all, under either extension.
    std::fs::write(d.join("notes.gltf"), "just some text").unwrap();
    let m = message(read(&d.join("notes.gltf"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("notes.gltf") && m.contains("not a glTF"), "{m}");
    std::fs::write(d.join("image.glb"), [0x89u8, b'P', b'N', b'G', 0, 0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
    let m = message(read(&d.join("image.glb"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("not a binary glTF") && m.contains("at byte 0"), "{m}");
    // JSON that is not a glTF document.
    std::fs::write(d.join("other.gltf"), "{\"hello\": 1}").unwrap();
    let m = message(read(&d.join("other.gltf"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("not a valid glTF 2.0 file"), "{m}");

    // Truncated .glb: the header's length no longer fits; the offset is where the file ends.
    let fox = std::fs::read(data_path("Fox.glb")).unwrap();
    std::fs::write(d.join("cut.glb"), &fox[..100_000]).unwrap();
    let m = message(read(&d.join("cut.glb"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("truncated") && m.contains("at byte 100000"), "{m}");
    std::fs::write(d.join("stub.glb"), &fox[..7]).unwrap();
    let m = message(read(&d.join("stub.glb"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("truncated") && m.contains("at byte 7"), "{m}");
    // A chunk that claims more than the file (header length patched to the cut size).
    let mut patched = fox[..100_000].to_vec();
    patched[8..12].copy_from_slice(&100_000u32.to_le_bytes());
    std::fs::write(d.join("chunk.glb"), &patched).unwrap();
    let m = message(read(&d.join("chunk.glb"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("truncated") && m.contains("chunk 1"), "{m}");

    // Missing buffer file: named.
    let sub = d.join("brain");
    std::fs::create_dir(&sub).unwrap();
    std::fs::copy(data_path("BrainStem/BrainStem.gltf"), sub.join("BrainStem.gltf")).unwrap();
    let m = message(read(&sub.join("BrainStem.gltf"), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("BrainStem0.bin"), "{m}");

    // Unknown clip: the message lists the clips.
    let options = ReadOptions { clip: Some("Gallop".into()), ..Default::default() };
    let m = message(read(&data_path("Fox.glb"), &options).unwrap_err());
    assert!(m.contains("Gallop") && m.contains("Survey, Walk, Run"), "{m}");

    // No mesh in the scene.
    let none = d.join("nomesh");
    std::fs::create_dir(&none).unwrap();
    let m = message(read(&write_bend(&none, false), &ReadOptions::default()).unwrap_err());
    assert!(m.contains("no mesh"), "{m}");

    // A buffer shorter than the document says, and a bad frame rate.
    let short = d.join("short");
    std::fs::create_dir(&short).unwrap();
    let path = write_bend(&short, true);
    let bin = std::fs::read(short.join("bend.bin")).unwrap();
    std::fs::write(short.join("bend.bin"), &bin[..bin.len() / 2]).unwrap();
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("buffer 0") && m.contains("declares"), "{m}");
    write_bend(&short, true);
    let m = message(read(&path, &ReadOptions { fps: Some(-3.0), ..Default::default() }).unwrap_err());
    assert!(m.contains("-3"), "{m}");

    // A buffer URI outside the glTF's folder is refused by name, never read: an absolute path, a
    // file: URL, one climbing out with ".." (each naming a file that exists).
    let outside = d.join("outside");
    std::fs::create_dir(&outside).unwrap();
    let path = write_bend(&outside, true);
    let secret = d.join("secret.bin");
    std::fs::write(&secret, std::fs::read(outside.join("bend.bin")).unwrap()).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    for uri in [secret.display().to_string(), format!("file://{}", secret.display()), "../secret.bin".to_string()] {
        std::fs::write(&path, text.replace("\"bend.bin\"", &format!("{uri:?}"))).unwrap();
        let m = message(read(&path, &ReadOptions::default()).unwrap_err());
        assert!(m.contains("buffer 0") && m.contains("not a file inside the glTF's folder"), "{uri}: {m}");
    }
    std::fs::write(&path, &text).unwrap();
    assert!(read(&path, &ReadOptions::default()).is_ok(), "a relative buffer beside the glTF is read");
    std::fs::remove_file(&secret).unwrap();

    // Nothing was written beside the inputs.
    let mut names: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["brain", "chunk.glb", "cut.glb", "image.glb", "nomesh", "notes.gltf", "other.gltf", "outside", "short", "stub.glb"]);
}

#[test]
fn second_influence_set_is_used() {
    // Joint "b" (only in JOINTS_1, weight 1/4) rises by 4 over one second; joint "a" stays.
    let mut b = Builder::default();
    let pos = b.f32s(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], "VEC3", 3);
    let j0 = b.u16s(&[0; 12], "VEC4", 4);
    let w0 = b.f32s(&[0.75, 0.0, 0.0, 0.0, 0.75, 0.0, 0.0, 0.0, 0.75, 0.0, 0.0, 0.0], "VEC4", 4);
    let j1 = b.u16s(&[1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], "VEC4", 4);
    let w1 = b.f32s(&[0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0], "VEC4", 4);
    let t = b.f32s(&[0.0, 1.0], "SCALAR", 1);
    let rise = b.f32s(&[0.0, 0.0, 0.0, 0.0, 4.0, 0.0], "VEC3", 3);
    let doc = json!({
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [{"name": "a"}, {"name": "b"}, {"mesh": 0, "skin": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": j0, "WEIGHTS_0": w0, "JOINTS_1": j1, "WEIGHTS_1": w1}}]}],
        "skins": [{"joints": [0, 1]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 1, "path": "translation"}}],
                        "samplers": [{"input": t, "output": rise}]}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"uri": "eight.bin", "byteLength": b.bin.len()}]
    });
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("eight.bin"), &b.bin).unwrap();
    let path = dir.path().join("eight.gltf");
    std::fs::write(&path, doc.to_string()).unwrap();
    let r = read(&path, &ReadOptions { fps: Some(2.0), ..Default::default() }).unwrap();
    // Unnamed clip, default LINEAR sampler, no inverse bind matrices (identities).
    assert_eq!(r.clip, "animation_0");
    assert_eq!(r.animation.frame_count(), 3);
    for (f, rise) in [(0, 0.0f32), (1, 0.5), (2, 1.0)] {
        for (v, p) in r.animation.frame(f).iter().enumerate() {
            assert!((p[1] - rise).abs() < 1e-6, "frame {f} vertex {v}: {p:?}");
        }
    }
    let rig = r.truth.as_ref().unwrap();
    assert_eq!(rig.weights.influences, 8);
    assert!(truth_error(&r, 0..3) < 1e-6);
}

#[test]
fn absurd_sizes_and_corrupt_accessors_are_refused() {
    // A rate that would need ~600 GB of positions: refused before allocating.
    let m = message(read(&data_path("Fox.glb"), &ReadOptions { fps: Some(1e8), ..Default::default() }).unwrap_err());
    assert!(m.contains("Survey") && m.contains("more than"), "{m}");

    // A buffer view that claims more bytes than its buffer holds.
    let dir = tempfile::tempdir().unwrap();
    let path = write_bend(dir.path(), true);
    let mut doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    doc["bufferViews"][0]["byteLength"] = json!(1_000_000);
    std::fs::write(&path, doc.to_string()).unwrap();
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("bend.gltf") && m.contains("buffer view 0") && m.contains("past the end"), "{m}");

    // An accessor of the wrong component type for its role (skin weights as u32).
    let path = write_bend(dir.path(), true);
    let mut doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    doc["accessors"][2]["componentType"] = json!(5125);
    doc["accessors"][2].as_object_mut().unwrap().remove("min");
    doc["accessors"][2].as_object_mut().unwrap().remove("max");
    std::fs::write(&path, doc.to_string()).unwrap();
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("skinned/skin/0 WEIGHTS_0") && m.contains("U32"), "{m}");
}

/// A change to a glTF document.
type Edit = fn(&mut serde_json::Value);

/// Fox.glb with its JSON chunk changed by `edit`, written to `dir/name`.
fn fox_edited(dir: &Path, name: &str, edit: Edit) -> PathBuf {
    let bytes = std::fs::read(data_path("Fox.glb")).unwrap();
    let (json, bin) = glb::split(&bytes).unwrap();
    let mut doc: serde_json::Value = serde_json::from_slice(&json).unwrap();
    edit(&mut doc);
    let path = dir.join(name);
    std::fs::write(&path, glb::join(doc.to_string().as_bytes(), bin.as_deref())).unwrap();
    path
}

#[test]
fn references_to_missing_elements_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    // Issue 18's case: POSITION names accessor 999, which gltf-json's validation indexed (a panic).
    let path = fox_edited(dir.path(), "position.glb", |d| d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(999));
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("position.glb: meshes[0].primitives[0].attributes.POSITION: accessor 999 does not exist (the file has 71)"), "{m}");
    // The binary says it in one line with exit code 1, not a panic's 101.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_skelcache")).arg("info").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.trim().lines().count() == 1 && stderr.contains("accessor 999"), "{stderr}");

    // Every other reference the reader follows; channels, which the crate's validation skips (their
    // node and path were unwrapped later: panics too), among them.
    let cases: [(Edit, &str); 12] = [
        (|d| d["animations"][1]["channels"][0]["target"]["node"] = json!(999), "animations[1].channels[0].target.node: node 999 does not exist (the file has 26)"),
        (|d| d["animations"][0]["channels"][3]["target"]["path"] = json!("bogus"), "animations[0].channels[3].target.path is not translation, rotation, scale or weights"),
        (|d| d["animations"][0]["channels"][2]["sampler"] = json!(21), "animations[0].channels[2].sampler: sampler 21 does not exist (the file has 21)"),
        (|d| d["animations"][2]["samplers"][4]["output"] = json!(71), "animations[2].samplers[4].output: accessor 71 does not exist"),
        (|d| d["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"] = json!(80), "attributes.JOINTS_0: accessor 80 does not exist"),
        (|d| d["meshes"][0]["primitives"][0]["targets"] = json!([{"POSITION": 500}]), "meshes[0].primitives[0].targets[0].POSITION: accessor 500"),
        (|d| d["scene"] = json!(1), "scene: scene 1 does not exist (the file has 1)"),
        (|d| d["nodes"][0]["children"] = json!([2, 26]), "nodes[0].children[1]: node 26 does not exist"),
        (|d| d["nodes"][1]["skin"] = json!(3), "nodes[1].skin: skin 3 does not exist"),
        (|d| d["skins"][0]["joints"][5] = json!(4000), "skins[0].joints[5]: node 4000 does not exist"),
        (|d| d["accessors"][0]["bufferView"] = json!(8), "accessors[0].bufferView: buffer view 8 does not exist (the file has 8)"),
        (|d| d["bufferViews"][0]["buffer"] = json!(1), "bufferViews[0].buffer: buffer 1 does not exist (the file has 1)"),
    ];
    for (i, (edit, expected)) in cases.into_iter().enumerate() {
        let name = format!("case{i}.glb");
        let path = fox_edited(dir.path(), &name, edit);
        let m = message(read(&path, &ReadOptions::default()).unwrap_err());
        assert!(m.contains(&name) && m.contains(expected), "case {i}: {m}");
    }
}

#[test]
fn errors_found_while_evaluating_name_the_file() {
    // Both named only the clip ("bend_Bend: ...") or the joint, not the file.
    let dir = tempfile::tempdir().unwrap();
    let path = write_bend(dir.path(), true);
    let bin_path = dir.path().join("bend.bin");
    let bin = std::fs::read(&bin_path).unwrap();

    // A NaN coordinate: the skinned triangle's first x is the bin's first float.
    let mut nan = bin.clone();
    nan[..4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&bin_path, &nan).unwrap();
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("bend.gltf: frame 0, vertex ") && m.contains("has a non-finite position"), "{m}");

    // Inverse bind matrices of zeros, which no bind pose inverts.
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let view = &doc["bufferViews"][doc["accessors"][doc["skins"][0]["inverseBindMatrices"].as_u64().unwrap() as usize]["bufferView"].as_u64().unwrap() as usize];
    let (start, len) = (view["byteOffset"].as_u64().unwrap() as usize, view["byteLength"].as_u64().unwrap() as usize);
    let mut singular = bin.clone();
    singular[start..start + len].iter_mut().for_each(|b| *b = 0);
    std::fs::write(&bin_path, &singular).unwrap();
    let m = message(read(&path, &ReadOptions::default()).unwrap_err());
    assert!(m.contains("bend.gltf: joint ") && m.contains("inverse bind matrix is not invertible"), "{m}");
}
