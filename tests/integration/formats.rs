//! Native point caches (OBJ sequence, PC2, MDD): round trips, byte layouts checked against the
//! specification by hand, every bad input with its message, the `info` command, atomic writes.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use skelcache::formats::{self, mdd, obj, pc2, ReadOptions};
use skelcache::model::{MeshAnimation, Topology};
use skelcache::Error;

/// A mixed polygon mesh (two quads, a triangle, a pentagon) on 9 vertices.
fn polygons() -> Topology {
    Topology {
        face_vertex_counts: vec![4, 4, 3, 5],
        face_vertex_indices: vec![0, 1, 4, 3, 1, 2, 5, 4, 3, 4, 6, 4, 5, 8, 7, 6],
    }
}

/// Positions chosen to stress float printing and byte order: tiny, huge, negative zero, values
/// with no short decimal form.
fn awkward_frames(frames: usize, vertices: usize) -> Vec<Vec<[f32; 3]>> {
    (0..frames)
        .map(|f| {
            (0..vertices)
                .map(|v| {
                    let a = (f * 31 + v * 17) as f32;
                    [
                        (a * 0.1).sin() / 3.0,
                        if v == 0 { -0.0 } else { 1.0e-7 * a + f32::MIN_POSITIVE },
                        -123456.79 + a * 1.0e-3 + (v as f32).sqrt() * 7.77e4,
                    ]
                })
                .collect()
        })
        .collect()
}

fn animation(frames: usize, fps: f64, start: f64, topology: Option<Topology>) -> MeshAnimation {
    MeshAnimation::new("test", topology, awkward_frames(frames, 9), fps, start).expect("valid test animation")
}

fn bits(anim: &MeshAnimation) -> Vec<u32> {
    anim.positions.iter().flatten().map(|c| c.to_bits()).collect()
}

/// The topology mesh of `polygons()` written by hand, in the forms other tools write.
fn write_topology_obj(dir: &Path) -> PathBuf {
    let path = dir.join("mesh.obj");
    let mut text = String::from("# hand-written\nmtllib none.mtl\no body\n");
    for v in 0..9 {
        text += &format!("v {} {} 0\n", v % 3, v / 3);
    }
    text += "vt 0 0\nvn 0 0 1\nusemtl skin\ns off\n";
    text += "f 1/1/1 2/1/1 5/1/1 4/1/1\nf 2//1 3//1 6//1 5//1\nf 4/1 5/1 7/1\nf -5 -4 -1 -2 -3\n";
    fs::write(&path, text).unwrap();
    path
}

fn pc2_bytes(points: i32, start: f32, rate: f32, samples: i32, data: &[f32]) -> Vec<u8> {
    let mut b = b"POINTCACHE2\0".to_vec();
    b.extend(1i32.to_le_bytes());
    b.extend(points.to_le_bytes());
    b.extend(start.to_le_bytes());
    b.extend(rate.to_le_bytes());
    b.extend(samples.to_le_bytes());
    for x in data {
        b.extend(x.to_le_bytes());
    }
    b
}

fn mdd_bytes(frames: i32, points: i32, times: &[f32], data: &[f32]) -> Vec<u8> {
    let mut b = frames.to_be_bytes().to_vec();
    b.extend(points.to_be_bytes());
    for t in times {
        b.extend(t.to_be_bytes());
    }
    for x in data {
        b.extend(x.to_be_bytes());
    }
    b
}

fn ramp(n: usize) -> Vec<f32> {
    (0..n).map(|i| i as f32 * 0.5 - 3.0).collect()
}

fn message(result: Result<MeshAnimation, Error>) -> String {
    match result {
        Ok(anim) => panic!("expected an error, read {} frames", anim.frame_count()),
        Err(e) => e.to_string(),
    }
}

fn assert_has(msg: &str, parts: &[&str]) {
    for part in parts {
        assert!(msg.contains(part), "message {msg:?} lacks {part:?}");
    }
}

// ---------------------------------------------------------------- round trips

#[test]
fn pc2_round_trip_is_bit_identical_with_topology_and_timing() {
    let dir = tempfile::tempdir().unwrap();
    let anim = animation(5, 24.0, 1001.0, Some(polygons()));
    let path = dir.path().join("cache.pc2");
    formats::write(&anim, &path).unwrap();
    let options = ReadOptions { topology: Some(write_topology_obj(dir.path())), fps: Some(24.0), ..Default::default() };
    let back = formats::read(&path, &options).unwrap();
    assert_eq!(bits(&back), bits(&anim));
    assert_eq!(back.topology, Some(polygons()));
    assert_eq!((back.frame_count(), back.vertex_count, back.fps, back.start_frame), (5, 9, 24.0, 1001.0));
}

