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
#[derive(Clone)]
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

/// Each region's Gram matrix of the rows of `y` (3 values per vertex; not centred), `n x n`: all a
/// PCA of any subset of the rows needs but the components themselves (a subset's centred Gram is
/// its double-centred block), so that the validation splits cost O(n^3) per region, not O(n^2 D).
pub struct RegionGrams {
    grams: Vec<Mat<f64>>,
    /// The values (3 per vertex) of each region, in the columns of `y`.
    columns: Vec<Vec<usize>>,
    rows: usize,
    dimension: usize,
}

/// A PCA of some rows (the training rows of a validation split) held as coefficients only, with the
/// coefficients of other rows (the test rows) in its basis: what validating a regressor needs.
pub struct SplitPca {
    /// Coefficients of the training rows, `train x k`.
    pub coefficients: Mat<f64>,
    /// `train x r`, the training rows' `PcaFit::gram_factor`.
    pub gram_factor: Mat<f64>,
    pub component_regions: Vec<usize>,
    /// Per test row, its coefficients on the `k` components (its values less the training mean).
    pub test_coefficients: Vec<Vec<f64>>,
    /// Per region, the test rows' squared distance to the training mean, summed.
    pub test_base: Vec<f64>,
    pub dimension: usize,
}

/// What a regressor is trained against: the training rows' PCA coefficients (`n x k`) and the
/// factor of their residuals' Gram matrix (`n x r`) over `dimension` values.
pub struct TrainingTargets<'a> {
    pub coefficients: &'a Mat<f64>,
    pub gram_factor: &'a Mat<f64>,
    pub dimension: usize,
}

impl PcaFit {
    pub fn targets(&self) -> TrainingTargets<'_> {
        TrainingTargets { coefficients: &self.coefficients, gram_factor: &self.gram_factor, dimension: self.basis.dimension }
    }
}

impl SplitPca {
    pub fn targets(&self) -> TrainingTargets<'_> {
        TrainingTargets { coefficients: &self.coefficients, gram_factor: &self.gram_factor, dimension: self.dimension }
    }
}

