//! GP regression from inputs to several outputs that share one RBF kernel, hyper-parameters by
//! maximum marginal likelihood (SCG). Used straight from joint features to residual coefficients
//! (the `gp` model) and as the sgplvm's back-mapping from features to latent points.

use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Mat, MatRef};

use crate::detail::gp_likelihood::{add_diagonal, cholesky, gp_negative_log_likelihood, trace, GramTargets};
use crate::detail::kernel::{squared_distances, Rbf};
use crate::detail::scg::{scg_minimise, ScgOptions};
use crate::error::{Error, Result};

/// A fitted GP regression: everything prediction needs. `k_inverse` is not stored in model files:
/// it is a function of the kernel, the noise and the inputs (`covariance_inverse`), recomputed on
/// load in milliseconds, and it would be the largest part of a stage's payload (n^2 values).
#[derive(Debug, Clone, PartialEq)]
pub struct GpRegression {
    pub kernel: Rbf,
    /// log of the output noise variance.
    pub log_noise: f64,
    pub input_dim: usize,
    /// Training inputs, `n x input_dim` row-major.
    pub inputs: Vec<f64>,
    /// Output mean removed before fitting (`r`).
    pub output_mean: Vec<f64>,
    /// K^-1 (Y - mean), `n x r`.
    pub alpha: Mat<f64>,
    /// K^-1 (noise included), `n x n`, for the predictive variance.
    pub k_inverse: Mat<f64>,
}

/// Mean and variance of one prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct GpPrediction {
    pub mean: Vec<f64>,
    /// Variance of the latent function (noise excluded), the same for every output.
    pub variance: f64,
}

/// The two products of a GP posterior at one point: k*^T alpha (one value per output) and
/// k*^T K^-1 k*. Columns of an owned faer matrix are contiguous, so both are plain dot products.
pub fn posterior_terms(k_star: &[f64], alpha: &Mat<f64>, k_inverse: &Mat<f64>) -> (Vec<f64>, f64) {
    // Four partial sums let the compiler vectorise the reduction (prediction runs per frame).
    let dot = |a: &[f64], b: &[f64]| {
        let mut acc = [0.0f64; 4];
        let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
        let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(p, q)| p * q).sum();
        for (x, y) in ca.zip(cb) {
            for k in 0..4 {
                acc[k] += x[k] * y[k];
            }
        }
        acc.iter().sum::<f64>() + tail
    };
    let weighted = (0..alpha.ncols()).map(|j| dot(k_star, alpha.col_as_slice(j))).collect();
    let quadratic = (0..k_inverse.ncols()).map(|j| k_star[j] * dot(k_star, k_inverse.col_as_slice(j))).sum();
    (weighted, quadratic)
}

/// Relative jitter on the diagonal: keeps K positive definite when the noise goes to zero.
pub const JITTER: f64 = 1e-8;

/// The posterior's covariance factor (K + (noise + jitter) I)^-1 at `points` (`n x q` row-major),
/// with the factorisation it came from.
pub fn posterior_covariance(kernel: &Rbf, points: &[f64], q: usize, log_noise: f64, context: &str) -> Result<(faer::linalg::solvers::Llt<f64>, Mat<f64>)> {
    let mut k = kernel.matrix(points, q);
    add_diagonal(&mut k, log_noise.exp() + JITTER * kernel.variance());
    let llt = cholesky(&k, context)?;
    let inverse = llt.inverse();
    Ok((llt, inverse))
}

/// Median distance between input points: a scale-free first guess for the lengthscale.
pub fn median_distance(x: &[f64], q: usize) -> f64 {
    let n = x.len() / q;
    let mut d = Vec::with_capacity(n * n.saturating_sub(1) / 2);
    // Subsample the pairs of long sequences: the median needs few.
    let stride = (n / 200).max(1);
    for i in (0..n).step_by(stride) {
        for j in (0..i).step_by(stride) {
            let s: f64 = (0..q).map(|k| (x[i * q + k] - x[j * q + k]).powi(2)).sum();
            d.push(s.sqrt());
        }
    }
    d.sort_by(|a, b| a.total_cmp(b));
    let m = d.get(d.len() / 2).copied().unwrap_or(1.0);
    if m > 0.0 && m.is_finite() {
        m
    } else {
        1.0
    }
}