#[test]
fn pc2_writer_follows_the_layout() {
    let dir = tempfile::tempdir().unwrap();
    let anim = animation(3, 30.0, 12.0, None);
    let path = dir.path().join("a.pc2");
    pc2::write(&anim, &path).unwrap();
    let b = fs::read(&path).unwrap();
    let le = |o: usize| [b[o], b[o + 1], b[o + 2], b[o + 3]];
    assert_eq!(&b[..12], b"POINTCACHE2\0");
    assert_eq!(i32::from_le_bytes(le(12)), 1);
    assert_eq!(i32::from_le_bytes(le(16)), 9);
    assert_eq!(f32::from_le_bytes(le(20)), 12.0);
    assert_eq!(f32::from_le_bytes(le(24)), 1.0);
    assert_eq!(i32::from_le_bytes(le(28)), 3);
    assert_eq!(b.len(), 32 + 3 * 9 * 12);
    // Frame 2, vertex 4, z.
    let o = 32 + (2 * 9 + 4) * 12 + 8;
    assert_eq!(f32::from_le_bytes(le(o)).to_bits(), anim.frame(2)[4][2].to_bits());
}

#[test]
fn pc2_sample_step_sets_the_rate_and_start() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("half.pc2");
    // Two samples per frame from frame 10: at a 30 fps scene, samples at 60 fps from sample 20.
    fs::write(&path, pc2_bytes(2, 10.0, 0.5, 3, &ramp(18))).unwrap();
    let anim = pc2::read(&path, None).unwrap();
    assert_eq!((anim.fps, anim.start_frame, anim.frame_count(), anim.vertex_count), (60.0, 20.0, 3, 2));
    assert_eq!(anim.frame(2)[1], [4.5, 5.0, 5.5]);
    let at_24 = pc2::read_at_rate(&path, None, 24.0).unwrap();
    assert_eq!(at_24.fps, 48.0);
}

#[test]
fn mdd_round_trip_is_bit_identical_with_topology_and_timing() {
    let dir = tempfile::tempdir().unwrap();
    for (fps, start) in [(24.0, 1001.0), (30000.0 / 1001.0, 0.0), (25.0, -12.0)] {
        let anim = animation(6, fps, start, Some(polygons()));
        let path = dir.path().join("cache.mdd");
        formats::write(&anim, &path).unwrap();
        let options = ReadOptions { topology: Some(write_topology_obj(dir.path())), ..Default::default() };
        let back = formats::read(&path, &options).unwrap();
        assert_eq!(bits(&back), bits(&anim));
        assert_eq!(back.topology, Some(polygons()));
        assert_eq!((back.fps, back.start_frame), (fps, start), "timing of {fps} fps from {start}");
    }
}

#[test]
fn mdd_writer_follows_the_layout() {
    let dir = tempfile::tempdir().unwrap();
    let anim = animation(4, 25.0, 5.0, None);
    let path = dir.path().join("a.mdd");
    mdd::write(&anim, &path).unwrap();
    let b = fs::read(&path).unwrap();
    let be = |o: usize| [b[o], b[o + 1], b[o + 2], b[o + 3]];
    assert_eq!(i32::from_be_bytes(be(0)), 4);
    assert_eq!(i32::from_be_bytes(be(4)), 9);
    for f in 0..4 {
        assert_eq!(f32::from_be_bytes(be(8 + 4 * f)), ((5 + f) as f64 / 25.0) as f32);
    }
    assert_eq!(b.len(), 8 + 4 * 4 + 4 * 9 * 12);
    let o = 24 + (3 * 9 + 8) * 12 + 4;
    assert_eq!(f32::from_be_bytes(be(o)).to_bits(), anim.frame(3)[8][1].to_bits());
}

#[test]
fn mdd_uncounted_rest_frame_is_set_apart() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("blender.mdd");
    // Header counts 3 frames of 2 points; 4 are stored, the first being the rest pose.
    let mut data = vec![9.0f32; 6];
    data.extend(ramp(18));
    fs::write(&path, mdd_bytes(3, 2, &[0.0, 0.04, 0.08], &data)).unwrap();
    let read = mdd::read_full(&path, None, 30.0).unwrap();
    assert_eq!(read.rest, Some(vec![[9.0; 3]; 2]));
    assert_eq!(read.animation.frame_count(), 3);
    assert_eq!(read.animation.frame(0)[0], [-3.0, -2.5, -2.0]);
    assert_eq!(read.animation.frame(2)[1], [4.5, 5.0, 5.5]);
    assert_eq!((read.animation.fps, read.animation.start_frame, read.rate_assumed), (25.0, 0.0, false));

    // Without the rest frame the same frames come back and nothing is set apart.
    fs::write(&path, mdd_bytes(3, 2, &[0.0, 0.04, 0.08], &ramp(18))).unwrap();
    let plain = mdd::read_full(&path, None, 30.0).unwrap();
    assert_eq!(plain.rest, None);
    assert_eq!(plain.animation.positions, read.animation.positions);
}

