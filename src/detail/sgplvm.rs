//! The paper's shared GPLVM with GPDM dynamics (Ek et al.'s SGPLVM as used by Ukita and de Aguiar):
//! one latent point per training frame (dimension 4), shared by two GPs, one to the residual
//! coefficients and one to the joint features, each with its own RBF kernel and noise, and a GPDM
//! prior on the latent trajectory (x_t from x_{t-1} through an RBF + linear kernel). The latent
//! points start at the PCA of the features, the negative log of the product of the likelihoods is
//! minimised by SCG over latent points and all hyper-parameters together, and a GP back-mapping
//! from features to latent points is fitted afterwards so a new frame can be placed in the latent
//! space from its joint motion alone; the placement's variance is carried into the prediction
//! (the residual GP's mean averaged over the uncertain latent point).
//!
//! The residual GP sees the residuals only through the factor of their Gram matrix, so an
//! iteration costs O(n^3) whatever the vertex count.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

use crate::detail::gp::{median_distance, posterior_covariance, posterior_terms, GpRegression, JITTER};
use crate::detail::gp_likelihood::{add_diagonal, gp_negative_log_likelihood, trace, GramTargets};
use crate::detail::kernel::{Linear, Rbf, RbfLinear};
use crate::detail::scg::{scg_minimise, ScgOptions};
use crate::error::{Error, Result};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgplvmOptions {
    pub latent_dimension: usize,
    /// SCG iterations of the joint optimisation (the paper: 100).
    pub iterations: usize,
    /// SCG iterations of the back-mapping's hyper-parameters.
    pub backmap_iterations: usize,
    /// GPDM prior on the latent trajectory.
    pub dynamics: bool,
}

impl Default for SgplvmOptions {
    fn default() -> Self {
        SgplvmOptions { latent_dimension: 4, iterations: 100, backmap_iterations: 100, dynamics: true }
    }
}

/// Which terms of the objective are on (all of them in training; single terms for checking).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SgplvmTerms {
    pub residuals: bool,
    pub features: bool,
    pub dynamics: bool,
}

/// Everything the objective needs besides the parameters.
#[derive(Debug, Clone)]
pub struct SgplvmProblem {
    pub latent_dimension: usize,
    /// Residual outputs through their Gram factor (dimension = 3V).
    pub residuals: GramTargets,
    /// Normalised features, `n x p` (factor = the features themselves, dimension = p).
    pub features: GramTargets,
    /// (previous, next) training-point pairs that are consecutive frames.
    pub transitions: Vec<(usize, usize)>,
    /// Points with no predecessor: they get a unit Gaussian prior instead.
    pub starts: Vec<usize>,
    pub terms: SgplvmTerms,
}

/// Number of hyper-parameters after the latent points: residual RBF + noise (3), feature RBF +
/// noise (3), dynamics RBF + linear + noise (4).
pub const HYPER_PARAMETERS: usize = 10;

/// The fitted model.
#[derive(Debug, Clone, PartialEq)]
pub struct Sgplvm {
    pub latent_dimension: usize,
    /// Latent points of the training frames, `n x q` row-major.
    pub latent: Vec<f64>,
    pub residual_kernel: Rbf,
    pub residual_log_noise: f64,
    pub feature_kernel: Rbf,
    pub feature_log_noise: f64,
    pub dynamics_kernel: RbfLinear,
    pub dynamics_log_noise: f64,
    /// K_Y^-1 C for the kept coefficients, `n x k`.
    pub alpha: Mat<f64>,
    /// K_Y^-1, `n x n`.
    pub k_inverse: Mat<f64>,
    /// Features -> latent point.
    pub backmap: GpRegression,
    /// Objective value at the start and at the end of the optimisation.
    pub objective_start: f64,
    pub objective_end: f64,
}

/// Transition pairs and start points of training frames given by their frame indices: a pair
/// wherever two training frames are consecutive in time.
pub fn transitions_of_frames(frames: &[usize]) -> (Vec<(usize, usize)>, Vec<usize>) {
    let position: std::collections::HashMap<usize, usize> = frames.iter().enumerate().map(|(i, &f)| (f, i)).collect();
    let mut pairs = Vec::new();
    let mut has_previous = vec![false; frames.len()];
    for (i, &f) in frames.iter().enumerate() {
        if let Some(&prev) = f.checked_sub(1).and_then(|p| position.get(&p)) {
            pairs.push((prev, i));
            has_previous[i] = true;
        }
    }
    let starts = (0..frames.len()).filter(|&i| !has_previous[i]).collect();
    (pairs, starts)
}