/// The regression's objective over [log s^2, log l, log noise]: value and gradient, for inputs
/// whose pairwise `squared_distances` are `d2`.
pub fn gp_objective(params: &[f64], d2: &Mat<f64>, targets: &GramTargets) -> Result<(f64, Vec<f64>)> {
    let kernel = Rbf { log_variance: params[0], log_lengthscale: params[1] };
    let k_rbf = kernel.matrix_of_distances(d2);
    let mut k = k_rbf.clone();
    let noise = params[2].exp();
    add_diagonal(&mut k, noise + JITTER * kernel.variance());
    let term = gp_negative_log_likelihood(&k, targets, true)?;
    let g = term.d_kernel.ok_or_else(|| Error::invalid("GP", "missing gradient"))?;
    let [d_var, d_len] = kernel.hyper_gradients(d2, &k_rbf, &g);
    // The jitter scales with the variance, so it belongs to d/dlog s^2 too.
    let d_var = d_var + trace(&g) * JITTER * kernel.variance();
    Ok((term.value, vec![d_var, d_len, trace(&g) * noise]))
}

/// The objective with one length-scale per input dimension (automatic relevance determination)
/// over [log s^2, log l_1 .. log l_q, log noise]: value and gradient at `inputs` (`n x q`
/// row-major). dK_ij/dlog l_d = K_ij (a_id - a_jd)^2 with a = x / l, so with W = dL/dK o K the
/// length-scale gradients are 2 sum_i (w_i a_id^2 - a_id (W a)_id), w the row sums of W: one
/// n x n by n x q product instead of q matrices of distances.
pub fn gp_relevance_objective(params: &[f64], inputs: &[f64], q: usize, targets: &GramTargets) -> Result<(f64, Vec<f64>)> {
    let n = inputs.len() / q;
    let scaled: Vec<f64> = inputs.chunks_exact(q).flat_map(|row| row.iter().zip(&params[1..=q]).map(|(x, l)| x * (-l).exp())).collect();
    let kernel = Rbf { log_variance: params[0], log_lengthscale: 0.0 };
    let k_rbf = kernel.matrix_of_distances(&squared_distances(&scaled, q));
    let mut k = k_rbf.clone();
    let noise = params[q + 1].exp();
    add_diagonal(&mut k, noise + JITTER * kernel.variance());
    let term = gp_negative_log_likelihood(&k, targets, true)?;
    let g = term.d_kernel.ok_or_else(|| Error::invalid("GP", "missing gradient"))?;
    let w = Mat::from_fn(n, n, |i, j| g[(i, j)] * k_rbf[(i, j)]);
    let row_sums: Vec<f64> = (0..n).map(|i| (0..n).map(|j| w[(i, j)]).sum()).collect();
    let a = MatRef::from_row_major_slice(&scaled, n, q);
    let wa = &w * a;
    let mut gradient = Vec::with_capacity(q + 2);
    // The jitter scales with the variance, so it belongs to d/dlog s^2 too.
    gradient.push(row_sums.iter().sum::<f64>() + trace(&g) * JITTER * kernel.variance());
    gradient.extend((0..q).map(|d| 2.0 * (0..n).map(|i| row_sums[i] * a[(i, d)] * a[(i, d)] - a[(i, d)] * wa[(i, d)]).sum::<f64>()));
    gradient.push(trace(&g) * noise);
    Ok((term.value, gradient))
}

impl GpRegression {
    /// `train` with one length-scale per input dimension (automatic relevance determination),
    /// refined by `iterations` more of SCG from the shared length-scale `train` finds. Returns the
    /// regression over the inputs divided by their length-scales (its own length-scale is 1) and
    /// the `q` length-scales: a caller divides new inputs by them, or folds them into the
    /// normalisation that made the inputs, so that the stored model stays an isotropic GP.
    /// A joint that does not move a region's residual gets a long length-scale and drops out of
    /// the distance, instead of diluting it among a hundred dimensions.
    pub fn train_with_relevance(inputs: &[f64], q: usize, outputs: &Mat<f64>, iterations: usize) -> Result<(Self, Vec<f64>)> {
        let shared = Self::train(inputs, q, outputs, iterations)?;
        let n = outputs.nrows();
        let centred = Mat::from_fn(n, outputs.ncols(), |i, j| outputs[(i, j)] - shared.output_mean[j]);
        let targets = GramTargets::of_outputs(&centred)?;
        let mut start = vec![shared.kernel.log_variance];
        start.extend(std::iter::repeat_n(shared.kernel.log_lengthscale, q));
        start.push(shared.log_noise);
        let options = ScgOptions { iterations, ..ScgOptions::default() };
        // The start is the shared fit's optimum, so the objective is defined there.
        let x = scg_minimise(|p| gp_relevance_objective(p, inputs, q, &targets).ok(), start.clone(), &options).map_or(start, |r| r.x);
        let lengthscales: Vec<f64> = x[1..=q].iter().map(|l| l.exp()).collect();
        let scaled: Vec<f64> = inputs.chunks_exact(q).flat_map(|row| row.iter().zip(&lengthscales).map(|(v, l)| v / l)).collect();
        let gp = Self::from_parameters(&scaled, q, &centred, shared.output_mean, &[x[0], 0.0, x[q + 1]])?;
        Ok((gp, lengthscales))
    }

