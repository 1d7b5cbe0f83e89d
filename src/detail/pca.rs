//! PCA of a residual matrix `Y` (`n` frames x `D` values) through the `n x n` Gram matrix of the
//! centred rows, never the `D x D` covariance: with D = 3V in the tens of thousands and n in the
//! hundreds, the Gram eigendecomposition is the cheap side of the SVD.
//!
//! With Yc = Y - mean and Yc Yc^T = U L U^T, the basis vectors are b_k = Yc^T u_k / sqrt(l_k)
//! (orthonormal, the blend shapes) and the coefficients are Yc b_k = sqrt(l_k) u_k.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::model::BlendShape;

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
    /// The `k` orthonormal components, each over the points it moves only (a regional component:
    /// its region's), in f32: the precision of the blend shapes they become, and the stage's
    /// sparse form, so that no `k x dimension` array is held from the PCA to the writer.
    pub components: Vec<BlendShape>,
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

/// Points of a group whose shapes `reconstruct_all_into` gathers into one dense block at a time:
/// bounds the block (points x 3 x (shapes + frames) floats) whatever the group's size.
const RECONSTRUCT_POINTS: usize = 4096;

/// Components that move the same points, and those points (increasing).
struct PointGroup {
    components: Vec<usize>,
    points: Vec<u32>,
}

impl PcaBasis {
    pub fn component_count(&self) -> usize {
        self.singular_values.len()
    }

    /// Coefficients of one row `y` (`dimension` values).
    pub fn project(&self, y: &[f64]) -> Vec<f64> {
        self.components
            .iter()
            .map(|b| {
                b.points.iter().zip(&b.offsets).map(|(&v, o)| (0..3).map(|a| o[a] as f64 * (y[3 * v as usize + a] - self.mean[3 * v as usize + a])).sum::<f64>()).sum()
            })
            .collect()
    }

    /// Writes into `rows` (`n x dimension`, one row after the other) the rows that `n` coefficient
    /// vectors stand for (mean + coefficients x components), in f32: the bake's hot path.
    /// Components that share points form a group (the components of one region of a regional
    /// basis), and each group is one matrix product over its points, a block of points at a time
    /// (so that a dense basis needs no second copy of itself).
    ///
    /// Inputs: `coefficients` n vectors (missing trailing ones are 0), `rows` n x dimension.
    pub fn reconstruct_all_into(&self, coefficients: &[Vec<f64>], rows: &mut [f32]) {
        let (d, n) = (self.dimension, coefficients.len());
        assert_eq!(rows.len(), n * d, "reconstruct_all_into: {n} rows of {d} values need a buffer of {}", n * d);
        let mean: Vec<f32> = self.mean.iter().map(|&m| m as f32).collect();
        rows.par_chunks_mut(d.max(1)).for_each(|row| row.copy_from_slice(&mean));
        if n == 0 {
            return;
        }
        // A group's points numbered inside the group, to place each component's offsets in its block.
        let mut local = vec![0u32; d / 3];
        for group in self.point_groups() {
            for (i, &v) in group.points.iter().enumerate() {
                local[v as usize] = i as u32;
            }
            let w = Mat::from_fn(group.components.len(), n, |k, f| coefficients[f].get(group.components[k]).copied().unwrap_or(0.0) as f32);
            for (block_index, block) in group.points.chunks(RECONSTRUCT_POINTS).enumerate() {
                let (first, last, at) = (block[0], block[block.len() - 1], block_index * RECONSTRUCT_POINTS);
                let mut shapes = Mat::<f32>::zeros(3 * block.len(), group.components.len());
                for (c, &k) in group.components.iter().enumerate() {
                    let b = &self.components[k];
                    let (lo, hi) = (b.points.partition_point(|&p| p < first), b.points.partition_point(|&p| p <= last));
                    for (&v, o) in b.points[lo..hi].iter().zip(&b.offsets[lo..hi]) {
                        let i = local[v as usize] as usize - at;
                        for a in 0..3 {
                            shapes[(3 * i + a, c)] = o[a];
                        }
                    }
                }
                let mut out = Mat::<f32>::zeros(3 * block.len(), n);
                matmul(out.as_mut(), Accum::Replace, shapes.as_ref(), w.as_ref(), 1.0, Par::rayon(0));
                rows.par_chunks_mut(d.max(1)).enumerate().for_each(|(f, row)| {
                    for (i, &v) in block.iter().enumerate() {
                        for a in 0..3 {
                            row[3 * v as usize + a] += out[(3 * i + a, f)];
                        }
                    }
                });
            }
        }
    }

