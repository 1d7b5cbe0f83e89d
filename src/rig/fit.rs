//! Rig extraction, end to end: auto (bones, hierarchy, weights and motion from the motion itself),
//! given skeleton (weights and motion), given skeleton and weights (motion only), and the pose
//! solve for new frames with a rig held fixed.

use nalgebra::{Matrix3x4, Matrix4, Vector3};

use crate::error::{Error, Result};
use crate::model::{check_frames, MeshAnimation, Rig, Skeleton, SkinWeights, SkinningMethod, Transform};
use crate::rig::cluster::{self, ClusterOptions};
use crate::rig::hierarchy;
use crate::rig::mesh_graph::vertex_neighbours;
use crate::rig::pose::{PivotSkeleton, PoseSolver};
use crate::rig::rigid::RigidMotion;
use crate::rig::translation;
use crate::rig::weights::{self, WeightOptions};
use crate::progress::phase;
use crate::rig::{point, Samples};

/// See `FitOptions::translation_tolerance`.
pub const DEFAULT_TRANSLATION_TOLERANCE: f64 = 0.05;
/// See `FitOptions::translation_floor_pct`: half a pixel of a 4K frame (2160 rows) that the
/// character fills top to bottom, its bounding-box diagonal some 1.2 of its height.
pub const DEFAULT_TRANSLATION_FLOOR_PCT: f64 = 0.02;
/// Whole fits `--target-error` may make to find the fewest bones that reach it.
const TARGET_FITS: usize = 5;
/// Rounds of choosing translating joints and solving with them free (`rig::translation`).
const TRANSLATION_ROUNDS: usize = 4;

#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Bones to find in auto mode (the maximum when `target_rmse_pct` is set).
    pub bones: usize,
    /// Stop adding bones once the segmentation's RMS error is this percentage of the diagonal.
    pub target_rmse_pct: Option<f64>,
    /// Most influences per vertex.
    pub influences: usize,
    /// Alternations of weights and skeleton-constrained motion.
    pub iterations: usize,
    /// Picks the vertex samples that link separate pieces; the fit is deterministic for a seed.
    pub seed: u64,
    pub method: SkinningMethod,
    /// See `WeightOptions::smoothness`.
    pub smoothness: f64,
    /// Most frames the segmentation looks at (evenly spaced); the later stages use every frame.
    pub segmentation_frames: usize,
    /// Auto mode: how much more squared error than free bones (a fraction of theirs) the
    /// constant-length skeleton may leave before joints translate per frame (`rig::translation`);
    /// None keeps every bone length constant.
    pub translation_tolerance: Option<f64>,
    /// Auto mode: while the constant-length fit's RMS error is within this percentage of the
    /// diagonal, no joint translates whatever the tolerance says: a stretching joint would buy
    /// an error nobody sees, at the price of a rig whose bone lengths an animator cannot trust.
    pub translation_floor_pct: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            bones: 20,
            target_rmse_pct: None,
            influences: 4,
            iterations: 3,
            seed: 1,
            method: SkinningMethod::Linear,
            smoothness: 1e-6,
            segmentation_frames: 48,
            translation_tolerance: Some(DEFAULT_TRANSLATION_TOLERANCE),
            translation_floor_pct: DEFAULT_TRANSLATION_FLOOR_PCT,
        }
    }
}

/// Where the skeleton comes from.
#[derive(Debug, Clone, Copy)]
pub enum SkeletonSource<'a> {
    /// Found from the motion.
    Auto,
    /// Joints and hierarchy given (rest pose = its bind transforms); weights and motion solved.
    /// `rest` is the mesh in that bind pose when known; otherwise the first fitted frame is used.
    Skeleton { skeleton: &'a Skeleton, rest: Option<&'a [[f32; 3]]> },
    /// Skeleton and weights given; only the motion is solved.
    SkeletonAndWeights { skeleton: &'a Skeleton, weights: &'a SkinWeights, rest: Option<&'a [[f32; 3]]> },
}

#[derive(Debug, Clone)]
pub struct RigFit {
    /// The rig; its joint motion covers `frames`, in order.
    pub rig: Rig,
    pub frames: Vec<usize>,
    /// Things the caller should know (a static animation, joints without vertices...).
    pub warnings: Vec<String>,
    /// Joints whose distance to their parent is solved per frame: those a given skeleton's
    /// animation translates, or in auto mode those whose constant length cost too much accuracy.
    pub translating_joints: Vec<usize>,
    /// With a target error, the whole fits that searched for the fewest bones reaching it, in the
    /// order made (the rig is the fewest within the target, else the smallest error); empty
    /// otherwise.
    pub bone_search: Vec<BoneCountFit>,
}

/// One whole fit of the search for the fewest bones within `--target-error`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BoneCountFit {
    pub bones: usize,
    /// Its RMS error over the fitted frames, % of the diagonal.
    pub rmse_pct: f64,
    /// Whether that is within the target.
    pub within: bool,
}

