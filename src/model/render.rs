//! `RenderData`: what a renderer needs of each mesh beyond its points and faces (UVs, a material),
//! as an input format that knows it states it (glTF), carried into the rig stage as USD primvars
//! and UsdPreviewSurface materials.

/// An image a material reads, as the bytes of its file (PNG, JPEG).
#[derive(Debug, Clone, PartialEq)]
pub struct TextureImage {
    pub name: String,
    pub mime_type: String,
    pub bytes: Vec<u8>,
}

/// A physically based material in the terms glTF and UsdPreviewSurface share.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub name: String,
    /// Linear RGBA base colour factor (alpha is opacity).
    pub base_color: [f32; 4],
    pub metallic: f32,
    pub roughness: f32,
    /// The base colour's texture, multiplied by `base_color`, read through the mesh's UVs.
    pub base_color_texture: Option<TextureImage>,
}

/// One mesh (a `MeshPiece`) of the animation: its UVs per point and its material.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshRender {
    /// One UV per point, texture space with v up (USD's st; glTF's TEXCOORD_0 has v down).
    pub uv: Option<Vec<[f32; 2]>>,
    /// Index into `RenderData::materials`.
    pub material: Option<usize>,
}

/// The render data of every mesh of an animation, in the order of its pieces.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RenderData {
    pub meshes: Vec<MeshRender>,
    pub materials: Vec<Material>,
}
