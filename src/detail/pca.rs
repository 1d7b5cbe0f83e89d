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
    /// error is within 0.25 % of the best, one basis per joint region (chosen by `detail::model`;
    /// `fit_pca` itself refuses it).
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
    /// The region (`fit_regional_pca`) each component belongs to.
    pub component_regions: Vec<usize>,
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

/// The eigendecomposition of a centred block's Gram matrix, largest eigenvalue first.
struct GramEigen {
    /// Eigenvalues, decreasing, clamped at 0.
    values: Vec<f64>,
    /// `n x n`, column k the eigenvector of `values[k]`.
    vectors: Mat<f64>,
    /// Eigenvalues above the numerical floor.
    rank: usize,
}

/// The eigendecomposition of `gram`, the Gram matrix of a centred block.
fn gram_eigen(gram: &Mat<f64>) -> Result<GramEigen> {
    let n = gram.nrows();
    let eigen = gram
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::invalid("PCA", "the eigendecomposition of the Gram matrix did not converge"))?;
    let (u, s) = (eigen.U(), eigen.S().column_vector());
    // faer sorts eigenvalues increasing; walk them from the largest.
    let values: Vec<f64> = (0..n).rev().map(|i| s[i].max(0.0)).collect();
    let vectors = Mat::from_fn(n, n, |i, k| u[(i, n - 1 - k)]);
    let floor = values[0] * 1e-12;
    let rank = values.iter().take_while(|&&l| l > floor && l > 0.0).count();
    Ok(GramEigen { values, vectors, rank })
}

/// How many of `eigen`'s components `size` keeps.
fn kept_count(eigen: &GramEigen, size: BasisSize) -> Result<usize> {
    match size {
        BasisSize::Predicted => Err(Error::usage("a predicted basis size is chosen by the detail model, not by the PCA")),
        BasisSize::Count(0) => Err(Error::usage("a detail basis needs at least 1 component")),
        BasisSize::Count(k) => Ok(k.min(eigen.rank)),
        BasisSize::Energy(fraction) => {
            if !(0.0..=1.0).contains(&fraction) {
                return Err(Error::usage(format!("basis energy {fraction} is not between 0 and 1")));
            }
            let total: f64 = eigen.values.iter().sum();
            let (mut sum, mut k) = (0.0, 0);
            while k < eigen.rank && sum < fraction * total {
                sum += eigen.values[k];
                k += 1;
            }
            Ok(k)
        }
    }
}

/// PCA of the rows of `y`.
pub fn fit_pca(y: MatRef<'_, f64>, size: BasisSize) -> Result<PcaFit> {
    let every: Vec<usize> = (0..y.ncols() / 3).collect();
    fit_regional_pca(y, &[every], &[size])
}

/// PCA of the rows of `y` (3 values per vertex) in which each region of vertices has a basis of
/// its own, of `sizes[r]` components: a component moves the vertices of one region only, so a
/// motion local to a region (a skirt's swing) costs its region's vertices, not the mesh's. The
/// components of all regions are orthonormal together (disjoint supports) and ordered by
/// singular value; one region holding every vertex is the plain PCA. Every vertex must be in
/// exactly one region.
pub fn fit_regional_pca(y: MatRef<'_, f64>, regions: &[Vec<usize>], sizes: &[BasisSize]) -> Result<PcaFit> {
    let (n, d) = (y.nrows(), y.ncols());
    if n < 2 || d == 0 {
        return Err(Error::invalid("PCA", format!("a {n} x {d} matrix has no principal components")));
    }
    if regions.len() != sizes.len() || regions.iter().map(|r| 3 * r.len()).sum::<usize>() != d {
        return Err(Error::invalid("PCA", format!("{} regions of {} vertices with {} sizes for {} vertices", regions.len(), regions.iter().map(|r| r.len()).sum::<usize>(), sizes.len(), d / 3)));
    }
    let mean: Vec<f64> = (0..d).map(|j| y.col(j).iter().sum::<f64>() / n as f64).collect();
    let centred = Mat::from_fn(n, d, |i, j| y[(i, j)] - mean[j]);
    // Each region's block of columns and its Gram matrix; the regions partition the columns, so
    // the whole matrix's Gram is their sum.
    let blocks: Vec<(Vec<usize>, Option<Mat<f64>>)> = regions
        .iter()
        .map(|region| {
            let columns: Vec<usize> = region.iter().flat_map(|&v| [3 * v, 3 * v + 1, 3 * v + 2]).collect();
            let block = (regions.len() > 1).then(|| Mat::from_fn(n, columns.len(), |i, j| centred[(i, columns[j])]));
            (columns, block)
        })
        .collect();
    let grams: Vec<Mat<f64>> = blocks
        .iter()
        .map(|(_, block)| {
            let b = block.as_ref().map_or(centred.as_ref(), |b| b.as_ref());
            b * b.transpose()
        })
        .collect();
    let whole_gram = grams.iter().skip(1).fold(grams[0].clone(), |sum, g| sum + g);
    let whole = gram_eigen(&whole_gram)?;
    let total: f64 = whole.values.iter().sum();
    // (singular value, region, component over the region's values, coefficients over the rows)
    let mut found: Vec<(f64, usize, Vec<f32>, Vec<f64>)> = Vec::new();
    for (r, ((columns, block), &size)) in blocks.iter().zip(sizes).enumerate() {
        let block_ref = block.as_ref().map_or(centred.as_ref(), |b| b.as_ref());
        let eigen = if block.is_some() { gram_eigen(&grams[r])? } else { GramEigen { values: whole.values.clone(), vectors: whole.vectors.clone(), rank: whole.rank } };
        let kept = kept_count(&eigen, size)?;
        if kept == 0 {
            continue;
        }
        // b_k = Yc^T u_k / sqrt(l_k), all k at once: (U_k / sqrt(L_k))^T Yc; coefficients sqrt(l_k) u_k.
        let scaled = Mat::from_fn(n, kept, |i, k| eigen.vectors[(i, k)] / eigen.values[k].sqrt());
        let components = scaled.transpose() * block_ref;
        for k in 0..kept {
            let coefficients = (0..n).map(|i| eigen.vectors[(i, k)] * eigen.values[k].sqrt()).collect();
            found.push((eigen.values[k].sqrt(), r, (0..columns.len()).map(|j| components[(k, j)] as f32).collect(), coefficients));
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    let kept = found.len();
    let mut components = vec![0.0f32; kept * d];
    for (k, (_, r, values, _)) in found.iter().enumerate() {
        for (j, &v) in regions[*r].iter().enumerate() {
            components[k * d + 3 * v..k * d + 3 * v + 3].copy_from_slice(&values[3 * j..3 * j + 3]);
        }
    }
    let coefficients = Mat::from_fn(n, kept, |i, k| found[k].3[i]);
    let gram_factor = Mat::from_fn(n, whole.rank, |i, k| whole.vectors[(i, k)] * whole.values[k].sqrt());
    let energy_kept = if total > 0.0 { found.iter().map(|f| f.0 * f.0).sum::<f64>() / total } else { 1.0 };
    Ok(PcaFit {
        basis: PcaBasis { dimension: d, mean, components, singular_values: found.iter().map(|f| f.0).collect(), energy_kept },
        coefficients,
        gram_factor,
        component_regions: found.iter().map(|f| f.1).collect(),
    })
}
