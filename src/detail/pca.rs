//! PCA of a residual matrix `Y` (`n` frames x `D` values) through the `n x n` Gram matrix of the
//! centred rows, never the `D x D` covariance: with D = 3V in the tens of thousands and n in the
//! hundreds, the Gram eigendecomposition is the cheap side of the SVD.
//!
//! With Yc = Y - mean and Yc Yc^T = U L U^T, the basis vectors are b_k = Yc^T u_k / sqrt(l_k)
//! (orthonormal, the blend shapes) and the coefficients are Yc b_k = sqrt(l_k) u_k.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rayon::prelude::*;

use crate::error::{Error, Result};

/// How many basis vectors to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BasisSize {
    /// As many as the regressor predicts on held-out training frames: the fewest whose held-out
    /// error is within 1 % of the best (chosen by `detail::model`; `fit_pca` itself refuses it).
    Predicted,
    /// The fewest vectors whose eigenvalues carry at least this fraction of the energy (0..=1).
    Energy(f64),
    /// Exactly this many (fewer when the data has lower rank).
    Count(usize),
}

impl Default for BasisSize {
    fn default() -> Self {
        BasisSize::Predicted
    }
}

/// The kept basis: offsets = mean + sum_k c_k b_k.
#[derive(Debug, Clone, PartialEq)]
pub struct PcaBasis {
    pub dimension: usize,
    pub mean: Vec<f64>,
    /// `k x dimension` row-major, orthonormal rows, in f32: the precision of the blend shapes they
    /// become, half the bytes in a stage, and twice the speed in the bake's matrix product.
    pub components: Vec<f32>,
    /// Singular values of the centred data for the kept components, decreasing.
    pub singular_values: Vec<f64>,
    /// Fraction of the energy the kept components carry.
    pub energy_kept: f64,
}

/// A fitted PCA together with what training needs of the data.
#[derive(Debug, Clone)]
pub struct PcaFit {
    pub basis: PcaBasis,
    /// Coefficients of the fitted rows, `n x k`.
    pub coefficients: Mat<f64>,
    /// `n x r` with `gram_factor gram_factor^T = Yc Yc^T` exactly (every non-zero eigenvalue, so
    /// a likelihood over it is the likelihood over the full residual matrix).
    pub gram_factor: Mat<f64>,
}

impl PcaBasis {
    pub fn component_count(&self) -> usize {
        self.singular_values.len()
    }

    /// Coefficients of one row `y` (`dimension` values).
    pub fn project(&self, y: &[f64]) -> Vec<f64> {
        let d = self.dimension;
        self.components
            .chunks_exact(d)
            .map(|b| b.iter().zip(y.iter().zip(&self.mean)).map(|(&bk, (yk, mk))| bk as f64 * (yk - mk)).sum())
            .collect()
    }

    /// Writes into `rows` (`n x dimension`, one row after the other) the rows that `n` coefficient
    /// vectors stand for (mean + coefficients x components), in f32: the bake's hot path, one
    /// matrix product accumulated onto the mean in place. Row-major `k x d` components are
    /// column-major `d x k`, and the rows are the columns of a column-major `d x n`: no copies.
    pub fn reconstruct_all_into(&self, coefficients: &[Vec<f64>], rows: &mut [f32]) {
        let (k, d, n) = (self.component_count(), self.dimension, coefficients.len());
        assert_eq!(rows.len(), n * d, "reconstruct_all_into: {n} rows of {d} values need a buffer of {}", n * d);
        let mean: Vec<f32> = self.mean.iter().map(|&m| m as f32).collect();
        rows.par_chunks_mut(d.max(1)).for_each(|row| row.copy_from_slice(&mean));
        if k > 0 && n > 0 {
            let components = MatRef::from_column_major_slice(&self.components, d, k);
            let c = Mat::from_fn(k, n, |i, f| coefficients[f].get(i).copied().unwrap_or(0.0) as f32);
            let out = MatMut::from_column_major_slice_mut(rows, d, n);
            matmul(out, Accum::Add, components, c.as_ref(), 1.0, Par::rayon(0));
        }
    }
}

/// PCA of the rows of `y`.
pub fn fit_pca(y: MatRef<'_, f64>, size: BasisSize) -> Result<PcaFit> {
    let (n, d) = (y.nrows(), y.ncols());
    if n < 2 || d == 0 {
        return Err(Error::invalid("PCA", format!("a {n} x {d} matrix has no principal components")));
    }
    let mean: Vec<f64> = (0..d).map(|j| y.col(j).iter().sum::<f64>() / n as f64).collect();
    let centred = Mat::from_fn(n, d, |i, j| y[(i, j)] - mean[j]);
    let gram = centred.as_ref() * centred.transpose();
    let eigen = gram
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::invalid("PCA", "the eigendecomposition of the Gram matrix did not converge"))?;
    let (u, s) = (eigen.U(), eigen.S().column_vector());
    // faer sorts eigenvalues increasing; walk them from the largest.
    let order: Vec<usize> = (0..n).rev().collect();
    let values: Vec<f64> = order.iter().map(|&i| s[i].max(0.0)).collect();
    let total: f64 = values.iter().sum();
    let floor = values[0] * 1e-12;
    let rank = values.iter().take_while(|&&l| l > floor && l > 0.0).count();
    let kept = match size {
        BasisSize::Predicted => return Err(Error::usage("a predicted basis size is chosen by the detail model, not by the PCA")),
        BasisSize::Count(0) => return Err(Error::usage("a detail basis needs at least 1 component")),
        BasisSize::Count(k) => k.min(rank),
        BasisSize::Energy(fraction) => {
            if !(0.0..=1.0).contains(&fraction) {
                return Err(Error::usage(format!("basis energy {fraction} is not between 0 and 1")));
            }
            let mut sum = 0.0;
            let mut k = 0;
            while k < rank && sum < fraction * total {
                sum += values[k];
                k += 1;
            }
            k
        }
    };
    let gram_factor = Mat::from_fn(n, rank, |i, k| u[(i, order[k])] * values[k].sqrt());
    let coefficients = Mat::from_fn(n, kept, |i, k| gram_factor[(i, k)]);
    // b_k = Yc^T u_k / sqrt(l_k), all k at once: (U_k / sqrt(L_k))^T Yc.
    let scaled = Mat::from_fn(n, kept, |i, k| u[(i, order[k])] / values[k].sqrt());
    let components_mat = scaled.transpose() * centred.as_ref();
    let mut components = Vec::with_capacity(kept * d);
    for k in 0..kept {
        components.extend((0..d).map(|j| components_mat[(k, j)] as f32));
    }
    let energy_kept = if total > 0.0 { values[..kept].iter().sum::<f64>() / total } else { 1.0 };
    let singular_values = values[..kept].iter().map(|l| l.sqrt()).collect();
    Ok(PcaFit { basis: PcaBasis { dimension: d, mean, components, singular_values, energy_kept }, coefficients, gram_factor })
}
