//! The built-in benchmark character: a humanoid whose point cache is skinning plus secondary
//! motion that depends on the motion's history (a cloth skirt and a jiggling belly), written
//! beside its ground truth (skeleton, weights, joint motion, pure-skinning positions, regions).
//!
//! `body` builds the mesh and weights, `skeleton` the joints and forward kinematics, `motion` the
//! procedural animation, `cloth` and `jiggle` the secondary motion, `output` the folder on disk.

pub mod body;
pub mod cloth;
pub mod jiggle;
pub mod motion;
pub mod output;
pub mod random;
pub mod skeleton;

use nalgebra::{Point3, Vector3};

use crate::error::{Error, Result};
use crate::math::skinning::skin;
use crate::model::{MeshAnimation, Rig, SkinningMethod, UpAxis};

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

#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub frames: usize,
    pub seed: u64,
    /// The mesh's tubes' rings and segments (`Resolution::FULL`: 9,354 vertices).
    pub resolution: body::Resolution,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions { frames: 400, seed: 1, resolution: body::Resolution::FULL }
    }
}

/// Vertex indices of each region of the mesh.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Regions {
    /// Every vertex that is not skirt (the jiggle region included).
    pub body: Vec<u32>,
    pub skirt: Vec<u32>,
    /// Body vertices moved by the belly jiggle.
    pub jiggle: Vec<u32>,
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
    let vertices = options.resolution.vertex_count();
    if vertices.saturating_mul(options.frames) > MAX_VERTEX_FRAMES {
        return Err(Error::usage(format!(
            "synth: {vertices} vertices x {} frames is more than {MAX_VERTEX_FRAMES} vertex-frames (the caches would need {:.1} GB of memory)",
            options.frames,
            24.0 * vertices as f64 * options.frames as f64 / 1e9
        )));
    }
    let body = body::build(&options.resolution);
    let motion = motion::generate(options.frames, FPS, options.seed);
    let joint_world: Vec<_> = motion.poses.iter().flat_map(skeleton::forward_kinematics).collect();
    let truth = Rig {
        skeleton: skeleton::bind_skeleton(),
        weights: body.weights.clone(),
        rest_positions: body.rest.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        joint_world,
        method: SkinningMethod::Linear,
    };
    let frames = options.frames;
    let matrices: Vec<_> = (0..frames).map(|f| truth.skinning_matrices(f)).collect();
    let skinning: Vec<Vec<[f32; 3]>> =
        matrices.iter().map(|m| skin(&truth.rest_positions, &truth.weights, m, SkinningMethod::Linear)).collect();

    // Belly: the offset rides on the spine in rest space, so it is skinned like the flesh it moves.
    let spine_world: Vec<_> = (0..frames).map(|f| truth.joint_world_of_frame(f)[skeleton::SPINE]).collect();
    let jiggle = jiggle::offsets(&spine_world, FPS, &jiggle::JiggleParams::default());
    let jiggle_vertices: Vec<usize> = (0..body.rest.len()).filter(|&v| body.jiggle_mask[v] > 0.0).collect();

    // Skirt: pinned to the pelvis skin of its waist ring, colliding with the legs.
    let grid = body.skirt;
    let skirt_rest = &body.rest[grid.first_vertex..grid.first_vertex + grid.vertex_count()];
    let cloth_frames: Vec<cloth::ClothFrame> = (0..frames)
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
    let bar = crate::progress::bar(frames as u64, "skirt");
    let skirt = cloth::simulate(&grid, skirt_rest, &initial, &cloth_frames, FPS, &cloth::ClothParams::default(), || bar.inc(1));
    bar.finish_and_clear();

    let mut cache = skinning.clone();
    for f in 0..frames {
        let frame = &mut cache[f];
        for &v in &jiggle_vertices {
            let offset = jiggle[f] * body.jiggle_mask[v];
            let mut moved = Vector3::zeros();
            for (j, w) in truth.weights.of_vertex(v) {
                moved += matrices[f][j].fixed_view::<3, 3>(0, 0) * offset * w as f64;
            }
            for k in 0..3 {
                frame[v][k] += moved[k] as f32;
            }
        }
        for (i, p) in skirt[f].iter().enumerate() {
            frame[grid.first_vertex + i] = [p.x as f32, p.y as f32, p.z as f32];
        }
    }

    let make = |name: &str, frames: Vec<Vec<[f32; 3]>>| -> Result<MeshAnimation> {
        let mut anim = MeshAnimation::new(name, Some(body.topology.clone()), frames, FPS, 0.0)?;
        anim.up_axis = Some(UpAxis::Y);
        anim.meters_per_unit = Some(1.0);
        anim.pieces = body.pieces.clone();
        Ok(anim)
    };
    let skirt_range = grid.first_vertex..grid.first_vertex + grid.vertex_count();
    let regions = Regions {
        body: (0..grid.first_vertex as u32).collect(),
        skirt: skirt_range.map(|v| v as u32).collect(),
        jiggle: jiggle_vertices.iter().map(|&v| v as u32).collect(),
    };
    Ok(SynthCharacter {
        animation: make("synth", cache)?,
        skinning: make("synth_skinning", skinning)?,
        truth,
        regions,
        capsules: LEG_CAPSULES.to_vec(),
        sections: motion.sections,
    })
}
