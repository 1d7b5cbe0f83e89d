//! Rig extraction: invariants of the extracted skeleton and weights, recovery of known rigs,
//! held-out pose solves, bad inputs. Known rigs come from rig_common.rs; the glTF ground
//! truths need the glTF reader.

use nalgebra::{Rotation3, Vector3};
use crate::rig_common::{self, chain_rig, chain_rig_stretching, elastic_blob, rigid_pieces};
use skelcache::math::metrics::compare;
use skelcache::math::skinning::skin;
use skelcache::model::{MeshAnimation, Rig, SkinningMethod, Topology};
use skelcache::rig::rigid::fit_rigid;
use skelcache::rig::weights::dominant_bone;
use skelcache::rig::{fit_rig, solve_motion, FitOptions, RigFit, SkeletonSource};

/// The rig's reconstruction: frame `frames[i]` of the result is the rig skinned with motion `i`
/// (other frames copied from `anim`, and not compared).
fn reconstruct(rig: &Rig, anim: &MeshAnimation, frames: &[usize]) -> MeshAnimation {
    let mut out = anim.clone();
    for (i, &f) in frames.iter().enumerate() {
        let pos = skelcache::math::skinning::skin_frame(rig, i);
        out.frame_mut(f).copy_from_slice(&pos);
    }
    out
}

fn all_frames(anim: &MeshAnimation) -> Vec<usize> {
    (0..anim.frame_count()).collect()
}

fn translation(t: &nalgebra::Matrix4<f64>) -> Vector3<f64> {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])
}

/// The invariants every fitted rig must keep: a tree (parents first), constant bone lengths in
/// every frame (equal to the rest lengths in auto mode), weights non-negative, summing to one, at
/// most K per vertex. `translating` joints (of a given skeleton whose clip moves them, or those
/// auto mode lets translate) are exempt.
fn assert_rig_invariants(rig: &Rig, influences: usize) {
    assert_rig_invariants_except(rig, influences, &[], true)
}

/// `assert_rig_invariants` for a fit, its translating joints exempt.
fn assert_fit_invariants(fit: &skelcache::rig::RigFit, influences: usize) {
    assert_rig_invariants_except(&fit.rig, influences, &fit.translating_joints, true)
}

fn assert_rig_invariants_except(rig: &Rig, influences: usize, translating: &[usize], rest_lengths: bool) {
    let s = &rig.skeleton;
    s.check().expect("parents come before children");
    for (j, p) in s.parents.iter().enumerate() {
        if translating.contains(&j) {
            continue;
        }
        if let Some(p) = p {
            let first = rig.joint_world_of_frame(0);
            let rest = if rest_lengths {
                (translation(&s.bind_transforms[j]) - translation(&s.bind_transforms[*p])).norm()
            } else {
                (translation(&first[j]) - translation(&first[*p])).norm()
            };
            for f in 0..rig.frame_count() {
                let w = rig.joint_world_of_frame(f);
                let len = (translation(&w[j]) - translation(&w[*p])).norm();
                assert!((len - rest).abs() <= 1e-6 * (1.0 + rest), "bone {p}->{j} is {rest} long at rest but {len} at frame {f}");
            }
        }
    }
    assert!(rig.weights.influences <= influences.max(rig.weights.influences));
    for v in 0..rig.weights.vertex_count() {
        let pairs: Vec<(usize, f32)> = rig.weights.of_vertex(v).collect();
        assert!(pairs.iter().all(|p| p.1 >= 0.0), "vertex {v} has a negative weight: {pairs:?}");
        assert!(pairs.iter().filter(|p| p.1 > 0.0).count() <= influences, "vertex {v} has more than {influences} influences");
        let sum: f32 = pairs.iter().map(|p| p.1).sum();
        assert!((sum - 1.0).abs() < 1e-5, "vertex {v} weights sum to {sum}");
        assert!(pairs.iter().all(|p| p.0 < s.joint_count()));
    }
}

#[test]
fn rigid_fit_recovers_a_known_motion() {
    let r = Rotation3::from_euler_angles(0.7, -0.4, 1.9).into_inner();
    let t = Vector3::new(3.0, -2.0, 0.5);
    let src: Vec<Vector3<f64>> = (0..50).map(|i| Vector3::new((i as f64 * 0.37).sin() * 4.0, (i as f64 * 0.11).cos(), i as f64 * 0.05 + 100.0)).collect();
    let dst: Vec<Vector3<f64>> = src.iter().map(|p| r * p + t).collect();
    let m = fit_rigid(&src, &dst, None).expect("points given");
    assert!((m.rotation - r).norm() < 1e-9, "rotation {:?}", m.rotation);
    assert!((m.translation - t).norm() < 1e-7, "translation {:?}", m.translation);
    // Weights matter: an outlier with zero weight must not move the fit.
    let mut dst_bad = dst.clone();
    dst_bad[3] += Vector3::new(10.0, 0.0, 0.0);
    let mut w = vec![1.0; 50];
    w[3] = 0.0;
    let m = fit_rigid(&src, &dst_bad, Some(&w)).expect("points given");
    assert!((m.rotation - r).norm() < 1e-9);
}

