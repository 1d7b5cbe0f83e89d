//! Render data: each primitive's TEXCOORD_0 and material (its PBR factors and base colour texture),
//! in the order `read` concatenates the primitives.

use super::*;
use crate::model::{Material, MeshRender, RenderData, TextureImage};

/// The render data of the scene's primitives of `path` (`meshes[k]` is `read`'s piece k).
pub fn read_render(path: &Path) -> Result<RenderData> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let (document, buffers) = load_document(path, &bytes)?;
    check_accessors(path, &document, &buffers)?;
    let graph = SceneGraph::of(path, &document)?;
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let nodes: Vec<gltf::Node> = document.nodes().collect();
    let mut meshes = Vec::new();
    for &n in &graph.order {
        let Some(mesh) = nodes[n].mesh() else { continue };
        for primitive in mesh.primitives() {
            let uv = match primitive.get(&gltf::Semantic::TexCoords(0)) {
                Some(_) => primitive.reader(get).read_tex_coords(0).map(|t| t.into_f32().map(|[u, v]| [u, 1.0 - v]).collect()),
                None => None,
            };
            meshes.push(MeshRender { uv, material: primitive.material().index() });
        }
    }
    let materials = document.materials().map(|m| material(path, &m, &buffers)).collect::<Result<Vec<_>>>()?;
    Ok(RenderData { meshes, materials })
}

fn material(path: &Path, m: &gltf::Material, buffers: &[Vec<u8>]) -> Result<Material> {
    let pbr = m.pbr_metallic_roughness();
    let name = m.name().map(str::to_string).unwrap_or_else(|| format!("material_{}", m.index().unwrap_or(0)));
    let base_color_texture = match pbr.base_color_texture() {
        Some(info) => Some(image(path, &info.texture().source(), buffers)?),
        None => None,
    };
    Ok(Material { name, base_color: pbr.base_color_factor(), metallic: pbr.metallic_factor(), roughness: pbr.roughness_factor(), base_color_texture })
}

/// An image's bytes: from a buffer view, a data URI, or a file beside the glTF (a relative path
/// inside its folder: an absolute path or one that climbs out of it is refused).
fn image(path: &Path, image: &gltf::Image, buffers: &[Vec<u8>]) -> Result<TextureImage> {
    let i = image.index();
    let name = image.name().map(str::to_string).unwrap_or_else(|| format!("image_{i}"));
    let (mime_type, bytes) = match image.source() {
        gltf::image::Source::View { view, mime_type } => {
            let buffer = buffers.get(view.buffer().index()).ok_or_else(|| Error::format(path, None, format!("image {i}: its buffer is missing")))?;
            let bytes = buffer.get(view.offset()..view.offset() + view.length()).ok_or_else(|| Error::format(path, None, format!("image {i}: its buffer view runs past its buffer")))?;
            (mime_type.to_string(), bytes.to_vec())
        }
        gltf::image::Source::Uri { uri, mime_type } if uri.starts_with("data:") => {
            let data = super::container::data_uri_bytes(uri).map_err(|e| Error::format(path, None, format!("image {i}: its data URI does not decode: {e}")))?;
            let mime = mime_type.map(str::to_string).or_else(|| uri.strip_prefix("data:").and_then(|r| r.split(';').next()).map(str::to_string));
            (mime.unwrap_or_default(), data)
        }
        gltf::image::Source::Uri { uri, mime_type } => {
            let file = file_inside(path, uri).map_err(|why| Error::format(path, None, format!("image {i}: {why}")))?;
            let bytes = std::fs::read(&file).map_err(|e| Error::format(path, None, format!("image {i}: cannot read its file '{uri}' ({}): {e}", file.display())))?;
            let mime = mime_type.map(str::to_string).unwrap_or_else(|| if uri.to_ascii_lowercase().ends_with(".png") { "image/png".into() } else { "image/jpeg".into() });
            (mime, bytes)
        }
    };
    Ok(TextureImage { name, mime_type, bytes })
}