#[test]
fn mdd_without_times_takes_the_given_rate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zeros.mdd");
    fs::write(&path, mdd_bytes(2, 1, &[0.0, 0.0], &ramp(6))).unwrap();
    let read = mdd::read_full(&path, None, 48.0).unwrap();
    assert!(read.rate_assumed);
    assert_eq!(read.animation.fps, 48.0);
    let via_options = formats::read(&path, &ReadOptions { fps: Some(12.0), ..Default::default() }).unwrap();
    assert_eq!(via_options.fps, 12.0);
}

#[test]
fn obj_sequence_round_trip_is_bit_identical_with_ngons_and_timing() {
    let dir = tempfile::tempdir().unwrap();
    let anim = animation(12, 30.0, 7.0, Some(polygons()));
    let out = dir.path().join("seq");
    formats::write(&anim, &out).unwrap();
    let mut names: Vec<String> = fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    let expected: Vec<String> = (7..19).map(|n| format!("frame_{n:04}.obj")).collect();
    assert_eq!(names, expected);
    // The pentagon is written as one face, 1-based.
    let text = fs::read_to_string(out.join("frame_0007.obj")).unwrap();
    assert!(text.lines().any(|l| l == "f 5 6 9 8 7"), "{text}");

    let back = formats::read(&out, &ReadOptions { fps: Some(24.0), ..Default::default() }).unwrap();
    assert_eq!(bits(&back), bits(&anim));
    assert_eq!(back.topology, Some(polygons()));
    assert_eq!((back.fps, back.start_frame), (24.0, 7.0));
    let default_rate = formats::read(&out, &ReadOptions::default()).unwrap();
    assert_eq!(default_rate.fps, 30.0);

    // Writing again over the previous sequence replaces it whole.
    let shorter = animation(3, 30.0, 0.0, None);
    formats::write(&shorter, &out).unwrap();
    assert_eq!(fs::read_dir(&out).unwrap().count(), 3);
    assert_eq!(bits(&obj::read_sequence(&out).unwrap()), bits(&shorter));
}

fn write_frame(dir: &Path, name: &str, x: f32, vertices: usize) {
    let mut text = String::new();
    for v in 0..vertices {
        text += &format!("v {x} {v} 0\n");
    }
    text += "f 1 2 3\n";
    fs::write(dir.join(name), text).unwrap();
}

#[test]
fn obj_frames_are_ordered_by_number_not_name() {
    let dir = tempfile::tempdir().unwrap();
    // By name, 10 and 11 come before 8 and 9.
    for (name, x) in [("take2_frame_10.obj", 10.0), ("take2_frame_9.obj", 9.0), ("take2_frame_8.obj", 8.0), ("take2_frame_11.obj", 11.0)] {
        write_frame(dir.path(), name, x, 3);
    }
    fs::write(dir.path().join("notes.txt"), "not a frame").unwrap();
    let pattern = dir.path().join("take2_*.obj");
    for input in [dir.path().to_path_buf(), pattern] {
        let anim = formats::read(&input, &ReadOptions::default()).unwrap();
        let xs: Vec<f32> = (0..anim.frame_count()).map(|f| anim.frame(f)[0][0]).collect();
        assert_eq!(xs, [8.0, 9.0, 10.0, 11.0], "order read from {}", input.display());
        assert_eq!(anim.start_frame, 8.0);
    }
}

