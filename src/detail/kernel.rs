//! Covariance functions over row-major point sets (`n` points of dimension `q`, point `i` at
//! `x[i*q..(i+1)*q]`), with analytic gradients. Hyper-parameters live in log space so that an
//! unconstrained optimiser keeps them positive.
//!
//! Gradients are contracted with `dL/dK` (an `n x n` matrix the likelihood supplies) instead of
//! forming the `n x n x q` tensor `dK/dX`: that keeps a gradient evaluation O(n^2 q).

use faer::{Mat, MatRef};
use rayon::prelude::*;

fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
}

/// |x_i - x_j|^2 for every pair of the points of `x` (dimension `q`). A GP over fixed inputs
/// computes them once: each hyper-parameter evaluation then costs O(n^2), not O(n^2 q).
pub fn squared_distances(x: &[f64], q: usize) -> Mat<f64> {
    let n = x.len() / q;
    let mut d2 = Mat::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..i {
            let d = squared_distance(&x[i * q..(i + 1) * q], &x[j * q..(j + 1) * q]);
            d2[(i, j)] = d;
            d2[(j, i)] = d;
        }
    }
    d2
}

/// Squared-exponential kernel k(a, b) = s^2 exp(-|a - b|^2 / (2 l^2)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rbf {
    /// log s^2.
    pub log_variance: f64,
    /// log l.
    pub log_lengthscale: f64,
}

/// s^2 exp(-d2 / (2 l^2)), from the constants `Rbf::scales` gives once per matrix.
fn rbf_value(variance: f64, half_inv_l2: f64, d2: f64) -> f64 {
    variance * (-half_inv_l2 * d2).exp()
}

impl Rbf {
    pub fn new(variance: f64, lengthscale: f64) -> Self {
        Rbf { log_variance: variance.ln(), log_lengthscale: lengthscale.ln() }
    }

    pub fn variance(&self) -> f64 {
        self.log_variance.exp()
    }

    pub fn lengthscale(&self) -> f64 {
        self.log_lengthscale.exp()
    }

    /// The kernel averaged over an uncertain first argument: E[k(a, b)] for a ~ N(m, v I) in `q`
    /// dimensions is again an RBF in m, with l^2 + v for l^2 and s^2 (l^2 / (l^2 + v))^(q/2) for s^2
    /// (Girard et al. 2003). A GP's mean at an uncertain input uses it in place of k.
    pub fn expected_over_input(&self, input_variance: f64, q: usize) -> Rbf {
        let l2 = self.lengthscale().powi(2);
        let widened = l2 + input_variance.max(0.0);
        Rbf {
            log_variance: self.log_variance + 0.5 * q as f64 * (l2 / widened).ln(),
            log_lengthscale: 0.5 * widened.ln(),
        }
    }

    /// (s^2, 1 / (2 l^2)): k(a, b) = s^2 exp(-|a - b|^2 / (2 l^2)), taken once per matrix.
    fn scales(&self) -> (f64, f64) {
        (self.variance(), 0.5 * (-2.0 * self.log_lengthscale).exp())
    }

