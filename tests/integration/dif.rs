//! The DIF residual space (issue 13): the uniform Laplacian against a dense one built from the
//! faces here, the residuals' turn with the character, the round trip residuals -> mesh against
//! what differential coordinates can and cannot carry, and evaluate/convert with `--space dif`.

use nalgebra::{DMatrix, Rotation3, Vector3};
use skelcache::detail::differential::{DifferentialSpace, DIF_REGULARISATION};
use skelcache::detail::laplacian::UniformLaplacian;
use skelcache::detail::residuals::{apply_offsets, frame_residuals, ResidualSpace};
use skelcache::detail::{DetailOptions, ModelChoice, ModelKind};
use skelcache::flow::convert::{convert, ConvertOptions};
use skelcache::flow::evaluate::{evaluate, EvaluateOptions, Holdout};
use skelcache::flow::InputSpec;
use skelcache::formats::ReadOptions;
use skelcache::math::skinning::skin_frame;
use skelcache::model::{MeshAnimation, Rig, Skeleton, SkinWeights, SkinningMethod, Topology, Transform};
use skelcache::synth::{self, output, Resolution, SynthOptions};
use skelcache::Error;

/// A pyramid of a quad and four triangles, a lone triangle, and a vertex on no face.
fn small_mesh() -> (Topology, usize) {
    let t = Topology { face_vertex_counts: vec![4, 3, 3, 3, 3, 3], face_vertex_indices: vec![0, 1, 2, 3, 0, 1, 4, 1, 2, 4, 2, 3, 4, 3, 0, 4, 5, 6, 7] };
    (t, 9)
}

/// Dense `L = D - A` from the faces' boundary loops (a quad has no diagonal); a vertex on no face
/// has a zero row.
fn dense_laplacian(t: &Topology, n: usize) -> DMatrix<f64> {
    let mut adjacent = vec![vec![false; n]; n];
    let mut start = 0;
    for &count in &t.face_vertex_counts {
        let face = &t.face_vertex_indices[start..start + count as usize];
        for k in 0..face.len() {
            let (a, b) = (face[k] as usize, face[(k + 1) % face.len()] as usize);
            adjacent[a][b] = true;
            adjacent[b][a] = true;
        }
        start += count as usize;
    }
    let mut l = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            if adjacent[i][j] {
                l[(i, j)] = -1.0;
                l[(i, i)] += 1.0;
            }
        }
    }
    l
}

fn points(n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    (0..n).map(|_| Vector3::new(next(), next(), next())).collect()
}

fn column(x: &[Vector3<f64>], k: usize) -> nalgebra::DVector<f64> {
    nalgebra::DVector::from_iterator(x.len(), x.iter().map(|p| p[k]))
}

#[test]
fn the_uniform_laplacian_and_its_normal_matrix_match_a_dense_one() {
    let (topology, n) = small_mesh();
    let laplacian = UniformLaplacian::new(&topology, n, "small mesh").unwrap();
    let dense = dense_laplacian(&topology, n);
    let x = points(n, 3);
    let lx = laplacian.apply(&x);
    for k in 0..3 {
        let want = &dense * column(&x, k);
        for (i, (got, want)) in lx.iter().zip(want.iter()).enumerate() {
            assert!((got[k] - want).abs() < 1e-14, "L x at vertex {i}");
        }
    }
    let eps = 1e-3;
    let normal = laplacian.normal_matrix(eps).unwrap().to_dense();
    let want = dense.transpose() * &dense + DMatrix::identity(n, n) * eps;
    for i in 0..n {
        for j in 0..n {
            let got = if i >= j { normal[(i, j)] } else { 0.0 };
            let expected = if i >= j { want[(i, j)] } else { 0.0 };
            assert!((got - expected).abs() < 1e-14, "(L^T L + eps I)[{i}, {j}]: {got} vs {expected}");
        }
    }
}

#[test]
fn a_mesh_without_faces_has_no_laplacian() {
    let none = Topology::default();
    let err = UniformLaplacian::new(&none, 4, "points.pc2").unwrap_err().to_string();
    assert!(err.contains("points.pc2") && err.contains("no faces"), "{err}");
    let bad = Topology::from_triangles(&[[0, 1, 7]]);
    let err = UniformLaplacian::new(&bad, 4, "bad.obj").unwrap_err().to_string();
    assert!(err.contains("bad.obj") && err.contains("vertex 7"), "{err}");
}