#[test]
fn obj_face_forms_and_ignored_statements() {
    let dir = tempfile::tempdir().unwrap();
    let (positions, topology) = obj::read_mesh(&write_topology_obj(dir.path())).unwrap();
    assert_eq!(positions.len(), 9);
    assert_eq!(positions[7], [1.0, 2.0, 0.0]);
    // v/vt/vn, v//vn, v/vt and negative forms all give the vertex index; -5..-1 are vertices 4..8.
    assert_eq!(topology, polygons());

    // A face may name a vertex defined after it.
    let forward = dir.path().join("forward.obj");
    fs::write(&forward, "f 1 2 3\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.5 0.5 0.5\n").unwrap();
    let (positions, topology) = obj::read_mesh(&forward).unwrap();
    assert_eq!(positions, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    assert_eq!(topology.face_vertex_indices, vec![0, 1, 2]);
}

// ---------------------------------------------------------------- bad input

fn read_bytes(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let path = dir.join(name);
    fs::write(&path, bytes).unwrap();
    message(formats::read(&path, &ReadOptions::default()))
}

#[test]
fn pc2_bad_inputs_name_the_file_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = pc2_bytes(2, 0.0, 1.0, 3, &ramp(18));

    let mut wrong = good.clone();
    wrong[..4].copy_from_slice(b"POIN".map(|c| c.to_ascii_lowercase()).as_slice());
    assert_has(&read_bytes(d, "sig.pc2", &wrong), &["sig.pc2", "not a PC2 file", "at byte 0"]);

    let mut version = good.clone();
    version[12..16].copy_from_slice(&2i32.to_le_bytes());
    assert_has(&read_bytes(d, "ver.pc2", &version), &["ver.pc2", "version 2", "at byte 12"]);

    // Cut inside the last sample: 2 whole samples of 24 bytes remain.
    let cut = &good[..32 + 24 * 2 + 10];
    assert_has(&read_bytes(d, "cut.pc2", cut), &["cut.pc2", "truncated", "2 whole samples", "at byte 90"]);

    // Cut inside the header.
    assert_has(&read_bytes(d, "head.pc2", &good[..26]), &["head.pc2", "truncated", "sample rate", "at byte 24"]);

    // A header claiming 2^31 x 2^31 points must be refused from the file size, not by allocating.
    let absurd = pc2_bytes(i32::MAX, 0.0, 1.0, i32::MAX, &ramp(6));
    assert_has(&read_bytes(d, "absurd.pc2", &absurd), &["absurd.pc2", "claims 2147483647 samples of 2147483647 points", "has 56 bytes"]);

    let negative = pc2_bytes(-4, 0.0, 1.0, 3, &ramp(18));
    assert_has(&read_bytes(d, "neg.pc2", &negative), &["neg.pc2", "-4", "at byte 16"]);

    let zero_step = pc2_bytes(2, 0.0, 0.0, 3, &ramp(18));
    assert_has(&read_bytes(d, "step.pc2", &zero_step), &["step.pc2", "sample rate is 0", "at byte 24"]);

    let mut trailing = good.clone();
    trailing.extend([0u8; 5]);
    assert_has(&read_bytes(d, "tail.pc2", &trailing), &["tail.pc2", "5 bytes after", "at byte 104"]);

    // One frame is a pose: a file that reads (a bake of one frame writes one), not a motion to fit.
    fs::write(d.join("one.pc2"), pc2_bytes(2, 0.0, 1.0, 1, &ramp(6))).unwrap();
    let one = formats::read(&d.join("one.pc2"), &ReadOptions::default()).unwrap();
    assert_eq!(one.frame_count(), 1);
    let fit = skelcache::rig::fit_rig(&one, None, &Default::default(), skelcache::rig::SkeletonSource::Auto);
    assert_has(&fit.err().expect("a one-frame fit is refused").to_string(), &["one", "1 frame", "2 or more"]);

    let mut nan = ramp(18);
    nan[(2 + 1) * 3 + 1] = f32::NAN; // frame 1, vertex 1, y
    assert_has(&read_bytes(d, "nan.pc2", &pc2_bytes(2, 0.0, 1.0, 3, &nan)), &["nan.pc2", "frame 1, vertex 1", "non-finite"]);
    let mut inf = ramp(18);
    inf[(2 * 2) * 3] = f32::NEG_INFINITY; // frame 2, vertex 0
    assert_has(&read_bytes(d, "inf.pc2", &pc2_bytes(2, 0.0, 1.0, 3, &inf)), &["inf.pc2", "frame 2, vertex 0"]);
}

#[test]
fn mdd_bad_inputs_name_the_file_and_offset() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let times = [0.0, 1.0 / 30.0, 2.0 / 30.0];
    let good = mdd_bytes(3, 2, &times, &ramp(18));

    // Ends 10 bytes into the third frame (which starts at 20 + 48 = 68).
    assert_has(&read_bytes(d, "cut.mdd", &good[..78]), &["cut.mdd", "truncated", "2 whole frames", "at byte 78"]);
    // Ends inside the times.
    assert_has(&read_bytes(d, "times.mdd", &good[..14]), &["times.mdd", "truncated", "at byte 14"]);

    let absurd = mdd_bytes(i32::MAX, i32::MAX, &times, &[]);
    assert_has(&read_bytes(d, "absurd.mdd", &absurd), &["absurd.mdd", "claims 2147483647 frames of 2147483647 points", "has 20 bytes"]);

    assert_has(&read_bytes(d, "neg.mdd", &mdd_bytes(-1, 2, &[], &[])), &["neg.mdd", "-1", "at byte 0"]);

    // Two frames beyond the header's count: more than a rest frame.
    let extra = mdd_bytes(3, 2, &times, &ramp(30));
    assert_has(&read_bytes(d, "extra.mdd", &extra), &["extra.mdd", "stores 5 frames for the header's 3", "at byte 116"]);

    // A shifted frame breaks the even spacing.
    let uneven = mdd_bytes(3, 2, &[0.0, 0.01, 2.0 / 30.0], &ramp(18));
    assert_has(&read_bytes(d, "uneven.mdd", &uneven), &["uneven.mdd", "frame 1", "evenly", "at byte 12"]);

    let bad_time = mdd_bytes(3, 2, &[0.0, f32::INFINITY, 0.1], &ramp(18));
    assert_has(&read_bytes(d, "inf_time.mdd", &bad_time), &["inf_time.mdd", "time of frame 1 is inf", "at byte 12"]);

    let mut nan = ramp(18);
    nan[(2 * 2 + 1) * 3 + 2] = f32::NAN; // frame 2, vertex 1
    assert_has(&read_bytes(d, "nan.mdd", &mdd_bytes(3, 2, &times, &nan)), &["nan.mdd", "frame 2, vertex 1", "non-finite"]);

    // A rest frame plus one counted frame is still a single frame.
    fs::write(d.join("single.mdd"), mdd_bytes(1, 2, &[0.0], &ramp(6))).unwrap();
    assert_eq!(formats::read(&d.join("single.mdd"), &ReadOptions::default()).unwrap().frame_count(), 1);
}