    /// k(a, b) for one pair.
    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        let (variance, half_inv_l2) = self.scales();
        rbf_value(variance, half_inv_l2, squared_distance(a, b))
    }

    /// The `m x n` matrix k(a_i, x_j) between the points of `a` and of `x` (dimension `q`), rows in
    /// parallel: a batch prediction's cross-covariances.
    pub fn cross_matrix(&self, a: &[f64], x: &[f64], q: usize) -> Mat<f64> {
        let (m, n) = (a.len() / q, x.len() / q);
        let rows: Vec<Vec<f64>> = a.par_chunks_exact(q).map(|ai| self.cross(ai, x, q)).collect();
        Mat::from_fn(m, n, |i, j| rows[i][j])
    }

    /// The `n x n` matrix over the points of `x` (dimension `q`).
    pub fn matrix(&self, x: &[f64], q: usize) -> Mat<f64> {
        let n = x.len() / q;
        let (variance, half_inv_l2) = self.scales();
        let mut k = Mat::<f64>::zeros(n, n);
        for i in 0..n {
            k[(i, i)] = variance;
            for j in 0..i {
                let v = rbf_value(variance, half_inv_l2, squared_distance(&x[i * q..(i + 1) * q], &x[j * q..(j + 1) * q]));
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
        }
        k
    }

    /// The `n x n` matrix over points whose `squared_distances` are `d2`.
    pub fn matrix_of_distances(&self, d2: &Mat<f64>) -> Mat<f64> {
        let (variance, half_inv_l2) = self.scales();
        Mat::from_fn(d2.nrows(), d2.ncols(), |i, j| rbf_value(variance, half_inv_l2, d2[(i, j)]))
    }

    /// [dL/dlog s^2, dL/dlog l] for `g = dL/dK`, with `k` this kernel's matrix over points whose
    /// squared distances are `d2` (dK/dlog s^2 = K, dK/dlog l = K d2 / l^2).
    pub fn hyper_gradients(&self, d2: &Mat<f64>, k: &Mat<f64>, g: &Mat<f64>) -> [f64; 2] {
        let inv_l2 = (-2.0 * self.log_lengthscale).exp();
        let (mut d_var, mut d_len) = (0.0, 0.0);
        for j in 0..k.ncols() {
            for i in 0..k.nrows() {
                let gk = g[(i, j)] * k[(i, j)];
                d_var += gk;
                d_len += gk * d2[(i, j)];
            }
        }
        [d_var, d_len * inv_l2]
    }

    /// The values k(a_i, x_j) for one point `a` against every point of `x`.
    pub fn cross(&self, a: &[f64], x: &[f64], q: usize) -> Vec<f64> {
        let (variance, half_inv_l2) = self.scales();
        x.chunks_exact(q).map(|xj| rbf_value(variance, half_inv_l2, squared_distance(a, xj))).collect()
    }

    /// Given `k` (this kernel's matrix over `x`) and `g = dL/dK` (symmetric), adds dL/dx to `dx`
    /// and returns [dL/dlog s^2, dL/dlog l].
    pub fn gradients(&self, x: &[f64], q: usize, k: &Mat<f64>, g: &Mat<f64>, dx: &mut [f64]) -> [f64; 2] {
        let n = x.len() / q;
        let inv_l2 = (-2.0 * self.log_lengthscale).exp();
        for i in 0..n {
            let xi = &x[i * q..(i + 1) * q];
            for j in 0..n {
                if j == i {
                    continue;
                }
                let xj = &x[j * q..(j + 1) * q];
                // dK_ij/dx_i = -K_ij (x_i - x_j) / l^2, and K_ji is the same entry.
                let c = -(g[(i, j)] + g[(j, i)]) * k[(i, j)] * inv_l2;
                for d in 0..q {
                    dx[i * q + d] += c * (xi[d] - xj[d]);
                }
            }
        }
        self.hyper_gradients(&squared_distances(x, q), k, g)
    }
}

/// Linear kernel k(a, b) = c a.b, the part of the GPDM dynamics kernel that lets a trajectory
/// extrapolate smoothly instead of falling back to the mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    /// log c.
    pub log_variance: f64,
}

impl Linear {
    pub fn variance(&self) -> f64 {
        self.log_variance.exp()
    }

    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        self.variance() * a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>()
    }

    /// c X X^T, one matrix product.
    pub fn matrix(&self, x: &[f64], q: usize) -> Mat<f64> {
        let n = x.len() / q;
        let points = MatRef::from_row_major_slice(x, n, q);
        let mut k = points * points.transpose();
        k *= faer::Scale(self.variance());
        k
    }

    /// Adds dL/dx to `dx` for `g = dL/dK` and returns dL/dlog c.
    pub fn gradients(&self, x: &[f64], q: usize, k: &Mat<f64>, g: &Mat<f64>, dx: &mut [f64]) -> f64 {
        let n = x.len() / q;
        let c = self.variance();
        let mut d_var = 0.0;
        for i in 0..n {
            for j in 0..n {
                d_var += g[(i, j)] * k[(i, j)];
                // dK_ij/dx_i = c x_j and dK_ji/dx_i = c x_j.
                let s = (g[(i, j)] + g[(j, i)]) * c;
                for d in 0..q {
                    dx[i * q + d] += s * x[j * q + d];
                }
            }
        }
        d_var
    }
}

/// The GPDM dynamics kernel: RBF plus linear, over the previous latent point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RbfLinear {
    pub rbf: Rbf,
    pub linear: Linear,
}

impl RbfLinear {
    pub fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        self.rbf.eval(a, b) + self.linear.eval(a, b)
    }

    /// The two parts' matrices separately (the gradients need each one).
    pub fn matrices(&self, x: &[f64], q: usize) -> (Mat<f64>, Mat<f64>) {
        (self.rbf.matrix(x, q), self.linear.matrix(x, q))
    }
}