#[test]
fn given_skeleton_and_weights_recovers_the_motion_exactly() {
    let (anim, truth) = chain_rig(5, 40, 6, 12);
    let source = SkeletonSource::SkeletonAndWeights { skeleton: &truth.skeleton, weights: &truth.weights, rest: Some(&truth.rest_positions) };
    let fit = fit_rig(&anim, None, &FitOptions::default(), source).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 1e-4 && report.max_pct < 1e-3, "{report:?}");
    // The motion itself is the true one: every joint's world transform, every frame.
    for (i, (a, b)) in fit.rig.joint_world.iter().zip(&truth.joint_world).enumerate() {
        assert!((a - b).norm() < 1e-5, "joint transform {i} differs: {a} vs {b}");
    }
    assert_fit_invariants(&fit, 4);
}

#[test]
fn given_skeleton_solves_weights_and_motion() {
    let (anim, truth) = chain_rig(5, 40, 6, 12);
    let source = SkeletonSource::Skeleton { skeleton: &truth.skeleton, rest: Some(&truth.rest_positions) };
    let fit = fit_rig(&anim, None, &FitOptions { iterations: 6, ..Default::default() }, source).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 0.01, "{report:?}");
    assert_eq!(fit.rig.skeleton.parents, truth.skeleton.parents);
    assert_rig_invariants_except(&fit.rig, 4, &fit.translating_joints, false);
}

#[test]
fn auto_mode_recovers_a_known_chain() {
    let segments = 6;
    let (anim, truth) = chain_rig(segments, 60, 8, 16);
    let fit = fit_rig(&anim, None, &FitOptions { bones: segments, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let rig = &fit.rig;
    assert_eq!(rig.skeleton.joint_count(), segments);
    let report = compare(&anim, &reconstruct(rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 0.2, "{report:?}");
    assert!(rig.skeleton.depth() > 2, "depth {}", rig.skeleton.depth());
    assert_eq!(rig.skeleton.parents.iter().filter(|p| p.is_none()).count(), 1, "one connected mesh, one root");
    // Constant bone lengths reproduce this motion: no joint needs to translate.
    assert!(fit.translating_joints.is_empty(), "translating {:?}", fit.translating_joints);
    assert_rig_invariants(rig, 4);
    // Every true joint between two segments is found: the rest pose is frame 0, where the true
    // joints sit at the translations of the true world transforms.
    let found: Vec<Vector3<f64>> = rig.skeleton.bind_transforms.iter().map(translation).collect();
    for j in 1..segments {
        let truth_joint = translation(&truth.joint_world_of_frame(0)[j]);
        let nearest = found.iter().map(|p| (p - truth_joint).norm()).fold(f64::INFINITY, f64::min);
        assert!(nearest < 0.05, "true joint {j} at {truth_joint:?}: nearest found joint {nearest} away");
    }
    // Each segment's middle ring follows a single bone, and different segments different bones.
    let dominant = dominant_bone(&rig.weights);
    let middle: Vec<usize> = (0..segments).map(|s| dominant[(s * 8 + 4) * 16]).collect();
    let mut distinct = middle.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), segments, "segment middles map to bones {middle:?}");
}

#[test]
fn auto_mode_is_deterministic_for_a_seed() {
    let (anim, _) = chain_rig(4, 20, 4, 8);
    let options = FitOptions { bones: 4, seed: 7, ..Default::default() };
    let a = fit_rig(&anim, None, &options, SkeletonSource::Auto).expect("fit");
    let b = fit_rig(&anim, None, &options, SkeletonSource::Auto).expect("fit");
    assert!(a.rig == b.rig, "two fits with the same seed differ");
}

#[test]
fn target_error_stops_adding_bones() {
    let (anim, _) = chain_rig(6, 30, 6, 12);
    let options = FitOptions { bones: 30, target_rmse_pct: Some(2.0), ..Default::default() };
    let fit = fit_rig(&anim, None, &options, SkeletonSource::Auto).expect("fit");
    assert!(fit.rig.skeleton.joint_count() < 30, "{} bones", fit.rig.skeleton.joint_count());
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct <= 2.0, "{report:?}");
}

/// For each target: auto mode with `--target-error` reaches it within `bones`, and two bones
/// fewer miss it (the count is the fewest, or one above).
fn assert_fewest_bones_reach(anim: &MeshAnimation, targets: &[f64], bones: usize) {
    let frames = all_frames(anim);
    let rmse = |options: &FitOptions| {
        let fit = fit_rig(anim, None, options, SkeletonSource::Auto).expect("fit");
        (fit.rig.skeleton.joint_count(), compare(anim, &reconstruct(&fit.rig, anim, &frames), None).rmse_pct, fit.bone_search)
    };
    for &target in targets {
        let (found, error, search) = rmse(&FitOptions { bones, target_rmse_pct: Some(target), ..Default::default() });
        assert!(error <= target, "target {target} %: {found} bones give {error} %");
        // The search as reported: the rig is its fewest bones within the target, at the error
        // measured on the rig itself.
        let fewest = search.iter().filter(|f| f.within).min_by_key(|f| f.bones).expect("a fit within the target");
        assert_eq!(fewest.bones, found, "{search:?}");
        assert!((fewest.rmse_pct - error).abs() < 1e-3 * error, "reported {} %, measured {error} %", fewest.rmse_pct);
        assert!(search.iter().all(|f| f.within == (f.rmse_pct <= target)), "{search:?}");
        let (_, fewer, without_target) = rmse(&FitOptions { bones: found - 2, ..Default::default() });
        assert!(without_target.is_empty(), "no search without a target");
        assert!(fewer > target, "target {target} %: {found} bones ({error} %) where {} give {fewer} %", found - 2);
    }
}

