//! Every index the reader follows, checked against the array it points into before the `gltf`
//! crate walks it. The crate's validation indexes some of them unchecked (a POSITION naming a
//! missing accessor panics inside gltf-json) and skips animation channels altogether (their
//! target node and path, which the crate later unwraps), so this runs first, on the parsed
//! JSON, and names the reference that points nowhere.

use super::*;

use gltf::json::validation::Checked;
use gltf::json::Root;

/// Refuses the first reference among scenes, nodes, meshes, skins, animations, accessors and
/// buffer views that names an element its array does not have, and a channel without a known path.
pub(super) fn check_indices(path: &Path, root: &Root) -> Result<()> {
    let check = |at: &dyn Fn() -> String, kind: &str, index: usize, len: usize| -> Result<()> {
        if index < len {
            return Ok(());
        }
        Err(Error::format(path, None, format!("{}: {kind} {index} does not exist (the file has {len})", at())))
    };
    let (accessors, views, nodes) = (root.accessors.len(), root.buffer_views.len(), root.nodes.len());

    if let Some(scene) = root.scene {
        check(&|| "scene".into(), "scene", scene.value(), root.scenes.len())?;
    }
    for (s, scene) in root.scenes.iter().enumerate() {
        for (k, node) in scene.nodes.iter().enumerate() {
            check(&|| format!("scenes[{s}].nodes[{k}]"), "node", node.value(), nodes)?;
        }
    }
    for (n, node) in root.nodes.iter().enumerate() {
        for (k, child) in node.children.iter().flatten().enumerate() {
            check(&|| format!("nodes[{n}].children[{k}]"), "node", child.value(), nodes)?;
        }
        if let Some(mesh) = node.mesh {
            check(&|| format!("nodes[{n}].mesh"), "mesh", mesh.value(), root.meshes.len())?;
        }
        if let Some(skin) = node.skin {
            check(&|| format!("nodes[{n}].skin"), "skin", skin.value(), root.skins.len())?;
        }
    }
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            let at = format!("meshes[{m}].primitives[{p}]");
            for (semantic, accessor) in &primitive.attributes {
                check(&|| format!("{at}.attributes.{}", semantic.to_string()), "accessor", accessor.value(), accessors)?;
            }
            if let Some(indices) = primitive.indices {
                check(&|| format!("{at}.indices"), "accessor", indices.value(), accessors)?;
            }
            for (t, target) in primitive.targets.iter().flatten().enumerate() {
                for (name, accessor) in [("POSITION", target.positions), ("NORMAL", target.normals), ("TANGENT", target.tangents)] {
                    if let Some(accessor) = accessor {
                        check(&|| format!("{at}.targets[{t}].{name}"), "accessor", accessor.value(), accessors)?;
                    }
                }
            }
        }
    }
    for (s, skin) in root.skins.iter().enumerate() {
        if let Some(matrices) = skin.inverse_bind_matrices {
            check(&|| format!("skins[{s}].inverseBindMatrices"), "accessor", matrices.value(), accessors)?;
        }
        for (k, joint) in skin.joints.iter().enumerate() {
            check(&|| format!("skins[{s}].joints[{k}]"), "node", joint.value(), nodes)?;
        }
        if let Some(skeleton) = skin.skeleton {
            check(&|| format!("skins[{s}].skeleton"), "node", skeleton.value(), nodes)?;
        }
    }
    for (a, animation) in root.animations.iter().enumerate() {
        for (c, channel) in animation.channels.iter().enumerate() {
            let at = format!("animations[{a}].channels[{c}]");
            check(&|| format!("{at}.sampler"), "sampler", channel.sampler.value(), animation.samplers.len())?;
            check(&|| format!("{at}.target.node"), "node", channel.target.node.value(), nodes)?;
            if let Checked::Invalid = channel.target.path {
                return Err(Error::format(path, None, format!("{at}.target.path is not translation, rotation, scale or weights")));
            }
        }
        for (k, sampler) in animation.samplers.iter().enumerate() {
            check(&|| format!("animations[{a}].samplers[{k}].input"), "accessor", sampler.input.value(), accessors)?;
            check(&|| format!("animations[{a}].samplers[{k}].output"), "accessor", sampler.output.value(), accessors)?;
        }
    }
    for (a, accessor) in root.accessors.iter().enumerate() {
        if let Some(view) = accessor.buffer_view {
            check(&|| format!("accessors[{a}].bufferView"), "buffer view", view.value(), views)?;
        }
        if let Some(sparse) = &accessor.sparse {
            check(&|| format!("accessors[{a}].sparse.indices.bufferView"), "buffer view", sparse.indices.buffer_view.value(), views)?;
            check(&|| format!("accessors[{a}].sparse.values.bufferView"), "buffer view", sparse.values.buffer_view.value(), views)?;
        }
    }
    for (v, view) in root.buffer_views.iter().enumerate() {
        check(&|| format!("bufferViews[{v}].buffer"), "buffer", view.buffer.value(), root.buffers.len())?;
    }
    Ok(())
}
