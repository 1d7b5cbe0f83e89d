//! The built-in benchmark character: a humanoid whose point cache is skinning plus secondary
//! motion that depends on the motion's history (a cloth skirt and jiggling flesh) and on the pose
//! (muscle bulges), written beside its ground truth (skeleton, weights, joint motion,
//! pure-skinning positions, regions).
//!
//! `body` builds the mesh and weights, `skeleton` the joints and forward kinematics, `motion` the
//! procedural animation, `retarget` a motion capture's instead, `quadruped` the four-legged
//! variant, `cloth`, `jiggle`, `flesh` and `bulge` the secondary motion, `output` the folder on disk.

pub mod body;
pub mod bulge;
pub mod cloth;
pub mod flesh;
pub mod jiggle;
pub mod motion;
pub mod output;
pub mod quadruped;
pub mod random;
pub mod retarget;
pub mod skeleton;

use nalgebra::{Point3, Vector3};

use crate::error::{Error, Result};
use crate::math::skinning::skin;
use crate::model::{MeshAnimation, Rig, SkinningMethod, Transform, UpAxis};

pub use body::{Capsule, Resolution, LEG_CAPSULES};
pub use motion::{MotionSection, SectionKind};
pub use output::write_character;

/// Frames per second of the character's animation.
pub const FPS: f64 = 30.0;
/// Refuse frame counts that would need absurd memory (about 40 MB per 1,000 frames of the full mesh).
pub const MAX_FRAMES: usize = 20_000;
/// Refuse sizes whose two caches (the point cache and pure skinning, 12 bytes a point each) would
/// not fit in memory: 500 million vertex-frames are 12 GB.
pub const MAX_VERTEX_FRAMES: usize = 500_000_000;

/// Where the character's skeletal motion comes from.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum MotionSource {
    /// The humanoid's procedural schedule (walks, swings, spin, dance): the hard extrapolation case.
    #[default]
    Procedural,
    /// A BVH motion capture retargeted onto the humanoid (`retarget`).
    Capture(std::path::PathBuf),
    /// The four-legged variant and its procedural gaits (`quadruped`).
    Quadruped,
}

/// Which soft tissue moves the flesh beyond skinning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Flesh {
    /// None: skinning (and the skirt) only.
    None,
    /// One spring on the belly (the procedural humanoid's default; the quadruped's belly).
    Belly,
    /// Springs all over (`flesh`) and joint-angle muscle bulges (`bulge`): the default with a
    /// capture or the quadruped.
    Full,
}

#[derive(Debug, Clone)]
pub struct SynthOptions {
    /// Number of frames; with a capture, at most this many of its frames.
    pub frames: usize,
    pub seed: u64,
    /// The mesh's tubes' rings and segments (`Resolution::FULL`: 9,354 vertices).
    pub resolution: body::Resolution,
    pub motion: MotionSource,
    /// `None` picks by the motion: `Belly` for the procedural humanoid, `Full` otherwise.
    pub flesh: Option<Flesh>,
    /// Standard deviation of Gaussian capture noise added to the point cache, millimetres (0 = none).
    pub noise_mm: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions { frames: 400, seed: 1, resolution: body::Resolution::FULL, motion: MotionSource::Procedural, flesh: None, noise_mm: 0.0 }
    }
}

/// Vertex indices of each region of the mesh.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Regions {
    /// Every vertex that is not skirt (the jiggle and bulge regions included).
    pub body: Vec<u32>,
    /// The cloth (empty on the quadruped).
    pub skirt: Vec<u32>,
    /// Body vertices moved by a flesh spring.
    pub jiggle: Vec<u32>,
    /// Body vertices moved by a muscle bulge (absent from files without bulges).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bulge: Vec<u32>,
}

pub struct SynthCharacter {
    /// The point cache: skinning plus cloth and jiggle.
    pub animation: MeshAnimation,
    /// Pure linear blend skinning of the truth rig, the same topology and frames.
    pub skinning: MeshAnimation,
    pub truth: Rig,
    pub regions: Regions,
    /// The skirt's collision capsules (joint to joint, radius), on the truth skeleton.
    pub capsules: Vec<Capsule>,
    /// The motion's sections, in seconds.
    pub sections: Vec<MotionSection>,
}

