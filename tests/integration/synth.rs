//! The benchmark character: determinism, sizes, weights, ground truth consistency, secondary motion
//! that is really there and depends on history, collisions, the rig JSON files and the fixture.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Matrix3, Point3, Vector3};
use skelcache::formats::rig_json;
use skelcache::math::skinning::skin_frame;
use skelcache::model::{Rig, Transform};
use skelcache::synth::{self, output, Resolution, SynthCharacter, SynthOptions};
use skelcache::Error;

fn full() -> &'static SynthCharacter {
    static FULL: OnceLock<SynthCharacter> = OnceLock::new();
    FULL.get_or_init(|| synth::generate(&SynthOptions::default()).expect("the default character generates"))
}

fn small(seed: u64) -> SynthCharacter {
    synth::generate(&SynthOptions { frames: 40, seed, resolution: Resolution::SMALL, ..SynthOptions::default() }).expect("the small character generates")
}

fn origin(m: &Transform) -> Vector3<f64> {
    Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])
}

fn rotation(m: &Transform) -> Matrix3<f64> {
    m.fixed_view::<3, 3>(0, 0).into_owned()
}

/// Angle of the rotation taking `a` to `b`.
fn rotation_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let r = a.transpose() * b;
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f64 {
    (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum::<f64>().sqrt()
}

fn joint(rig: &Rig, name: &str) -> usize {
    rig.skeleton.joint_names.iter().position(|n| n == name).unwrap_or_else(|| panic!("joint {name} is missing"))
}

#[test]
fn deterministic_for_a_seed_and_different_for_another() {
    let (a, b, c) = (small(7), small(7), small(8));
    assert_eq!(a.animation.positions, b.animation.positions);
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.regions, b.regions);
    let diag = a.animation.diagonal();
    let moved = a.animation.positions.iter().zip(&c.animation.positions).map(|(p, q)| dist(*p, *q)).fold(0.0, f64::max);
    assert!(moved > 0.05 * diag, "seeds 7 and 8 differ by only {moved} (diagonal {diag})");
    // The seed changes the motion, not the character.
    assert_eq!(a.truth.rest_positions, c.truth.rest_positions);
    assert_ne!(a.truth.joint_world, c.truth.joint_world);
}

#[test]
fn sizes_and_skeleton_are_in_range() {
    let ch = full();
    let v = ch.animation.vertex_count;
    assert!((8_000..=12_000).contains(&v), "{v} vertices");
    assert_eq!(ch.animation.frame_count(), 400);
    assert_eq!(ch.truth.frame_count(), 400);
    assert_eq!(ch.truth.rest_positions.len(), v);
    let rig = &ch.truth;
    assert!(rig.skeleton.joint_count() >= 15);
    rig.skeleton.check().expect("parents come before children");
    let pelvis = joint(rig, "pelvis");
    assert_eq!(rig.skeleton.parents[pelvis], None);
    assert_eq!(rig.skeleton.parents.iter().filter(|p| p.is_none()).count(), 1, "a single root");
    for name in ["spine", "chest", "neck", "head", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"] {
        joint(rig, name);
    }
    // Head above the pelvis above the knees above the ankles in the bind pose, arms to the sides.
    let y = |n: &str| origin(&rig.skeleton.bind_transforms[joint(rig, n)]).y;
    assert!(y("head") > y("chest") && y("chest") > y("pelvis") && y("pelvis") > y("l_knee") && y("l_knee") > y("l_ankle"));
    assert!(origin(&rig.skeleton.bind_transforms[joint(rig, "l_wrist")]).x > 0.5);
    assert!(origin(&rig.skeleton.bind_transforms[joint(rig, "r_wrist")]).x < -0.5);
    // The regions partition the mesh; the jiggle lies in the body.
    let r = &ch.regions;
    assert_eq!(r.body.len() + r.skirt.len(), v);
    let mut all: Vec<u32> = r.body.iter().chain(&r.skirt).copied().collect();
    all.sort_unstable();
    assert!(all.iter().enumerate().all(|(i, &x)| i as u32 == x));
    assert!(!r.jiggle.is_empty() && r.jiggle.iter().all(|j| r.body.binary_search(j).is_ok()));
    assert!(r.skirt.len() > 500);
    let s = small(1);
    assert!((200..1000).contains(&s.animation.vertex_count), "{} vertices in the small variant", s.animation.vertex_count);
    assert_eq!(s.animation.frame_count(), 40);
    assert!(synth::generate(&SynthOptions { frames: 1, seed: 1, resolution: Resolution::SMALL, ..SynthOptions::default() }).is_err());
    let shortest = synth::generate(&SynthOptions { frames: 2, seed: 1, resolution: Resolution::SMALL, ..SynthOptions::default() }).expect("two frames");
    assert_eq!((shortest.animation.frame_count(), shortest.truth.frame_count()), (2, 2));
}