/// One joint rotated by `rotation` at frame 1 (identity at frame 0), every vertex bound to it.
fn rigid_rig(rest: &[[f32; 3]], rotation: Rotation3<f64>) -> Rig {
    let n = rest.len();
    let mut moved = Transform::identity();
    moved.fixed_view_mut::<3, 3>(0, 0).copy_from(rotation.matrix());
    moved[(0, 3)] = 0.3;
    Rig {
        skeleton: Skeleton { joint_names: vec!["root".into()], parents: vec![None], bind_transforms: vec![Transform::identity()] },
        weights: SkinWeights { influences: 1, joint_indices: vec![0; n], weights: vec![1.0; n] },
        rest_positions: rest.to_vec(),
        joint_world: vec![Transform::identity(), moved],
        method: SkinningMethod::Linear,
    }
}

#[test]
fn dif_residuals_are_the_detail_s_differential_coordinates_in_the_rest_frame() {
    // Input = skinning + the detail q turned by the joint: the residual is L q plus the mean of q
    // over the vertex's piece, whatever the turn.
    let (topology, n) = small_mesh();
    let rest: Vec<[f32; 3]> = points(n, 5).iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let rotation = Rotation3::from_euler_angles(0.4, -0.9, 1.3);
    let rig = rigid_rig(&rest, rotation);
    let q = points(n, 7);
    let skinned = skin_frame(&rig, 1);
    let input: Vec<[f32; 3]> = skinned.iter().zip(&q).map(|(s, q)| {
        let x = Vector3::new(s[0] as f64, s[1] as f64, s[2] as f64) + rotation * q;
        [x.x as f32, x.y as f32, x.z as f32]
    }).collect();
    let anim = MeshAnimation::new("turned", Some(topology.clone()), vec![rest.clone(), input], 24.0, 0.0).unwrap();
    let r = frame_residuals(&anim, &rig, 1, ResidualSpace::Dif).unwrap();
    let dense = dense_laplacian(&topology, n);
    let piece = components(&topology, n);
    for k in 0..3 {
        let mut want = &dense * column(&q, k);
        for v in 0..n {
            let members: Vec<usize> = (0..n).filter(|&u| piece[u] == piece[v]).collect();
            want[v] += members.iter().map(|&u| q[u][k]).sum::<f64>() / members.len() as f64;
        }
        for v in 0..n {
            assert!((r[v][k] - want[v]).abs() < 1e-5, "vertex {v} axis {k}: {} vs {}", r[v][k], want[v]);
        }
    }
    // The rig holds no faces: applying DIF offsets without the animation's is refused.
    let o: Vec<[f32; 3]> = r.iter().map(|o| o.map(|x| x as f32)).collect();
    assert!(matches!(apply_offsets(&rig, 1, &o, ResidualSpace::Dif), Err(Error::Usage(_))));
    // And an animation without faces names itself.
    let bare = MeshAnimation { topology: None, ..anim };
    let err = frame_residuals(&bare, &rig, 1, ResidualSpace::Dif).unwrap_err().to_string();
    assert!(err.contains("turned") && err.contains("--topology"), "{err}");
}

/// Connected component of each vertex along face edges (union-find, independent of the crate's).
fn components(t: &Topology, n: usize) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for [a, b, c] in t.triangles() {
        for (p, q) in [(a, b), (b, c)] {
            let (rp, rq) = (root(&mut parent, p as usize), root(&mut parent, q as usize));
            parent[rp] = rq;
        }
    }
    (0..n).map(|i| root(&mut parent, i)).collect()
}