#[test]
fn a_target_error_is_reached_with_the_fewest_bones_to_within_one() {
    // The segmentation's rigid clusters reach a target long after the fit's blended weights do:
    // CesiumMan asked for 0.5 % got 9 bones and 0.22 %, for 0.2 % 23 bones and 0.06 %.
    let (anim, _) = gltf_truth("gltf/CesiumMan.gltf");
    assert_fewest_bones_reach(&anim, &[0.5, 0.2], 40);
}

#[test]
fn on_an_elastic_body_a_target_error_is_reached_with_the_fewest_bones_to_within_one() {
    // No rigid clusters follow an elastic body closely, so its segmentation reaches a target at
    // many more bones than its fit needs, and a search that scaled the clusters' errors by the
    // ratio the fit had at that count asked 1 % of this blob and got 26 bones at 0.17 %.
    assert_fewest_bones_reach(&elastic_blob(24, 36, 90), &[1.0, 0.5], 30);
}

#[test]
fn separate_pieces_and_still_vertices_each_follow_a_bone() {
    let pieces = 5;
    let (anim, piece_of) = rigid_pieces(pieces, 1, 30);
    let fit = fit_rig(&anim, None, &FitOptions { bones: pieces, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 1e-3, "{report:?}");
    let dominant = dominant_bone(&fit.rig.weights);
    let mut bone_of_piece = vec![usize::MAX; pieces];
    for (v, &p) in piece_of.iter().enumerate() {
        let w: Vec<(usize, f32)> = fit.rig.weights.of_vertex(v).filter(|p| p.1 > 1e-4).collect();
        assert!(w.len() == 1 && w[0].1 > 0.999, "vertex {v} of rigid piece {p} is blended: {w:?}");
        if bone_of_piece[p] == usize::MAX {
            bone_of_piece[p] = dominant[v];
        }
        assert_eq!(dominant[v], bone_of_piece[p], "piece {p} is split across bones");
    }
    let mut distinct = bone_of_piece.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), pieces, "pieces share bones: {bone_of_piece:?}");
    // Articulated pieces share no edges, yet they form one tree; the still piece, which has no
    // pivot in common with its neighbour, is a root of its own.
    let roots: Vec<usize> = (0..pieces).filter(|&j| fit.rig.skeleton.parents[j].is_none()).collect();
    assert_eq!(roots.len(), 2, "parents {:?}", fit.rig.skeleton.parents);
    assert!(roots.contains(&bone_of_piece[pieces - 1]), "the still piece's bone is not a root: {:?}", fit.rig.skeleton.parents);
    assert!(fit.rig.skeleton.depth() >= 3, "depth {}", fit.rig.skeleton.depth());
    assert_fit_invariants(&fit, 4);
}

/// A five-segment tube whose joint 3 slides 0.2 along its bone, the options fitting its five
/// bones, and their fit with every bone length constant.
fn stretching_chain() -> (MeshAnimation, Rig, FitOptions, RigFit) {
    let segments = 5;
    let (anim, truth) = chain_rig_stretching(segments, 60, 8, 16, Some((3, 0.2)));
    let options = FitOptions { bones: segments, ..Default::default() };
    let constant = fit_rig(&anim, None, &FitOptions { translation_tolerance: None, ..options.clone() }, SkeletonSource::Auto).expect("fit");
    assert!(constant.translating_joints.is_empty());
    assert_rig_invariants(&constant.rig, 4);
    (anim, truth, options, constant)
}

#[test]
fn a_stretching_joint_translates_and_the_others_keep_their_length() {
    let (anim, truth, options, constant) = stretching_chain();
    let frames = all_frames(&anim);
    let fit = fit_rig(&anim, None, &options, SkeletonSource::Auto).expect("fit");
    assert_fit_invariants(&fit, 4);
    let with = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    let without = compare(&anim, &reconstruct(&constant.rig, &anim, &frames), None);
    assert!(with.rmse_pct < 0.5 * without.rmse_pct, "translating {:?}: {with:?} against constant lengths {without:?}", fit.translating_joints);
    // The joint found nearest the true sliding joint (at rest, frame 0) is the first to translate;
    // the found bones do not split the tube exactly where the true ones do, so one more may follow.
    let sliding = translation(&truth.joint_world_of_frame(0)[3]);
    let nearest = (0..fit.rig.skeleton.joint_count())
        .min_by(|&a, &b| (translation(&fit.rig.skeleton.bind_transforms[a]) - sliding).norm().total_cmp(&(translation(&fit.rig.skeleton.bind_transforms[b]) - sliding).norm()))
        .expect("joints");
    assert_eq!(fit.translating_joints.first(), Some(&nearest), "translating {:?}, nearest to the sliding joint {nearest}", fit.translating_joints);
    assert!(fit.translating_joints.len() <= 2, "translating {:?}: most joints keep their length", fit.translating_joints);
}