#[test]
fn the_mesh_is_closed_and_the_skirt_open_only_at_waist_and_hem() {
    // Every edge of a closed piece is shared by exactly two faces.
    let ch = small(1);
    let topo = ch.animation.topology.as_ref().expect("topology");
    let mut count = std::collections::HashMap::new();
    for face in topo.faces() {
        for k in 0..face.len() {
            let (a, b) = (face[k], face[(k + 1) % face.len()]);
            *count.entry(if a < b { (a, b) } else { (b, a) }).or_insert(0) += 1;
        }
    }
    let skirt_start = ch.regions.skirt[0];
    let boundary: Vec<_> = count.iter().filter(|(_, &n)| n != 2).map(|(e, _)| *e).collect();
    assert!(count.values().all(|&n| n <= 2));
    assert!(boundary.iter().all(|e| e.0 >= skirt_start), "the body has open edges: {:?}", &boundary[..boundary.len().min(5)]);
}

#[test]
fn weights_are_convex_sparse_and_smooth() {
    let ch = full();
    let w = &ch.truth.weights;
    assert!(w.influences <= 4);
    let joints = ch.truth.skeleton.joint_count();
    let dense = |v: usize| {
        let mut d = vec![0.0f64; joints];
        for (j, x) in w.of_vertex(v) {
            d[j] += x as f64;
        }
        d
    };
    for v in 0..ch.animation.vertex_count {
        let mut sum = 0.0;
        for (j, x) in w.of_vertex(v) {
            assert!(j < joints && x >= 0.0 && x <= 1.0 + 1e-6, "vertex {v}: joint {j} weight {x}");
            sum += x as f64;
        }
        assert!((sum - 1.0).abs() < 1e-5, "vertex {v}: weights sum to {sum}");
    }
    // Smooth: neighbours on the mesh never jump far in weight space.
    let topo = ch.animation.topology.as_ref().expect("topology");
    let (worst, edge) = topo
        .edges()
        .iter()
        .map(|&[a, b]| (dense(a as usize).iter().zip(dense(b as usize)).map(|(x, y)| (x - y).abs()).sum::<f64>(), [a, b]))
        .fold((0.0, [0, 0]), |m, e| if e.0 > m.0 { e } else { m });
    assert!(worst < 0.6, "weights jump by {worst} (L1) across edge {edge:?}");
}

/// Linear blend skinning written out here, independently of the crate's.
fn skin_by_hand(rig: &Rig, f: usize, v: usize) -> [f32; 3] {
    let p = rig.rest_positions[v];
    let p = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let world = rig.joint_world_of_frame(f);
    let mut out = Vector3::zeros();
    for (j, w) in rig.weights.of_vertex(v) {
        let bind_inverse = rig.skeleton.bind_transforms[j].try_inverse().expect("invertible bind");
        out += (world[j] * bind_inverse).transform_point(&p).coords * w as f64;
    }
    [out.x as f32, out.y as f32, out.z as f32]
}