#[test]
fn dif_residuals_rebuild_the_input_exactly_as_eps_goes_to_zero() {
    let character = synth::generate(&SynthOptions { frames: 12, seed: 1, resolution: Resolution::SMALL, ..Default::default() }).unwrap();
    let (anim, rig) = (&character.animation, &character.truth);
    let space = DifferentialSpace::of_animation(anim).unwrap();
    let diagonal = anim.diagonal();
    let point = |p: &[f32; 3]| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let mut offset_size = 0.0f64;
    let mut errors = Vec::new();
    for eps in [1e-2, DIF_REGULARISATION, 1e-5, 1e-8] {
        let reconstruction = space.reconstruction(eps).unwrap();
        let mut worst = 0.0f64;
        for f in [0, 5, 11] {
            // Zero residuals are skinning exactly.
            let zeros = vec![[0.0f32; 3]; anim.vertex_count];
            let s = skin_frame(rig, f);
            assert_eq!(reconstruction.reconstruct(rig, f, &zeros), s, "frame {f}");
            let r: Vec<[f32; 3]> = space.residuals(rig, f, anim.frame(f)).iter().map(|o| o.map(|x| x as f32)).collect();
            let y = reconstruction.reconstruct(rig, f, &r);
            for (v, x) in anim.frame(f).iter().enumerate() {
                worst = worst.max((point(&y[v]) - point(x)).norm() / diagonal);
                offset_size = offset_size.max((point(x) - point(&s[v])).norm() / diagonal);
            }
        }
        errors.push(worst);
    }
    eprintln!("DIF round trip, max error of the diagonal at eps 1e-2, default, 1e-5, 1e-8: {errors:?}; largest offset from skinning {offset_size:.3e}");
    assert!(errors.windows(2).all(|w| w[1] < w[0]), "the error does not fall with eps: {errors:?}");
    assert!(errors[1] < offset_size, "at the default eps the mesh is no closer to the input than skinning");
    assert!(errors[3] < 1e-6, "round trip error {:e} of the diagonal at eps 1e-8", errors[3]);
}

fn synth_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let character = synth::generate(&SynthOptions { frames: 40, seed: 1, resolution: Resolution::SMALL, ..Default::default() }).unwrap();
    output::write_character(&character, &dir.path().join("c")).unwrap();
    dir
}

fn options(dir: &std::path::Path, topology: bool, model: ModelKind, space: ResidualSpace) -> EvaluateOptions {
    EvaluateOptions {
        input: InputSpec {
            path: dir.join("c").join(output::CACHE_FILE),
            read: ReadOptions { topology: topology.then(|| dir.join("c").join(output::MESH_FILE)), ..ReadOptions::default() },
        },
        convert: ConvertOptions { detail: DetailOptions { model: ModelChoice::Fixed(model), space, ..DetailOptions::default() }, ..ConvertOptions::default() },
        holdout: Holdout::Every5,
        ..EvaluateOptions::default()
    }
}

#[test]
fn evaluate_learns_dif_detail_and_convert_and_a_faceless_cache_refuse_it() {
    let dir = synth_dir();
    let dif = evaluate(&options(dir.path(), true, ModelKind::Gp, ResidualSpace::Dif)).unwrap();
    let rest = evaluate(&options(dir.path(), true, ModelKind::Gp, ResidualSpace::Rest)).unwrap();
    // The same rig fit: the coarse error does not depend on the space.
    assert_eq!(dif.coarse.rmse_pct, rest.coarse.rmse_pct);
    eprintln!("held-out every5, gp: coarse {:.4} %, hybrid dif {:.4} %, rest {:.4} %", dif.coarse.rmse_pct, dif.hybrid.rmse_pct, rest.hybrid.rmse_pct);
    assert!(dif.hybrid.rmse_pct < dif.coarse.rmse_pct, "dif hybrid {} vs coarse {}", dif.hybrid.rmse_pct, dif.coarse.rmse_pct);
    let none = evaluate(&options(dir.path(), true, ModelKind::None, ResidualSpace::Dif)).unwrap();
    assert_eq!(none.coarse.rmse_pct, dif.coarse.rmse_pct);
    eprintln!("none, dif (the mean training residual): hybrid {:.4} %", none.hybrid.rmse_pct);
    // Without --topology the PC2 has no faces: refused before the fit, naming the cache.
    let err = evaluate(&options(dir.path(), false, ModelKind::Gp, ResidualSpace::Dif)).unwrap_err().to_string();
    assert!(err.contains(output::CACHE_FILE) || err.contains("character") , "{err}");
    assert!(err.contains("--topology"), "{err}");
    // convert stores rest-space blend shapes only.
    let anim = skelcache::formats::read(&dir.path().join("c").join(output::CACHE_FILE), &options(dir.path(), true, ModelKind::Gp, ResidualSpace::Dif).input.read).unwrap();
    let convert_options = ConvertOptions { detail: DetailOptions { space: ResidualSpace::Dif, ..DetailOptions::default() }, ..ConvertOptions::default() };
    match convert(&anim, None, &convert_options) {
        Err(Error::Usage(message)) => assert!(message.contains("--space rest"), "{message}"),
        other => panic!("convert accepted --space dif: {:?}", other.err()),
    }
}
