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

use faer::Mat;

use crate::detail::pca::PcaBasis;
use crate::error::{Error, Result};
use crate::model::BlendShape;

/// Fraction of the weight range [0, 1] left free below and above the training weights.
pub const WEIGHT_MARGIN: f64 = 0.3;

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
        let mut mean = basis.mean.clone();
        let mut components = basis.components.clone();
        for (component, (&offset, &scale)) in components.iter_mut().zip(weight_offset.iter().zip(&weight_scale)) {
            for (&v, o) in component.points.iter().zip(component.offsets.iter_mut()) {
                for a in 0..3 {
                    mean[3 * v as usize + a] += offset * o[a] as f64;
                    o[a] = (o[a] as f64 * scale) as f32;
                }
            }
        }
        let mean = mean.into_iter().map(|m| m as f32 as f64).collect();
        ShapeBasis { basis: PcaBasis { mean, components, ..basis }, weight_offset, weight_scale }
    }

    /// The basis a stage's blend shapes hold on a mesh of `vertex_count` points: `shapes[0]` the
    /// mean, the others the components, with the weight map of the model that goes with them.
    pub fn from_shapes(shapes: &[BlendShape], vertex_count: usize, weight_offset: Vec<f64>, weight_scale: Vec<f64>, singular_values: Vec<f64>, energy_kept: f64) -> Result<Self> {
        let Some(first) = shapes.first() else { return Err(Error::invalid("detail blend shapes", "the mesh has no detail blend shapes")) };
        if let Some(k) = shapes.iter().position(|s| s.extent() > vertex_count || s.points.len() != s.offsets.len()) {
            return Err(Error::invalid("detail blend shapes", format!("shape {k} moves point {} of a mesh of {vertex_count} points", shapes[k].extent().max(1) - 1)));
        }
        let k = shapes.len() - 1;
        if weight_offset.len() != k || weight_scale.len() != k || singular_values.len() != k {
            return Err(Error::invalid(
                "detail blend shapes",
                format!("{k} basis shapes, but the model maps {} weights ({} singular values)", weight_offset.len(), singular_values.len()),
            ));
        }
        let mean = first.dense(vertex_count).as_flattened().iter().map(|&x| x as f64).collect();
        let basis = PcaBasis { dimension: 3 * vertex_count, mean, components: shapes[1..].to_vec(), singular_values, energy_kept };
        Ok(ShapeBasis { basis, weight_offset, weight_scale })
    }

    pub fn component_count(&self) -> usize {
        self.basis.component_count()
    }

    /// The blend-shape weights of PCA coefficients `c` (one per component).
    pub fn weights_of(&self, c: &[f64]) -> Vec<f64> {
        c.iter().zip(self.weight_offset.iter().zip(&self.weight_scale)).map(|(&c, (&o, &s))| (c - o) / s).collect()
    }

    /// The rest-space offsets of `n` frames of blend-shape `weights`, frame after frame
    /// (`n x dimension`), as UsdSkel evaluates the shapes: shape 0 plus the weighted others
    /// (`PcaBasis::reconstruct_all_into`: the shapes' weights are the coefficients of this form).
    pub fn reconstruct_all_into(&self, weights: &[Vec<f64>], rows: &mut [f32]) {
        self.basis.reconstruct_all_into(weights, rows)
    }

    /// Sets to exactly zero every offset of shape 0 shorter than `tolerance`, and leaves such
    /// offsets out of the components; returns how many (shape, vertex) offsets are left.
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
        kept + self.basis.components.iter_mut().map(|c| c.drop_offsets_below(tolerance)).sum::<usize>()
    }

    /// The blend shapes, shape 0 first.
    pub fn shapes(&self) -> Vec<BlendShape> {
        let mean: Vec<[f32; 3]> = self.basis.mean.chunks_exact(3).map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]).collect();
        std::iter::once(BlendShape::from_dense(&mean)).chain(self.basis.components.iter().cloned()).collect()
    }
}