/// The kept components of every region, largest singular value first: (singular value, region,
/// the eigenvector's index in the region's `GramEigen`).
fn chosen_components(eigens: &[GramEigen], sizes: &[BasisSize]) -> Result<Vec<(f64, usize, usize)>> {
    let mut found = Vec::new();
    for (r, (eigen, &size)) in eigens.iter().zip(sizes).enumerate() {
        for k in 0..kept_count(eigen, size)? {
            found.push((eigen.values[k].sqrt(), r, k));
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(found)
}

/// `gram[rows, rows]` double-centred: the Gram matrix of those rows less their mean.
fn centred_gram(gram: &Mat<f64>, rows: &[usize]) -> Mat<f64> {
    let t = rows.len();
    let sub = Mat::from_fn(t, t, |i, j| gram[(rows[i], rows[j])]);
    let row_mean: Vec<f64> = (0..t).map(|i| (0..t).map(|j| sub[(i, j)]).sum::<f64>() / t as f64).collect();
    let all_mean = row_mean.iter().sum::<f64>() / t as f64;
    Mat::from_fn(t, t, |i, j| sub[(i, j)] - row_mean[i] - row_mean[j] + all_mean)
}

impl RegionGrams {
    /// Every vertex must be in exactly one region.
    pub fn new(y: MatRef<'_, f64>, regions: &[Vec<usize>]) -> Result<Self> {
        let (n, d) = (y.nrows(), y.ncols());
        if n < 2 || d == 0 {
            return Err(Error::invalid("PCA", format!("a {n} x {d} matrix has no principal components")));
        }
        if regions.iter().map(|r| 3 * r.len()).sum::<usize>() != d {
            return Err(Error::invalid("PCA", format!("{} regions of {} vertices for {} vertices", regions.len(), regions.iter().map(|r| r.len()).sum::<usize>(), d / 3)));
        }
        let columns: Vec<Vec<usize>> = regions.iter().map(|r| r.iter().flat_map(|&v| [3 * v, 3 * v + 1, 3 * v + 2]).collect()).collect();
        // One region's block at a time: never a second copy of the whole matrix.
        let grams = columns
            .iter()
            .map(|cols| {
                let block = Mat::from_fn(n, cols.len(), |i, j| y[(i, cols[j])]);
                &block * block.transpose()
            })
            .collect();
        Ok(RegionGrams { grams, columns, rows: n, dimension: d })
    }

    pub fn region_count(&self) -> usize {
        self.grams.len()
    }

    /// The eigendecompositions of `rows`' centred Gram matrices, per region and of their sum (the
    /// whole matrix's: the regions partition the columns).
    fn eigens(&self, rows: &[usize]) -> Result<(Vec<GramEigen>, GramEigen)> {
        let centred: Vec<Mat<f64>> = self.grams.iter().map(|g| centred_gram(g, rows)).collect();
        let whole = gram_eigen(&centred.iter().skip(1).fold(centred[0].clone(), |sum, g| sum + g))?;
        let regions = if centred.len() == 1 { vec![whole.clone()] } else { centred.iter().map(gram_eigen).collect::<Result<_>>()? };
        Ok((regions, whole))
    }

    /// The PCA of rows `train` with `sizes[r]` components per region, and rows `test` projected
    /// onto it, from the Gram matrices alone.
    pub fn split(&self, train: &[usize], test: &[usize], sizes: &[BasisSize]) -> Result<SplitPca> {
        if train.len() < 2 || sizes.len() != self.grams.len() {
            return Err(Error::invalid("PCA", format!("{} training rows with {} sizes for {} regions", train.len(), sizes.len(), self.grams.len())));
        }
        let (eigens, whole) = self.eigens(train)?;
        let found = chosen_components(&eigens, sizes)?;
        let t = train.len() as f64;
        // (y_i - m).(y_s - m) = G_is - mean_j G_js - mean_j G_ij + mean_jk G_jk, i in train, s in test.
        let mut test_coefficients = vec![vec![0.0; found.len()]; test.len()];
        let mut test_base = vec![0.0; self.grams.len()];
        for (r, gram) in self.grams.iter().enumerate() {
            let row_mean: Vec<f64> = train.iter().map(|&i| train.iter().map(|&j| gram[(i, j)]).sum::<f64>() / t).collect();
            let all_mean = row_mean.iter().sum::<f64>() / t;
            let mut cross = Mat::zeros(train.len(), test.len());
            for (s_index, &s) in test.iter().enumerate() {
                let test_mean = train.iter().map(|&j| gram[(j, s)]).sum::<f64>() / t;
                test_base[r] += gram[(s, s)] - 2.0 * test_mean + all_mean;
                for (i_index, (&i, m)) in train.iter().zip(&row_mean).enumerate() {
                    cross[(i_index, s_index)] = gram[(i, s)] - test_mean - m + all_mean;
                }
            }
            let own: Vec<usize> = (0..found.len()).filter(|&k| found[k].1 == r && found[k].0 > 0.0).collect();
            if own.is_empty() {
                continue;
            }
            // a_k(s) = u_k . cross_s / sigma_k for the region's components, as one product.
            let scaled = Mat::from_fn(train.len(), own.len(), |i, c| eigens[r].vectors[(i, found[own[c]].2)] / found[own[c]].0);
            let projected = scaled.transpose() * &cross;
            for (s_index, row) in test_coefficients.iter_mut().enumerate() {
                for (c, &k) in own.iter().enumerate() {
                    row[k] = projected[(c, s_index)];
                }
            }
        }
        Ok(SplitPca {
            coefficients: Mat::from_fn(train.len(), found.len(), |i, k| eigens[found[k].1].vectors[(i, found[k].2)] * found[k].0),
            gram_factor: Mat::from_fn(train.len(), whole.rank, |i, k| whole.vectors[(i, k)] * whole.values[k].sqrt()),
            component_regions: found.iter().map(|f| f.1).collect(),
            test_coefficients,
            test_base,
            dimension: self.dimension,
        })
    }

    /// The PCA of every row of `y` (the matrix these Grams are of): `fit_regional_pca`.
    pub fn fit(&self, y: MatRef<'_, f64>, sizes: &[BasisSize]) -> Result<PcaFit> {
        let (n, d) = (self.rows, self.dimension);
        if y.nrows() != n || y.ncols() != d || sizes.len() != self.grams.len() {
            return Err(Error::invalid("PCA", format!("{} regions with {} sizes, a {} x {} matrix for Grams of {n} x {d}", self.grams.len(), sizes.len(), y.nrows(), y.ncols())));
        }
        let all: Vec<usize> = (0..n).collect();
        let (eigens, whole) = self.eigens(&all)?;
        let found = chosen_components(&eigens, sizes)?;
        let mean: Vec<f64> = (0..d).map(|j| y.col(j).iter().sum::<f64>() / n as f64).collect();
        // b_k = Yc^T u_k / sqrt(l_k), a region's components at once: (U_k / sqrt(L_k))^T Yc.
        let mut components = vec![0.0f32; found.len() * d];
        for (r, cols) in self.columns.iter().enumerate() {
            let own: Vec<usize> = (0..found.len()).filter(|&k| found[k].1 == r).collect();
            if own.is_empty() {
                continue;
            }
            let block = Mat::from_fn(n, cols.len(), |i, j| y[(i, cols[j])] - mean[cols[j]]);
            let scaled = Mat::from_fn(n, own.len(), |i, c| eigens[r].vectors[(i, found[own[c]].2)] / found[own[c]].0);
            let values = scaled.transpose() * &block;
            for (c, &k) in own.iter().enumerate() {
                for (j, &col) in cols.iter().enumerate() {
                    components[k * d + col] = values[(c, j)] as f32;
                }
            }
        }
        let total: f64 = whole.values.iter().sum();
        let energy_kept = if total > 0.0 { found.iter().map(|f| f.0 * f.0).sum::<f64>() / total } else { 1.0 };
        Ok(PcaFit {
            basis: PcaBasis { dimension: d, mean, components, singular_values: found.iter().map(|f| f.0).collect(), energy_kept },
            coefficients: Mat::from_fn(n, found.len(), |i, k| eigens[found[k].1].vectors[(i, found[k].2)] * found[k].0),
            gram_factor: Mat::from_fn(n, whole.rank, |i, k| whole.vectors[(i, k)] * whole.values[k].sqrt()),
            component_regions: found.iter().map(|f| f.1).collect(),
        })
    }
}

/// PCA of the rows of `y` (3 values per vertex) in which each region of vertices has a basis of
/// its own, of `sizes[r]` components: a component moves the vertices of one region only, so a
/// motion local to a region (a skirt's swing) costs its region's vertices, not the mesh's. The
/// components of all regions are orthonormal together (disjoint supports) and ordered by
/// singular value; one region holding every vertex is the plain PCA. Every vertex must be in
/// exactly one region.
pub fn fit_regional_pca(y: MatRef<'_, f64>, regions: &[Vec<usize>], sizes: &[BasisSize]) -> Result<PcaFit> {
    if regions.len() != sizes.len() {
        return Err(Error::invalid("PCA", format!("{} regions with {} sizes", regions.len(), sizes.len())));
    }
    RegionGrams::new(y, regions)?.fit(y, sizes)
}