#[test]
fn topology_must_fit_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write_topology_obj(dir.path());
    let path = dir.path().join("small.pc2");
    fs::write(&path, pc2_bytes(2, 0.0, 1.0, 3, &ramp(18))).unwrap();
    let options = ReadOptions { topology: Some(mesh), ..Default::default() };
    assert_has(&message(formats::read(&path, &options)), &["small.pc2", "2 points per frame", "mesh.obj has 9 vertices"]);
    let mdd_path = dir.path().join("small.mdd");
    fs::write(&mdd_path, mdd_bytes(3, 2, &[0.0, 0.1, 0.2], &ramp(18))).unwrap();
    assert_has(&message(formats::read(&mdd_path, &options)), &["small.mdd", "mesh.obj has 9 vertices"]);
    let not_obj = ReadOptions { topology: Some(dir.path().join("mesh.ply")), ..Default::default() };
    assert_has(&message(formats::read(&path, &not_obj)), &["mesh.ply", "expected a Wavefront .obj"]);
}

#[test]
fn obj_bad_inputs_name_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let seq = |name: &str, frames: &[&str]| {
        let d = dir.path().join(name);
        fs::create_dir(&d).unwrap();
        for (i, text) in frames.iter().enumerate() {
            fs::write(d.join(format!("f_{i}.obj")), text).unwrap();
        }
        message(formats::read(&d, &ReadOptions::default()))
    };
    let tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    // "v 0 0 0\n" is 8 bytes: line 2 starts at byte 8.
    assert_has(&seq("coord", &[tri, "v 0 0 0\nv 1 x 0\nv 0 1 0\n"]), &["f_1.obj", "line 2", "\"x\" is not a number", "at byte 8"]);
    assert_has(&seq("short", &["v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", tri]), &["f_0.obj", "line 2", "2 coordinates"]);
    assert_has(&seq("range", &["v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", tri]), &["f_0.obj", "line 4", "face index 4", "at byte 24"]);
    assert_has(&seq("neg", &["v 0 0 0\nf -1 -2 -3\nv 1 0 0\nv 0 1 0\n", tri]), &["f_0.obj", "line 2", "face index -2"]);
    assert_has(&seq("zero", &["v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", tri]), &["f_0.obj", "line 4", "face index 0"]);
    assert_has(&seq("edge", &["v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", tri]), &["f_0.obj", "line 4", "2 vertices"]);
    assert_has(&seq("word", &["v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n", tri]), &["f_0.obj", "\"two\" is not an integer"]);
    assert_has(&seq("count", &[tri, tri, "v 0 0 0\nv 1 0 0\n"]), &["f_2.obj", "has 2 vertices", "f_0.obj", "has 3"]);
    assert_has(&seq("inf", &[tri, "v 0 0 0\nv 1 0 0\nv 0 inf 0\n"]), &["inf", "frame 1, vertex 2", "non-finite"]);
    let single = dir.path().join("single");
    fs::create_dir(&single).unwrap();
    fs::write(single.join("f_0.obj"), tri).unwrap();
    assert_eq!(formats::read(&single, &ReadOptions::default()).unwrap().frame_count(), 1);
    // Faces that change over the sequence are said (the first frame's are read); the same faces
    // written another way are not a change.
    for (name, later, changed) in [("retopo", "f 1 3 2\n", true), ("respelled", "f 1/1 2/2 3/3\n", false)] {
        let folder = dir.path().join(name);
        fs::create_dir(&folder).unwrap();
        fs::write(folder.join("f_0.obj"), tri).unwrap();
        fs::write(folder.join("f_1.obj"), format!("v 0 0 0\nv 1 0 0\nv 0 1 0\n{later}")).unwrap();
        let anim = formats::read(&folder, &ReadOptions::default()).unwrap();
        assert_eq!(anim.warnings.iter().any(|w| w.contains("f_1.obj") && w.contains("faces differ")), changed, "{name}: {:?}", anim.warnings);
    }
    // Frames before 0 (Houdini's f_-001.obj) come first; a '-' after a name is a separator.
    for (name, files, start) in [("negative", ["f_-002.obj", "f_-001.obj", "f_000.obj", "f_001.obj"], -2.0), ("dashed", ["walk-0008.obj", "walk-0009.obj", "walk-0010.obj", "walk-0011.obj"], 8.0)] {
        let folder = dir.path().join(name);
        fs::create_dir(&folder).unwrap();
        for (i, file) in files.iter().enumerate() {
            fs::write(folder.join(file), format!("v {i} 0 0\nv 1 {i} 0\nv 0 1 {i}\nf 1 2 3\n")).unwrap();
        }
        let anim = formats::read(&folder, &ReadOptions::default()).unwrap();
        assert_eq!(anim.start_frame, start, "{name}");
        assert!((0..4).all(|f| anim.frame(f)[0][0] == f as f32), "{name}: the frames in time order");
    }
    assert_has(&seq("empty", &[]), &["empty", "holds no .obj files"]);

    let dup = dir.path().join("dup");
    fs::create_dir(&dup).unwrap();
    fs::write(dup.join("a_1.obj"), tri).unwrap();
    fs::write(dup.join("a_01.obj"), tri).unwrap();
    assert_has(&message(formats::read(&dup, &ReadOptions::default())), &["a_01.obj", "a_1.obj", "same frame number 1"]);

    let unnumbered = dir.path().join("unnumbered");
    fs::create_dir(&unnumbered).unwrap();
    fs::write(unnumbered.join("a_1.obj"), tri).unwrap();
    fs::write(unnumbered.join("rest.obj"), tri).unwrap();
    assert_has(&message(formats::read(&unnumbered, &ReadOptions::default())), &["rest.obj", "no frame number"]);

    let none = dir.path().join("nothing_*.obj");
    assert_has(&message(formats::read(&none, &ReadOptions::default())), &["nothing_*.obj", "no .obj files match"]);
}