#[test]
fn truth_skinning_reproduces_the_pure_skinning_cache() {
    let ch = full();
    let rig = &ch.truth;
    for f in 0..ch.skinning.frame_count() {
        assert_eq!(skin_frame(rig, f), ch.skinning.frame(f), "frame {f}");
    }
    for f in [0, 133, 399] {
        for v in (0..ch.animation.vertex_count).step_by(97) {
            assert!(dist(skin_by_hand(rig, f, v), ch.skinning.frame(f)[v]) < 1e-5, "frame {f} vertex {v}");
        }
    }
    // A real skeleton: every bone keeps its bind length on every frame.
    for f in 0..rig.frame_count() {
        let world = rig.joint_world_of_frame(f);
        for (j, p) in rig.skeleton.parents.iter().enumerate() {
            if let Some(p) = p {
                let bind = (origin(&rig.skeleton.bind_transforms[j]) - origin(&rig.skeleton.bind_transforms[*p])).norm();
                let now = (origin(&world[j]) - origin(&world[*p])).norm();
                assert!((bind - now).abs() < 1e-9, "frame {f}: bone {j} is {now} long, bind {bind}");
            }
        }
    }
}

/// Largest residual (cache minus pure skinning) of each vertex over all frames.
fn residual_per_vertex(ch: &SynthCharacter) -> Vec<f64> {
    let mut worst = vec![0.0f64; ch.animation.vertex_count];
    for f in 0..ch.animation.frame_count() {
        for (v, (p, q)) in ch.animation.frame(f).iter().zip(ch.skinning.frame(f)).enumerate() {
            worst[v] = worst[v].max(dist(*p, *q));
        }
    }
    worst
}

#[test]
fn residual_lives_on_the_skirt_and_the_belly_only() {
    let ch = full();
    let diag = ch.animation.diagonal();
    let worst = residual_per_vertex(ch);
    let skirt = ch.regions.skirt.iter().map(|&v| worst[v as usize]).fold(0.0, f64::max);
    assert!(skirt >= 0.01 * diag, "skirt residual {:.3}% of the diagonal", 100.0 * skirt / diag);
    let jiggle = ch.regions.jiggle.iter().map(|&v| worst[v as usize]).fold(0.0, f64::max);
    assert!(jiggle >= 0.002 * diag, "jiggle residual {:.4}% of the diagonal", 100.0 * jiggle / diag);
    let mut elsewhere = 0.0f64;
    for &v in &ch.regions.body {
        if ch.regions.jiggle.binary_search(&v).is_err() {
            elsewhere = elsewhere.max(worst[v as usize]);
        }
    }
    eprintln!(
        "largest residual: skirt {:.2}%, jiggle {:.3}%, elsewhere {:.2e}% of the diagonal {diag:.3}",
        100.0 * skirt / diag,
        100.0 * jiggle / diag,
        100.0 * elsewhere / diag
    );
    assert!(elsewhere < 1e-6 * diag, "residual {elsewhere} away from skirt and jiggle");
}

struct FrameState {
    local: Vec<Matrix3<f64>>,
    up: Vector3<f64>,
    /// Root velocity in the root's heading frame, root yaw rate, local angular velocities.
    root_velocity: Vector3<f64>,
    yaw_rate: f64,
    angular: Vec<f64>,
}

fn frame_states(rig: &Rig, fps: f64) -> Vec<FrameState> {
    let root = rig.skeleton.parents.iter().position(|p| p.is_none()).expect("root");
    let locals: Vec<Vec<Matrix3<f64>>> =
        (0..rig.frame_count()).map(|f| rig.joint_local_of_frame(f).iter().map(rotation).collect()).collect();
    let heading = |f: usize| {
        let z = rotation(&rig.joint_world_of_frame(f)[root]) * Vector3::z();
        z.x.atan2(z.z)
    };
    (1..rig.frame_count() - 1)
        .map(|f| {
            let world = rig.joint_world_of_frame(f);
            let velocity = (origin(&rig.joint_world_of_frame(f + 1)[root]) - origin(&rig.joint_world_of_frame(f - 1)[root])) * (fps / 2.0);
            let mut turn = heading(f + 1) - heading(f - 1);
            turn = (turn + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            FrameState {
                local: locals[f].clone(),
                up: rotation(&world[root]) * Vector3::y(),
                root_velocity: nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), -heading(f)) * velocity,
                yaw_rate: turn * fps / 2.0,
                angular: (0..locals[f].len()).map(|j| rotation_angle(&locals[f - 1][j], &locals[f + 1][j]) * fps / 2.0).collect(),
            }
        })
        .collect()
}

