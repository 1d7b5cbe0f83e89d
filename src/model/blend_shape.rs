//! `BlendShape`: one sparse blend shape, the offsets of the points it moves and nothing else. The
//! detail basis is one of these per shape from the PCA to the stage's writer (a regional component
//! moves its region's points only, a twentieth of the mesh or so), so that no `shapes x vertices`
//! array is ever held.

/// A blend shape over a mesh of `V` points: `offsets[i]` moves point `points[i]`; every other
/// point stays. `points` is strictly increasing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BlendShape {
    pub points: Vec<u32>,
    pub offsets: Vec<[f32; 3]>,
}

impl BlendShape {
    /// The shape whose offsets are `dense` (one per point), the points it does not move left out.
    pub fn from_dense(dense: &[[f32; 3]]) -> Self {
        let (points, offsets) = dense.iter().enumerate().filter(|(_, o)| moves(o)).map(|(v, o)| (v as u32, *o)).unzip();
        BlendShape { points, offsets }
    }

    /// The shape from `points` and their `offsets` (any order of unique points), the points it
    /// does not move (zero offsets) left out.
    pub fn from_points(points: &[u32], offsets: &[[f32; 3]]) -> Self {
        let mut pairs: Vec<(u32, [f32; 3])> = points.iter().copied().zip(offsets.iter().copied()).filter(|(_, o)| moves(o)).collect();
        pairs.sort_unstable_by_key(|p| p.0);
        let (points, offsets) = pairs.into_iter().unzip();
        BlendShape { points, offsets }
    }

    /// The offsets of every one of `vertex_count` points (zero where the shape does not move it).
    pub fn dense(&self, vertex_count: usize) -> Vec<[f32; 3]> {
        let mut out = vec![[0.0f32; 3]; vertex_count];
        for (&v, o) in self.points.iter().zip(&self.offsets) {
            out[v as usize] = *o;
        }
        out
    }

    /// Adds `weight` times the shape to `points` (one per mesh point).
    pub fn add_into(&self, points: &mut [[f32; 3]], weight: f32) {
        for (&v, o) in self.points.iter().zip(&self.offsets) {
            let p = &mut points[v as usize];
            for k in 0..3 {
                p[k] += weight * o[k];
            }
        }
    }

    /// Leaves out the points whose offset is shorter than `tolerance`; returns how many are left.
    pub fn drop_offsets_below(&mut self, tolerance: f64) -> usize {
        let t2 = tolerance * tolerance;
        let keep: Vec<bool> = self.offsets.iter().map(|o| o.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>() >= t2).collect();
        let mut i = 0;
        self.points.retain(|_| (keep[i], i += 1).0);
        let mut i = 0;
        self.offsets.retain(|_| (keep[i], i += 1).0);
        self.points.len()
    }

    /// The largest point index plus one (0 for a shape that moves nothing).
    pub fn extent(&self) -> usize {
        self.points.last().map_or(0, |&v| v as usize + 1)
    }
}

fn moves(o: &[f32; 3]) -> bool {
    o.iter().any(|&x| x != 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_round_trip_and_dropping() {
        let dense = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, -2.0]];
        let mut shape = BlendShape::from_dense(&dense);
        assert_eq!(shape.points, [1, 3, 4]);
        assert_eq!(shape.dense(5), dense);
        assert_eq!(BlendShape::from_points(&[4, 1, 3, 0], &[dense[4], dense[1], dense[3], [0.0; 3]]), shape);
        assert_eq!(shape.drop_offsets_below(1e-3), 2);
        assert_eq!(shape.points, [1, 4]);
        assert_eq!(shape.offsets, [[1.0, 0.0, 0.0], [0.0, 0.0, -2.0]]);
        let mut mesh = vec![[1.0f32; 3]; 5];
        shape.add_into(&mut mesh, 0.5);
        assert_eq!(mesh[1], [1.5, 1.0, 1.0]);
        assert_eq!(mesh[4], [1.0, 1.0, 0.0]);
        assert_eq!(mesh[0], [1.0; 3]);
    }
}
