//! Moller's scaled conjugate gradients (Neural Networks 6, 1993): conjugate directions with a
//! Levenberg-Marquardt style scale instead of a line search. Each iteration costs one gradient at a
//! nearby point (the curvature along the direction) and one evaluation at the step.

/// What a minimisation ended with.
#[derive(Debug, Clone)]
pub struct ScgResult {
    pub x: Vec<f64>,
    pub value: f64,
    pub iterations: usize,
    /// Objective value after each iteration (the first entry is the start).
    pub trace: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
pub struct ScgOptions {
    pub iterations: usize,
    /// Stop when the step and the change of value are both below these.
    pub x_tolerance: f64,
    pub f_tolerance: f64,
}

impl Default for ScgOptions {
    fn default() -> Self {
        ScgOptions { iterations: 100, x_tolerance: 1e-8, f_tolerance: 1e-8 }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

/// Minimises `objective` from `x0`. `objective(x)` returns the value and the gradient, or `None`
/// where the objective is undefined (a covariance that is not positive definite): such a point is
/// treated as a failed step, which makes the scale grow and the next step shorter.
pub fn scg_minimise<F>(mut objective: F, x0: Vec<f64>, options: &ScgOptions) -> Option<ScgResult>
where
    F: FnMut(&[f64]) -> Option<(f64, Vec<f64>)>,
{
    let _sequential = SequentialLinearAlgebra::new();
    let n = x0.len();
    let sigma0 = 1e-4;
    let (beta_min, beta_max) = (1e-15, 1e100);
    let mut x = x0;
    let (mut f_old, mut grad_new) = objective(&x)?;
    let mut trace = vec![f_old];
    let mut grad_old = grad_new.clone();
    let mut d: Vec<f64> = grad_new.iter().map(|g| -g).collect();
    let mut success = true;
    let mut successes = 0usize;
    let mut beta = 1.0f64;
    let (mut mu, mut kappa, mut theta) = (0.0f64, 0.0f64, 0.0f64);
    let mut iterations = 0;
    for _ in 0..options.iterations {
        iterations += 1;
        crate::progress::advance("iterations", 1);
        if success {
            mu = dot(&d, &grad_new);
            if mu >= 0.0 {
                // Not a descent direction: restart along the steepest descent.
                d = grad_new.iter().map(|g| -g).collect();
                mu = dot(&d, &grad_new);
            }
            kappa = dot(&d, &d);
            if kappa < f64::EPSILON {
                break;
            }
            // Curvature along d from a gradient difference over a tiny step.
            let sigma = sigma0 / kappa.sqrt();
            let x_plus: Vec<f64> = x.iter().zip(&d).map(|(xi, di)| xi + sigma * di).collect();
            theta = match objective(&x_plus) {
                Some((_, g_plus)) => d.iter().zip(g_plus.iter().zip(&grad_new)).map(|(di, (gp, g))| di * (gp - g)).sum::<f64>() / sigma,
                None => 0.0,
            };
        }
        // Scale the curvature so the quadratic model is positive definite.
        let mut delta = theta + beta * kappa;
        if delta <= 0.0 {
            delta = beta * kappa;
            beta -= theta / kappa;
        }
        let alpha = -mu / delta;
        let x_new: Vec<f64> = x.iter().zip(&d).map(|(xi, di)| xi + alpha * di).collect();
        let evaluated = objective(&x_new);
        let f_new = evaluated.as_ref().map_or(f64::INFINITY, |(f, _)| *f);
        // Comparison of the actual and the predicted decrease.
        let ratio = if f_new.is_finite() { 2.0 * (f_new - f_old) / (alpha * mu) } else { -1.0 };
        if ratio >= 0.0 {
            success = true;
            successes += 1;
            let step = alpha.abs() * d.iter().fold(0.0f64, |m, di| m.max(di.abs()));
            let change = (f_new - f_old).abs();
            x = x_new;
            let (_, g) = evaluated.unwrap_or((f_new, grad_new.clone()));
            trace.push(f_new);
            if step < options.x_tolerance && change < options.f_tolerance {
                return Some(ScgResult { x, value: f_new, iterations, trace });
            }
            f_old = f_new;
            grad_old = std::mem::replace(&mut grad_new, g);
            if dot(&grad_new, &grad_new) == 0.0 {
                return Some(ScgResult { x, value: f_new, iterations, trace });
            }
        } else {
            success = false;
            trace.push(f_old);
        }
        if ratio < 0.25 {
            beta = (4.0 * beta).min(beta_max);
        }
        if ratio > 0.75 {
            beta = (0.5 * beta).max(beta_min);
        }
        if successes == n {
            d = grad_new.iter().map(|g| -g).collect();
            successes = 0;
        } else if success {
            let gamma = (dot(&grad_old, &grad_new) - dot(&grad_new, &grad_new)) / mu;
            d = d.iter().zip(&grad_new).map(|(di, g)| gamma * di - g).collect();
        }
    }
    Some(ScgResult { x, value: f_old, iterations, trace })
}

/// faer runs single-threaded while it lives, and as before afterwards. The objectives here are
/// hundreds of small factorisations and products (matrices of a few hundred rows): waking threads
/// for each cost more than it saved (the sgplvm of the GPy benchmark trained 2.5x faster without).
/// The setting is process-wide; a concurrent user of faer would only run slower, never differently.
struct SequentialLinearAlgebra(faer::Par);

impl SequentialLinearAlgebra {
    fn new() -> Self {
        let previous = faer::get_global_parallelism();
        faer::set_global_parallelism(faer::Par::Seq);
        SequentialLinearAlgebra(previous)
    }
}

impl Drop for SequentialLinearAlgebra {
    fn drop(&mut self) {
        faer::set_global_parallelism(self.0);
    }
}