/// Fits a rig to the frames `frames` of `anim` (every frame when None).
pub fn fit_rig(anim: &MeshAnimation, frames: Option<&[usize]>, options: &FitOptions, source: SkeletonSource) -> Result<RigFit> {
    let frames: Vec<usize> = frames.map_or_else(|| (0..anim.frame_count()).collect(), |f| f.to_vec());
    let mut warnings = Vec::new();
    crate::progress::note("inputs");
    let fit = phase("rig inputs", || FitInputs::new(anim, &frames, options, source, &mut warnings))?;
    let found = match source {
        SkeletonSource::Auto => fit.auto_skeleton(&mut warnings),
        SkeletonSource::Skeleton { skeleton, .. } => fit.given_skeleton(skeleton, &mut warnings)?,
        SkeletonSource::SkeletonAndWeights { skeleton, weights, .. } => fit.given_weights(skeleton, weights, &mut warnings)?,
    };
    let Found { skeleton, weights, motions, translating, bone_search } = found;
    // Dual-quaternion skinning: the linear-blend fit's skeleton; the motion re-solved for
    // dual-quaternion blending, the weights refitted under it (unless they were given), and the
    // motion solved again for the new weights. Without that last solve the training frames'
    // motion no longer matches the weights that held-out frames are solved with, and the detail
    // predicted for them was 3-5x worse (built-in character every5 hybrid 0.234 against 0.047 %).
    let samples = &fit.samples;
    let (weights, motions) = if options.method == SkinningMethod::DualQuaternion {
        phase("dual quaternion", || {
        let solve = solve_skeleton(&skeleton, &motions, samples.frames.len(), fit.diagonal);
        let motions = PoseSolver::new(&samples.rest, &weights, &solve).solve_frames_dual_quaternion(&samples.frames, &motions, DQ_SAMPLE);
        if matches!(source, SkeletonSource::SkeletonAndWeights { .. }) {
            (weights, motions)
        } else {
            let weights = weights::refit_dual_quaternion(samples, &weights, &motions, skeleton.joint_count());
            let motions = PoseSolver::new(&samples.rest, &weights, &solve).solve_frames_dual_quaternion(&samples.frames, &motions, DQ_SAMPLE);
            (weights, motions)
        }
        })
    } else {
        (weights, motions)
    };
    let joint_world = world_from_skinning(&motions, &skeleton.bind_transforms);
    let rig = Rig {
        skeleton,
        weights,
        rest_positions: samples.rest.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        joint_world,
        method: options.method,
    };
    Ok(RigFit { rig, frames, warnings, translating_joints: translating, bone_search })
}

/// What a fit found before the motion is turned into joint transforms.
struct Found {
    skeleton: Skeleton,
    weights: SkinWeights,
    /// Per frame, one skinning matrix per bone.
    motions: Vec<Matrix3x4<f64>>,
    /// Joints whose distance to their parent is solved per frame.
    translating: Vec<usize>,
    /// `RigFit::bone_search`.
    bone_search: Vec<BoneCountFit>,
}

/// The checked inputs of a fit, shared by its three sources.
struct FitInputs<'a> {
    anim: &'a MeshAnimation,
    options: &'a FitOptions,
    samples: Samples<'a>,
    neighbours: Vec<Vec<u32>>,
    diagonal: f64,
    moving: bool,
    weight_options: WeightOptions,
}

impl<'a> FitInputs<'a> {
    fn new(anim: &'a MeshAnimation, frames: &[usize], options: &'a FitOptions, source: SkeletonSource, warnings: &mut Vec<String>) -> Result<Self> {
        anim.check()?;
        if anim.frame_count() < 2 {
            return Err(Error::invalid(&anim.name, format!("the animation has {} frame: a rig is learned from the motion of 2 or more", anim.frame_count())));
        }
        anim.check_extent()?;
        check_frames(frames, anim.frame_count(), &anim.name)?;
        if options.influences == 0 {
            return Err(Error::usage("influences must be at least 1"));
        }
        // The command line's parsers refuse these already; the Python functions reach here.
        let refuse = |name: &str, value: f64, positive: bool| {
            let bad = !value.is_finite() || value < 0.0 || (positive && value == 0.0);
            let wanted = if positive { "> 0" } else { ">= 0" };
            if bad { Err(Error::usage(format!("{name} must be a number {wanted}, not {value}"))) } else { Ok(()) }
        };
        if let Some(target) = options.target_rmse_pct {
            refuse("target_error", target, true)?;
        }
        if let Some(tolerance) = options.translation_tolerance {
            refuse("translation_tolerance", tolerance, false)?;
        }
        refuse("translation_floor", options.translation_floor_pct, false)?;
        refuse("smoothness", options.smoothness, false)?;
        let diagonal = anim.diagonal();
        let rest_given = match source {
            SkeletonSource::Auto => None,
            SkeletonSource::Skeleton { skeleton, rest } | SkeletonSource::SkeletonAndWeights { skeleton, rest, .. } => {
                if skeleton.joint_count() == 0 {
                    return Err(Error::invalid(&anim.name, "the given skeleton has no joints"));
                }
                rest
            }
        };
        let rest: Vec<Vector3<f64>> = match rest_given {
            Some(rest) if rest.len() == anim.vertex_count => rest.iter().map(point).collect(),
            Some(rest) => {
                return Err(Error::invalid(
                    &anim.name,
                    format!("the skeleton's rest mesh has {} vertices but the animation has {}", rest.len(), anim.vertex_count),
                ))
            }
            None => anim.frame(frames[0]).iter().map(point).collect(),
        };
        let samples = Samples { rest, frames: frames.iter().map(|&f| anim.frame(f)).collect() };
        let neighbours = vertex_neighbours(anim.topology.as_ref(), anim.vertex_count);
        let moving = max_displacement(&samples) > 1e-7 * diagonal;
        if !moving {
            warnings.push(format!("{}: the animation does not move over the fitted frames; the rig has a single bone", anim.name));
        }
        let weight_options =
            WeightOptions { influences: options.influences, max_candidates: (3 * options.influences).max(8), smoothness: options.smoothness, ..WeightOptions::default() };
        Ok(FitInputs { anim, options, samples, neighbours, diagonal, moving, weight_options })
    }

