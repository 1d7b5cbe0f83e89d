//! The scene graph: node parents and world matrices.

use super::*;

/// The nodes of the scene in an order where a parent comes before its children, and each node's parent.
pub(super) struct SceneGraph {
    pub(super) order: Vec<usize>,
    pub(super) parent: Vec<Option<usize>>,
    pub(super) in_scene: Vec<bool>,
}

impl SceneGraph {
    pub(super) fn of(path: &Path, document: &gltf::Document) -> Result<SceneGraph> {
        let n = document.nodes().len();
        let roots: Vec<usize> = match document.default_scene().or_else(|| document.scenes().next()) {
            Some(scene) => scene.nodes().map(|node| node.index()).collect(),
            None => {
                // No scene: every node that is nobody's child.
                let mut is_child = vec![false; n];
                for node in document.nodes() {
                    for child in node.children() {
                        is_child[child.index()] = true;
                    }
                }
                (0..n).filter(|&i| !is_child[i]).collect()
            }
        };
        let mut graph = SceneGraph { order: Vec::with_capacity(n), parent: vec![None; n], in_scene: vec![false; n] };
        let mut stack: Vec<(usize, Option<usize>)> = roots.iter().rev().map(|&r| (r, None)).collect();
        while let Some((node, parent)) = stack.pop() {
            if graph.in_scene[node] {
                return Err(Error::format(
                    path,
                    None,
                    format!("node {node} is reached twice in the scene (a cycle, or a node with two parents)"),
                ));
            }
            graph.in_scene[node] = true;
            graph.parent[node] = parent;
            graph.order.push(node);
            let gnode = document.nodes().nth(node).ok_or_else(|| Error::format(path, None, format!("node {node} does not exist")))?;
            let children: Vec<usize> = gnode.children().map(|c| c.index()).collect();
            for &c in children.iter().rev() {
                stack.push((c, Some(node)));
            }
        }
        Ok(graph)
    }
}
