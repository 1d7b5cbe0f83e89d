//! Output-only formats (vertex animation textures, .glb morph animations) read back by independent
//! readers (the exr and gltf crates) and compared with the animation written.

use skelcache::formats::{self, vat};
use skelcache::model::{MeshAnimation, Topology};

/// A wavy grid of quads, moving per frame by a known function.
fn wavy_grid(n: usize, frames: usize) -> MeshAnimation {
    let mut faces = Vec::new();
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            let a = (i * n + j) as u32;
            faces.extend_from_slice(&[a, a + 1, a + 1 + n as u32, a + n as u32]);
        }
    }
    let topology = Topology { face_vertex_counts: vec![4; (n - 1) * (n - 1)], face_vertex_indices: faces };
    let data = (0..frames)
        .map(|f| {
            (0..n * n)
                .map(|v| {
                    let (x, y) = ((v % n) as f32 / n as f32, (v / n) as f32 / n as f32);
                    [x, y, 0.1 * (x * 6.0 + f as f32 * 0.3).sin()]
                })
                .collect()
        })
        .collect();
    MeshAnimation::new("grid", Some(topology), data, 24.0, 1.0).expect("valid animation")
}

#[test]
fn vat_positions_read_back_exactly_with_the_exr_crate() {
    let dir = tempfile::tempdir().unwrap();
    let anim = wavy_grid(70, 5); // 4,900 vertices: wraps onto 2 rows per frame at width 4096
    let out = dir.path().join("bake.exr");
    formats::write(&anim, &out).unwrap();
    let sidecar: vat::VatSidecar = serde_json::from_slice(&std::fs::read(dir.path().join("bake.json")).unwrap()).unwrap();
    assert_eq!((sidecar.width, sidecar.rows_per_frame, sidecar.frame_count), (4096, 2, 5));
    let image = exr::prelude::read_first_rgba_layer_from_file(
        &out,
        |size, _| vec![[0.0f32; 3]; size.width() * size.height()],
        |pixels, pos, (r, g, b, _a): (f32, f32, f32, f32)| pixels[pos.y() * 4096 + pos.x()] = [r, g, b],
    )
    .unwrap();
    let pixels = &image.layer_data.channel_data.pixels;
    for f in 0..5 {
        for v in [0usize, 1, 4095, 4096, 4899] {
            let texel = pixels[(f * sidecar.rows_per_frame + v / sidecar.width) * 4096 + v % sidecar.width];
            assert_eq!(texel, anim.frame(f)[v], "frame {f} vertex {v}");
        }
    }
}

#[test]
fn vat_normals_of_a_flat_grid_point_up() {
    let dir = tempfile::tempdir().unwrap();
    let mut anim = wavy_grid(8, 2);
    for p in anim.positions.iter_mut() {
        p[2] = 0.5; // flat: every normal is +Z (faces wind counter-clockwise seen from +Z)
    }
    let out = dir.path().join("flat.exr");
    formats::write(&anim, &out).unwrap();
    let image = exr::prelude::read_first_rgba_layer_from_file(
        dir.path().join("flat.normals.exr"),
        |size, _| vec![[0.0f32; 3]; size.width() * size.height()],
        |pixels, pos, (r, g, b, _a): (f32, f32, f32, f32)| pixels[pos.y() * 64 + pos.x()] = [r, g, b],
    )
    .unwrap();
    for n in &image.layer_data.channel_data.pixels {
        assert!((n[0].abs() + n[1].abs()) < 1e-6 && (n[2] - 1.0).abs() < 1e-6, "{n:?}");
    }
}

#[test]
fn glb_morph_animation_replays_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let anim = wavy_grid(10, 6);
    let out = dir.path().join("bake.glb");
    formats::write(&anim, &out).unwrap();
    // The gltf crate's own validating parser (without its import feature, which skelcache does
    // not build): the GLB's binary chunk is its one buffer.
    let glb = gltf::Gltf::from_slice(&std::fs::read(&out).unwrap()).expect("the gltf crate reads what we wrote");
    let buffers = vec![glb.blob.clone().expect("the GLB has a binary chunk")];
    let document = &glb.document;
    assert_eq!(document.buffers().count(), 1);
    let mesh = document.meshes().next().unwrap();
    let primitive = mesh.primitives().next().unwrap();
    let reader = primitive.reader(|b| Some(buffers[b.index()].as_slice()));
    let base: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
    let targets: Vec<Vec<[f32; 3]>> = reader.read_morph_targets().map(|(p, _, _)| p.unwrap().collect()).collect();
    assert_eq!(targets.len(), 6);
    for f in 0..6 {
        for v in 0..anim.vertex_count {
            let got = [base[v][0] + targets[f][v][0], base[v][1] + targets[f][v][1], base[v][2] + targets[f][v][2]];
            for k in 0..3 {
                assert!((got[k] - anim.frame(f)[v][k]).abs() < 1e-6, "frame {f} vertex {v}");
            }
        }
    }
    let triangles: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
    assert_eq!(triangles.len(), 9 * 9 * 2 * 3);
    let animation = document.animations().next().unwrap();
    let channel = animation.channels().next().unwrap();
    let channel_reader = channel.reader(|b| Some(buffers[b.index()].as_slice()));
    let times: Vec<f32> = channel_reader.read_inputs().unwrap().collect();
    assert!((times[5] - 5.0 / 24.0).abs() < 1e-6);
    match channel_reader.read_outputs().unwrap() {
        gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => {
            let w: Vec<f32> = w.into_f32().collect();
            assert_eq!(w.len(), 36);
            for f in 0..6 {
                for t in 0..6 {
                    assert_eq!(w[f * 6 + t], if f == t { 1.0 } else { 0.0 });
                }
            }
        }
        _ => panic!("the channel must drive morph weights"),
    }
}

#[test]
fn vat_failure_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let anim = wavy_grid(5, 2);
    let out = dir.path().join("missing-folder").join("bake.exr");
    let err = formats::write(&anim, &out).unwrap_err().to_string();
    assert!(err.contains("missing-folder"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn glb_morph_animation_reads_back_through_the_gltf_reader() {
    let dir = tempfile::tempdir().unwrap();
    let anim = wavy_grid(12, 7);
    let out = dir.path().join("bake.glb");
    formats::write(&anim, &out).unwrap();
    let back = formats::read(&out, &formats::ReadOptions::default()).unwrap();
    assert_eq!((back.frame_count(), back.vertex_count), (7, anim.vertex_count));
    assert!((back.fps - 24.0).abs() < 1e-9);
    let report = skelcache::math::metrics::compare(&anim, &back, None);
    assert!(report.max_pct < 1e-4, "{report:?}");
}
