//! The negative log marginal likelihood of a GP with `D` independent outputs that share one
//! covariance matrix, evaluated from a factor `C` of the outputs' Gram matrix (`C C^T = Y Y^T`,
//! `C` is `n x r` with `r <= n`). With `D = 3V` outputs this is what makes an iteration O(n^3)
//! rather than O(n^2 D): `Y` itself never appears.
//!
//!   L = D/2 log|K| + 1/2 tr(K^-1 C C^T) + n D/2 log(2 pi)
//!   dL/dK = D/2 K^-1 - 1/2 (K^-1 C)(K^-1 C)^T,   dL/dC = K^-1 C

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};

use crate::error::{Error, Result};

/// Outputs of a GP seen only through their Gram factor.
#[derive(Debug, Clone)]
pub struct GramTargets {
    /// `n x r` with `factor * factor^T = Y Y^T`.
    pub factor: Mat<f64>,
    /// Number of output dimensions `D` of `Y` (not `r`).
    pub dimension: f64,
}

impl GramTargets {
    /// The targets of outputs `y` (`n x D`, centred as the model needs): `y` itself when it has
    /// at most `n` columns, else an `n x rank` factor of `y y^T` (its eigenvectors scaled by the
    /// square roots of the eigenvalues). The likelihood sees `y` only through `y y^T`, so both
    /// give the same value and gradients; the factor makes each evaluation O(n^3) instead of
    /// O(n^2 D), which is what a GP on thousands of coefficients spent its training on.
    pub fn of_outputs(y: &Mat<f64>) -> Result<Self> {
        let (n, d) = (y.nrows(), y.ncols());
        if d <= n {
            return Ok(GramTargets { factor: y.clone(), dimension: d as f64 });
        }
        let gram = y * y.transpose();
        let eigen = gram
            .self_adjoint_eigen(Side::Lower)
            .map_err(|_| Error::invalid("GP likelihood", "the eigendecomposition of the outputs' Gram matrix did not converge"))?;
        let (u, s) = (eigen.U(), eigen.S().column_vector());
        let largest = (0..n).map(|i| s[i]).fold(0.0, f64::max);
        let kept: Vec<usize> = (0..n).filter(|&i| s[i] > largest * 1e-14).collect();
        let factor = Mat::from_fn(n, kept.len(), |i, k| u[(i, kept[k])] * s[kept[k]].sqrt());
        Ok(GramTargets { factor, dimension: d as f64 })
    }
}

/// The value and, on request, the derivatives of the term.
pub struct GpTerm {
    pub value: f64,
    /// dL/dK (`n x n`), when gradients were asked for.
    pub d_kernel: Option<Mat<f64>>,
    /// dL/dC = K^-1 C (`n x r`), when gradients were asked for.
    pub d_factor: Option<Mat<f64>>,
}

/// Cholesky factor of `k`, or an error when it is not positive definite.
pub fn cholesky(k: &Mat<f64>, context: &str) -> Result<faer::linalg::solvers::Llt<f64>> {
    k.llt(Side::Lower)
        .map_err(|_| Error::invalid(context, "covariance matrix is not positive definite"))
}

/// log|K| from its Cholesky factor.
pub fn log_determinant(llt: &faer::linalg::solvers::Llt<f64>) -> f64 {
    let l = llt.L();
    (0..l.nrows()).map(|i| 2.0 * l[(i, i)].ln()).sum()
}

/// Evaluates the term for the full covariance `k` (noise included).
pub fn gp_negative_log_likelihood(k: &Mat<f64>, targets: &GramTargets, gradients: bool) -> Result<GpTerm> {
    let n = k.nrows();
    let llt = cholesky(k, "GP likelihood")?;
    let alpha = llt.solve(targets.factor.as_ref());
    let mut trace = 0.0;
    for j in 0..alpha.ncols() {
        for i in 0..n {
            trace += alpha[(i, j)] * targets.factor[(i, j)];
        }
    }
    let d = targets.dimension;
    let value = 0.5 * d * log_determinant(&llt)
        + 0.5 * trace
        + 0.5 * n as f64 * d * (2.0 * std::f64::consts::PI).ln();
    if !value.is_finite() {
        return Err(Error::invalid("GP likelihood", "the likelihood is not finite"));
    }
    if !gradients {
        return Ok(GpTerm { value, d_kernel: None, d_factor: None });
    }
    let mut g = llt.inverse();
    let outer = alpha.as_ref() * alpha.transpose();
    for j in 0..n {
        for i in 0..n {
            g[(i, j)] = 0.5 * d * g[(i, j)] - 0.5 * outer[(i, j)];
        }
    }
    Ok(GpTerm { value, d_kernel: Some(g), d_factor: Some(alpha) })
}

/// Adds `value` to the diagonal of `k`.
pub fn add_diagonal(k: &mut Mat<f64>, value: f64) {
    for i in 0..k.nrows() {
        k[(i, i)] += value;
    }
}

/// Sum of the diagonal of `g` (dL/d of a noise variance added to the diagonal).
pub fn trace(g: &Mat<f64>) -> f64 {
    (0..g.nrows()).map(|i| g[(i, i)]).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gram_factor_of_wide_outputs_gives_the_same_likelihood_and_gradients() {
        // 6 points, 40 outputs: the factor has at most 6 columns.
        let (n, d) = (6, 40);
        let y = Mat::from_fn(n, d, |i, j| ((i * 7 + j * 3) as f64 * 0.37).sin() + 0.1 * j as f64 / d as f64);
        let mut k = Mat::from_fn(n, n, |i, j| (-((i as f64 - j as f64).powi(2)) / 4.0).exp());
        add_diagonal(&mut k, 0.05);
        let direct = gp_negative_log_likelihood(&k, &GramTargets { factor: y.clone(), dimension: d as f64 }, true).unwrap();
        let compressed_targets = GramTargets::of_outputs(&y).unwrap();
        assert!(compressed_targets.factor.ncols() <= n);
        let compressed = gp_negative_log_likelihood(&k, &compressed_targets, true).unwrap();
        assert!((direct.value - compressed.value).abs() < 1e-9 * direct.value.abs(), "{} vs {}", direct.value, compressed.value);
        let (a, b) = (direct.d_kernel.unwrap(), compressed.d_kernel.unwrap());
        let worst = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| (a[(i, j)] - b[(i, j)]).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-9, "dL/dK differs by {worst}");
        // Narrow outputs are kept as they are.
        let narrow = Mat::from_fn(n, 3, |i, j| (i + j) as f64);
        assert_eq!(GramTargets::of_outputs(&narrow).unwrap().factor, narrow);
    }
}