    /// Bones, hierarchy, weights and motion found from the motion itself: `options.bones` of them,
    /// or with a target error the fewest (at most that many) whose fit reaches it.
    fn auto_skeleton(&self, warnings: &mut Vec<String>) -> Found {
        let bones = if self.moving { self.options.bones.max(1) } else { 1 };
        match self.options.target_rmse_pct {
            Some(target_pct) if bones > 1 => self.auto_skeleton_to_target(bones, target_pct * self.diagonal / 100.0, warnings),
            _ => self.auto_fit(bones, None, warnings).0,
        }
    }

    /// The fewest bones (at most `bones`) whose fit's RMS error is within `target`. Splitting stops
    /// where the segmentation's rigid clusters reach the target, but the fit's blended weights and
    /// translating joints end far below it (CesiumMan: 9 bones and 0.22 % for a 0.5 % target; an
    /// elastic body's clusters reach a target at many more bones than its fit needs, if at all):
    /// the counts below are searched with `next_bone_count`, within `TARGET_FITS` fits.
    fn auto_skeleton_to_target(&self, bones: usize, target: f64, warnings: &mut Vec<String>) -> Found {
        let mut first_warnings = Vec::new();
        let (first, mut curve) = self.auto_fit(bones, Some(target), &mut first_warnings);
        let mut fits = vec![(first.skeleton.joint_count(), self.fit_rms(&first))];
        // A segmentation that stopped short of both the count and the target could split no more.
        let stuck = fits[0].0 < bones && curve.last().is_none_or(|c| c.1 > target);
        let mut most = if stuck { fits[0].0 } else { bones };
        let mut found = vec![(first, first_warnings)];
        for _ in 1..TARGET_FITS {
            let Some(next) = next_bone_count(&fits, &curve, target, most) else { break };
            let mut next_warnings = Vec::new();
            let (fit, next_curve) = self.auto_fit(next, None, &mut next_warnings);
            if next_curve.len() > curve.len() {
                curve = next_curve;
            }
            let count = fit.skeleton.joint_count();
            if count < next {
                most = most.min(count);
            }
            fits.push((count, self.fit_rms(&fit)));
            found.push((fit, next_warnings));
        }
        // The fewest bones within the target, else the smallest error.
        let within = |i: &usize| fits[*i].1 <= target;
        let pick = (0..fits.len()).filter(within).min_by_key(|&i| fits[i].0);
        let pick = pick.or_else(|| (0..fits.len()).min_by(|&i, &j| fits[i].1.total_cmp(&fits[j].1))).unwrap_or(0);
        let (mut best, best_warnings) = found.swap_remove(pick);
        warnings.extend(best_warnings);
        let percent = 100.0 / self.diagonal;
        best.bone_search = fits.iter().map(|&(bones, rms)| BoneCountFit { bones, rmse_pct: rms * percent, within: rms <= target }).collect();
        best
    }

    /// RMS skinning error of a fit over the fitted frames, scene units.
    fn fit_rms(&self, found: &Found) -> f64 {
        let errors = translation::vertex_errors(&self.samples, &found.weights, &found.motions, found.skeleton.joint_count());
        translation::rms(&errors, self.samples.frames.len())
    }

