//! The multiresolution detail of the paper: the basis is learned on a control mesh (a few percent
//! of the vertices) and the other vertices' offsets are interpolated from it by radial basis
//! functions, so PCA and validation see a fraction of the columns.
//!
//! Control vertices are picked per region by farthest-point sampling over the rest positions;
//! every vertex is interpolated from its own region's controls only (a skirt is not smeared onto
//! the leg beside it), with the polyharmonic spline phi(r) = r plus an affine term:
//!
//!   f(x) = sum_j w_j |x - x_j| + a . [1, x]     with  [Phi P; P^T 0] [w; a] = [f_c; 0]
//!
//! The interpolant is linear in the control values, so each region keeps its `V_r x C_r`
//! interpolation matrix and lifting a basis is a matrix product per region. Controls reproduce
//! their own values exactly; an affine field is reproduced everywhere.

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::detail::pca::PcaBasis;
use crate::error::{Error, Result};
use crate::model::BlendShape;

/// Components `lift_basis` interpolates at once.
const LIFT_CHUNK: usize = 32;

/// Fewest control vertices a region gets (all of its vertices when it has fewer).
const MINIMUM_CONTROLS: usize = 8;

/// One region's controls and the matrix that interpolates its vertices from them.
struct RegionInterpolation {
    /// Mesh indices of the region's vertices.
    vertices: Vec<usize>,
    /// Indices into the control list of the region's controls.
    controls: Vec<usize>,
    /// `vertices.len() x controls.len()`: a vertex's value is this row times the controls' values.
    matrix: DMatrix<f64>,
}

/// A control mesh over a mesh's regions.
pub struct ControlMesh {
    /// Mesh indices of the control vertices, in control order.
    pub vertices: Vec<usize>,
    /// The regions over control indices (the mesh's regions restricted to the controls).
    pub regions: Vec<Vec<usize>>,
    interpolation: Vec<RegionInterpolation>,
    vertex_count: usize,
}

/// Inputs: `points` (the region's rest positions), `count`. Output: indices into `points` of
/// `count` points, each the farthest from those already picked, starting from the point nearest
/// the centroid.
fn farthest_points(points: &[[f64; 3]], count: usize) -> Vec<usize> {
    let n = points.len();
    let count = count.min(n);
    if count == 0 {
        return Vec::new();
    }
    let centroid = points.iter().fold([0.0; 3], |c, p| [c[0] + p[0] / n as f64, c[1] + p[1] / n as f64, c[2] + p[2] / n as f64]);
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2);
    let first = (0..n).min_by(|&a, &b| d2(&points[a], &centroid).total_cmp(&d2(&points[b], &centroid))).unwrap_or(0);
    let mut picked = vec![first];
    let mut nearest: Vec<f64> = points.iter().map(|p| d2(p, &points[first])).collect();
    while picked.len() < count {
        let next = (0..n).max_by(|&a, &b| nearest[a].total_cmp(&nearest[b])).unwrap_or(0);
        if nearest[next] <= 0.0 {
            break; // only duplicates of picked points are left
        }
        picked.push(next);
        nearest.par_iter_mut().zip(points.par_iter()).for_each(|(d, p)| *d = d.min(d2(p, &points[next])));
    }
    picked
}