#[test]
fn the_skirt_depends_on_the_motion_history() {
    let ch = full();
    let rig = &ch.truth;
    let diag = ch.animation.diagonal();
    let root = rig.skeleton.parents.iter().position(|p| p.is_none()).expect("root");
    let states = frame_states(rig, ch.animation.fps);
    // The skirt in the pelvis's frame, so where the body stands and faces does not count.
    let skirt_local = |f: usize| -> Vec<Vector3<f64>> {
        let inverse = rig.joint_world_of_frame(f)[root].try_inverse().expect("invertible");
        ch.regions
            .skirt
            .iter()
            .map(|&v| {
                let p = ch.animation.frame(f)[v as usize];
                inverse.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).coords
            })
            .collect()
    };
    let skirts: Vec<Vec<Vector3<f64>>> = (0..ch.animation.frame_count()).map(skirt_local).collect();
    // Pairs at least 10 frames apart, joint pose within 0.03 rad, some velocity 0.5 (m/s or rad/s) apart.
    let mut candidates = 0;
    let mut best = (0.0f64, 0, 0, 0.0, 0.0);
    for a in 0..states.len() {
        for b in a + 10..states.len() {
            let (sa, sb) = (&states[a], &states[b]);
            let pose = (0..sa.local.len())
                .filter(|&j| j != root)
                .map(|j| rotation_angle(&sa.local[j], &sb.local[j]))
                .fold(sa.up.angle(&sb.up), f64::max);
            if pose > 0.03 {
                continue;
            }
            let velocity = (sa.root_velocity - sb.root_velocity)
                .norm()
                .max((sa.yaw_rate - sb.yaw_rate).abs())
                .max(sa.angular.iter().zip(&sb.angular).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max));
            if velocity < 0.5 {
                continue;
            }
            candidates += 1;
            let (fa, fb) = (a + 1, b + 1);
            let differ = skirts[fa].iter().zip(&skirts[fb]).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max);
            if differ > best.0 {
                best = (differ, fa, fb, pose, velocity);
            }
        }
    }
    let (differ, fa, fb, pose, velocity) = best;
    eprintln!(
        "{candidates} same-pose pairs with different velocities; frames {fa} and {fb}: pose within {pose:.4} rad, velocities differ by {velocity:.2}, skirts by {:.2}% of the diagonal",
        100.0 * differ / diag
    );
    assert!(candidates > 0, "the motion has no two frames with the same pose and different velocities");
    assert!(differ > 0.005 * diag, "skirts of same-pose frames differ by at most {:.3}% of the diagonal", 100.0 * differ / diag);
}

#[test]
fn the_skirt_stays_outside_the_leg_capsules() {
    let ch = full();
    let rig = &ch.truth;
    // The capsules enclose the legs of the rest mesh (between ankle and hip).
    for c in &ch.capsules {
        let (a, b) = (origin(&rig.skeleton.bind_transforms[c.from_joint]), origin(&rig.skeleton.bind_transforms[c.to_joint]));
        for (v, p) in rig.rest_positions.iter().enumerate() {
            let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let side = (p.x > 0.0) == (a.x > 0.0);
            if side && p.x.abs() > 0.02 && p.y > b.y + 0.05 && p.y < a.y && ch.regions.body.binary_search(&(v as u32)).is_ok() {
                let ab = b - a;
                let q = a + ab * ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                // Only the leg's own surface: torso vertices are farther from the axis than the leg radius.
                if (p - q).norm() < 0.12 && v >= ch.animation.pieces[1].first_vertex {
                    assert!((p - q).norm() <= c.radius, "leg vertex {v} is outside its capsule");
                }
            }
        }
    }
    let mut closest = f64::INFINITY;
    for f in 0..ch.animation.frame_count() {
        let world = rig.joint_world_of_frame(f);
        for c in &ch.capsules {
            let (a, b) = (origin(&world[c.from_joint]), origin(&world[c.to_joint]));
            let ab = b - a;
            for &v in &ch.regions.skirt {
                let p = ch.animation.frame(f)[v as usize];
                let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let q = a + ab * ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                let gap = (p - q).norm() - c.radius;
                closest = closest.min(gap);
                assert!(gap > -1e-4, "frame {f}: skirt vertex {v} is {:.5} inside a leg capsule", -gap);
            }
        }
    }
    eprintln!("closest skirt-to-capsule gap {closest:.5}");
    // The legs really push the skirt: it comes close to them.
    assert!(closest < 0.01, "the skirt never comes within 1 cm of the legs ({closest})");
}