    /// A fit of `bones` bones (fewer where the segmentation reaches `target_rms` first), and the
    /// segmentation's RMS error per bone count.
    fn auto_fit(&self, bones: usize, target_rms: Option<f64>, warnings: &mut Vec<String>) -> (Found, Vec<(usize, f64)>) {
        let (anim, options) = (self.anim, self.options);
        let (pivots, initial, free, curve) =
            auto_skeleton(&self.samples, anim, &self.neighbours, bones, options, self.diagonal, &self.weight_options, target_rms);
        if pivots.parents.len() < bones && target_rms.is_none() {
            warnings.push(format!("{}: the motion supports only {} near-rigid bones of the {} asked for", anim.name, pivots.parents.len(), bones));
        }
        let samples = &self.samples;
        let (mut weights, mut motions) =
            alternate(samples, &self.neighbours, &pivots, &pivots.parents, &initial, &free, options.iterations, &self.weight_options);
        let mut translating: Vec<translation::TranslatingJoint> = Vec::new();
        if let (Some(tolerance), true) = (options.translation_tolerance, self.moving) {
            // Rounds with the weights held: free bones' errors once, the skeleton's after each
            // round's joints are freed; then weights and motion alternate with the joints chosen.
            let bones = pivots.parents.len();
            let mut solve = pivots.clone();
            let (floor, frames) = (options.translation_floor_pct / 100.0 * self.diagonal, samples.frames.len());
            crate::progress::note("translation");
            let constrained = |motions: &[Matrix3x4<f64>]| phase("translation", || translation::vertex_errors(samples, &weights, motions, bones));
            let mut constrained_errors = constrained(&motions);
            // Free bones' errors are only needed where the lengths do not already suffice.
            let free_errors = if translation::lengths_suffice(&constrained_errors, frames, floor) {
                Vec::new()
            } else {
                phase("translation", || {
                    let (free, _) = PoseSolver::new(&samples.rest, &weights, &PivotSkeleton::free(bones)).solve_frames(&samples.frames, &motions);
                    translation::vertex_errors(samples, &weights, &free, bones)
                })
            };
            let mut solved = motions.clone();
            for round in 0..TRANSLATION_ROUNDS {
                if round > 0 {
                    constrained_errors = constrained(&solved);
                }
                if translation::lengths_suffice(&constrained_errors, frames, floor) {
                    break;
                }
                let chosen = translation::joints_to_translate(&weights, &constrained_errors, &free_errors, &solve.parents, tolerance);
                if chosen.is_empty() {
                    break;
                }
                chosen.iter().for_each(|c| solve.parents[c.joint] = None);
                solved = phase("pose", || PoseSolver::new(&samples.rest, &weights, &solve).solve_frames(&samples.frames, &solved).0);
                translating.extend(chosen);
            }
            if !translating.is_empty() {
                (weights, motions) =
                    alternate(samples, &self.neighbours, &solve, &pivots.parents, &weights, &solved, options.iterations, &self.weight_options);
            }
        }
        if !translating.is_empty() {
            let shares: Vec<String> = translating.iter().map(|c| format!("bone_{} ({:.0} %)", c.joint, 100.0 * c.share)).collect();
            warnings.push(format!(
                "{}: constant bone lengths cannot follow this motion near joint(s) {} (share of the extra error when chosen): they translate per frame",
                anim.name,
                shares.join(", ")
            ));
        }
        let translating: Vec<usize> = translating.iter().map(|c| c.joint).collect();
        let skeleton = Skeleton {
            joint_names: (0..pivots.parents.len()).map(|j| format!("bone_{j}")).collect(),
            parents: pivots.parents.clone(),
            bind_transforms: pivots.pivots.iter().map(Matrix4::new_translation).collect(),
        };
        (Found { skeleton, weights, motions, translating, bone_search: Vec::new() }, curve)
    }

    /// Weights and motion for a given skeleton.
    fn given_skeleton(&self, skeleton: &Skeleton, warnings: &mut Vec<String>) -> Result<Found> {
        skeleton.check()?;
        let (samples, options, wo) = (&self.samples, self.options, &self.weight_options);
        let pivots = pivot_skeleton(skeleton);
        let labels = nearest_bone_labels(&samples.rest, &pivots);
        report_unused(&labels, skeleton, warnings);
        let init = init_motions(samples, &labels, &pivots.parents);
        // Free bones first (weights and motion), then the skeleton fitted to them.
        let free_skeleton = PivotSkeleton::free(pivots.parents.len());
        let hard = hard_weights(&labels, options.influences);
        let (w, free) = alternate(samples, &self.neighbours, &free_skeleton, &pivots.parents, &hard, &init, options.iterations, wo);
        let (solve, _) = fit_offsets(&pivots, &free, samples.frames.len(), 1e-4 * self.diagonal);
        let (w, m) = alternate(samples, &self.neighbours, &solve, &pivots.parents, &w, &free, options.iterations, wo);
        // The first bone vectors came from the free bones of hard-initialised weights; with
        // the solved weights, free bones are closer to the truth: measure the vectors again.
        let (free, _) = phase("pose", || PoseSolver::new(&samples.rest, &w, &free_skeleton).solve_frames(&samples.frames, &m));
        let (solve, translating) = fit_offsets(&pivots, &free, samples.frames.len(), 1e-4 * self.diagonal);
        let (weights, motions) = alternate(samples, &self.neighbours, &solve, &pivots.parents, &w, &m, options.iterations, wo);
        report_translating(&translating, skeleton, warnings);
        Ok(Found { skeleton: skeleton.clone(), weights, motions, translating, bone_search: Vec::new() })
    }

    /// The motion only, for a given skeleton and weights.
    fn given_weights(&self, skeleton: &Skeleton, weights: &SkinWeights, warnings: &mut Vec<String>) -> Result<Found> {
        skeleton.check()?;
        check_weights(weights, skeleton, self.anim)?;
        let samples = &self.samples;
        let pivots = pivot_skeleton(skeleton);
        let labels = weights::dominant_bone(weights);
        let init = init_motions(samples, &labels, &pivots.parents);
        let (free, _) = phase("pose", || PoseSolver::new(&samples.rest, weights, &PivotSkeleton::free(pivots.parents.len())).solve_frames(&samples.frames, &init));
        let (solve, translating) = fit_offsets(&pivots, &free, samples.frames.len(), 1e-4 * self.diagonal);
        report_translating(&translating, skeleton, warnings);
        let (motions, _) = phase("pose", || PoseSolver::new(&samples.rest, weights, &solve).solve_frames(&samples.frames, &free));
        Ok(Found { skeleton: skeleton.clone(), weights: weights.clone(), motions, translating, bone_search: Vec::new() })
    }
}