pub fn generate(options: &SynthOptions) -> Result<SynthCharacter> {
    if options.frames < 2 || options.frames > MAX_FRAMES {
        return Err(Error::usage(format!(
            "synth: --frames {} is out of range (2 to {MAX_FRAMES})",
            options.frames
        )));
    }
    if !(options.noise_mm.is_finite() && options.noise_mm >= 0.0) {
        return Err(Error::usage(format!("synth: --noise {} must be a standard deviation of 0 mm or more", options.noise_mm)));
    }
    let quadruped = options.motion == MotionSource::Quadruped;
    let vertices = if quadruped { quadruped::vertex_count(&options.resolution) } else { options.resolution.vertex_count() };
    let check_size = |frames: usize| {
        if vertices.saturating_mul(frames) > MAX_VERTEX_FRAMES {
            return Err(Error::usage(format!(
                "synth: {vertices} vertices x {frames} frames is more than {MAX_VERTEX_FRAMES} vertex-frames (the caches would need {:.1} GB of memory)",
                24.0 * vertices as f64 * frames as f64 / 1e9
            )));
        }
        Ok(())
    };
    // A capture's frame count is known once it is read; --frames only caps it.
    if !matches!(options.motion, MotionSource::Capture(_)) {
        check_size(options.frames)?;
    }

    // The skeleton's motion: world transforms of every joint on every frame.
    let (joints, joint_world, fps, sections): (&[skeleton::JointDef], _, f64, _) = match &options.motion {
        MotionSource::Procedural => {
            let motion = motion::generate(options.frames, FPS, options.seed);
            let world: Vec<_> = motion.poses.iter().flat_map(skeleton::forward_kinematics).collect();
            (&skeleton::JOINTS, world, FPS, motion.sections)
        }
        MotionSource::Capture(path) => {
            let capture = crate::formats::bvh::read_motion(path)?;
            let moved = retarget::retarget(&capture, path, options.frames)?;
            let section = MotionSection { kind: SectionKind::Capture, start: 0.0, end: (moved.frames - 1) as f64 / moved.fps };
            (&skeleton::JOINTS, moved.joint_world, moved.fps, vec![section])
        }
        MotionSource::Quadruped => {
            let (world, sections) = quadruped::motion(options.frames, FPS, options.seed);
            (&quadruped::JOINTS, world, FPS, sections)
        }
    };
    let frames = joint_world.len() / joints.len();
    check_size(frames)?;
    let body = if quadruped { quadruped::build(&options.resolution) } else { body::build(&options.resolution) };
    let truth = Rig {
        skeleton: skeleton::skeleton_of(joints),
        weights: body.weights.clone(),
        rest_positions: body.rest.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        joint_world,
        method: SkinningMethod::Linear,
    };
    let matrices: Vec<_> = (0..frames).map(|f| truth.skinning_matrices(f)).collect();
    let skinning: Vec<Vec<[f32; 3]>> =
        matrices.iter().map(|m| skin(&truth.rest_positions, &truth.weights, m, SkinningMethod::Linear)).collect();

    // Flesh and muscles: rest-space offsets, skinned like the flesh they move.
    let flesh = options.flesh.unwrap_or(if options.motion == MotionSource::Procedural { Flesh::Belly } else { Flesh::Full });
    let (springs, bulges) = soft_tissue(flesh, quadruped, &body, &truth, fps);
    let jiggle_vertices: Vec<usize> = (0..body.rest.len()).filter(|&v| springs.iter().any(|s| s.mask[v] > 0.0)).collect();
    let bulge_vertices: Vec<usize> =
        (0..body.rest.len()).filter(|&v| bulges.iter().any(|b| b.displacement[v] != Vector3::zeros())).collect();
    let mut moved_vertices: Vec<usize> = jiggle_vertices.iter().chain(&bulge_vertices).copied().collect();
    moved_vertices.sort_unstable();
    moved_vertices.dedup();

    let mut cache = skinning.clone();
    for f in 0..frames {
        let frame = &mut cache[f];
        for &v in &moved_vertices {
            let mut offset = Vector3::zeros();
            for s in springs.iter().filter(|s| s.mask[v] > 0.0) {
                offset += s.offsets[f] * s.mask[v];
            }
            for b in &bulges {
                offset += b.displacement[v] * b.bend[f];
            }
            let mut moved = Vector3::zeros();
            for (j, w) in truth.weights.of_vertex(v) {
                moved += matrices[f][j].fixed_view::<3, 3>(0, 0) * offset * w as f64;
            }
            for k in 0..3 {
                frame[v][k] += moved[k] as f32;
            }
        }
    }
    if let Some(grid) = body.skirt {
        for (f, positions) in simulate_skirt(&grid, &body, &truth, &matrices, fps).into_iter().enumerate() {
            for (i, p) in positions.iter().enumerate() {
                cache[f][grid.first_vertex + i] = [p.x as f32, p.y as f32, p.z as f32];
            }
        }
    }
    if options.noise_mm > 0.0 {
        add_noise(&mut cache, options.noise_mm / 1000.0, options.seed);
    }

    let make = |name: &str, frames: Vec<Vec<[f32; 3]>>| -> Result<MeshAnimation> {
        let mut anim = MeshAnimation::new(name, Some(body.topology.clone()), frames, fps, 0.0)?;
        anim.up_axis = Some(UpAxis::Y);
        anim.meters_per_unit = Some(1.0);
        anim.pieces = body.pieces.clone();
        Ok(anim)
    };
    let skirt_range = body.skirt.map_or(body.rest.len()..body.rest.len(), |g| g.first_vertex..g.first_vertex + g.vertex_count());
    let indices = |v: &[usize]| v.iter().map(|&v| v as u32).collect();
    let regions = Regions {
        body: (0..skirt_range.start as u32).collect(),
        skirt: skirt_range.map(|v| v as u32).collect(),
        jiggle: indices(&jiggle_vertices),
        bulge: indices(&bulge_vertices),
    };
    Ok(SynthCharacter {
        animation: make("synth", cache)?,
        skinning: make("synth_skinning", skinning)?,
        truth,
        regions,
        capsules: if body.skirt.is_some() { LEG_CAPSULES.to_vec() } else { Vec::new() },
        sections,
    })
}