fn rbf_at(params: &[f64], at: usize) -> Rbf {
    Rbf { log_variance: params[at], log_lengthscale: params[at + 1] }
}

/// Adds one GP term over latent points `x` (kernel `rbf` + noise at `params[at + 2]`) to `value`
/// and the gradients.
fn shared_term(x: &[f64], q: usize, params: &[f64], at: usize, targets: &GramTargets, dx: &mut [f64], dp: &mut [f64]) -> Result<f64> {
    let kernel = rbf_at(params, at);
    let k_rbf = kernel.matrix(x, q);
    let mut k = k_rbf.clone();
    let noise = params[at + 2].exp();
    add_diagonal(&mut k, noise + JITTER * kernel.variance());
    let term = gp_negative_log_likelihood(&k, targets, true)?;
    let g = term.d_kernel.ok_or_else(|| Error::invalid("sgplvm", "missing gradient"))?;
    let [d_var, d_len] = kernel.gradients(x, q, &k_rbf, &g, dx);
    let tr = trace(&g);
    dp[at] += d_var + tr * JITTER * kernel.variance();
    dp[at + 1] += d_len;
    dp[at + 2] += tr * noise;
    Ok(term.value)
}

/// The negative log of the product of the likelihoods and its gradient. Parameters: the latent
/// points (`n x q` row-major), then the HYPER_PARAMETERS log hyper-parameters.
pub fn sgplvm_objective(params: &[f64], problem: &SgplvmProblem) -> Result<(f64, Vec<f64>)> {
    let q = problem.latent_dimension;
    let n = problem.residuals.factor.nrows();
    let nx = n * q;
    if params.len() != nx + HYPER_PARAMETERS || problem.features.factor.nrows() != n {
        return Err(Error::invalid(
            "sgplvm",
            format!("{} parameters for {n} latent points of dimension {q} (expected {})", params.len(), nx + HYPER_PARAMETERS),
        ));
    }
    if let Some(&(a, b)) = problem.transitions.iter().find(|&&(a, b)| a >= n || b >= n) {
        return Err(Error::invalid("sgplvm", format!("transition ({a}, {b}) names a point beyond the {n} latent points")));
    }
    if let Some(&s) = problem.starts.iter().find(|&&s| s >= n) {
        return Err(Error::invalid("sgplvm", format!("start point {s} is beyond the {n} latent points")));
    }
    let (x, hyper) = params.split_at(nx);
    // The three terms are independent: the residual GP on one core, the feature GP and the
    // dynamics on the other (each term's linear algebra runs single-threaded, see scg.rs).
    let residual_term = || -> Result<(f64, Vec<f64>)> {
        let mut gradient = vec![0.0; params.len()];
        let (dx, dp) = gradient.split_at_mut(nx);
        let value = if problem.terms.residuals { shared_term(x, q, hyper, 0, &problem.residuals, dx, dp)? } else { 0.0 };
        Ok((value, gradient))
    };
    let other_terms = || -> Result<(f64, Vec<f64>)> {
        let mut gradient = vec![0.0; params.len()];
        let (dx, dp) = gradient.split_at_mut(nx);
        let mut value = 0.0;
        if problem.terms.features {
            value += shared_term(x, q, hyper, 3, &problem.features, dx, dp)?;
        }
        if problem.terms.dynamics && !problem.transitions.is_empty() {
            value += dynamics_term(x, q, hyper, problem, dx, dp)?;
        }
        Ok((value, gradient))
    };
    let (residual, other) = rayon::join(residual_term, other_terms);
    let (value_a, mut gradient) = residual?;
    let (value_b, gradient_b) = other?;
    for (g, h) in gradient.iter_mut().zip(&gradient_b) {
        *g += h;
    }
    Ok((value_a + value_b, gradient))
}