/// Pose solve for new frames with the rig held fixed (joint motion only): the world transform of
/// every joint for each of `frames` of `anim`, entry `i * joint_count + j`.
pub fn solve_motion(rig: &Rig, anim: &MeshAnimation, frames: &[usize]) -> Result<Vec<Transform>> {
    check_frames(frames, anim.frame_count(), &anim.name)?;
    if rig.rest_positions.len() != anim.vertex_count || rig.weights.vertex_count() != anim.vertex_count {
        return Err(Error::invalid(
            &anim.name,
            format!(
                "the rig skins {} vertices but the animation has {}",
                rig.rest_positions.len(),
                anim.vertex_count
            ),
        ));
    }
    rig.skeleton.check()?;
    check_weights(&rig.weights, &rig.skeleton, anim)?;
    let rest: Vec<Vector3<f64>> = rig.rest_positions.iter().map(point).collect();
    let samples = Samples { rest, frames: frames.iter().map(|&f| anim.frame(f)).collect() };
    let pivots = pivot_skeleton(&rig.skeleton);
    // The rig's own fitted motion says where each parent carries its child (and which joints
    // translate): the same skeleton the fit solved with.
    let bind_inverse: Vec<Transform> =
        rig.skeleton.bind_transforms.iter().map(|b| b.try_inverse().unwrap_or_else(Transform::identity)).collect();
    let trained: Vec<Matrix3x4<f64>> = rig
        .joint_world
        .iter()
        .enumerate()
        .map(|(i, w)| (w * bind_inverse[i % bind_inverse.len().max(1)]).fixed_view::<3, 4>(0, 0).into_owned())
        .collect();
    let diagonal = anim.diagonal();
    let pivots = if rig.frame_count() > 0 { solve_skeleton(&rig.skeleton, &trained, rig.frame_count(), diagonal) } else { pivots };
    let labels = weights::dominant_bone(&rig.weights);
    let init = init_motions(&samples, &labels, &pivots.parents);
    let solver = PoseSolver::new(&samples.rest, &rig.weights, &pivots);
    let (motions, _) = solver.solve_frames(&samples.frames, &init);
    let motions = if rig.method == SkinningMethod::DualQuaternion {
        solver.solve_frames_dual_quaternion(&samples.frames, &motions, DQ_SAMPLE)
    } else {
        motions
    };
    Ok(world_from_skinning(&motions, &rig.skeleton.bind_transforms))
}

/// Vertices the dual-quaternion pose solve looks at per frame.
const DQ_SAMPLE: usize = 600;

/// The constraint a rig's motion was solved under: its skeleton with the bone vectors (and
/// translating joints) its own skinning matrices `motions` show.
fn solve_skeleton(skeleton: &Skeleton, motions: &[Matrix3x4<f64>], frames: usize, diagonal: f64) -> PivotSkeleton {
    fit_offsets(&pivot_skeleton(skeleton), motions, frames, 1e-4 * diagonal).0
}

fn check_weights(weights: &SkinWeights, skeleton: &Skeleton, anim: &MeshAnimation) -> Result<()> {
    if weights.vertex_count() != anim.vertex_count || weights.joint_indices.len() != weights.weights.len() {
        return Err(Error::invalid(
            &anim.name,
            format!("the skin weights cover {} vertices but the animation has {}", weights.vertex_count(), anim.vertex_count),
        ));
    }
    for v in 0..weights.vertex_count() {
        for (j, w) in weights.of_vertex(v) {
            if w != 0.0 && j >= skeleton.joint_count() {
                return Err(Error::invalid(
                    &anim.name,
                    format!("vertex {v} is weighted to joint {j}, but the skeleton has {} joints", skeleton.joint_count()),
                ));
            }
            if !w.is_finite() || w < 0.0 {
                return Err(Error::invalid(&anim.name, format!("vertex {v} has skin weight {w} (must be finite, non-negative)")));
            }
        }
    }
    Ok(())
}

/// Largest distance any vertex moves away from its rest position over the samples.
fn max_displacement(samples: &Samples) -> f64 {
    samples
        .frames
        .iter()
        .flat_map(|fr| fr.iter().zip(&samples.rest).map(|(p, r)| (point(p) - r).norm()))
        .fold(0.0, f64::max)
}

