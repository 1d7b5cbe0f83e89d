//! The data model: one in-memory type per stage of the flow. Knows nothing of files.

pub mod blend_shape;
pub mod mesh_animation;
pub mod render;
pub mod rig;
pub mod rig_stage;
pub mod topology;

pub use blend_shape::BlendShape;
pub use mesh_animation::{bounds_of, check_frames, irregular_times, sample_time, MeshAnimation, MeshPiece, SourceAsset, UpAxis};
pub use render::{Material, MeshRender, RenderData, TextureImage};
pub use rig::{Rig, SkinWeights, Skeleton, SkinningMethod, Transform};
pub use rig_stage::{BlendShapeData, DetailLayer, RigStage};
pub use topology::Topology;