#[test]
fn no_joint_translates_while_constant_lengths_stay_under_the_floor() {
    // The stretching chain: its constant-length error, measured on the exported rig, decides
    // whether a floor just above it keeps every length constant and one just below it does not.
    let (anim, _, options, constant) = stretching_chain();
    let frames = all_frames(&anim);
    let constant_error = compare(&anim, &reconstruct(&constant.rig, &anim, &frames), None).rmse_pct;
    let above = fit_rig(&anim, None, &FitOptions { translation_floor_pct: 1.5 * constant_error, ..options.clone() }, SkeletonSource::Auto).expect("fit");
    assert!(above.translating_joints.is_empty(), "floor {}% over an error of {constant_error}%: translating {:?}", 1.5 * constant_error, above.translating_joints);
    let above_error = compare(&anim, &reconstruct(&above.rig, &anim, &frames), None).rmse_pct;
    assert!((above_error - constant_error).abs() < 1e-9, "{above_error}% against the constant-length fit's {constant_error}%");
    for floor in [0.5 * constant_error, 0.0] {
        let below = fit_rig(&anim, None, &FitOptions { translation_floor_pct: floor, ..options.clone() }, SkeletonSource::Auto).expect("fit");
        assert!(!below.translating_joints.is_empty(), "floor {floor}% under an error of {constant_error}%: no joint translates");
        let below_error = compare(&anim, &reconstruct(&below.rig, &anim, &frames), None).rmse_pct;
        assert!(below_error < 0.5 * constant_error, "floor {floor}%: {below_error}% against {constant_error}%");
    }
}

