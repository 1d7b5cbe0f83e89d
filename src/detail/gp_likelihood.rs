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