#[test]
fn rig_json_round_trips_and_rejects_bad_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ch = small(3);
    let path = dir.path().join("truth.json");
    rig_json::write(&ch.truth, &path).expect("write");
    let back = rig_json::read(&path).expect("read");
    // Exact, bit for bit (compared in parts to keep a failure readable).
    assert_eq!(back.skeleton, ch.truth.skeleton);
    assert_eq!(back.weights, ch.truth.weights);
    assert_eq!(back.rest_positions, ch.truth.rest_positions);
    assert!(back.joint_world == ch.truth.joint_world, "joint transforms changed");
    assert_eq!(back.method, ch.truth.method);

    // Truncated: a format error with the byte offset.
    let text = std::fs::read_to_string(&path).expect("read text");
    let cut = dir.path().join("cut.json");
    std::fs::write(&cut, &text[..text.len() / 2]).expect("write cut");
    match rig_json::read(&cut) {
        Err(Error::Format { offset: Some(o), .. }) => assert!(o as usize >= text.len() / 2 - 1 && o as usize <= text.len() / 2),
        other => panic!("expected a format error with an offset, got {other:?}"),
    }
    // A joint index past the skeleton names the vertex.
    let mut value: serde_json::Value = serde_json::from_str(&text).expect("json");
    value["joint_indices"][4 * 5] = serde_json::json!(99);
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, value.to_string()).expect("write bad");
    let message = rig_json::read(&bad).expect_err("bad joint index").to_string();
    assert!(message.contains("vertex 5") && message.contains("joint 99"), "{message}");
    // A frame with a joint missing names the frame.
    let mut value: serde_json::Value = serde_json::from_str(&text).expect("json");
    value["joint_world"][7].as_array_mut().expect("frame").pop();
    std::fs::write(&bad, value.to_string()).expect("write bad");
    let message = rig_json::read(&bad).expect_err("short frame").to_string();
    assert!(message.contains("frame 7"), "{message}");

    // Nothing is written for a rig JSON cannot hold.
    let mut broken = ch.truth.clone();
    broken.joint_world[3][(0, 3)] = f64::NAN;
    let target = dir.path().join("nan.json");
    assert!(rig_json::write(&broken, &target).is_err());
    assert!(!target.exists());
    assert_eq!(std::fs::read_dir(dir.path()).expect("list").count(), 3, "a temporary was left behind");
}

#[test]
fn cli_refuses_bad_frame_counts_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("out");
    let code = skelcache::cli::run(["skelcache", "--quiet", "synth", "--small", "--frames", "1", "--out", out.to_str().expect("utf8")]);
    assert_eq!(code, 1);
    assert!(!out.exists());
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/synth_small")
}

/// Faces and positions of the rest OBJ, parsed here.
fn read_obj(path: &Path) -> (Vec<[f32; 3]>, Vec<Vec<u32>>) {
    let text = std::fs::read_to_string(path).expect("fixture obj");
    let mut points = Vec::new();
    let mut faces = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it.map(|x| x.parse().expect("number")).collect();
                points.push([c[0], c[1], c[2]]);
            }
            Some("f") => faces.push(it.map(|x| x.parse::<u32>().expect("index") - 1).collect()),
            _ => {}
        }
    }
    (points, faces)
}

/// `cargo run --release -- synth --small --out fixtures/synth_small` rebuilds the fixture.
#[test]
fn the_fixture_is_what_the_generator_makes() {
    let dir = fixture_dir();
    let ch = synth::generate(&SynthOptions { frames: 40, seed: 1, resolution: Resolution::SMALL, ..SynthOptions::default() }).expect("generate");
    assert_eq!(rig_json::read(&dir.join(output::TRUTH_FILE)).expect("fixture truth"), ch.truth);
    assert_eq!(output::read_regions(&dir.join(output::REGIONS_FILE)).expect("fixture regions"), ch.regions);
    let (points, faces) = read_obj(&dir.join(output::MESH_FILE));
    assert_eq!(points, ch.truth.rest_positions);
    let topo = ch.animation.topology.as_ref().expect("topology");
    assert_eq!(faces, topo.faces().map(|f| f.to_vec()).collect::<Vec<_>>());
    // The point caches, parsed here from the PC2 layout (docs/DESIGN.md, "Formats").
    for (file, anim) in [(output::CACHE_FILE, &ch.animation), (output::SKINNING_FILE, &ch.skinning)] {
        let frames = read_pc2(&dir.join(file));
        assert_eq!(frames.len(), anim.frame_count(), "{file}");
        for (f, frame) in frames.iter().enumerate() {
            assert_eq!(frame.as_slice(), anim.frame(f), "{file}, frame {f}");
        }
    }
}