    /// The components grouped by the points they move: two components that move a common point
    /// are in one group, with every point any of them moves.
    fn point_groups(&self) -> Vec<PointGroup> {
        let k = self.components.len();
        // Union-find over the components, joined through the points they share.
        let mut parent: Vec<usize> = (0..k).collect();
        fn root(parent: &mut [usize], mut x: usize) -> usize {
            while parent[x] != x {
                parent[x] = parent[parent[x]];
                x = parent[x];
            }
            x
        }
        let mut first_at = vec![usize::MAX; self.dimension / 3];
        for (c, b) in self.components.iter().enumerate() {
            for &v in &b.points {
                let v = v as usize;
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
            by_root.entry(r).or_insert_with(|| PointGroup { components: Vec::new(), points: Vec::new() }).components.push(c);
        }
        for group in by_root.values_mut() {
            let mut points: Vec<u32> = group.components.iter().flat_map(|&c| self.components[c].points.iter().copied()).collect();
            points.sort_unstable();
            points.dedup();
            group.points = points;
        }
        by_root.into_values().filter(|g| !g.points.is_empty()).collect()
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

/// An element of a residual matrix: f32 where the matrix is held (its values come from f32
/// positions, so f64 would double the largest array of the detail fit and add no precision), f64
/// in the sums, one region's block at a time.
pub trait Residual: Copy + Into<f64> {}
impl Residual for f32 {}
impl Residual for f64 {}

/// PCA of the rows of `y`.
pub fn fit_pca<T: Residual>(y: MatRef<'_, T>, size: BasisSize) -> Result<PcaFit> {
    let every: Vec<usize> = (0..y.ncols() / 3).collect();
    fit_regional_pca(y, &[every], &[size])
}

/// Columns of a region converted to f64 at once (a multiple of 3: whole points): 400 training
/// frames make such a block 13 MB.
const BLOCK_COLUMNS: usize = 4095;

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
    pub fn new<T: Residual>(y: MatRef<'_, T>, regions: &[Vec<usize>]) -> Result<Self> {
        let (n, d) = (y.nrows(), y.ncols());
        if n < 2 || d == 0 {
            return Err(Error::invalid("PCA", format!("a {n} x {d} matrix has no principal components")));
        }
        if regions.iter().map(|r| 3 * r.len()).sum::<usize>() != d {
            return Err(Error::invalid("PCA", format!("{} regions of {} vertices for {} vertices", regions.len(), regions.iter().map(|r| r.len()).sum::<usize>(), d / 3)));
        }
        let columns: Vec<Vec<usize>> = regions.iter().map(|r| r.iter().flat_map(|&v| [3 * v, 3 * v + 1, 3 * v + 2]).collect()).collect();
        // A few thousand columns of one region at a time, in f64: never a second copy of the
        // matrix, nor of a region (a large one is a third of the mesh).
        let grams = columns
            .iter()
            .map(|cols| {
                let mut gram = Mat::<f64>::zeros(n, n);
                for chunk in cols.chunks(BLOCK_COLUMNS) {
                    let block = Mat::from_fn(n, chunk.len(), |i, j| y[(i, chunk[j])].into());
                    matmul(gram.as_mut(), Accum::Add, block.as_ref(), block.transpose(), 1.0, Par::rayon(0));
                }
                gram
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
    pub fn fit<T: Residual>(&self, y: MatRef<'_, T>, sizes: &[BasisSize]) -> Result<PcaFit> {
        let (n, d) = (self.rows, self.dimension);
        if y.nrows() != n || y.ncols() != d || sizes.len() != self.grams.len() {
            return Err(Error::invalid("PCA", format!("{} regions with {} sizes, a {} x {} matrix for Grams of {n} x {d}", self.grams.len(), sizes.len(), y.nrows(), y.ncols())));
        }
        let all: Vec<usize> = (0..n).collect();
        let (eigens, whole) = self.eigens(&all)?;
        let found = chosen_components(&eigens, sizes)?;
        let mean: Vec<f64> = (0..d).map(|j| y.col(j).iter().map(|&v| v.into()).sum::<f64>() / n as f64).collect();
        // b_k = Yc^T u_k / sqrt(l_k), a region's components at once: (U_k / sqrt(L_k))^T Yc.
        // Each component over its region's points only: the blend shape it becomes.
        let mut components = vec![BlendShape::default(); found.len()];
        for (r, cols) in self.columns.iter().enumerate() {
            let own: Vec<usize> = (0..found.len()).filter(|&k| found[k].1 == r).collect();
            if own.is_empty() {
                continue;
            }
            let scaled = Mat::from_fn(n, own.len(), |i, c| eigens[r].vectors[(i, found[own[c]].2)] / found[own[c]].0);
            let mut values = Mat::<f64>::zeros(own.len(), cols.len());
            for (index, chunk) in cols.chunks(BLOCK_COLUMNS).enumerate() {
                let block = Mat::from_fn(n, chunk.len(), |i, j| y[(i, chunk[j])].into() - mean[chunk[j]]);
                let part = values.as_mut().subcols_mut(index * BLOCK_COLUMNS, chunk.len());
                matmul(part, Accum::Replace, scaled.transpose(), block.as_ref(), 1.0, Par::rayon(0));
            }
            let points: Vec<u32> = cols.iter().step_by(3).map(|&col| (col / 3) as u32).collect();
            for (c, &k) in own.iter().enumerate() {
                let offsets: Vec<[f32; 3]> = (0..points.len()).map(|i| [0, 1, 2].map(|a| values[(c, 3 * i + a)] as f32)).collect();
                components[k] = BlendShape::from_points(&points, &offsets);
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
pub fn fit_regional_pca<T: Residual>(y: MatRef<'_, T>, regions: &[Vec<usize>], sizes: &[BasisSize]) -> Result<PcaFit> {
    if regions.len() != sizes.len() {
        return Err(Error::invalid("PCA", format!("{} regions with {} sizes", regions.len(), sizes.len())));
    }
    RegionGrams::new(y, regions)?.fit(y, sizes)
}