/// The GPDM prior on the latent trajectory: x_t from x_{t-1} through an RBF + linear kernel, and
/// a unit Gaussian on the points with no predecessor.
fn dynamics_term(x: &[f64], q: usize, hyper: &[f64], problem: &SgplvmProblem, dx: &mut [f64], dp: &mut [f64]) -> Result<f64> {
    let m = problem.transitions.len();
    let x_in: Vec<f64> = problem.transitions.iter().flat_map(|&(a, _)| x[a * q..(a + 1) * q].iter().copied()).collect();
    let x_out = Mat::from_fn(m, q, |i, d| x[problem.transitions[i].1 * q + d]);
    let kernel = RbfLinear { rbf: rbf_at(hyper, 6), linear: Linear { log_variance: hyper[8] } };
    let (k_rbf, k_lin) = kernel.matrices(&x_in, q);
    let mut k = Mat::from_fn(m, m, |i, j| k_rbf[(i, j)] + k_lin[(i, j)]);
    let noise = hyper[9].exp();
    add_diagonal(&mut k, noise + JITTER);
    let term = gp_negative_log_likelihood(&k, &GramTargets { factor: x_out, dimension: q as f64 }, true)?;
    let g = term.d_kernel.ok_or_else(|| Error::invalid("sgplvm", "missing gradient"))?;
    let d_out = term.d_factor.ok_or_else(|| Error::invalid("sgplvm", "missing gradient"))?;
    let mut dx_in = vec![0.0; m * q];
    let [d_var, d_len] = kernel.rbf.gradients(&x_in, q, &k_rbf, &g, &mut dx_in);
    let d_lin = kernel.linear.gradients(&x_in, q, &k_lin, &g, &mut dx_in);
    for (i, &(a, b)) in problem.transitions.iter().enumerate() {
        for d in 0..q {
            dx[a * q + d] += dx_in[i * q + d];
            dx[b * q + d] += d_out[(i, d)];
        }
    }
    dp[6] += d_var;
    dp[7] += d_len;
    dp[8] += d_lin;
    dp[9] += trace(&g) * noise;
    let mut value = term.value;
    for &s in &problem.starts {
        for d in 0..q {
            value += 0.5 * x[s * q + d].powi(2);
            dx[s * q + d] += x[s * q + d];
        }
    }
    Ok(value)
}

/// Latent start: the first `q` principal components of the features, scaled so the first has unit
/// variance (the others keep their relative size, so weak directions start small).
pub fn latent_from_feature_pca(features: &Mat<f64>, q: usize) -> Result<Vec<f64>> {
    let n = features.nrows();
    let p = features.ncols();
    let mean: Vec<f64> = (0..p).map(|k| (0..n).map(|i| features[(i, k)]).sum::<f64>() / n as f64).collect();
    let centred = Mat::from_fn(n, p, |i, k| features[(i, k)] - mean[k]);
    let gram = centred.as_ref() * centred.transpose();
    let eigen = gram
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::invalid("sgplvm", "the PCA of the features did not converge"))?;
    let (u, s) = (eigen.U(), eigen.S().column_vector());
    let top = s[n - 1].max(0.0);
    let unit = if top > 0.0 { (n as f64 / top).sqrt() } else { 1.0 };
    let mut x = vec![0.0; n * q];
    for d in 0..q.min(n) {
        let col = n - 1 - d;
        let scale = s[col].max(0.0).sqrt() * unit;
        for i in 0..n {
            x[i * q + d] = u[(i, col)] * scale;
        }
    }
    Ok(x)
}

fn mean_square(t: &GramTargets) -> f64 {
    let f = &t.factor;
    let mut s = 0.0;
    for j in 0..f.ncols() {
        for i in 0..f.nrows() {
            s += f[(i, j)].powi(2);
        }
    }
    (s / (f.nrows() as f64 * t.dimension)).max(1e-12)
}