/// The springs and muscles of `flesh` on this body, simulated over the truth rig's motion.
fn soft_tissue(flesh: Flesh, quadruped: bool, body: &body::Body, truth: &Rig, fps: f64) -> (Vec<flesh::Spring>, Vec<bulge::Swelling>) {
    let frames = truth.frame_count();
    let world_of = |j: usize| -> Vec<Transform> { (0..frames).map(|f| truth.joint_world_of_frame(f)[j]).collect() };
    let (regions, bulges) = match (flesh, quadruped) {
        (Flesh::None, _) => (Vec::new(), Vec::new()),
        (Flesh::Belly, false) => {
            // The belly rides on the spine's origin, as the procedural character always had it.
            let offsets = jiggle::offsets(&world_of(skeleton::SPINE), fps, &jiggle::JiggleParams::default());
            return (vec![flesh::Spring { offsets, mask: body.jiggle_mask.clone() }], Vec::new());
        }
        (Flesh::Belly, true) => (quadruped::flesh_regions().into_iter().filter(|r| r.name == "belly").collect(), Vec::new()),
        (Flesh::Full, false) => (flesh::human_regions(), bulge::human_bulges()),
        (Flesh::Full, true) => (quadruped::flesh_regions(), quadruped::bulges()),
    };
    let springs = regions
        .iter()
        .map(|r| flesh::simulate(r, &world_of(r.joint), &truth.skeleton.bind_transforms[r.joint], &body.rest, &body.pieces, fps))
        .collect();
    let normals = crate::math::normals::vertex_normals(&truth.rest_positions, &body.topology);
    let swellings = bulges
        .iter()
        .map(|b| {
            let parent = truth.skeleton.parents[b.joint].expect("a bulge's joint has a parent");
            let local: Vec<Transform> = (0..frames)
                .map(|f| {
                    let world = truth.joint_world_of_frame(f);
                    world[parent].try_inverse().unwrap_or_else(Transform::identity) * world[b.joint]
                })
                .collect();
            bulge::swelling(b, &local, &body.rest, &normals, &body.pieces)
        })
        .collect();
    (springs, swellings)
}

/// The skirt's positions on every frame: pinned to the pelvis skin of its waist ring, colliding with the legs.
fn simulate_skirt(grid: &body::SkirtGrid, body: &body::Body, truth: &Rig, matrices: &[Vec<Transform>], fps: f64) -> Vec<Vec<Vector3<f64>>> {
    let skirt_rest = &body.rest[grid.first_vertex..grid.first_vertex + grid.vertex_count()];
    let cloth_frames: Vec<cloth::ClothFrame> = (0..matrices.len())
        .map(|f| {
            let pelvis = &matrices[f][skeleton::PELVIS];
            let world = truth.joint_world_of_frame(f);
            cloth::ClothFrame {
                pins: skirt_rest[..grid.segments].iter().map(|p| pelvis.transform_point(&Point3::from(*p)).coords).collect(),
                capsules: LEG_CAPSULES
                    .iter()
                    .map(|c| cloth::WorldCapsule {
                        a: skeleton::origin(&world[c.from_joint]),
                        b: skeleton::origin(&world[c.to_joint]),
                        radius: c.radius,
                    })
                    .collect(),
            }
        })
        .collect();
    let initial: Vec<Vector3<f64>> =
        skirt_rest.iter().map(|p| matrices[0][skeleton::PELVIS].transform_point(&Point3::from(*p)).coords).collect();
    let bar = crate::progress::bar(matrices.len() as u64, "skirt");
    let skirt = cloth::simulate(grid, skirt_rest, &initial, &cloth_frames, fps, &cloth::ClothParams::default(), || bar.inc(1));
    bar.finish_and_clear();
    skirt
}

/// Adds seeded Gaussian noise of standard deviation `sigma` (metres) to every coordinate, as a
/// capture system's jitter.
fn add_noise(cache: &mut [Vec<[f32; 3]>], sigma: f64, seed: u64) {
    let mut rng = random::SplitMix64::new(seed ^ 0x0015_E0F0_CA97_0000);
    for p in cache.iter_mut().flatten() {
        for x in p.iter_mut() {
            *x += (sigma * rng.gaussian()) as f32;
        }
    }
}