/// Auto mode's skeleton: segmentation into near-rigid clusters, a tree over their adjacency, joints
/// where parent and child pivot. Returns the pivot skeleton (bones renumbered parents first), each
/// vertex's bone, and the free rigid motion of every bone per sample frame.
fn auto_skeleton(
    samples: &Samples,
    anim: &MeshAnimation,
    neighbours: &[Vec<u32>],
    bones: usize,
    options: &FitOptions,
    diagonal: f64,
    weight_options: &WeightOptions,
    target_rms: Option<f64>,
) -> (PivotSkeleton, SkinWeights, Vec<Matrix3x4<f64>>, Vec<(usize, f64)>) {
    let total = samples.frames.len();
    let wanted = options.segmentation_frames.max(2).min(total);
    let subset: Vec<usize> = (0..wanted).map(|i| if wanted == 1 { 0 } else { i * (total - 1) / (wanted - 1) }).collect();
    let sub = Samples { rest: samples.rest.clone(), frames: subset.iter().map(|&i| samples.frames[i]).collect() };
    let cluster_options = ClusterOptions {
        max_clusters: bones,
        target_rms,
        passes: 2,
    };
    crate::progress::note("segmentation");
    let (seg, motions) = phase("segmentation", || {
        let seg = cluster::segment(&sub, neighbours, &cluster_options);
        let motions = cluster::fit_cluster_motions(samples, &seg.labels, seg.cluster_count);
        (seg, motions)
    });
    let count = seg.cluster_count;

    let edges = anim.topology.as_ref().map(|t| t.edges()).unwrap_or_default();
    let adjacency = hierarchy::bone_adjacency(&seg.labels, count, &edges, &samples.rest, options.seed);
    let tree = hierarchy::maximum_spanning_tree(&adjacency);
    let mut size = vec![0usize; count];
    seg.labels.iter().for_each(|&l| size[l] += 1);
    let roots = hierarchy::tree_roots(&tree, &size);
    let (order, mut parents) = hierarchy::order_from_roots(&tree, &roots);
    let mut new_index = vec![0usize; count];
    for (n, &old) in order.iter().enumerate() {
        new_index[old] = n;
    }
    let labels: Vec<usize> = seg.labels.iter().map(|&l| new_index[l]).collect();
    let frames = samples.frames.len();
    let hard: Vec<Matrix3x4<f64>> = (0..frames)
        .flat_map(|f| order.iter().map(move |&old| (f, old)))
        .map(|(f, old)| motions[f * count + old].to_affine())
        .collect();
    // Free bones with blended weights first (SSDR): the hard clusters' motions are biased by the
    // vertices their neighbours share, and joint pivots inherit any bias.
    let (weights, free_affine) = alternate(
        samples,
        neighbours,
        &PivotSkeleton::free(count),
        &parents,
        &hard_weights(&labels, options.influences),
        &hard,
        options.iterations,
        weight_options,
    );
    let free: Vec<RigidMotion> = free_affine
        .iter()
        .map(|a| RigidMotion { rotation: a.fixed_view::<3, 3>(0, 0).into_owned(), translation: a.column(3).into_owned() })
        .collect();

    let mut pivots = vec![Vector3::zeros(); count];
    let mut centroid = vec![Vector3::zeros(); count];
    let mut members = vec![0usize; count];
    for (v, &l) in labels.iter().enumerate() {
        centroid[l] += samples.rest[v];
        members[l] += 1;
    }
    for j in 0..count {
        centroid[j] /= members[j].max(1) as f64;
    }
    // Boundary middles: the mean of edge midpoints between a child and its parent.
    let mut boundary = vec![(Vector3::zeros(), 0usize); count];
    for &[a, b] in &edges {
        let (la, lb) = (labels[a as usize], labels[b as usize]);
        let mid = (samples.rest[a as usize] + samples.rest[b as usize]) * 0.5;
        for (child, other) in [(la, lb), (lb, la)] {
            if parents[child] == Some(other) {
                boundary[child].0 += mid;
                boundary[child].1 += 1;
            }
        }
    }
    for j in 0..count {
        match parents[j] {
            None => pivots[j] = centroid[j],
            Some(p) => {
                let fallback = if boundary[j].1 > 0 {
                    boundary[j].0 / boundary[j].1 as f64
                } else {
                    closest_midpoint(samples, &labels, p, j)
                };
                pivots[j] = hierarchy::joint_pivot((0..frames).map(|f| (free[f * count + p], free[f * count + j])), fallback, 1.0);
                // A piece linked only by proximity whose motion has no pivot in common with its
                // neighbour (a separate prop, a still object) moves on its own: a root of its own.
                if boundary[j].1 == 0 {
                    let c = pivots[j];
                    let apart = (0..frames).map(|f| (free[f * count + p].apply(&c) - free[f * count + j].apply(&c)).norm_squared()).sum::<f64>();
                    if (apart / frames.max(1) as f64).sqrt() > 1e-3 * diagonal {
                        parents[j] = None;
                        pivots[j] = centroid[j];
                    }
                }
            }
        }
    }
    (PivotSkeleton::new(parents, pivots), weights, free_affine, seg.rms_by_count)
}

/// The next bone count to fit in the search for the fewest bones whose fit is within `target`,
/// or None when the search is over.
///
/// Inputs: `fits` (bone count, fit RMS error) so far; `curve` the segmentation's rigid RMS error
/// per bone count; `most` the bones allowed.
///
/// A fit's error is its count's rigid error times a ratio (what blended weights and translating
/// joints gain) that falls as bones are added. The ratio is interpolated in log-log between the
/// largest miss below the fewest hit and that hit, or from one bone, whose fit is its rigid fit
/// (ratio 1), when nothing below missed; the fewest count it puts within the target is next.
/// Where it puts none, the count just below the hit is next. When every fit so far missed,
/// `most` bones are fitted, if they were not.
pub fn next_bone_count(fits: &[(usize, f64)], curve: &[(usize, f64)], target: f64, most: usize) -> Option<usize> {
    let rigid = |k: usize| curve.iter().rev().find(|c| c.0 == k).map(|c| c.1).filter(|&e| e > 0.0);
    let Some(hit) = fits.iter().filter(|f| f.1 <= target).map(|f| f.0).min() else {
        return fits.iter().all(|f| f.0 < most).then_some(most);
    };
    let ratio = |(k, error): (usize, f64)| Some((k, (error / rigid(k)?).max(1e-12)));
    let high = ratio(*fits.iter().find(|f| f.0 == hit)?)?;
    let low_miss = fits.iter().filter(|f| f.1 > target && f.0 < hit).max_by_key(|f| f.0);
    let (low, first) = match low_miss {
        Some(&miss) => (ratio(miss)?, miss.0 + 1),
        None => ((1, 1.0), 1),
    };
    let predicted = |k: usize| {
        let t = ((k as f64).ln() - (low.0 as f64).ln()) / ((high.0 as f64).ln() - (low.0 as f64).ln());
        (low.1.ln() + t * (high.1.ln() - low.1.ln())).exp()
    };
    // Where the ratio predicts no count below the hit, the one just below is still tried: the
    // prediction errs on the side of more bones.
    (first..hit).find(|&k| rigid(k).is_some_and(|e| predicted(k) * e <= target)).or((hit > first).then(|| hit - 1))
}