impl Sgplvm {
    /// Trains on `n` frames: `features` (`n x p`, normalised), the residuals' Gram factor and
    /// dimension, and the kept coefficients (`n x k`) to predict.
    pub fn train(
        features: &Mat<f64>,
        residuals: &GramTargets,
        coefficients: &Mat<f64>,
        frames: &[usize],
        options: &SgplvmOptions,
    ) -> Result<Self> {
        let n = features.nrows();
        let q = options.latent_dimension;
        if residuals.factor.nrows() != n || coefficients.nrows() != n || frames.len() != n {
            return Err(Error::invalid("sgplvm", "features, residuals and frames differ in their number of frames"));
        }
        if n < 3 || q == 0 {
            return Err(Error::invalid("sgplvm", format!("{n} training frames and latent dimension {q}: at least 3 frames and 1 dimension are needed")));
        }
        let (transitions, starts) = transitions_of_frames(frames);
        let problem = SgplvmProblem {
            latent_dimension: q,
            residuals: residuals.clone(),
            features: GramTargets { factor: features.clone(), dimension: features.ncols() as f64 },
            transitions,
            starts,
            terms: SgplvmTerms { residuals: true, features: true, dynamics: options.dynamics },
        };
        let x0 = latent_from_feature_pca(features, q)?;
        let spread = median_distance(&x0, q);
        let (vy, vz) = (mean_square(&problem.residuals), mean_square(&problem.features));
        let mut start = x0;
        start.extend_from_slice(&[vy.ln(), spread.ln(), (0.01 * vy).ln()]);
        start.extend_from_slice(&[vz.ln(), spread.ln(), (0.01 * vz).ln()]);
        start.extend_from_slice(&[0.0, spread.ln(), (0.1f64).ln(), (0.01f64).ln()]);
        let scg = ScgOptions { iterations: options.iterations, ..ScgOptions::default() };
        let result = scg_minimise(|p| sgplvm_objective(p, &problem).ok(), start, &scg)
            .ok_or_else(|| Error::invalid("sgplvm", "the objective is undefined at the starting point"))?;
        let objective_start = result.trace.first().copied().unwrap_or(f64::NAN);
        let (latent, hyper) = result.x.split_at(n * q);
        let residual_kernel = rbf_at(hyper, 0);
        let (llt, k_inverse) = posterior_covariance(&residual_kernel, latent, q, hyper[2], "sgplvm residual GP")?;
        let alpha = llt.solve(coefficients.as_ref());
        let latent_mat = Mat::from_fn(n, q, |i, d| latent[i * q + d]);
        let feature_rows: Vec<f64> = (0..n).flat_map(|i| (0..features.ncols()).map(move |k| (i, k))).map(|(i, k)| features[(i, k)]).collect();
        let backmap = GpRegression::train(&feature_rows, features.ncols(), &latent_mat, options.backmap_iterations)?;
        Ok(Sgplvm {
            latent_dimension: q,
            latent: latent.to_vec(),
            residual_kernel,
            residual_log_noise: hyper[2],
            feature_kernel: rbf_at(hyper, 3),
            feature_log_noise: hyper[5],
            dynamics_kernel: RbfLinear { rbf: rbf_at(hyper, 6), linear: Linear { log_variance: hyper[8] } },
            dynamics_log_noise: hyper[9],
            alpha,
            k_inverse,
            backmap,
            objective_start,
            objective_end: result.value,
        })
    }

    /// Coefficients at latent point `x` and the residual GP's relative variance there.
    pub fn coefficients_at(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let q = self.latent_dimension;
        let k_star = self.residual_kernel.cross(x, &self.latent, q);
        let (mean, quadratic) = posterior_terms(&k_star, &self.alpha, &self.k_inverse);
        let variance = (self.residual_kernel.variance() - quadratic).max(0.0);
        (mean, (variance / self.residual_kernel.variance()).clamp(0.0, 1.0))
    }

    /// Features -> latent -> coefficients; the relative variance is the larger of the two steps'
    /// (an edit that leaves the trained motion shows up in the back-mapping first). The latent
    /// point is uncertain (the back-mapping's variance), so the coefficients are the residual
    /// GP's mean averaged over it: near the training motion that is the mean at the point, far
    /// from it the prediction returns to the mean residual instead of the residual at whichever
    /// training point the back-mapping falls back to.
    pub fn predict(&self, features: &[f64]) -> (Vec<f64>, f64) {
        let latent = self.backmap.predict(features);
        let v_back = self.backmap.relative_variance(latent.variance);
        let (_, v_y) = self.coefficients_at(&latent.mean);
        let q = self.latent_dimension;
        let k_star = self.residual_kernel.expected_over_input(latent.variance, q).cross(&latent.mean, &self.latent, q);
        let c = (0..self.alpha.ncols()).map(|j| (0..k_star.len()).map(|i| k_star[i] * self.alpha[(i, j)]).sum()).collect();
        (c, v_back.max(v_y))
    }
}
