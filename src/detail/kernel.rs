//! Covariance functions over row-major point sets (`n` points of dimension `q`, point `i` at
//! `x[i*q..(i+1)*q]`), with analytic gradients. Hyper-parameters live in log space so that an
//! unconstrained optimiser keeps them positive.
//!
//! Gradients are contracted with `dL/dK` (an `n x n` matrix the likelihood supplies) instead of
//! forming the `n x n x q` tensor `dK/dX`: that keeps a gradient evaluation O(n^2 q).

//!
//! The loops over matrix entries are the detail training's own hot code (faer's products and
//! factorisations are the rest): each is compiled for baseline x86-64 and for AVX2 + FMA, the
//! second chosen at run time where the CPU has it (`cpu::multiversion`).

use faer::{Mat, MatRef};
use rayon::prelude::*;

use crate::cpu::multiversion;

#[inline(always)]
fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
}

multiversion! {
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
}

multiversion! {
    /// The RBF matrix over the points of `x` from `Rbf::scales`.
    fn rbf_matrix(variance: f64, half_inv_l2: f64, x: &[f64], q: usize) -> Mat<f64> {
        let n = x.len() / q;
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
}

multiversion! {
    /// The RBF matrix of squared distances `d2`, column after column as faer stores it.
    fn rbf_of_distances(variance: f64, half_inv_l2: f64, d2: &Mat<f64>) -> Mat<f64> {
        let mut k = Mat::<f64>::zeros(d2.nrows(), d2.ncols());
        for j in 0..d2.ncols() {
            for i in 0..d2.nrows() {
                k[(i, j)] = rbf_value(variance, half_inv_l2, d2[(i, j)]);
            }
        }
        k
    }
}

multiversion! {
    /// The RBF values of one point `a` against every point of `x`.
    fn rbf_cross(variance: f64, half_inv_l2: f64, a: &[f64], x: &[f64], q: usize) -> Vec<f64> {
        let mut out = Vec::with_capacity(x.len() / q);
        for xj in x.chunks_exact(q) {
            out.push(rbf_value(variance, half_inv_l2, squared_distance(a, xj)));
        }
        out
    }
}

multiversion! {
    /// sum g.k and sum g.k.d2 over every entry (the RBF's hyper-parameter gradients before scaling).
    fn rbf_hyper_sums(d2: &Mat<f64>, k: &Mat<f64>, g: &Mat<f64>) -> [f64; 2] {
        let (mut d_var, mut d_len) = (0.0, 0.0);
        for j in 0..k.ncols() {
            for i in 0..k.nrows() {
                let gk = g[(i, j)] * k[(i, j)];
                d_var += gk;
                d_len += gk * d2[(i, j)];
            }
        }
        [d_var, d_len]
    }
}

multiversion! {
    /// Adds the RBF's dL/dx to `dx` (`Rbf::gradients`).
    fn rbf_input_gradients(x: &[f64], q: usize, k: &Mat<f64>, g: &Mat<f64>, inv_l2: f64, dx: &mut [f64]) -> () {
        let n = x.len() / q;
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
    }
}

multiversion! {
    /// Adds the linear kernel's dL/dx to `dx` and returns sum g.k (`Linear::gradients`).
    fn linear_gradients(x: &[f64], q: usize, k: &Mat<f64>, g: &Mat<f64>, c: f64, dx: &mut [f64]) -> f64 {
        let n = x.len() / q;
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

/// Squared-exponential kernel k(a, b) = s^2 exp(-|a - b|^2 / (2 l^2)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rbf {
    /// log s^2.
    pub log_variance: f64,
    /// log l.
    pub log_lengthscale: f64,
}

/// s^2 exp(-d2 / (2 l^2)), from the constants `Rbf::scales` gives once per matrix.
#[inline(always)]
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
        let (variance, half_inv_l2) = self.scales();
        rbf_matrix(variance, half_inv_l2, x, q)
    }

    /// The `n x n` matrix over points whose `squared_distances` are `d2`.
    pub fn matrix_of_distances(&self, d2: &Mat<f64>) -> Mat<f64> {
        let (variance, half_inv_l2) = self.scales();
        rbf_of_distances(variance, half_inv_l2, d2)
    }

    /// [dL/dlog s^2, dL/dlog l] for `g = dL/dK`, with `k` this kernel's matrix over points whose
    /// squared distances are `d2` (dK/dlog s^2 = K, dK/dlog l = K d2 / l^2).
    pub fn hyper_gradients(&self, d2: &Mat<f64>, k: &Mat<f64>, g: &Mat<f64>) -> [f64; 2] {
        let inv_l2 = (-2.0 * self.log_lengthscale).exp();
        let [d_var, d_len] = rbf_hyper_sums(d2, k, g);
        [d_var, d_len * inv_l2]
    }

    /// The values k(a_i, x_j) for one point `a` against every point of `x`.
    pub fn cross(&self, a: &[f64], x: &[f64], q: usize) -> Vec<f64> {
        let (variance, half_inv_l2) = self.scales();
        rbf_cross(variance, half_inv_l2, a, x, q)
    }

    /// Given `k` (this kernel's matrix over `x`) and `g = dL/dK` (symmetric), adds dL/dx to `dx`
    /// and returns [dL/dlog s^2, dL/dlog l].
    pub fn gradients(&self, x: &[f64], q: usize, k: &Mat<f64>, g: &Mat<f64>, dx: &mut [f64]) -> [f64; 2] {
        let inv_l2 = (-2.0 * self.log_lengthscale).exp();
        rbf_input_gradients(x, q, k, g, inv_l2, dx);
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
        linear_gradients(x, q, k, g, self.variance(), dx)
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