/// A PC2 file: "POINTCACHE2\0", version, points, start frame, sample rate, samples, then the points.
fn read_pc2(path: &Path) -> Vec<Vec<[f32; 3]>> {
    let bytes = std::fs::read(path).expect("fixture cache");
    assert_eq!(&bytes[..12], b"POINTCACHE2\0");
    let int = |o: usize| i32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let float = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let (points, start, rate, samples) = (int(16) as usize, float(20), float(24), int(28) as usize);
    assert_eq!((int(12), start), (1, 0.0), "version 1, starting at frame 0");
    assert_eq!(bytes.len(), 32 + samples * points * 12);
    // A sample rate is the spacing of samples in frames (1 = every frame).
    assert_eq!(rate, 1.0);
    (0..samples).map(|f| (0..points).map(|v| std::array::from_fn(|k| float(32 + ((f * points + v) * 3 + k) * 4))).collect()).collect()
}

#[test]
fn a_finer_character_keeps_its_size_shape_and_ground_truth() {
    let resolution = Resolution::with_vertices(30_000);
    assert_eq!(Resolution::with_vertices(Resolution::FULL.vertex_count()), Resolution::FULL);
    let fine = synth::generate(&SynthOptions { frames: 30, seed: 1, resolution, ..SynthOptions::default() }).expect("the finer character generates");
    let count = fine.animation.vertex_count;
    assert_eq!(count, resolution.vertex_count());
    assert!((count as f64 / 30_000.0 - 1.0).abs() < 0.03, "{count} vertices for 30,000 asked");
    // The same body: the bounding box of the rest mesh matches the default character's.
    let coarse = full();
    let (coarse_box, fine_box) = (coarse.animation.frame_bounds(0), fine.animation.frame_bounds(0));
    let apart = (0..3).map(|k| (coarse_box.0[k] - fine_box.0[k]).abs().max((coarse_box.1[k] - fine_box.1[k]).abs())).fold(0.0f32, f32::max);
    assert!(apart < 0.02, "frame 0's boxes {coarse_box:?} and {fine_box:?} differ by {apart}");
    // Its ground truth still skins its pure-skinning cache (by hand, at sampled vertices), and the
    // residual is the skirt's and the belly's only, as at the default size.
    for f in [0, 17, 29] {
        for v in (0..count).step_by(331) {
            assert!(dist(skin_by_hand(&fine.truth, f, v), fine.skinning.frame(f)[v]) < 1e-5, "frame {f} vertex {v}");
        }
    }
    let worst = residual_per_vertex(&fine);
    let (skirt, jiggle): (std::collections::HashSet<u32>, std::collections::HashSet<u32>) =
        (fine.regions.skirt.iter().copied().collect(), fine.regions.jiggle.iter().copied().collect());
    let elsewhere = (0..count as u32).filter(|v| !skirt.contains(v) && !jiggle.contains(v)).map(|v| worst[v as usize]).fold(0.0, f64::max);
    assert!(elsewhere < 1e-6, "a vertex outside the skirt and belly moves {elsewhere} off skinning");
    assert!(fine.regions.skirt.iter().any(|&v| worst[v as usize] > 1e-3 * fine.animation.diagonal()), "the skirt does not move off skinning");
    // Sizes whose caches would not fit are refused before any work.
    let huge = SynthOptions { frames: 20_000, seed: 1, resolution: Resolution::with_vertices(100_000), ..SynthOptions::default() };
    assert!(matches!(synth::generate(&huge), Err(Error::Usage(_))));
}
