//! Vertex-clustering decimation (Rossignac and Borrel): the rest mesh's vertices are binned in a
//! uniform grid, each occupied cell is represented by one of its own vertices, and triangles are
//! re-indexed to the representatives (those that collapse are dropped). The kept vertices are
//! original ones, so a decimated view shows exactly the positions of those vertices, frame after
//! frame; the report's player uses it for large caches.

use std::collections::{HashMap, HashSet};

/// The vertices kept (original indices, ascending) and the triangles over them (indices into `kept`).
#[derive(Debug, Clone, PartialEq)]
pub struct Decimation {
    pub kept: Vec<usize>,
    pub triangles: Vec<[u32; 3]>,
}

/// Cell of `p` in a grid of `cells` cells along the longest side of the box (`lo`, `extent`).
fn cell_of(p: &[f32; 3], lo: &[f32; 3], size: f64) -> (i64, i64, i64) {
    let c = |k: usize| ((p[k] - lo[k]) as f64 / size).floor() as i64;
    (c(0), c(1), c(2))
}

fn occupied_cells(points: &[[f32; 3]], lo: &[f32; 3], size: f64) -> usize {
    points.iter().map(|p| cell_of(p, lo, size)).collect::<HashSet<_>>().len()
}

/// At most `max_vertices` of `points` (the rest mesh) and the `triangles` over them; all of them
/// when the mesh is that small already.
pub fn decimate(points: &[[f32; 3]], triangles: &[[u32; 3]], max_vertices: usize) -> Decimation {
    if points.len() <= max_vertices.max(1) {
        return Decimation { kept: (0..points.len()).collect(), triangles: triangles.to_vec() };
    }
    let (lo, hi) = crate::model::bounds_of(points);
    let extent = (0..3).map(|k| (hi[k] - lo[k]) as f64).fold(f64::MIN_POSITIVE, f64::max);
    // The finest grid whose occupied cells fit the budget: occupancy grows with the cell count.
    let (mut coarse, mut fine) = (1usize, 4096usize);
    while fine - coarse > 1 {
        let mid = (coarse + fine) / 2;
        if occupied_cells(points, &lo, extent / mid as f64) <= max_vertices {
            coarse = mid;
        } else {
            fine = mid;
        }
    }
    let size = extent / coarse as f64;
    // Each cell's representative: its member nearest the members' centroid.
    let mut members: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (v, p) in points.iter().enumerate() {
        members.entry(cell_of(p, &lo, size)).or_default().push(v);
    }
    let mut representative = vec![0usize; points.len()];
    let mut kept = Vec::with_capacity(members.len());
    for vertices in members.values() {
        let n = vertices.len() as f64;
        let centroid: [f64; 3] = std::array::from_fn(|k| vertices.iter().map(|&v| points[v][k] as f64).sum::<f64>() / n);
        let distance = |v: usize| (0..3).map(|k| (points[v][k] as f64 - centroid[k]).powi(2)).sum::<f64>();
        let best = vertices.iter().copied().min_by(|&a, &b| distance(a).total_cmp(&distance(b)).then(a.cmp(&b))).unwrap_or(0);
        kept.push(best);
        for &v in vertices {
            representative[v] = best;
        }
    }
    kept.sort_unstable();
    let slot: HashMap<usize, u32> = kept.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for t in triangles {
        let [a, b, c] = t.map(|v| slot[&representative[v as usize]]);
        if a == b || b == c || a == c {
            continue;
        }
        // One triangle per vertex triple, whatever its rotation; both windings may stay (thin parts).
        let key = if a < b && a < c { [a, b, c] } else if b < c { [b, c, a] } else { [c, a, b] };
        if seen.insert(key) {
            out.push([a, b, c]);
        }
    }
    Decimation { kept, triangles: out }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let points = (0..n * n).map(|i| [(i % n) as f32, (i / n) as f32, 0.0]).collect();
        let mut triangles = Vec::new();
        for y in 0..n - 1 {
            for x in 0..n - 1 {
                let v = (y * n + x) as u32;
                triangles.push([v, v + 1, v + n as u32]);
                triangles.push([v + 1, v + n as u32 + 1, v + n as u32]);
            }
        }
        (points, triangles)
    }

    #[test]
    fn a_small_mesh_is_kept_whole() {
        let (points, triangles) = grid(4);
        let d = decimate(&points, &triangles, 100);
        assert_eq!(d.kept, (0..16).collect::<Vec<_>>());
        assert_eq!(d.triangles, triangles);
    }

    #[test]
    fn a_large_mesh_keeps_original_vertices_within_budget_and_covers_the_surface() {
        let (points, triangles) = grid(60);
        let d = decimate(&points, &triangles, 400);
        assert!(d.kept.len() <= 400 && d.kept.len() > 200, "{} vertices kept", d.kept.len());
        assert!(d.kept.windows(2).all(|w| w[0] < w[1]));
        assert!(d.triangles.iter().flatten().all(|&i| (i as usize) < d.kept.len()));
        // The decimated triangles still cover the square: their area is most of the grid's.
        let area: f64 = d
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| points[d.kept[i as usize]]);
                0.5 * (((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])) as f64).abs()
            })
            .sum();
        assert!(area > 0.8 * 59.0 * 59.0 && area < 1.05 * 59.0 * 59.0, "area {area}");
    }
}