    /// Fits the GP to `outputs` (`n x r`) at `inputs` (`n x q` row-major), `iterations` of SCG on
    /// the marginal likelihood from a data-driven start.
    pub fn train(inputs: &[f64], q: usize, outputs: &Mat<f64>, iterations: usize) -> Result<Self> {
        let n = outputs.nrows();
        if q == 0 || inputs.len() != n * q {
            return Err(Error::invalid("GP regression", format!("{} input values for {n} points of dimension {q}", inputs.len())));
        }
        if n < 2 {
            return Err(Error::invalid("GP regression", "at least 2 training points are needed"));
        }
        let r = outputs.ncols();
        let output_mean: Vec<f64> = (0..r).map(|j| (0..n).map(|i| outputs[(i, j)]).sum::<f64>() / n as f64).collect();
        let centred = Mat::from_fn(n, r, |i, j| outputs[(i, j)] - output_mean[j]);
        let targets = GramTargets::of_outputs(&centred)?;
        let variance = ((0..r).map(|j| (0..n).map(|i| centred[(i, j)].powi(2)).sum::<f64>()).sum::<f64>() / (n * r) as f64)
            .max(1e-12);
        let start = vec![variance.ln(), median_distance(inputs, q).ln(), (0.01 * variance).ln()];
        let options = ScgOptions { iterations, ..ScgOptions::default() };
        let d2 = squared_distances(inputs, q);
        let result = scg_minimise(|p| gp_objective(p, &d2, &targets).ok(), start, &options)
            .ok_or_else(|| Error::invalid("GP regression", "the marginal likelihood is undefined at the starting point"))?;
        Self::from_parameters(inputs, q, &centred, output_mean, &result.x)
    }

    /// The regression for given hyper-parameters [log s^2, log l, log noise] and centred outputs.
    pub fn from_parameters(inputs: &[f64], q: usize, centred: &Mat<f64>, output_mean: Vec<f64>, params: &[f64]) -> Result<Self> {
        let kernel = Rbf { log_variance: params[0], log_lengthscale: params[1] };
        let (llt, k_inverse) = posterior_covariance(&kernel, inputs, q, params[2], "GP regression")?;
        let alpha = llt.solve(centred.as_ref());
        Ok(GpRegression { kernel, log_noise: params[2], input_dim: q, inputs: inputs.to_vec(), output_mean, alpha, k_inverse })
    }

    pub fn point_count(&self) -> usize {
        self.alpha.nrows()
    }

    /// Predictive mean and latent variance at `x` (`input_dim` values).
    pub fn predict(&self, x: &[f64]) -> GpPrediction {
        let k_star = self.kernel.cross(x, &self.inputs, self.input_dim);
        let (weighted, quadratic) = posterior_terms(&k_star, &self.alpha, &self.k_inverse);
        let mean = weighted.iter().zip(&self.output_mean).map(|(w, m)| w + m).collect();
        GpPrediction { mean, variance: (self.kernel.variance() - quadratic).max(0.0) }
    }

    /// `predict` at many points (`m x input_dim` row-major) at once: the posterior's products as
    /// matrix products (K* alpha, and the row sums of (K* K^-1) o K*), the bake's way.
    pub fn predict_all(&self, xs: &[f64]) -> Vec<GpPrediction> {
        let k_star = self.kernel.cross_matrix(xs, &self.inputs, self.input_dim);
        let means = &k_star * &self.alpha;
        let projected = &k_star * &self.k_inverse;
        (0..k_star.nrows())
            .map(|i| {
                let quadratic: f64 = (0..k_star.ncols()).map(|j| projected[(i, j)] * k_star[(i, j)]).sum();
                GpPrediction {
                    mean: (0..means.ncols()).map(|j| means[(i, j)] + self.output_mean[j]).collect(),
                    variance: (self.kernel.variance() - quadratic).max(0.0),
                }
            })
            .collect()
    }

    /// Variance at `x` relative to the prior variance: 0 on the training data, 1 far from it.
    pub fn relative_variance(&self, variance: f64) -> f64 {
        (variance / self.kernel.variance()).clamp(0.0, 1.0)
    }
}
