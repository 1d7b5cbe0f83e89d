//! Ridge regression from features to coefficients, the ridge chosen from a grid by exact
//! leave-one-out error (the hat-matrix shortcut, so no refits).

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, Side};

use crate::error::{Error, Result};

#[derive(Debug, Clone, PartialEq)]
pub struct Ridge {
    pub input_mean: Vec<f64>,
    pub output_mean: Vec<f64>,
    /// `p x r`: outputs = output_mean + (z - input_mean)^T weights.
    pub weights: Mat<f64>,
    /// (Zc^T Zc + lambda I)^-1, `p x p`, for the leverage of a new point.
    pub gram_inverse: Mat<f64>,
    pub lambda: f64,
    /// Largest leverage of a training point: beyond it a prediction extrapolates.
    pub max_training_leverage: f64,
}

/// Ridge values tried, relative to the mean diagonal of Zc^T Zc.
const RIDGE_GRID: [f64; 9] = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0];

impl Ridge {
    /// Fits `outputs` (`n x r`) from `inputs` (`n x p` row-major), picking lambda by leave-one-out.
    pub fn train(inputs: &[f64], p: usize, outputs: &Mat<f64>) -> Result<Self> {
        let (n, r) = (outputs.nrows(), outputs.ncols());
        if p == 0 || inputs.len() != n * p || n < 2 {
            return Err(Error::invalid("ridge regression", format!("{} input values for {n} rows of dimension {p}", inputs.len())));
        }
        let input_mean: Vec<f64> = (0..p).map(|k| (0..n).map(|i| inputs[i * p + k]).sum::<f64>() / n as f64).collect();
        let output_mean: Vec<f64> = (0..r).map(|j| (0..n).map(|i| outputs[(i, j)]).sum::<f64>() / n as f64).collect();
        let z = Mat::from_fn(n, p, |i, k| inputs[i * p + k] - input_mean[k]);
        let c = Mat::from_fn(n, r, |i, j| outputs[(i, j)] - output_mean[j]);
        let zz = z.transpose() * z.as_ref();
        let zc = z.transpose() * c.as_ref();
        let scale = ((0..p).map(|k| zz[(k, k)]).sum::<f64>() / p as f64).max(1e-300);
        let mut best: Option<(f64, Ridge)> = None;
        for relative in RIDGE_GRID {
            let lambda = relative * scale;
            let mut a = zz.clone();
            for k in 0..p {
                a[(k, k)] += lambda;
            }
            let Ok(llt) = a.llt(Side::Lower) else { continue };
            let weights = llt.solve(zc.as_ref());
            let gram_inverse = llt.inverse();
            let fitted = z.as_ref() * weights.as_ref();
            let hz = z.as_ref() * gram_inverse.as_ref();
            let mut loo = 0.0;
            let mut max_leverage = 0.0f64;
            for i in 0..n {
                let h: f64 = (0..p).map(|k| hz[(i, k)] * z[(i, k)]).sum();
                max_leverage = max_leverage.max(h);
                let shrink = (1.0 - h).max(1e-9);
                for j in 0..r {
                    loo += ((c[(i, j)] - fitted[(i, j)]) / shrink).powi(2);
                }
            }
            if best.as_ref().is_none_or(|(e, _)| loo < *e) {
                let model = Ridge {
                    input_mean: input_mean.clone(),
                    output_mean: output_mean.clone(),
                    weights,
                    gram_inverse,
                    lambda,
                    max_training_leverage: max_leverage,
                };
                best = Some((loo, model));
            }
        }
        best.map(|(_, m)| m).ok_or_else(|| Error::invalid("ridge regression", "no ridge value gave a solvable system"))
    }

    /// Outputs at `z` and the relative variance: 0 while the leverage stays within the training
    /// range, rising towards 1 as the point moves beyond it. Beyond that range the point is first
    /// pulled back along its line from the training mean to the largest training leverage: a
    /// linear map extrapolated without bound turns a motion the model never saw into an offset
    /// many times larger than any it was trained on.
    pub fn predict(&self, z: &[f64]) -> (Vec<f64>, f64) {
        let p = self.input_mean.len();
        let mut zc: Vec<f64> = (0..p).map(|k| z[k] - self.input_mean[k]).collect();
        let mut h = 0.0;
        for j in 0..p {
            h += zc[j] * (0..p).map(|k| self.gram_inverse[(k, j)] * zc[k]).sum::<f64>();
        }
        let excess = if h > self.max_training_leverage { (h - self.max_training_leverage) / h } else { 0.0 };
        if excess > 0.0 {
            let pull = (self.max_training_leverage / h).sqrt();
            zc.iter_mut().for_each(|x| *x *= pull);
        }
        let out = (0..self.weights.ncols())
            .map(|j| self.output_mean[j] + (0..p).map(|k| zc[k] * self.weights[(k, j)]).sum::<f64>())
            .collect();
        (out, excess)
    }
}