// ---------------------------------------------------------------- writers refuse and leave nothing

fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    names
}

#[test]
fn writers_refuse_bad_animations_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut anim = animation(3, 30.0, 0.0, None);
    anim.positions[9 + 4][1] = f32::NAN; // frame 1, vertex 4
    for name in ["x.pc2", "x.mdd", "seq"] {
        let msg = formats::write(&anim, &dir.path().join(name)).unwrap_err().to_string();
        assert_has(&msg, &["frame 1, vertex 4"]);
    }
    assert!(listing(dir.path()).is_empty(), "{:?}", listing(dir.path()));
}

#[test]
fn obj_writer_will_not_replace_a_folder_of_other_files() {
    let dir = tempfile::tempdir().unwrap();
    let precious = dir.path().join("shots");
    fs::create_dir(&precious).unwrap();
    fs::write(precious.join("frame_0000.obj"), "v 0 0 0\n").unwrap();
    fs::write(precious.join("notes.txt"), "keep me").unwrap();
    let msg = formats::write(&animation(2, 30.0, 0.0, None), &precious).unwrap_err().to_string();
    assert_has(&msg, &["refusing to replace", "notes.txt"]);
    assert_eq!(listing(&precious), ["frame_0000.obj", "notes.txt"]);
    assert_eq!(listing(dir.path()), ["shots"]);
}