/// Inputs: `controls` (`C` positions), `at` (`V` positions). Output: the `V x C` matrix of the
/// polyharmonic interpolant, with an affine term when the controls span 3-D and a constant one
/// otherwise (phi(r) = r is conditionally negative definite of order 1: the constant alone keeps
/// the system non-singular for distinct controls).
fn interpolation_matrix(controls: &[[f64; 3]], at: &[[f64; 3]]) -> Option<DMatrix<f64>> {
    let c = controls.len();
    let distance = |a: &[f64; 3], b: &[f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    let polynomial = |p: &[f64; 3], terms: usize| [1.0, p[0], p[1], p[2]].into_iter().take(terms).collect::<Vec<f64>>();
    for terms in [4, 1] {
        if c < terms {
            continue;
        }
        let size = c + terms;
        let mut system = DMatrix::<f64>::zeros(size, size);
        for i in 0..c {
            for j in 0..c {
                system[(i, j)] = distance(&controls[i], &controls[j]);
            }
            for (t, value) in polynomial(&controls[i], terms).into_iter().enumerate() {
                system[(i, c + t)] = value;
                system[(c + t, i)] = value;
            }
        }
        // The evaluation rows [phi(x, x_j), p(x)], solved against the system once for every vertex:
        // M = E S^-1 restricted to the control columns (S is symmetric).
        let evaluation = DMatrix::from_fn(size, at.len(), |i, v| if i < c { distance(&at[v], &controls[i]) } else { polynomial(&at[v], terms)[i - c] });
        let Some(solved) = system.clone().lu().solve(&evaluation) else { continue };
        let residual = (&system * &solved - &evaluation).amax();
        if solved.iter().all(|x| x.is_finite()) && residual <= 1e-6 * evaluation.amax().max(1.0) {
            return Some(solved.rows(0, c).transpose());
        }
    }
    None
}

impl ControlMesh {
    /// Inputs: `rest` (`V` rest positions), `regions` (a partition of the vertices), `fraction` of
    /// each region's vertices to keep as controls (at least `MINIMUM_CONTROLS`).
    pub fn new(rest: &[[f32; 3]], regions: &[Vec<usize>], fraction: f64) -> Result<Self> {
        if !(fraction > 0.0 && fraction <= 1.0) {
            return Err(Error::usage(format!("--multiresolution {fraction}: the control mesh's share of the vertices must be in (0, 1]")));
        }
        let mut vertices = Vec::new();
        let mut control_regions = Vec::with_capacity(regions.len());
        let mut interpolation = Vec::with_capacity(regions.len());
        for region in regions {
            let points: Vec<[f64; 3]> = region.iter().map(|&v| rest[v].map(|x| x as f64)).collect();
            let wanted = ((fraction * region.len() as f64).ceil() as usize).max(MINIMUM_CONTROLS);
            let picked = farthest_points(&points, wanted);
            let control_points: Vec<[f64; 3]> = picked.iter().map(|&i| points[i]).collect();
            let matrix = interpolation_matrix(&control_points, &points).ok_or_else(|| {
                Error::invalid("multiresolution detail", format!("the {} control vertices of a {}-vertex region give no interpolant", picked.len(), region.len()))
            })?;
            let controls: Vec<usize> = (vertices.len()..vertices.len() + picked.len()).collect();
            vertices.extend(picked.iter().map(|&i| region[i]));
            control_regions.push(controls.clone());
            interpolation.push(RegionInterpolation { vertices: region.clone(), controls, matrix });
        }
        Ok(ControlMesh { vertices, regions: control_regions, interpolation, vertex_count: rest.len() })
    }

    /// The columns of a `3V`-wide residual row that belong to the controls (`3C` values).
    pub fn control_columns(&self) -> Vec<usize> {
        self.vertices.iter().flat_map(|&v| [3 * v, 3 * v + 1, 3 * v + 2]).collect()
    }

    /// Inputs: `values` (`m x 3C`, one row per field, xyz per control). Output: `m x 3V` rows of
    /// the interpolated fields.
    fn lift_rows(&self, values: &[f64], m: usize) -> Vec<f64> {
        let (c3, v3) = (3 * self.vertices.len(), 3 * self.vertex_count);
        let mut out = vec![0.0; m * v3];
        for region in &self.interpolation {
            // Control values of the region as a `C_r x 3m` matrix, interpolated in one product.
            let at_controls = DMatrix::from_fn(region.controls.len(), 3 * m, |i, j| values[(j / 3) * c3 + 3 * region.controls[i] + j % 3]);
            let lifted = &region.matrix * at_controls;
            for (i, &v) in region.vertices.iter().enumerate() {
                for j in 0..3 * m {
                    out[(j / 3) * v3 + 3 * v + j % 3] = lifted[(i, j)];
                }
            }
        }
        out
    }

    /// The full-resolution form of a basis learned on the controls: mean and components
    /// interpolated; singular values and energy are those of the control basis.
    pub fn lift_basis(&self, basis: PcaBasis) -> PcaBasis {
        let mean = self.lift_rows(&basis.mean, 1);
        let c3 = basis.dimension;
        // A few components at a time: the lifted rows are dense until they are made shapes again.
        let mut components = Vec::with_capacity(basis.components.len());
        for chunk in basis.components.chunks(LIFT_CHUNK) {
            let mut values = vec![0.0; chunk.len() * c3];
            for (row, b) in values.chunks_exact_mut(c3.max(1)).zip(chunk) {
                for (&v, o) in b.points.iter().zip(&b.offsets) {
                    (0..3).for_each(|a| row[3 * v as usize + a] = o[a] as f64);
                }
            }
            let lifted = self.lift_rows(&values, chunk.len());
            for row in lifted.chunks_exact(3 * self.vertex_count) {
                let row: Vec<[f32; 3]> = row.chunks_exact(3).map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]).collect();
                components.push(BlendShape::from_dense(&row));
            }
        }
        PcaBasis { dimension: 3 * self.vertex_count, mean, components, ..basis }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<[f32; 3]> {
        (0..n * n * n).map(|i| [(i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32 * 0.5]).collect()
    }

    #[test]
    fn controls_keep_their_values_and_affine_fields_are_reproduced() {
        let rest = grid(6);
        let regions = vec![(0..rest.len()).collect::<Vec<_>>()];
        let mesh = ControlMesh::new(&rest, &regions, 0.1).unwrap();
        assert_eq!(mesh.vertices.len(), 22);
        // An affine field f(x) = A x + b, given at the controls only.
        let field = |p: &[f32; 3]| [0.3 * p[0] - 0.1 * p[2] + 1.0, 2.0 * p[1], -p[0] + p[1] + 4.0 * p[2]];
        let at_controls: Vec<f64> = mesh.vertices.iter().flat_map(|&v| field(&rest[v]).map(|x| x as f64)).collect();
        let lifted = mesh.lift_rows(&at_controls, 1);
        for (v, p) in rest.iter().enumerate() {
            let expected = field(p);
            for a in 0..3 {
                assert!((lifted[3 * v + a] - expected[a] as f64).abs() < 1e-6, "vertex {v} axis {a}: {} vs {}", lifted[3 * v + a], expected[a]);
            }
        }
        // A non-affine field is exact at the controls.
        let bump: Vec<f64> = mesh.vertices.iter().flat_map(|&v| [(rest[v][0] as f64).sin(), 0.0, (rest[v][1] as f64).powi(2)]).collect();
        let lifted = mesh.lift_rows(&bump, 1);
        for (c, &v) in mesh.vertices.iter().enumerate() {
            assert!((lifted[3 * v] - bump[3 * c]).abs() < 1e-8 && (lifted[3 * v + 2] - bump[3 * c + 2]).abs() < 1e-8);
        }
    }

    #[test]
    fn a_region_is_interpolated_from_its_own_controls_only() {
        let rest = grid(4);
        let (left, right): (Vec<usize>, Vec<usize>) = (0..rest.len()).partition(|&v| rest[v][0] < 2.0);
        let mesh = ControlMesh::new(&rest, &[left.clone(), right.clone()], 0.3).unwrap();
        // Move only the left region's controls: the right region stays still.
        let values: Vec<f64> = mesh.vertices.iter().flat_map(|&v| if rest[v][0] < 2.0 { [1.0, 2.0, 3.0] } else { [0.0; 3] }).collect();
        let lifted = mesh.lift_rows(&values, 1);
        assert!(right.iter().all(|&v| lifted[3 * v..3 * v + 3].iter().all(|&x| x == 0.0)));
        assert!(left.iter().all(|&v| (lifted[3 * v + 1] - 2.0).abs() < 1e-9));
    }

    #[test]
    fn a_fraction_outside_zero_one_is_refused() {
        let rest = grid(3);
        assert!(ControlMesh::new(&rest, &[(0..rest.len()).collect()], 0.0).is_err());
        assert!(ControlMesh::new(&rest, &[(0..rest.len()).collect()], 1.5).is_err());
    }
}