/// Midpoint of the closest pair of rest vertices of bones `a` and `b` (sampled): the joint guess for
/// pieces that share no edge.
fn closest_midpoint(samples: &Samples, labels: &[usize], a: usize, b: usize) -> Vector3<f64> {
    let pick = |bone: usize| -> Vec<Vector3<f64>> {
        let m: Vec<Vector3<f64>> = labels.iter().enumerate().filter(|(_, &l)| l == bone).map(|(v, _)| samples.rest[v]).collect();
        let stride = (m.len() / 256).max(1);
        m.into_iter().step_by(stride).collect()
    };
    let (pa, pb) = (pick(a), pick(b));
    let mut best = (f64::INFINITY, Vector3::zeros());
    for p in &pa {
        for q in &pb {
            let d = (p - q).norm_squared();
            if d < best.0 {
                best = (d, (p + q) * 0.5);
            }
        }
    }
    best.1
}

/// Alternates sparse weights and bone motion constrained to `pivots` (free bones when every bone is
/// a root), starting from `initial` weights and motions; candidates also come from `tree` parents.
/// Keeps the best of the alternations.
#[allow(clippy::too_many_arguments)]
fn alternate(
    samples: &Samples,
    neighbours: &[Vec<u32>],
    pivots: &PivotSkeleton,
    tree: &[Option<usize>],
    initial: &SkinWeights,
    motions: &[Matrix3x4<f64>],
    iterations: usize,
    weight_options: &WeightOptions,
) -> (SkinWeights, Vec<Matrix3x4<f64>>) {
    let bones = pivots.parents.len();
    let mut motions = motions.to_vec();
    let mut previous = initial.clone();
    let mut best: Option<(f64, SkinWeights, Vec<Matrix3x4<f64>>)> = None;
    let rings = weights::VertexRings::new(neighbours, 2);
    for _ in 0..iterations.max(1) {
        let own = weights::bones_of(&previous);
        let candidates = weights::candidate_bones(&own, &rings, tree);
        crate::progress::note("weights");
        let w = phase("weights", || weights::solve_weights(samples, &motions, bones, &candidates, neighbours, Some(&previous), weight_options));
        crate::progress::note("pose");
        let (m, energy) = phase("pose", || PoseSolver::new(&samples.rest, &w, pivots).solve_frames(&samples.frames, &motions));
        crate::progress::advance("iterations", 1);
        let better = best.as_ref().is_none_or(|b| energy < b.0 * (1.0 - 1e-6));
        motions = m.clone();
        previous = w.clone();
        if best.as_ref().is_none_or(|b| energy < b.0) {
            best = Some((energy, w, m));
        }
        if !better {
            break;
        }
    }
    let (_, w, m) = best.expect("at least one alternation runs");
    (w, m)
}

/// One influence per vertex: its label.
fn hard_weights(labels: &[usize], influences: usize) -> SkinWeights {
    weights::pack(&labels.iter().map(|&l| vec![(l as u32, 1.0f32)]).collect::<Vec<_>>(), influences)
}

/// The pivot skeleton of a given skeleton: its parents and the translations of its bind transforms.
fn pivot_skeleton(skeleton: &Skeleton) -> PivotSkeleton {
    PivotSkeleton::new(
        skeleton.parents.clone(),
        skeleton.bind_transforms.iter().map(|t| Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])).collect(),
    )
}

/// A given skeleton fitted to free bone motions: each child's bone vector is where its parent
/// really carries it in the animation (a file's bind pose may hold other offsets than its clip);
/// a joint the animation translates (the carried point wanders more than `tolerance`) gets a free
/// position of its own in the solve. Returns the solve's skeleton and the translating joints.
fn fit_offsets(skeleton: &PivotSkeleton, free: &[Matrix3x4<f64>], frames: usize, tolerance: f64) -> (PivotSkeleton, Vec<usize>) {
    let b = skeleton.parents.len();
    let rigid = |a: &Matrix3x4<f64>| RigidMotion { rotation: a.fixed_view::<3, 3>(0, 0).into_owned(), translation: a.column(3).into_owned() };
    let mut solve = skeleton.clone();
    let mut translating = Vec::new();
    for j in 0..b {
        let Some(p) = skeleton.parents[j] else { continue };
        let c = skeleton.pivots[j];
        let (x, spread) = hierarchy::carried_joint((0..frames).map(|f| (rigid(&free[f * b + p]), rigid(&free[f * b + j]).apply(&c))));
        if spread > tolerance {
            solve.parents[j] = None;
            translating.push(j);
        } else if (x - c).norm() > tolerance {
            // Keep the bind pose's own offset unless the animation clearly holds another.
            solve.offsets[j] = x - skeleton.pivots[p];
        }
    }
    (solve, translating)
}

