//! The detail basis as the blend shapes a rig stage holds, in the form every DCC evaluates as it
//! is: shape 0 at weight 1 on every frame, and one shape per basis component whose weight stays
//! inside [0, 1] over the training motion.
//!
//! A PCA coefficient c_k runs over both signs, and DCCs clamp a shape weight to its slider range
//! (Blender: 0..1 unless the slider is widened). Each component is therefore re-parametrised
//! affinely, c_k = offset_k + scale_k w_k, with offset_k and scale_k chosen so that the training
//! coefficients map to [margin, 1 - margin] of the weight range (room for edits on both sides);
//! the shift folds into shape 0 and the scale into the component's offsets:
//!
//!   mean + sum_k c_k b_k = (mean + sum_k offset_k b_k) + sum_k w_k (scale_k b_k)
//!
//! Offsets below a tolerance are then dropped (exactly zero here, left out of the stage's sparse
//! blend shapes), so what is predicted in memory is what the stage and every client evaluate.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

use crate::detail::pca::PcaBasis;
use crate::error::{Error, Result};

/// Fraction of the weight range [0, 1] left free below and above the training weights.
pub const WEIGHT_MARGIN: f64 = 0.3;

/// Shapes that move the same points, and those points.
struct PointGroup {
    shapes: Vec<usize>,
    points: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ShapeBasis {
    /// In blend-shape form: `mean` is shape 0 (values that are f32 exactly) and `components`
    /// the shapes 1..k; its singular values are those of the PCA it came from.
    pub basis: PcaBasis,
    /// Per component: c_k = weight_offset[k] + weight_scale[k] * w_k.
    pub weight_offset: Vec<f64>,
    pub weight_scale: Vec<f64>,
}

impl ShapeBasis {
    /// The blend-shape form of an orthonormal PCA `basis` whose training coefficients are
    /// `coefficients` (`n x k`).
    pub fn from_pca(basis: PcaBasis, coefficients: &Mat<f64>) -> Self {
        let k = basis.component_count();
        let (mut weight_offset, mut weight_scale) = (Vec::with_capacity(k), Vec::with_capacity(k));
        for c in 0..k {
            let column = coefficients.col(c);
            let (lo, hi) = column.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            let (lo, hi) = if lo.is_finite() && hi > lo { (lo, hi) } else { (-1.0, 1.0) };
            let scale = (hi - lo) / (1.0 - 2.0 * WEIGHT_MARGIN);
            weight_offset.push(lo - WEIGHT_MARGIN * scale);
            weight_scale.push(scale);
        }
        let d = basis.dimension;
        let mut mean = basis.mean.clone();
        let mut components = basis.components.clone();
        for (component, (&offset, &scale)) in components.chunks_exact_mut(d.max(1)).zip(weight_offset.iter().zip(&weight_scale)) {
            for (m, b) in mean.iter_mut().zip(component.iter_mut()) {
                *m += offset * *b as f64;
                *b = (*b as f64 * scale) as f32;
            }
        }
        let mean = mean.into_iter().map(|m| m as f32 as f64).collect();
        ShapeBasis { basis: PcaBasis { mean, components, ..basis }, weight_offset, weight_scale }
    }

    /// The basis a stage's blend shapes hold: `shapes[0]` the mean, the others the components,
    /// with the weight map of the model that goes with them.
    pub fn from_shapes(shapes: &[Vec<[f32; 3]>], weight_offset: Vec<f64>, weight_scale: Vec<f64>, singular_values: Vec<f64>, energy_kept: f64) -> Result<Self> {
        let Some(first) = shapes.first() else { return Err(Error::invalid("detail blend shapes", "the mesh has no detail blend shapes")) };
        let d = 3 * first.len();
        if let Some(k) = shapes.iter().position(|s| 3 * s.len() != d) {
            return Err(Error::invalid("detail blend shapes", format!("shape {k} has {} offsets, shape 0 has {}", shapes[k].len(), first.len())));
        }
        let k = shapes.len() - 1;
        if weight_offset.len() != k || weight_scale.len() != k || singular_values.len() != k {
            return Err(Error::invalid(
                "detail blend shapes",
                format!("{k} basis shapes, but the model maps {} weights ({} singular values)", weight_offset.len(), singular_values.len()),
            ));
        }
        let mean = first.as_flattened().iter().map(|&x| x as f64).collect();
        let mut components = Vec::with_capacity(k * d);
        shapes[1..].iter().for_each(|s| components.extend_from_slice(s.as_flattened()));
        Ok(ShapeBasis { basis: PcaBasis { dimension: d, mean, components, singular_values, energy_kept }, weight_offset, weight_scale })
    }

    pub fn component_count(&self) -> usize {
        self.basis.component_count()
    }

    /// The blend-shape weights of PCA coefficients `c` (one per component).
    pub fn weights_of(&self, c: &[f64]) -> Vec<f64> {
        c.iter().zip(self.weight_offset.iter().zip(&self.weight_scale)).map(|(&c, (&o, &s))| (c - o) / s).collect()
    }