/// Issue 33: an OBJ-sequence bake into an existing folder removes only the frames an earlier bake
/// named as it names them (`frame_<4+ digits>.obj`); any other OBJ there (a mesh, another
/// sequence's frames, a frame named by hand) is refused by name before anything is written.
#[test]
fn obj_writer_replaces_only_its_own_frames_and_refuses_other_objs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("e3");
    fs::create_dir(&out).unwrap();
    // An earlier bake's frames (four and five digits), longer than the new one: all of them go.
    for name in ["frame_0000.obj", "frame_0001.obj", "frame_0002.obj", "frame_0003.obj", "frame_10000.obj"] {
        fs::write(out.join(name), "v 0 0 0\n").unwrap();
    }
    let anim = animation(2, 30.0, 0.0, None);
    formats::write(&anim, &out).unwrap();
    assert_eq!(listing(&out), ["frame_0000.obj", "frame_0001.obj"]);
    assert_eq!(bits(&obj::read_sequence(&out).unwrap()), bits(&anim));
    assert_eq!(listing(dir.path()), ["e3"], "no temporary or old folder left beside");

    for foreign in ["scan_0001.obj", "character.obj", "hero_v2.obj", "frame_12.obj", "frame_0001_v2.obj", "FRAME_0001.obj", "frame_0001.OBJ"] {
        let case = dir.path().join(format!("case_{}", foreign.replace('.', "_")));
        fs::create_dir(&case).unwrap();
        fs::write(case.join("frame_0000.obj"), "v 0 0 0\n").unwrap();
        fs::write(case.join(foreign), "keep me").unwrap();
        let msg = formats::write(&anim, &case).unwrap_err().to_string();
        assert_has(&msg, &[&case.display().to_string(), "refusing to replace", foreign]);
        assert_eq!(msg.lines().count(), 1, "{msg}");
        let mut expected = vec!["frame_0000.obj".to_string(), foreign.to_string()];
        expected.sort();
        assert_eq!(listing(&case), expected, "{foreign}: nothing written or removed");
        assert_eq!(fs::read_to_string(case.join(foreign)).unwrap(), "keep me");
        assert_eq!(fs::read_to_string(case.join("frame_0000.obj")).unwrap(), "v 0 0 0\n");
    }
    // A folder or a link inside is not a frame either, whatever its name.
    let nested = dir.path().join("nested");
    fs::create_dir_all(nested.join("frame_0005.obj")).unwrap();
    assert_has(&formats::write(&anim, &nested).unwrap_err().to_string(), &["refusing to replace", "frame_0005.obj"]);
    assert!(nested.join("frame_0005.obj").is_dir());
    #[cfg(unix)]
    {
        let linked = dir.path().join("linked");
        fs::create_dir(&linked).unwrap();
        std::os::unix::fs::symlink(dir.path().join("case_character_obj").join("character.obj"), linked.join("frame_0000.obj")).unwrap();
        assert_has(&formats::write(&anim, &linked).unwrap_err().to_string(), &["refusing to replace", "frame_0000.obj"]);
        assert!(fs::symlink_metadata(linked.join("frame_0000.obj")).unwrap().file_type().is_symlink());
    }
    let leftovers: Vec<String> = listing(dir.path()).into_iter().filter(|n| n.starts_with('.')).collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// A write that fails part-way (the file-size limit is hit after the first megabyte has been
/// buffered and flushed) leaves neither the target nor its temporary behind. The limit is set on a
/// child copy of this test binary, so it cannot disturb the other tests.
#[test]
fn writer_failing_part_way_leaves_nothing() {
    if let Some(dir) = std::env::var_os("SKELCACHE_FSIZE_CHILD") {
        let dir = PathBuf::from(dir);
        // 3000 vertices x 100 frames = 3.6 MB per cache, 60-90 kB per OBJ frame.
        let frames: Vec<Vec<[f32; 3]>> = (0..100)
            .map(|f| (0..3000).map(|v| [v as f32 * 0.123_456_7, f as f32 * 1.000_001, -(v as f32) / 7.0]).collect())
            .collect();
        let anim = MeshAnimation::new("big", None, frames, 30.0, 0.0).unwrap();
        for name in ["big.pc2", "big.mdd", "seq", "big.exr", "big.glb"] {
            let err = formats::write(&anim, &dir.join(name)).unwrap_err().to_string();
            assert!(err.contains("File too large"), "{name}: {err}");
            assert!(err.contains(&dir.join(name).display().to_string()) && !err.contains(".tmp-"), "names the output, not its temporary: {err}");
        }
        assert!(listing(&dir).is_empty(), "left behind: {:?}", listing(&dir));
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    // `ulimit -f` counts 512-byte blocks in dash and 1024 in bash: 40 stays under 64 kB either way.
    // An ignored SIGXFSZ stays ignored across exec, so the write fails with EFBIG instead of killing.
    let status = Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 40 && exec \"$0\" --exact formats::writer_failing_part_way_leaves_nothing --test-threads 1")
        .arg(&exe)
        .env("SKELCACHE_FSIZE_CHILD", dir.path())
        .output()
        .unwrap();
    assert!(status.status.success(), "child failed:\n{}\n{}", String::from_utf8_lossy(&status.stdout), String::from_utf8_lossy(&status.stderr));
    assert!(String::from_utf8_lossy(&status.stdout).contains("1 passed"));
    assert!(listing(dir.path()).is_empty());
}

// ---------------------------------------------------------------- the command line

fn skelcache(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_skelcache")).args(args).output().unwrap()
}

