//! Vertex neighbourhoods from mesh edges: the graph the segmentation and the weight smoothing walk.

use crate::model::Topology;

/// Neighbours of each vertex along mesh edges (sorted, no self). Without topology every list is empty.
pub fn vertex_neighbours(topology: Option<&Topology>, vertex_count: usize) -> Vec<Vec<u32>> {
    let mut neighbours = vec![Vec::new(); vertex_count];
    if let Some(topology) = topology {
        for [a, b] in topology.edges() {
            let (a, b) = (a as usize, b as usize);
            if a < vertex_count && b < vertex_count && a != b {
                neighbours[a].push(b as u32);
                neighbours[b].push(a as u32);
            }
        }
    }
    for n in &mut neighbours {
        n.sort_unstable();
        n.dedup();
    }
    neighbours
}

/// Connected component of each vertex (the pieces of a multi-piece mesh) and the component count.
pub fn connected_components(neighbours: &[Vec<u32>]) -> (Vec<usize>, usize) {
    let mut component = vec![usize::MAX; neighbours.len()];
    let mut count = 0;
    let mut stack = Vec::new();
    for start in 0..neighbours.len() {
        if component[start] != usize::MAX {
            continue;
        }
        component[start] = count;
        stack.push(start);
        while let Some(v) = stack.pop() {
            for &n in &neighbours[v] {
                if component[n as usize] == usize::MAX {
                    component[n as usize] = count;
                    stack.push(n as usize);
                }
            }
        }
        count += 1;
    }
    (component, count)
}