    /// The rest-space offsets of `n` frames of blend-shape `weights`, frame after frame
    /// (`n x dimension`), as UsdSkel evaluates the shapes: shape 0 plus the weighted others.
    /// Shapes that move few points (a regional basis, dropped offsets) are applied over the points
    /// they move only: shapes that share points form a group, and each group is one matrix
    /// product over its points; a basis of mostly dense shapes is one product over the mesh.
    pub fn reconstruct_all_into(&self, weights: &[Vec<f64>], rows: &mut [f32]) {
        let (d, basis) = (self.basis.dimension, &self.basis);
        let groups = self.point_groups();
        let stored: usize = groups.iter().map(|g| g.points.len() * g.shapes.len()).sum();
        if 2 * 3 * stored >= basis.components.len() {
            return basis.reconstruct_all_into(weights, rows);
        }
        let n = weights.len();
        assert_eq!(rows.len(), n * d, "reconstruct_all_into: {n} rows of {d} values need a buffer of {}", n * d);
        let mean: Vec<f32> = basis.mean.iter().map(|&m| m as f32).collect();
        rows.par_chunks_mut(d.max(1)).for_each(|row| row.copy_from_slice(&mean));
        for group in &groups {
            let values: Vec<usize> = group.points.iter().flat_map(|&v| [3 * v, 3 * v + 1, 3 * v + 2]).collect();
            let shapes = Mat::from_fn(values.len(), group.shapes.len(), |i, k| basis.components[group.shapes[k] * d + values[i]]);
            let w = Mat::from_fn(group.shapes.len(), n, |k, f| weights[f].get(group.shapes[k]).copied().unwrap_or(0.0) as f32);
            let mut out = Mat::<f32>::zeros(values.len(), n);
            matmul(out.as_mut(), Accum::Replace, shapes.as_ref(), w.as_ref(), 1.0, Par::rayon(0));
            rows.par_chunks_mut(d.max(1)).enumerate().for_each(|(f, row)| {
                for (i, &j) in values.iter().enumerate() {
                    row[j] += out[(i, f)];
                }
            });
        }
    }

    /// The components grouped by the points they move: two shapes that move a common point are
    /// in one group (the shapes of one region of a regional basis), with every point any of them
    /// moves.
    fn point_groups(&self) -> Vec<PointGroup> {
        let (d, k) = (self.basis.dimension, self.component_count());
        let moved: Vec<Vec<usize>> = self
            .basis
            .components
            .par_chunks_exact(d.max(1))
            .map(|c| c.chunks_exact(3).enumerate().filter(|(_, o)| o.iter().any(|&x| x != 0.0)).map(|(v, _)| v).collect())
            .collect();
        // Union-find over the shapes, joined through the points they share.
        let mut parent: Vec<usize> = (0..k).collect();
        fn root(parent: &mut [usize], mut x: usize) -> usize {
            while parent[x] != x {
                parent[x] = parent[parent[x]];
                x = parent[x];
            }
            x
        }
        let mut first_at = vec![usize::MAX; d / 3];
        for (c, points) in moved.iter().enumerate() {
            for &v in points {
                if first_at[v] == usize::MAX {
                    first_at[v] = c;
                } else {
                    let (a, b) = (root(&mut parent, first_at[v]), root(&mut parent, c));
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
        let mut by_root: std::collections::BTreeMap<usize, PointGroup> = std::collections::BTreeMap::new();
        for c in 0..k {
            let r = root(&mut parent, c);
            by_root.entry(r).or_insert_with(|| PointGroup { shapes: Vec::new(), points: Vec::new() }).shapes.push(c);
        }
        for group in by_root.values_mut() {
            let mut points: Vec<usize> = group.shapes.iter().flat_map(|&c| moved[c].iter().copied()).collect();
            points.sort_unstable();
            points.dedup();
            group.points = points;
        }
        by_root.into_values().filter(|g| !g.points.is_empty()).collect()
    }

    /// Sets to exactly zero every vertex offset (of shape 0 or a component) shorter than
    /// `tolerance`; returns how many (shape, vertex) offsets are left non-zero.
    pub fn drop_offsets_below(&mut self, tolerance: f64) -> usize {
        let t2 = tolerance * tolerance;
        let mut kept = 0;
        for o in self.basis.mean.chunks_exact_mut(3) {
            if o.iter().map(|x| x * x).sum::<f64>() < t2 {
                o.fill(0.0);
            } else {
                kept += 1;
            }
        }
        for o in self.basis.components.chunks_exact_mut(3) {
            if o.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>() < t2 {
                o.fill(0.0);
            } else {
                kept += 1;
            }
        }
        kept
    }

    /// The blend shapes, shape 0 first, one `Vec` of V offsets each.
    pub fn shapes(&self) -> Vec<Vec<[f32; 3]>> {
        let basis = &self.basis;
        let mut shapes = vec![basis.mean.chunks_exact(3).map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]).collect()];
        shapes.extend(basis.components.chunks_exact(basis.dimension.max(1)).map(|b| b.as_chunks::<3>().0.to_vec()));
        shapes
    }
}