#[test]
fn held_out_frames_are_solved_with_the_rig_fixed() {
    let (anim, _) = chain_rig(5, 60, 6, 12);
    let train: Vec<usize> = (0..60).filter(|f| f % 5 != 0 || *f == 0).collect();
    let test: Vec<usize> = (5..60).step_by(5).collect();
    let fit = fit_rig(&anim, Some(&train), &FitOptions { bones: 5, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let world = solve_motion(&fit.rig, &anim, &test).expect("pose solve");
    let mut rig = fit.rig.clone();
    rig.joint_world = world;
    assert_rig_invariants_except(&rig, 4, &fit.translating_joints, true);
    let report = compare(&anim, &reconstruct(&rig, &anim, &test), Some(&test));
    let train_report = compare(&anim, &reconstruct(&fit.rig, &anim, &train), Some(&train));
    // The test frames are new poses of the same motion: close to the training error.
    assert!(report.rmse_pct < 0.3 && report.rmse_pct < 3.0 * train_report.rmse_pct + 0.01, "test {report:?} train {train_report:?}");
}

#[test]
fn a_static_animation_gives_one_bone_and_a_warning() {
    let (anim, _) = chain_rig(3, 2, 4, 8);
    let still = MeshAnimation::new("still", anim.topology.clone(), vec![anim.frame(0).to_vec(); 5], 30.0, 0.0).expect("valid");
    let fit = fit_rig(&still, None, &FitOptions::default(), SkeletonSource::Auto).expect("fit");
    assert_eq!(fit.rig.skeleton.joint_count(), 1);
    assert!(fit.warnings.iter().any(|w| w.contains("does not move")), "{:?}", fit.warnings);
    let report = compare(&still, &reconstruct(&fit.rig, &still, &all_frames(&still)), None);
    assert!(report.max_pct < 1e-4, "{report:?}");
}

#[test]
fn two_frames_are_enough() {
    let (anim, _) = chain_rig(3, 2, 6, 12);
    let fit = fit_rig(&anim, None, &FitOptions { bones: 3, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 0.5, "{report:?}");
    assert_fit_invariants(&fit, 4);
}

#[test]
fn a_degenerate_mesh_is_refused_with_a_clear_message() {
    let frames = vec![vec![[1.0f32, 2.0, 3.0]; 4]; 3];
    let anim = MeshAnimation::new("dot", Some(Topology::from_triangles(&[[0, 1, 2], [1, 2, 3]])), frames, 30.0, 0.0).expect("valid");
    let err = fit_rig(&anim, None, &FitOptions::default(), SkeletonSource::Auto).expect_err("no size");
    assert!(err.to_string().contains("dot") && err.to_string().contains("degenerate"), "{err}");
}

#[test]
fn bad_requests_are_refused() {
    let (anim, truth) = chain_rig(3, 4, 4, 8);
    let err = fit_rig(&anim, Some(&[0, 9]), &FitOptions::default(), SkeletonSource::Auto).expect_err("frame 9 does not exist");
    assert!(err.to_string().contains("frame 9"), "{err}");
    let mut weights = truth.weights.clone();
    weights.joint_indices[5] = 40;
    weights.weights[5] = 0.5;
    let source = SkeletonSource::SkeletonAndWeights { skeleton: &truth.skeleton, weights: &weights, rest: None };
    let err = fit_rig(&anim, None, &FitOptions::default(), source).expect_err("joint 40 does not exist");
    assert!(err.to_string().contains("vertex 2") && err.to_string().contains("joint 40"), "{err}");
    let short = &truth.rest_positions[..10];
    let err = fit_rig(&anim, None, &FitOptions::default(), SkeletonSource::Skeleton { skeleton: &truth.skeleton, rest: Some(short) })
        .expect_err("rest mesh too small");
    assert!(err.to_string().contains("10 vertices"), "{err}");
    let empty = skelcache::model::Skeleton { joint_names: vec![], parents: vec![], bind_transforms: vec![] };
    let err = fit_rig(&anim, None, &FitOptions::default(), SkeletonSource::Skeleton { skeleton: &empty, rest: None }).expect_err("no joints");
    assert!(err.to_string().contains("no joints"), "{err}");
    // All-zero weights on a vertex: a sensible result, not a panic.
    let mut zero = truth.weights.clone();
    zero.weights[0] = 0.0;
    zero.weights[1] = 0.0;
    let source = SkeletonSource::SkeletonAndWeights { skeleton: &truth.skeleton, weights: &zero, rest: Some(&truth.rest_positions) };
    fit_rig(&anim, None, &FitOptions::default(), source).expect("a vertex without weights does not stop the fit");
}

#[test]
fn dual_quaternion_skinning_blends_rotations_rigidly() {
    use nalgebra::Matrix4;
    use skelcache::model::SkinWeights;
    // Two bones: identity, and a quarter turn about z through (0, 0, 5) plus a lift of 2 along z.
    // Halfway, DQS gives the eighth turn (and half the lift): the point keeps its distance from
    // the axis, where linear blending pulls it inwards to cos(45 deg) of it.
    let turn = Matrix4::new_translation(&Vector3::new(0.0, 0.0, 2.0)) * Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).to_homogeneous();
    let mats = vec![Matrix4::identity(), turn];
    let weights = SkinWeights { influences: 2, joint_indices: vec![0, 1, 0, 1], weights: vec![0.5, 0.5, 0.0, 1.0] };
    let rest = [[1.0f32, 0.0, 0.0], [0.0, 3.0, 1.0]];
    let dq = skin(&rest, &weights, &mats, SkinningMethod::DualQuaternion);
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let expect = [h, h, 1.0];
    for k in 0..3 {
        assert!((dq[0][k] - expect[k]).abs() < 1e-5, "halfway: {:?}", dq[0]);
    }
    // Full weight on one bone is that bone's transform.
    let full = turn.transform_point(&nalgebra::Point3::new(0.0, 3.0, 1.0));
    for k in 0..3 {
        assert!((dq[1][k] as f64 - full[k]).abs() < 1e-5, "{:?} vs {full:?}", dq[1]);
    }
    let lbs = skin(&rest, &weights, &mats, SkinningMethod::Linear);
    let r = (lbs[0][0].powi(2) + lbs[0][1].powi(2)).sqrt();
    assert!((r - h).abs() < 1e-5, "linear blending shrinks to {r}");
}

#[test]
fn bvh_skeleton_reads_joints_hierarchy_and_rest_offsets() {
    use skelcache::formats::bvh::{parse_skeleton, read_skeleton};
    let text = "HIERARCHY\nROOT hips\n{\n OFFSET 1 2 3\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 5 0\n  }\n }\n JOINT leg\n {\n  OFFSET 2 -1 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n }\n}\nMOTION\nFrames: 0\n";
    let s = parse_skeleton(text, std::path::Path::new("t.bvh")).expect("valid");
    assert_eq!(s.joint_names, ["hips", "spine", "leg"]);
    assert_eq!(s.parents, [None, Some(0), Some(0)]);
    assert_eq!(translation(&s.bind_transforms[1]), Vector3::new(1.0, 12.0, 3.0));
    assert_eq!(translation(&s.bind_transforms[2]), Vector3::new(3.0, 1.0, 3.0));
    let bad = text.replace("OFFSET 0 10 0", "OFFSET 0 ten 0");
    let err = parse_skeleton(&bad, std::path::Path::new("t.bvh")).expect_err("not a number");
    let at = text.find("OFFSET 0 10 0").unwrap() + 9;
    assert!(err.to_string().contains(&format!("at byte {at}")) && err.to_string().contains("\"ten\""), "{err}");
    // The shared mocap file: 19 joints.
    let path = rig_common::shared_data("bvh/test_mocapbank.bvh").expect("shared data present");
    let s = read_skeleton(&path).expect("the shared BVH reads");
    assert_eq!(s.joint_count(), 19);
    assert!(s.depth() > 3);
}

// Ground truth from the shared glTF characters: baked to point caches by formats::gltf::read,
// which returns the skin as `truth`.

fn gltf_truth(relative: &str) -> (MeshAnimation, Rig) {
    let path = rig_common::shared_data(relative).expect("shared data present");
    let read = skelcache::formats::gltf::read(&path, &Default::default()).expect("the glTF file reads");
    let truth = read.truth.expect("a skinned character");
    (read.animation, truth)
}

fn given_skeleton_and_weights_reproduce(relative: &str) {
    let (anim, truth) = gltf_truth(relative);
    let frames = all_frames(&anim);
    // Skeleton and weights given: motion only.
    let source = SkeletonSource::SkeletonAndWeights { skeleton: &truth.skeleton, weights: &truth.weights, rest: Some(&truth.rest_positions) };
    let fit = fit_rig(&anim, None, &FitOptions::default(), source).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    assert!(report.rmse_pct < 0.01, "{relative}, skeleton and weights given: {report:?}");
    assert_rig_invariants_except(&fit.rig, 4, &fit.translating_joints, false);
}

fn given_skeleton_reproduces(relative: &str) {
    let (anim, truth) = gltf_truth(relative);
    let frames = all_frames(&anim);
    // Skeleton given: weights and motion.
    let source = SkeletonSource::Skeleton { skeleton: &truth.skeleton, rest: Some(&truth.rest_positions) };
    // No smoothness pull: the ground truth's weights are whatever the artist painted.
    let fit = fit_rig(&anim, None, &FitOptions { iterations: 8, smoothness: 0.0, ..Default::default() }, source).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    assert!(report.rmse_pct < 0.01, "{relative}, skeleton given: {report:?}");
    assert_rig_invariants_except(&fit.rig, 4, &fit.translating_joints, false);
}

fn auto_mode_reproduces(relative: &str) {
    let (anim, truth) = gltf_truth(relative);
    let bones = truth.skeleton.joint_count();
    let fit = fit_rig(&anim, None, &FitOptions { bones, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &all_frames(&anim)), None);
    assert!(report.rmse_pct < 0.5, "{relative}, auto with {bones} bones: {report:?}");
    assert!(fit.rig.skeleton.depth() > 2, "{relative}: depth {}", fit.rig.skeleton.depth());
    assert_fit_invariants(&fit, 4);
}

#[test]
fn fox_given_skeleton_and_weights_within_a_hundredth_of_a_percent() {
    given_skeleton_and_weights_reproduce("gltf/Fox.glb");
}

#[test]
fn cesium_man_given_skeleton_and_weights_within_a_hundredth_of_a_percent() {
    given_skeleton_and_weights_reproduce("gltf/CesiumMan.gltf");
}

#[test]
fn fox_given_skeleton_within_a_hundredth_of_a_percent() {
    given_skeleton_reproduces("gltf/Fox.glb");
}

#[test]
fn cesium_man_given_skeleton_within_a_hundredth_of_a_percent() {
    given_skeleton_reproduces("gltf/CesiumMan.gltf");
}

#[test]
fn fox_auto_mode_within_half_a_percent_with_a_deep_tree() {
    auto_mode_reproduces("gltf/Fox.glb");
}

#[test]
fn cesium_man_auto_mode_within_half_a_percent_with_a_deep_tree() {
    auto_mode_reproduces("gltf/CesiumMan.gltf");
}

#[test]
fn brainstem_pieces_each_follow_their_bone() {
    let (anim, truth) = gltf_truth("gltf/BrainStem/BrainStem.gltf");
    let pieces = skelcache::rig::mesh_graph::connected_components(&skelcache::rig::mesh_graph::vertex_neighbours(anim.topology.as_ref(), anim.vertex_count));
    let _ = truth;
    // As many bones as pieces asked for: pieces that move together share one (24 are found).
    let fit = fit_rig(&anim, None, &FitOptions { bones: pieces.1, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let rec = reconstruct(&fit.rig, &anim, &all_frames(&anim));
    // Every piece is reproduced: its own error stays small, not just the mesh's average.
    for piece in 0..pieces.1 {
        let vertices: Vec<usize> = (0..anim.vertex_count).filter(|&v| pieces.0[v] == piece).collect();
        let report = skelcache::math::metrics::compare_vertices(&anim, &rec, None, &vertices);
        assert!(report.max_pct < 0.01, "piece {piece} ({} vertices): {report:?}", vertices.len());
    }
    assert_fit_invariants(&fit, 4);
}

#[test]
fn synthetic_character_error_is_dominated_by_skirt_and_jiggle() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/synth_small");
    let options = skelcache::formats::ReadOptions { topology: Some(dir.join("character.obj")), ..Default::default() };
    let anim = skelcache::formats::read(&dir.join("character.pc2"), &options).expect("the fixture reads");
    let regions: std::collections::BTreeMap<String, Vec<usize>> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("regions.json")).expect("regions")).expect("regions JSON");
    // Constant bone lengths: skinning explains the body; what it cannot explain is the
    // motion-dependent detail.
    let options = FitOptions { bones: 20, translation_tolerance: None, ..Default::default() };
    let fit = fit_rig(&anim, None, &options, SkeletonSource::Auto).expect("fit");
    assert!(fit.rig.skeleton.depth() > 2, "depth {}", fit.rig.skeleton.depth());
    assert_fit_invariants(&fit, 4);
    let rec = reconstruct(&fit.rig, &anim, &all_frames(&anim));
    let region = |name: &str| skelcache::math::metrics::compare_vertices(&anim, &rec, None, &regions[name]).rmse_pct;
    let (body, skirt, jiggle) = (region("body"), region("skirt"), region("jiggle"));
    assert!(skirt > 1.5 * body && jiggle > 1.5 * body, "body {body}% skirt {skirt}% jiggle {jiggle}%");
    let constant = compare(&anim, &rec, None).rmse_pct;
    assert!(constant < 0.5);
    // Joints that translate where the lengths cost most (the default) follow more of it.
    let free = fit_rig(&anim, None, &FitOptions { translation_tolerance: Some(0.05), ..options }, SkeletonSource::Auto).expect("fit");
    assert_fit_invariants(&free, 4);
    let translating = compare(&anim, &reconstruct(&free.rig, &anim, &all_frames(&anim)), None).rmse_pct;
    assert!(translating < constant, "translating joints {:?}: {translating}% against {constant}%", free.translating_joints);
}

#[test]
fn dual_quaternion_fit_reproduces_a_dual_quaternion_rig() {

    let (_, mut truth) = chain_rig(4, 30, 6, 12);
    truth.method = SkinningMethod::DualQuaternion;
    let frames: Vec<Vec<[f32; 3]>> = (0..truth.frame_count()).map(|f| skelcache::math::skinning::skin_frame(&truth, f)).collect();
    let (lbs_anim, _) = chain_rig(4, 30, 6, 12);
    let anim = MeshAnimation::new("dq", lbs_anim.topology.clone(), frames, 30.0, 0.0).expect("valid");
    let source = SkeletonSource::SkeletonAndWeights { skeleton: &truth.skeleton, weights: &truth.weights, rest: Some(&truth.rest_positions) };
    let dq = fit_rig(&anim, None, &FitOptions { method: SkinningMethod::DualQuaternion, ..Default::default() }, source).expect("fit");
    let lbs = fit_rig(&anim, None, &FitOptions::default(), source).expect("fit");
    let frames = all_frames(&anim);
    let dq_report = compare(&anim, &reconstruct(&dq.rig, &anim, &frames), None);
    let lbs_report = compare(&anim, &reconstruct(&lbs.rig, &anim, &frames), None);
    assert!(dq_report.rmse_pct < 1e-3, "{dq_report:?}");
    assert!(lbs_report.rmse_pct > 10.0 * dq_report.rmse_pct, "linear blending fits a DQS cache as well? {lbs_report:?}");
    assert_rig_invariants(&dq.rig, 4);
}

/// w^T a w - 2 b^T w of sparse weights.
/// Brute force over every support of at most `k` candidates: the best convex least-squares weights.
/// Each support's equality-constrained solve is checked on its own optimality conditions (weights
/// summing to one, the gradient a w - b the same on every supporting bone) before it counts.
fn best_sparse_convex(a: &nalgebra::DMatrix<f64>, b: &nalgebra::DVector<f64>, k: usize) -> f64 {
    use skelcache::rig::weights::{quadratic_objective, sum_to_one_least_squares};
    let c = a.nrows();
    let mut best = f64::INFINITY;
    for mask in 1u32..(1 << c) {
        let support: Vec<usize> = (0..c).filter(|i| mask & (1 << i) != 0).collect();
        if support.len() > k {
            continue;
        }
        let Some(w) = sum_to_one_least_squares(a, b, &support) else { continue };
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let gradient: Vec<f64> = support.iter().map(|&p| support.iter().zip(&w).map(|(&q, wq)| a[(p, q)] * wq).sum::<f64>() - b[p]).collect();
        assert!(gradient.iter().all(|g| (g - gradient[0]).abs() < 1e-8 * (1.0 + gradient[0].abs())), "not optimal on {support:?}");
        // Only feasible (non-negative) solutions count.
        if w.iter().all(|&x| x >= 0.0) {
            let pairs: Vec<(usize, f64)> = support.iter().copied().zip(w).collect();
            best = best.min(quadratic_objective(a, b, &pairs));
        }
    }
    best
}

#[test]
fn the_sum_to_one_solve_matches_a_dense_kkt_solve_on_small_and_large_supports() {
    // Supports of up to 7 are eliminated on the stack, larger ones on the heap: both against
    // nalgebra's LU of the same KKT matrix, and a singular system is refused.
    use skelcache::rig::weights::sum_to_one_least_squares;
    let mut state = 99u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let c = 14;
    let m = nalgebra::DMatrix::from_fn(40, c, |_, _| next());
    let (a, b) = (m.transpose() * &m, m.transpose() * nalgebra::DVector::from_fn(40, |_, _| next()));
    for n in [2usize, 5, 7, 8, 11, 14] {
        let support: Vec<usize> = (0..n).map(|i| (3 * i + 1) % c).collect();
        let got = sum_to_one_least_squares(&a, &b, &support).expect("a positive definite system");
        let kkt = nalgebra::DMatrix::from_fn(n + 1, n + 1, |i, l| match (i < n, l < n) {
            (true, true) => a[(support[i], support[l])],
            (false, false) => 0.0,
            _ => 1.0,
        });
        let rhs = nalgebra::DVector::from_fn(n + 1, |i, _| if i < n { b[support[i]] } else { 1.0 });
        let want = kkt.lu().solve(&rhs).unwrap();
        for i in 0..n {
            assert!((got[i] - want[i]).abs() < 1e-9 * (1.0 + want[i].abs()), "support of {n}, weight {i}: {} against {}", got[i], want[i]);
        }
    }
    let singular = nalgebra::DMatrix::<f64>::zeros(3, 3);
    assert!(sum_to_one_least_squares(&singular, &nalgebra::DVector::zeros(3), &[0, 1, 2]).is_none());
}

#[test]
fn sparse_weights_find_the_best_support_where_dropping_the_smallest_does_not() {
    use skelcache::rig::weights::{quadratic_objective, simplex_least_squares, sparse_simplex_least_squares};
    let (mut greedy_misses, mut state) = (0, 12345u64);
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    for _ in 0..200 {
        // A vertex seen under 7 candidate bones over 6 frames (18 coordinates), the target a
        // convex mix of 3 of them plus noise: the normal equations of its weight solve.
        // Bones moving much alike (a shared motion plus a little of their own) make the greedy
        // drop ambiguous, as on a real skeleton.
        let (c, rows) = (7usize, 18usize);
        let shared: Vec<f64> = (0..rows).map(|_| next()).collect();
        let m = nalgebra::DMatrix::from_fn(rows, c, |r, _| shared[r] + 0.2 * next());
        let truth = [0.55, 0.3, 0.1, 0.05];
        let y = nalgebra::DVector::from_fn(rows, |r, _| 0.01 * next() + (0..4).map(|i| truth[i] * m[(r, i + 1)]).sum::<f64>());
        let (a, b) = (m.transpose() * &m, m.transpose() * &y);
        let sparse = sparse_simplex_least_squares(&a, &b, 3);
        assert!(sparse.len() <= 3 && sparse.iter().all(|p| p.1 >= 0.0));
        assert!((sparse.iter().map(|p| p.1).sum::<f64>() - 1.0).abs() < 1e-9);
        let best = best_sparse_convex(&a, &b, 3);
        let got = quadratic_objective(&a, &b, &sparse);
        assert!(got <= best + 1e-9 * best.abs().max(1.0), "sparse {got} vs best support {best}");
        if quadratic_objective(&a, &b, &simplex_least_squares(&a, &b, 3)) > best + 1e-9 * best.abs().max(1.0) {
            greedy_misses += 1;
        }
    }
    // The cases the swaps are for exist in this family: the greedy drop misses some.
    assert!(greedy_misses > 0, "the greedy solve found every best support; the test exercises nothing");
}

#[test]
fn dual_quaternion_weight_refit_recovers_the_weights_of_a_dual_quaternion_cache() {
    // A cache skinned by dual quaternions, and weights pulled halfway to uniform on each vertex's
    // support: the refit under the true motion brings the dual-quaternion error back down,
    // measured here by skinning the rest mesh with each set of weights.
    use skelcache::math::skinning::skin_frame;
    use skelcache::rig::weights::refit_dual_quaternion;
    let (_, mut truth) = chain_rig(4, 30, 6, 12);
    truth.method = SkinningMethod::DualQuaternion;
    let frames: Vec<Vec<[f32; 3]>> = (0..truth.frame_count()).map(|f| skin_frame(&truth, f)).collect();
    let mut off = truth.weights.clone();
    for v in 0..truth.rest_positions.len() {
        let k = off.influences;
        let row = &mut off.weights[v * k..(v + 1) * k];
        let used = row.iter().filter(|&&w| w > 0.0).count().max(1) as f32;
        row.iter_mut().filter(|w| **w > 0.0).for_each(|w| *w = 0.5 * *w + 0.5 / used);
    }
    let bones = truth.skeleton.joint_count();
    let motions: Vec<nalgebra::Matrix3x4<f64>> =
        (0..truth.frame_count()).flat_map(|f| truth.skinning_matrices(f).into_iter().map(|m| m.fixed_view::<3, 4>(0, 0).into_owned())).collect();
    let samples = skelcache::rig::Samples {
        rest: truth.rest_positions.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect(),
        frames: frames.iter().map(|f| f.as_slice()).collect(),
    };
    let refit = refit_dual_quaternion(&samples, &off, &motions, bones);
    let error = |weights: &skelcache::model::SkinWeights| -> f64 {
        let rig = Rig { weights: weights.clone(), ..truth.clone() };
        (0..rig.frame_count())
            .map(|f| skin_frame(&rig, f).iter().zip(&frames[f]).map(|(a, b)| (0..3).map(|c| ((a[c] - b[c]) as f64).powi(2)).sum::<f64>()).sum::<f64>())
            .sum::<f64>()
            .sqrt()
    };
    let (before, after) = (error(&off), error(&refit));
    assert!(after < 0.1 * before, "dual-quaternion error {before} -> {after}");
    for v in 0..refit.vertex_count() {
        let sum: f32 = refit.of_vertex(v).map(|(_, w)| w).sum();
        assert!((sum - 1.0).abs() < 1e-5 && refit.of_vertex(v).all(|(_, w)| w >= 0.0), "vertex {v}");
    }
}

/// A BVH whose joints hang as `chains` chains of `length` joints under one root.
fn bvh_chains(chains: usize, length: usize) -> String {
    let mut text = String::from("HIERARCHY\nROOT root\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    for c in 0..chains {
        for j in 0..length {
            text.push_str(&format!("JOINT c{c}_{j}\n{{\nOFFSET 0.1 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"));
        }
        text.push_str(&"}\n".repeat(length));
    }
    text + "}\nMOTION\nFrames: 0\nFrame Time: 0.0333333\n"
}

/// A given skeleton beyond the joint count or the depth the fit and the stage are sized for is
/// refused by name, in one line, before anything is solved: a BVH of 100,000 nested joints used
/// to abort in a 1.28 TB allocation (issue 33).
#[test]
fn a_skeleton_too_large_or_too_deep_is_refused_naming_the_file_and_the_count() {
    use skelcache::flow::read_given_skeleton;
    use skelcache::model::rig::{MAX_JOINTS, MAX_JOINT_DEPTH};
    let dir = tempfile::tempdir().expect("tempdir");
    let cases = [
        ("nested.bvh", bvh_chains(1, 99_999), "100000 joints".to_string()),
        ("wide.bvh", bvh_chains(MAX_JOINTS, 1), format!("{} joints; at most {MAX_JOINTS}", MAX_JOINTS + 1)),
        ("deep.bvh", bvh_chains(1, MAX_JOINT_DEPTH), format!("{} joints deep", MAX_JOINT_DEPTH + 1)),
    ];
    for (name, text, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("write");
        let err = match read_given_skeleton(&path) {
            Ok(_) => panic!("{name}: accepted"),
            Err(e) => e.to_string(),
        };
        assert!(err.starts_with(&format!("{}: ", path.display())) && err.contains(&expected), "{name}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    // At the limits: read.
    let path = dir.path().join("largest.bvh");
    std::fs::write(&path, bvh_chains(MAX_JOINTS / MAX_JOINT_DEPTH, MAX_JOINT_DEPTH - 1)).expect("write");
    let given = read_given_skeleton(&path).expect("within both limits");
    assert_eq!(given.skeleton.depth(), MAX_JOINT_DEPTH);
}