#[test]
fn info_json_on_every_native_format() {
    let dir = tempfile::tempdir().unwrap();
    let anim = animation(4, 24.0, 0.0, Some(polygons()));
    let (lo, hi) = {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for frame in awkward_frames(4, 9) {
            for p in frame {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        (lo, hi)
    };
    let mesh = write_topology_obj(dir.path());
    formats::write(&anim, &dir.path().join("a.pc2")).unwrap();
    formats::write(&anim, &dir.path().join("a.mdd")).unwrap();
    formats::write(&anim, &dir.path().join("seq")).unwrap();
    let mesh = mesh.to_str().unwrap();
    let pc2_path = dir.path().join("a.pc2");
    let mdd_path = dir.path().join("a.mdd");
    let seq_path = dir.path().join("seq");
    let glob_path = dir.path().join("seq/frame_*.obj");
    let cases: Vec<(Vec<&str>, &str, f64)> = vec![
        (vec![pc2_path.to_str().unwrap(), "--topology", mesh, "--fps", "24"], "pc2", 24.0),
        (vec![mdd_path.to_str().unwrap(), "--topology", mesh], "mdd", 24.0),
        (vec![seq_path.to_str().unwrap()], "obj-sequence", 30.0),
        (vec![glob_path.to_str().unwrap(), "--fps", "12.5"], "obj-sequence", 12.5),
    ];
    for (args, format, fps) in cases {
        let mut full = vec!["info", "--json"];
        full.extend(&args);
        let out = skelcache(&full);
        assert!(out.status.success(), "{full:?}: {}", String::from_utf8_lossy(&out.stderr));
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(json["format"], format);
        assert_eq!(json["frames"], 4);
        assert_eq!(json["vertices"], 9);
        assert_eq!(json["faces"], 4);
        assert_eq!(json["fps"], fps);
        let read3 = |key: &str| -> Vec<f32> { (0..3).map(|k| json["bbox"][key][k].as_f64().unwrap() as f32).collect() };
        assert_eq!(read3("min"), lo.to_vec());
        assert_eq!(read3("max"), hi.to_vec());
    }
    // Text form works too.
    let out = skelcache(&["info", seq_path.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("obj-sequence"));
}

#[test]
fn info_on_bad_input_fails_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.pc2");
    fs::write(&cut, &pc2_bytes(2, 0.0, 1.0, 3, &ramp(18))[..70]).unwrap();
    let absurd = dir.path().join("absurd.mdd");
    fs::write(&absurd, mdd_bytes(i32::MAX, i32::MAX, &[], &[])).unwrap();
    let seq = dir.path().join("seq");
    fs::create_dir(&seq).unwrap();
    fs::write(seq.join("f_1.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
    fs::write(seq.join("f_2.obj"), "v 0 0 0\nv 1 0 nope\n").unwrap();
    let missing = dir.path().join("missing.pc2");
    for (path, expect) in [(&cut, "at byte 70"), (&absurd, "claims"), (&seq, "line 2"), (&missing, "missing.pc2")] {
        let out = skelcache(&["info", "--json", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("skelcache: error: ") && stderr.contains(expect), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn spaced_frames_of_pc2_and_mdd_are_the_files_own_frames() {
    // 2 points, 11 frames: frame f's values are 100 f + i, so every value says which frame and
    // which float it came from.
    let dir = tempfile::tempdir().unwrap();
    let (points, frames) = (2usize, 11usize);
    let data: Vec<f32> = (0..frames * points * 3).map(|i| (100 * (i / (points * 3)) + i % (points * 3)) as f32).collect();
    let pc2_path = dir.path().join("c.pc2");
    fs::write(&pc2_path, pc2_bytes(points as i32, 3.0, 1.0, frames as i32, &data)).unwrap();
    // MDD with the uncounted rest frame (all -1) before the counted ones.
    let mdd_path = dir.path().join("c.mdd");
    let times: Vec<f32> = (0..frames).map(|f| f as f32 / 24.0).collect();
    let with_rest: Vec<f32> = std::iter::repeat_n(-1.0, points * 3).chain(data.iter().copied()).collect();
    fs::write(&mdd_path, mdd_bytes(frames as i32, points as i32, &times, &with_rest)).unwrap();
    for path in [&pc2_path, &mdd_path] {
        let full = formats::read(path, &ReadOptions::default()).unwrap();
        let read = formats::read_spaced_frames(path, &ReadOptions::default(), 4).unwrap();
        assert_eq!(read.frame_count, frames, "{}", path.display());
        // 4 of 11 evenly spaced, the first and the last included: 0, 3, 6, 10.
        let expected: Vec<f32> = [0usize, 3, 6, 10].iter().flat_map(|&f| (0..points * 3).map(move |i| (100 * f + i) as f32)).collect();
        assert_eq!(read.animation.positions.as_flattened(), expected.as_slice(), "{}", path.display());
        assert_eq!((read.animation.fps, read.animation.start_frame), (full.fps, full.start_frame), "{}", path.display());
        // As many as the file has: every frame.
        let all = formats::read_spaced_frames(path, &ReadOptions::default(), 50).unwrap();
        assert_eq!(all.animation.positions, full.positions);
    }
    // A non-finite value in a frame read is named by the file's frame number, not the sample's.
    let mut broken = data.clone();
    broken[6 * points * 3 + 4] = f32::NAN;
    fs::write(&pc2_path, pc2_bytes(points as i32, 3.0, 1.0, frames as i32, &broken)).unwrap();
    let e = formats::read_spaced_frames(&pc2_path, &ReadOptions::default(), 4).err().unwrap().to_string();
    assert!(e.contains("c.pc2") && e.contains("frame 6, vertex 1"), "{e}");
}