/// Each vertex's nearest bone in the rest pose: distance to the segments from a joint to its
/// children (to the joint itself for a leaf).
fn nearest_bone_labels(rest: &[Vector3<f64>], skeleton: &PivotSkeleton) -> Vec<usize> {
    let n = skeleton.parents.len();
    let mut has_child = vec![false; n];
    for p in skeleton.parents.iter().flatten() {
        has_child[*p] = true;
    }
    // A leaf owns the segment continuing its parent bone (same length) past the leaf joint; leaves
    // are listed first so that they win ties at the shared joint.
    let mut segments: Vec<(usize, Vector3<f64>, Vector3<f64>)> = Vec::new();
    for j in 0..n {
        if !has_child[j] {
            let c = skeleton.pivots[j];
            let end = skeleton.parents[j].map_or(c, |p| c + (c - skeleton.pivots[p]));
            segments.push((j, c, end));
        }
    }
    for j in 0..n {
        if let Some(p) = skeleton.parents[j] {
            segments.push((p, skeleton.pivots[p], skeleton.pivots[j]));
        }
    }
    use rayon::prelude::*;
    rest.par_iter()
        .map(|x| {
            let mut best = (f64::INFINITY, 0usize);
            for &(j, a, b) in &segments {
                let ab = b - a;
                let t = if ab.norm_squared() > 0.0 { ((x - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
                let d = (x - (a + ab * t)).norm_squared();
                if d < best.0 {
                    best = (d, j);
                }
            }
            best.1
        })
        .collect()
}

/// Free rigid motion of each bone per frame from the vertices labelled with it; a bone with too few
/// vertices follows its parent (identity for a root).
fn init_motions(samples: &Samples, labels: &[usize], parents: &[Option<usize>]) -> Vec<Matrix3x4<f64>> {
    let bones = parents.len();
    // A vertex whose weights are all zero names no bone; let it start on the first.
    let labels: Vec<usize> = labels.iter().map(|&l| if l < bones { l } else { 0 }).collect();
    let labels = &labels[..];
    let motions = cluster::fit_cluster_motions(samples, labels, bones);
    let mut members = vec![0usize; bones];
    labels.iter().for_each(|&l| members[l] += 1);
    let mut out: Vec<Matrix3x4<f64>> = motions.iter().map(|m| m.to_affine()).collect();
    for f in 0..samples.frames.len() {
        for j in 0..bones {
            if members[j] < 3 {
                if let Some(p) = parents[j] {
                    out[f * bones + j] = out[f * bones + p];
                }
            }
        }
    }
    out
}

fn report_translating(translating: &[usize], skeleton: &Skeleton, warnings: &mut Vec<String>) {
    if !translating.is_empty() {
        let names: Vec<&str> = translating.iter().map(|&j| skeleton.joint_names[j].as_str()).collect();
        warnings.push(format!("the animation translates joint(s) {}: their positions are solved per frame", names.join(", ")));
    }
}

fn report_unused(labels: &[usize], skeleton: &Skeleton, warnings: &mut Vec<String>) {
    let mut used = vec![false; skeleton.joint_count()];
    labels.iter().for_each(|&l| used[l] = true);
    let unused = used.iter().filter(|u| !**u).count();
    if unused > 0 {
        warnings.push(format!("{unused} of {} joints have no nearby vertices and follow their parents", skeleton.joint_count()));
    }
}

/// World transforms (skinning matrix * bind) from skinning matrices, per frame per joint.
fn world_from_skinning(motions: &[Matrix3x4<f64>], bind: &[Transform]) -> Vec<Transform> {
    let j = bind.len().max(1);
    motions
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 4>(0, 0).copy_from(a);
            m * bind[i % j]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::next_bone_count;

    /// A fit whose ratio to the rigid clusters is a power law of the bone count, as log-log
    /// interpolation from one bone assumes: the search lands on the fewest count exactly.
    #[test]
    fn the_bone_count_search_finds_the_fewest_bones_of_a_power_law() {
        let rigid = |k: usize| 10.0 / (k as f64).sqrt();
        let fit = |k: usize| rigid(k) / k as f64;
        let curve: Vec<(usize, f64)> = (1..=40).map(|k| (k, rigid(k))).collect();
        let fewest = (1..=40).find(|&k| fit(k) <= 1.0).expect("40 bones reach it");
        assert_eq!(fewest, 5);
        let mut fits = vec![(40, fit(40))];
        while let Some(next) = next_bone_count(&fits, &curve, 1.0, 40) {
            assert!(fits.iter().all(|f| f.0 != next), "{next} bones fitted twice");
            fits.push((next, fit(next)));
        }
        assert_eq!(fits.iter().map(|f| f.0).collect::<Vec<_>>(), [40, 5, 4], "the first guess is exact, the one below it checked");
    }

    #[test]
    fn after_misses_only_the_most_bones_are_tried_once() {
        let curve: Vec<(usize, f64)> = (1..=12).map(|k| (k, 3.0 / k as f64)).collect();
        assert_eq!(next_bone_count(&[(12, 2.0)], &curve, 1.0, 30), Some(30));
        assert_eq!(next_bone_count(&[(12, 2.0), (30, 1.5)], &curve, 1.0, 30), None);
    }

    #[test]
    fn between_a_miss_and_a_hit_the_next_count_lies_strictly_inside() {
        let curve: Vec<(usize, f64)> = (1..=40).map(|k| (k, 4.0 / k as f64)).collect();
        for (miss, hit) in [(10, 40), (3, 8), (19, 21)] {
            let fits = [(hit, 0.5), (miss, 1.5)];
            let next = next_bone_count(&fits, &curve, 1.0, 40).expect("a count in between");
            assert!(miss < next && next < hit, "{next} not between {miss} and {hit}");
        }
        assert_eq!(next_bone_count(&[(21, 0.5), (20, 1.5)], &curve, 1.0, 40), None, "nothing left between");
    }
}
