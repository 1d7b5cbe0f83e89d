//! Detail model (MCA_F): gradients against finite differences, each regressor against a known
//! function, residuals against independent skinning, PCA against a dense SVD, model files.

use faer::Mat;
use nalgebra::{DMatrix, Rotation3, Translation3, Vector3};

use skelcache::detail::features::{joint_features, FeatureSpec, RotationRepresentation};
use skelcache::detail::gp::{gp_objective, GpRegression};
use skelcache::detail::gp_likelihood::{gp_negative_log_likelihood, GramTargets};
use skelcache::detail::io::{
    model_file_of_payload, model_from_bytes, model_layout, model_to_bytes, payload_of_model_file, read_model, read_model_for_rig, write_model, BasisStorage,
};
use skelcache::detail::kernel::{squared_distances, Linear, Rbf};
use skelcache::detail::linear::Ridge;
use skelcache::detail::pca::{fit_pca, BasisSize};
use skelcache::detail::residuals::{apply_offsets, frame_residuals, residual_matrix, ResidualSpace};
use skelcache::detail::scg::{scg_minimise, ScgOptions};
use skelcache::detail::sgplvm::{sgplvm_objective, transitions_of_frames, Sgplvm, SgplvmOptions, SgplvmProblem, SgplvmTerms, HYPER_PARAMETERS};
use skelcache::detail::shapes::{ShapeBasis, WEIGHT_MARGIN};
use skelcache::detail::{fit_detail_model, DetailOptions, ModelChoice, ModelKind};
use skelcache::math::skinning::{skin, skin_with_offsets};
use skelcache::model::{BlendShape, MeshAnimation, Rig, SkinWeights, Skeleton, SkinningMethod, Transform};

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.next()).collect()
    }
}

/// Central finite differences of `f` at `x`, compared with `gradient` entry by entry.
fn check_gradient(name: &str, f: &dyn Fn(&[f64]) -> f64, x: &[f64], gradient: &[f64], tolerance: f64) {
    assert_eq!(x.len(), gradient.len(), "{name}: gradient length");
    let mut worst = 0.0f64;
    for i in 0..x.len() {
        let h = 1e-5 * x[i].abs().max(1.0);
        let mut xp = x.to_vec();
        let mut xm = x.to_vec();
        xp[i] += h;
        xm[i] -= h;
        let numeric = (f(&xp) - f(&xm)) / (2.0 * h);
        let err = (numeric - gradient[i]).abs() / numeric.abs().max(gradient[i].abs()).max(1.0);
        worst = worst.max(err);
        assert!(err < tolerance, "{name}: d/dx[{i}] analytic {} vs numeric {numeric} (relative error {err})", gradient[i]);
    }
    assert!(worst.is_finite());
}

fn symmetric(rng: &mut Lcg, n: usize) -> Mat<f64> {
    let a = rng.vec(n * n);
    Mat::from_fn(n, n, |i, j| a[i * n + j] + a[j * n + i])
}

fn contract(g: &Mat<f64>, k: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for i in 0..k.nrows() {
        for j in 0..k.ncols() {
            s += g[(i, j)] * k[(i, j)];
        }
    }
    s
}

#[test]
fn rbf_kernel_gradients_match_finite_differences() {
    let mut rng = Lcg(1);
    let (n, q) = (7, 3);
    let x = rng.vec(n * q);
    let g = symmetric(&mut rng, n);
    let kernel = Rbf::new(1.7, 0.8);
    let mut dx = vec![0.0; n * q];
    let k = kernel.matrix(&x, q);
    let [d_var, d_len] = kernel.gradients(&x, q, &k, &g, &mut dx);
    check_gradient("rbf x", &|x: &[f64]| contract(&g, &kernel.matrix(x, q)), &x, &dx, 1e-6);
    let theta = [kernel.log_variance, kernel.log_lengthscale];
    let of_theta = |t: &[f64]| contract(&g, &Rbf { log_variance: t[0], log_lengthscale: t[1] }.matrix(&x, q));
    check_gradient("rbf hyper", &of_theta, &theta, &[d_var, d_len], 1e-6);
}

#[test]
fn rbf_expected_over_a_gaussian_input_matches_monte_carlo() {
    // E[k(a, b)] for a ~ N(m, v I): the closed form against the average over 200,000 draws.
    let kernel = Rbf::new(1.7, 0.8);
    let (m, b, v) = ([0.3, -0.2, 0.5], [-0.4, 0.1, 0.9], 0.35);
    let expected = kernel.expected_over_input(v, 3).eval(&m, &b);
    let mut rng = Lcg(5);
    let draws = 200_000;
    let mut sum = 0.0;
    for _ in 0..draws {
        // Box-Muller from two uniforms in (0, 1).
        let a: Vec<f64> = (0..3)
            .map(|k| {
                let (u1, u2) = (0.5 * (rng.next() + 1.0) + 1e-12, 0.5 * (rng.next() + 1.0));
                m[k] + v.sqrt() * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        sum += kernel.eval(&a, &b);
    }
    let monte_carlo = sum / draws as f64;
    assert!((expected - monte_carlo).abs() < 0.01 * monte_carlo, "closed form {expected} vs Monte Carlo {monte_carlo}");
    // No uncertainty: the kernel itself.
    assert!((kernel.expected_over_input(0.0, 3).eval(&m, &b) - kernel.eval(&m, &b)).abs() < 1e-15);
}

#[test]
fn linear_kernel_gradients_match_finite_differences() {
    let mut rng = Lcg(2);
    let (n, q) = (6, 4);
    let x = rng.vec(n * q);
    let g = symmetric(&mut rng, n);
    let kernel = Linear { log_variance: 0.3 };
    let mut dx = vec![0.0; n * q];
    let k = kernel.matrix(&x, q);
    let d_var = kernel.gradients(&x, q, &k, &g, &mut dx);
    check_gradient("linear x", &|x: &[f64]| contract(&g, &kernel.matrix(x, q)), &x, &dx, 1e-6);
    check_gradient("linear hyper", &|t: &[f64]| contract(&g, &Linear { log_variance: t[0] }.matrix(&x, q)), &[0.3], &[d_var], 1e-6);
}

fn spd(rng: &mut Lcg, n: usize) -> Mat<f64> {
    let a = rng.vec(n * n);
    let a = Mat::from_fn(n, n, |i, j| a[i * n + j]);
    let mut k = a.as_ref() * a.transpose();
    for i in 0..n {
        k[(i, i)] += n as f64;
    }
    k
}

#[test]
fn gp_likelihood_matches_dense_formula_and_its_gradients() {
    let mut rng = Lcg(3);
    let (n, r, d) = (6, 3, 40.0);
    let k = spd(&mut rng, n);
    let c = Mat::from_fn(n, r, |_, _| rng.next());
    let targets = GramTargets { factor: c.clone(), dimension: d };
    let term = gp_negative_log_likelihood(&k, &targets, true).unwrap();
    // Independent value: nalgebra determinant and inverse of the dense matrices.
    let kd = DMatrix::from_fn(n, n, |i, j| k[(i, j)]);
    let cd = DMatrix::from_fn(n, r, |i, j| c[(i, j)]);
    let s = &cd * cd.transpose();
    let expected = 0.5 * d * kd.determinant().ln()
        + 0.5 * (kd.clone().try_inverse().unwrap() * s).trace()
        + 0.5 * n as f64 * d * (2.0 * std::f64::consts::PI).ln();
    assert!((term.value - expected).abs() < 1e-9 * expected.abs().max(1.0), "{} vs {expected}", term.value);
    // dL/dK, perturbing K_ij and K_ji together (the derivative is then G_ij + G_ji).
    let g = term.d_kernel.unwrap();
    let upper: Vec<(usize, usize)> = (0..n).flat_map(|i| (i..n).map(move |j| (i, j))).collect();
    let values: Vec<f64> = upper.iter().map(|&(i, j)| k[(i, j)]).collect();
    let analytic: Vec<f64> = upper.iter().map(|&(i, j)| if i == j { g[(i, i)] } else { g[(i, j)] + g[(j, i)] }).collect();
    let of_k = |v: &[f64]| {
        let mut m = k.clone();
        for (&(i, j), &x) in upper.iter().zip(v) {
            m[(i, j)] = x;
            m[(j, i)] = x;
        }
        gp_negative_log_likelihood(&m, &targets, false).unwrap().value
    };
    check_gradient("likelihood dK", &of_k, &values, &analytic, 1e-6);
    // dL/dC.
    let dc = term.d_factor.unwrap();
    let cv: Vec<f64> = (0..n * r).map(|t| c[(t / r, t % r)]).collect();
    let dcv: Vec<f64> = (0..n * r).map(|t| dc[(t / r, t % r)]).collect();
    let of_c = |v: &[f64]| {
        let f = Mat::from_fn(n, r, |i, j| v[i * r + j]);
        gp_negative_log_likelihood(&k, &GramTargets { factor: f, dimension: d }, false).unwrap().value
    };
    check_gradient("likelihood dC", &of_c, &cv, &dcv, 1e-6);
}

#[test]
fn gp_hyper_parameter_gradients_match_finite_differences() {
    let mut rng = Lcg(4);
    let (n, q, r) = (12, 2, 3);
    let x = rng.vec(n * q);
    let y = Mat::from_fn(n, r, |_, _| rng.next());
    let targets = GramTargets { factor: y, dimension: r as f64 };
    let p = [0.2, -0.3, -2.0];
    let d2 = squared_distances(&x, q);
    let (_, g) = gp_objective(&p, &d2, &targets).unwrap();
    check_gradient("gp hyper", &|p: &[f64]| gp_objective(p, &d2, &targets).unwrap().0, &p, &g, 1e-5);
}

fn sgplvm_problem(rng: &mut Lcg, terms: SgplvmTerms) -> (SgplvmProblem, Vec<f64>) {
    let (n, q, p, r) = (10, 3, 4, 5);
    // Frames with a gap so that the dynamics have two segments (two start points).
    let frames: Vec<usize> = (0..n).map(|i| if i < 6 { i } else { i + 2 }).collect();
    let (transitions, starts) = transitions_of_frames(&frames);
    assert_eq!(starts, vec![0, 6]);
    assert_eq!(transitions.len(), n - 2);
    let problem = SgplvmProblem {
        latent_dimension: q,
        residuals: GramTargets { factor: Mat::from_fn(n, r, |_, _| rng.next()), dimension: 50.0 },
        features: GramTargets { factor: Mat::from_fn(n, p, |_, _| rng.next()), dimension: p as f64 },
        transitions,
        starts,
        terms,
    };
    let mut params = rng.vec(n * q);
    params.extend_from_slice(&[0.1, 0.2, -1.5, -0.2, 0.1, -1.8, 0.0, 0.3, -1.0, -2.0]);
    assert_eq!(params.len(), n * q + HYPER_PARAMETERS);
    (problem, params)
}

#[test]
fn sgplvm_objective_gradients_match_finite_differences_term_by_term() {
    let all = SgplvmTerms { residuals: true, features: true, dynamics: true };
    let cases = [
        ("residual GP", SgplvmTerms { residuals: true, features: false, dynamics: false }),
        ("feature GP", SgplvmTerms { residuals: false, features: true, dynamics: false }),
        ("GPDM dynamics", SgplvmTerms { residuals: false, features: false, dynamics: true }),
        ("all terms", all),
    ];
    for (name, terms) in cases {
        let mut rng = Lcg(5);
        let (problem, params) = sgplvm_problem(&mut rng, terms);
        let (_, g) = sgplvm_objective(&params, &problem).unwrap();
        check_gradient(name, &|p: &[f64]| sgplvm_objective(p, &problem).unwrap().0, &params, &g, 1e-5);
    }
}

#[test]
fn scg_finds_the_minimum_of_the_rosenbrock_function() {
    let f = |x: &[f64]| {
        let v = (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let g = vec![-2.0 * (1.0 - x[0]) - 400.0 * x[0] * (x[1] - x[0] * x[0]), 200.0 * (x[1] - x[0] * x[0])];
        Some((v, g))
    };
    let result = scg_minimise(f, vec![-1.2, 1.0], &ScgOptions { iterations: 2000, x_tolerance: 1e-12, f_tolerance: 1e-16 }).unwrap();
    assert!((result.x[0] - 1.0).abs() < 1e-4 && (result.x[1] - 1.0).abs() < 1e-4, "{:?}", result.x);
    // Accepted steps never increase the objective.
    assert!(result.trace.windows(2).all(|w| w[1] <= w[0] + 1e-12));
}

#[test]
fn pca_through_the_gram_matrix_matches_a_dense_svd() {
    let mut rng = Lcg(6);
    let (n, d) = (8, 30);
    // Rank 5 plus a little noise, so the spectrum has a clear top.
    let a = DMatrix::from_fn(n, 5, |_, _| rng.next());
    let b = DMatrix::from_fn(5, d, |_, _| rng.next());
    let noise = DMatrix::from_fn(n, d, |_, _| 1e-3 * rng.next());
    let y = a * b + noise;
    let fit = fit_pca(Mat::from_fn(n, d, |i, j| y[(i, j)]).as_ref(), BasisSize::Count(3)).unwrap();
    let mean = DMatrix::from_fn(1, d, |_, j| y.column(j).mean());
    let yc = DMatrix::from_fn(n, d, |i, j| y[(i, j)] - mean[(0, j)]);
    let svd = yc.clone().svd(true, true);
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&i, &j| svd.singular_values[j].total_cmp(&svd.singular_values[i]));
    let basis = &fit.basis;
    for k in 0..3 {
        let s = svd.singular_values[order[k]];
        assert!((basis.singular_values[k] - s).abs() < 1e-9 * s, "singular value {k}: {} vs {s}", basis.singular_values[k]);
        // Same direction up to sign.
        let v = svd.v_t.as_ref().unwrap().row(order[k]);
        let component = basis.components[k].dense(d / 3);
        let dot: f64 = (0..d).map(|j| v[j] * component.as_flattened()[j] as f64).sum();
        // The components are stored in f32.
        assert!((dot.abs() - 1.0).abs() < 1e-6, "component {k}: |cos| = {}", dot.abs());
    }
    // Coefficients are the projections; the Gram factor reproduces Yc Yc^T exactly.
    for i in 0..n {
        let row: Vec<f64> = (0..d).map(|j| y[(i, j)]).collect();
        let c = basis.project(&row);
        for k in 0..3 {
            assert!((c[k] - fit.coefficients[(i, k)]).abs() < 1e-6 * row.iter().map(|x| x.abs()).sum::<f64>());
        }
    }
    let gram = &yc * yc.transpose();
    let f = &fit.gram_factor;
    for i in 0..n {
        for j in 0..n {
            let v: f64 = (0..f.ncols()).map(|k| f[(i, k)] * f[(j, k)]).sum();
            assert!((v - gram[(i, j)]).abs() < 1e-9 * gram.norm(), "Gram factor ({i},{j})");
        }
    }
    // An energy threshold keeps the fewest components reaching it.
    let by_energy = fit_pca(Mat::from_fn(n, d, |i, j| y[(i, j)]).as_ref(), BasisSize::Energy(0.9)).unwrap();
    let s2: Vec<f64> = order.iter().map(|&i| svd.singular_values[i].powi(2)).collect();
    let total: f64 = s2.iter().sum();
    let expected = (1..=s2.len()).find(|&k| s2[..k].iter().sum::<f64>() >= 0.9 * total).unwrap();
    assert_eq!(by_energy.basis.component_count(), expected);
}

// A small character: a chain of 4 joints up the y axis under a root that turns and moves, a tube
// of vertices around it, and rest-space detail that depends on the joint angles of t and t-1.

const JOINTS: usize = 4;

fn joint_angles(f: usize) -> [f64; JOINTS] {
    let t = f as f64;
    [0.0, 0.6 * (0.11 * t).sin(), 0.5 * (0.07 * t + 1.0).sin(), 0.4 * (0.13 * t + 2.0).sin()]
}

fn chain_world(f: usize, angles: &[f64; JOINTS]) -> Vec<Transform> {
    let t = f as f64;
    let root: Transform = Translation3::new(0.3 * (0.05 * t).sin(), 0.0, 0.1 * t / 10.0).to_homogeneous()
        * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.02 * t).to_homogeneous();
    let mut world = vec![root];
    for j in 1..JOINTS {
        let local: Transform = Translation3::new(0.0, 1.0, 0.0).to_homogeneous()
            * Rotation3::from_axis_angle(&Vector3::z_axis(), angles[j]).to_homogeneous()
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.5 * angles[j]).to_homogeneous();
        world.push(world[j - 1] * local);
    }
    world
}

fn rest_mesh() -> (Vec<[f32; 3]>, SkinWeights) {
    let mut rest = Vec::new();
    let (mut joints, mut weights) = (Vec::new(), Vec::new());
    for h in 0..16 {
        let y = h as f64 * 0.2;
        for a in 0..8 {
            let phi = a as f64 * std::f64::consts::TAU / 8.0;
            rest.push([(0.3 * phi.cos()) as f32, y as f32, (0.3 * phi.sin()) as f32]);
            let s = (y).min(2.999);
            let lower = s.floor() as usize;
            let w = (s - lower as f64) as f32;
            joints.extend_from_slice(&[lower as u32, (lower + 1) as u32]);
            weights.extend_from_slice(&[1.0 - w, w]);
        }
    }
    (rest, SkinWeights { influences: 2, joint_indices: joints, weights })
}

/// Rest-space detail of frame f: a radial bulge driven by the angles of frames f and f-1.
fn true_detail(rest: &[[f32; 3]], f: usize) -> Vec<[f64; 3]> {
    let a = joint_angles(f);
    let b = joint_angles(f.saturating_sub(1));
    rest.iter()
        .map(|p| {
            let y = p[1] as f64;
            let radial = [p[0] as f64 / 0.3, 0.0, p[2] as f64 / 0.3];
            let amount = 0.05 * ((a[1] * 2.0 + y).sin() * a[2] + 3.0 * (a[3] - b[3]) * (y * 1.5).cos());
            [amount * radial[0], 0.02 * a[1] * y, amount * radial[2]]
        })
        .collect()
}

fn character(frames: usize) -> (MeshAnimation, Rig) {
    let (rest, weights) = rest_mesh();
    let bind_rest: Vec<Transform> = (0..JOINTS).map(|j| Translation3::new(0.0, j as f64, 0.0).to_homogeneous()).collect();
    let skeleton = Skeleton {
        joint_names: (0..JOINTS).map(|j| format!("joint{j}")).collect(),
        parents: (0..JOINTS).map(|j| j.checked_sub(1)).collect(),
        bind_transforms: bind_rest,
    };
    let mut joint_world = Vec::new();
    for f in 0..frames {
        joint_world.extend(chain_world(f, &joint_angles(f)));
    }
    let rig = Rig { skeleton, weights, rest_positions: rest.clone(), joint_world, method: SkinningMethod::Linear };
    let mut out = Vec::new();
    for f in 0..frames {
        let detail = true_detail(&rest, f);
        let moved: Vec<[f32; 3]> = rest
            .iter()
            .zip(&detail)
            .map(|(p, d)| [p[0] + d[0] as f32, p[1] + d[1] as f32, p[2] + d[2] as f32])
            .collect();
        out.push(skin(&moved, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear));
    }
    (MeshAnimation::new("tube", None, out, 24.0, 0.0).unwrap(), rig)
}

#[test]
fn rest_space_residuals_reproduce_the_input_through_skinning() {
    let (anim, rig) = character(12);
    for f in [0, 5, 11] {
        let r = frame_residuals(&anim, &rig, f, ResidualSpace::Rest).unwrap();
        // Independent check: the crate's plain LBS of rest + offset.
        let moved: Vec<[f32; 3]> = rig.rest_positions.iter().zip(&r).map(|(p, o)| [p[0] + o[0] as f32, p[1] + o[1] as f32, p[2] + o[2] as f32]).collect();
        let skinned = skin(&moved, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear);
        for (v, (a, b)) in skinned.iter().zip(anim.frame(f)).enumerate() {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 2e-5, "frame {f} vertex {v}: {a:?} vs {b:?}");
            }
        }
        // The offsets are the detail the animation was built from.
        for (o, d) in r.iter().zip(true_detail(&rig.rest_positions, f)) {
            for k in 0..3 {
                assert!((o[k] - d[k]).abs() < 2e-5);
            }
        }
        // World space: plain skinning plus the offset, and apply_offsets inverts both.
        let w = frame_residuals(&anim, &rig, f, ResidualSpace::World).unwrap();
        let plain = skin(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear);
        for ((p, o), x) in plain.iter().zip(&w).zip(anim.frame(f)) {
            for k in 0..3 {
                assert!((p[k] as f64 + o[k] - x[k] as f64).abs() < 2e-5);
            }
        }
        for (space, offsets) in [(ResidualSpace::Rest, &r), (ResidualSpace::World, &w)] {
            let o32: Vec<[f32; 3]> = offsets.iter().map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]).collect();
            let back = apply_offsets(&rig, f, &o32, space).unwrap();
            for (a, b) in back.iter().zip(anim.frame(f)) {
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() < 2e-5);
                }
            }
        }
    }
    // Shape of the matrix: one row per frame, x y z per vertex.
    let y = residual_matrix(&anim, &rig, &[1, 3], ResidualSpace::Rest).unwrap();
    assert_eq!((y.nrows(), y.ncols()), (2, 3 * anim.vertex_count));
}

#[test]
fn features_are_local_rotations_without_the_root() {
    let (_, rig) = character(6);
    let spec = FeatureSpec { rotation: RotationRepresentation::ExpMap, history: 2, ..FeatureSpec::default() };
    let z = joint_features(&rig, &[4], &spec).unwrap();
    assert_eq!(z.len(), (JOINTS - 1) * 3 * 2);
    // Independent: the local rotation of joint j is Rz(a) Rx(a/2), built directly.
    for (h, f) in [(0usize, 4usize), (1, 3)] {
        let a = joint_angles(f);
        for j in 1..JOINTS {
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), a[j]) * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.5 * a[j]);
            let e = r.scaled_axis();
            let at = (h * (JOINTS - 1) + (j - 1)) * 3;
            for k in 0..3 {
                assert!((z[at + k] - e[k]).abs() < 1e-9, "history {h} joint {j}");
            }
        }
    }
    let q = joint_features(&rig, &[4], &FeatureSpec { rotation: RotationRepresentation::Quaternion, history: 1, ..FeatureSpec::default() }).unwrap();
    assert_eq!(q.len(), (JOINTS - 1) * 4);
    for j in 0..JOINTS - 1 {
        let norm: f64 = q[j * 4..j * 4 + 4].iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-9 && q[j * 4] >= 0.0);
    }
}

#[test]
fn gp_regression_recovers_a_known_function() {
    let truth = |x: &[f64]| [x[0].sin() + 0.5 * (2.0 * x[1]).cos(), x[0] * x[1]];
    let mut rng = Lcg(7);
    let n = 80;
    let x: Vec<f64> = rng.vec(n * 2).iter().map(|v| 2.0 * v).collect();
    let y = Mat::from_fn(n, 2, |i, j| truth(&x[i * 2..i * 2 + 2])[j]);
    let gp = GpRegression::train(&x, 2, &y, 200).unwrap();
    let queries: Vec<f64> = (0..100).map(|_| 1.5 * rng.next()).chain([30.0, -30.0]).collect();
    let batch = gp.predict_all(&queries);
    let mut worst = 0.0f64;
    for (t, b) in queries.chunks_exact(2).zip(&batch).take(50) {
        let p = gp.predict(t);
        let e = truth(t);
        worst = worst.max((p.mean[0] - e[0]).abs()).max((p.mean[1] - e[1]).abs());
        // The batch (matrix products) and the one-point path agree to rounding (the variance is a
        // difference of nearly equal numbers near the data: compared on the prior's scale).
        assert!((p.mean[0] - b.mean[0]).abs() < 1e-8 && (p.mean[1] - b.mean[1]).abs() < 1e-8, "{p:?} vs {b:?}");
        assert!((p.variance - b.variance).abs() < 1e-6 * gp.kernel.variance(), "{p:?} vs {b:?}");
    }
    assert!(worst < 0.02, "largest error {worst} of a function of range ~2");
    assert!(gp.relative_variance(batch[50].variance) > 0.99, "the batch's far point has the prior variance");
    // Far from the data the variance returns to the prior.
    let far = gp.predict(&[30.0, -30.0]);
    assert!(gp.relative_variance(far.variance) > 0.99);
    assert!(gp.relative_variance(gp.predict(&x[0..2]).variance) < 0.01);
}

#[test]
fn ridge_recovers_a_known_linear_map() {
    let mut rng = Lcg(8);
    let (n, p, r) = (60, 5, 3);
    let w = rng.vec(p * r);
    let bias = [0.5, -1.0, 2.0];
    let x = rng.vec(n * p);
    let y = Mat::from_fn(n, r, |i, j| bias[j] + (0..p).map(|k| x[i * p + k] * w[k * r + j]).sum::<f64>());
    let ridge = Ridge::train(&x, p, &y).unwrap();
    let t = rng.vec(p);
    let (out, excess) = ridge.predict(&t);
    for j in 0..r {
        let e = bias[j] + (0..p).map(|k| t[k] * w[k * r + j]).sum::<f64>();
        assert!((out[j] - e).abs() < 1e-3, "output {j}: {} vs {e}", out[j]);
    }
    assert_eq!(excess, 0.0);
    // Far outside the training box the prediction is the known map at a point pulled back along
    // the line from the training mean: on that segment (one fraction s for every output), and no
    // further out than the training data (inputs in [-1, 1]) instead of 100x beyond it.
    let far_point = [100.0; 5];
    let (out, far) = ridge.predict(&far_point);
    assert!(far > 0.9);
    let mean: Vec<f64> = (0..p).map(|k| (0..n).map(|i| x[i * p + k]).sum::<f64>() / n as f64).collect();
    let at = |z: &[f64], j: usize| bias[j] + (0..p).map(|k| z[k] * w[k * r + j]).sum::<f64>();
    let s = (out[0] - at(&mean, 0)) / (at(&far_point, 0) - at(&mean, 0));
    assert!(s > 0.0 && s * 100.0 < 2.0, "pulled back by s = {s}");
    for j in 0..r {
        let expected = at(&mean, j) + s * (at(&far_point, j) - at(&mean, j));
        assert!((out[j] - expected).abs() < 1e-3, "output {j}: {} is not on the segment ({expected})", out[j]);
    }
}

/// Data from a known smooth latent trajectory: features and outputs are two different smooth
/// functions of the same 2-D latent point.
fn latent_case(n: usize) -> (Vec<[f64; 2]>, Mat<f64>, Mat<f64>) {
    let latent: Vec<[f64; 2]> = (0..n).map(|t| {
        let s = t as f64 * 0.08;
        [s.cos() * (1.0 + 0.3 * (0.5 * s).sin()), s.sin()]
    }).collect();
    let mut rng = Lcg(9);
    let a = rng.vec(10 * 2);
    let b = rng.vec(120 * 2);
    let phase = rng.vec(120);
    let z = Mat::from_fn(n, 10, |i, k| (a[2 * k] * latent[i][0] + a[2 * k + 1] * latent[i][1]).tanh());
    let y = Mat::from_fn(n, 120, |i, k| (1.5 * (b[2 * k] * latent[i][0] + b[2 * k + 1] * latent[i][1]) + phase[k]).sin());
    (latent, z, y)
}

#[test]
fn sgplvm_fits_a_known_latent_trajectory_and_predicts_held_out_frames() {
    let n = 120;
    let (_, z, y) = latent_case(n);
    let train: Vec<usize> = (0..n).filter(|i| i % 5 != 0 || *i == 0).collect();
    let test: Vec<usize> = (1..n).filter(|i| i % 5 == 0).collect();
    let pick = |m: &Mat<f64>, rows: &[usize]| Mat::from_fn(rows.len(), m.ncols(), |i, j| m[(rows[i], j)]);
    let pca = fit_pca(pick(&y, &train).as_ref(), BasisSize::Energy(0.9999)).unwrap();
    // Normalise the features with training statistics, as the model does.
    let zt = pick(&z, &train);
    let targets = GramTargets { factor: pca.gram_factor.clone(), dimension: y.ncols() as f64 };
    let model = Sgplvm::train(&zt, &targets, &pca.coefficients, &train, &SgplvmOptions::default()).unwrap();
    assert!(model.objective_end < model.objective_start, "SCG did not lower the objective");
    let (mut err, mut spread) = (0.0, 0.0);
    for &t in &test {
        let features: Vec<f64> = (0..z.ncols()).map(|k| z[(t, k)]).collect();
        let (c, v) = model.predict(&features);
        assert!(v < 0.5, "held-out frame {t} inside the trajectory has relative variance {v}");
        let r = reconstruct_row(&pca.basis, &c);
        for j in 0..y.ncols() {
            err += (r[j] - y[(t, j)]).powi(2);
            spread += (pca.basis.mean[j] - y[(t, j)]).powi(2);
        }
    }
    let relative = (err / spread).sqrt();
    assert!(relative < 0.03, "held-out error is {relative} of predicting the mean");
    // A motion far from anything trained on: the back-mapped latent point is uncertain, and the
    // prediction returns to the mean residual (zero coefficients) with a high variance, rather
    // than to the residual of some training frame.
    let (c, v) = model.predict(&[5.0; 10]);
    let norm = |c: &[f64]| c.iter().map(|x| x * x).sum::<f64>().sqrt();
    let typical = (0..pca.coefficients.nrows()).map(|i| norm(&(0..pca.coefficients.ncols()).map(|j| pca.coefficients[(i, j)]).collect::<Vec<_>>())).sum::<f64>()
        / pca.coefficients.nrows() as f64;
    assert!(v > 0.9, "relative variance {v} far from the training motion");
    // (The residual at the back-mapping's mean latent point alone is at a third of `typical`.)
    assert!(norm(&c) < 0.2 * typical, "far prediction {} against typical training coefficients {typical}", norm(&c));
}

fn every5(frames: usize) -> (Vec<usize>, Vec<usize>) {
    ((0..frames).filter(|f| f % 5 != 0 || *f == 0).collect(), (1..frames).filter(|f| f % 5 == 0).collect())
}

/// RMS over held-out frames of predicted rest-space detail against the truth.
fn detail_error(model: ModelChoice, space: ResidualSpace) -> (f64, f64, skelcache::detail::DetailModel) {
    let (anim, rig) = character(100);
    let (train, test) = every5(100);
    let options = DetailOptions { model, space, ..DetailOptions::default() };
    let model = fit_detail_model(&anim, &rig, &train, &options).unwrap();
    let (meshes, prediction) = model.predict_positions(&rig, &test).unwrap();
    assert_eq!(prediction.offsets.len(), test.len() * rig.rest_positions.len());
    let (mut hybrid, mut coarse) = (0.0, 0.0);
    for (i, &f) in test.iter().enumerate() {
        let rebuilt = &meshes[i];
        let skinned = skin(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear);
        for ((a, s), x) in rebuilt.iter().zip(&skinned).zip(anim.frame(f)) {
            for k in 0..3 {
                hybrid += ((a[k] - x[k]) as f64).powi(2);
                coarse += ((s[k] - x[k]) as f64).powi(2);
            }
        }
    }
    (hybrid.sqrt(), coarse.sqrt(), model)
}

#[test]
fn every_model_beats_skinning_alone_on_held_out_frames() {
    for (kind, factor) in [(ModelKind::Gp, 1000.0), (ModelKind::Sgplvm, 300.0), (ModelKind::Linear, 20.0)] {
        let (hybrid, coarse, model) = detail_error(ModelChoice::Fixed(kind), ResidualSpace::Rest);
        assert_eq!(model.kind(), kind);
        assert!(hybrid * factor < coarse, "{}: hybrid {hybrid} vs skinning only {coarse}", kind.name());
    }
    let (hybrid, coarse, _) = detail_error(ModelChoice::Fixed(ModelKind::None), ResidualSpace::Rest);
    // `none` predicts the mean residual only.
    assert!(hybrid < coarse && hybrid > 0.3 * coarse);
}

#[test]
fn auto_picks_the_candidate_with_the_lowest_validation_error() {
    let (hybrid, coarse, model) = detail_error(ModelChoice::Auto, ResidualSpace::Rest);
    assert_eq!(model.validation.len(), 4);
    let best = model.validation.iter().min_by(|a, b| a.rms_error.total_cmp(&b.rms_error)).unwrap();
    assert_eq!(model.kind(), best.kind);
    assert!(hybrid * 3.0 < coarse);
}

#[test]
fn confidence_drops_when_the_motion_leaves_the_training_range() {
    let (anim, mut rig) = character(60);
    let train: Vec<usize> = (0..60).collect();
    let model = fit_detail_model(&anim, &rig, &train, &DetailOptions { model: ModelChoice::Fixed(ModelKind::Gp), ..DetailOptions::default() }).unwrap();
    let inside = model.predict(&rig, &[30]).unwrap().confidence[0];
    // Edit frame 30 (and 29, its history) to bend every joint far beyond the trained angles.
    for f in [29, 30] {
        let world = chain_world(f, &[0.0, 2.5, -2.5, 2.5]);
        rig.joint_world[f * JOINTS..(f + 1) * JOINTS].copy_from_slice(&world);
    }
    let outside = model.predict(&rig, &[30]).unwrap().confidence[0];
    assert!(inside > 0.9 && outside < 0.5, "confidence inside {inside}, outside {outside}");
}

#[test]
fn model_files_round_trip_exactly_and_bad_ones_are_refused() {
    let (anim, rig) = character(40);
    let train: Vec<usize> = (0..40).collect();
    let dir = tempfile::tempdir().unwrap();
    for kind in [ModelKind::Sgplvm, ModelKind::Gp, ModelKind::Linear, ModelKind::None] {
        let model = fit_detail_model(&anim, &rig, &train, &DetailOptions { model: ModelChoice::Fixed(kind), ..DetailOptions::default() }).unwrap();
        let path = dir.path().join(format!("{}.skdetail", kind.name()));
        write_model(&path, &model).unwrap();
        let back = read_model(&path).unwrap();
        assert!(back == model, "{}: the model read back differs", kind.name());
        let (a, b) = (model.predict(&rig, &[3, 17]).unwrap(), back.predict(&rig, &[3, 17]).unwrap());
        assert!(a == b, "{}: predictions differ after the round trip", kind.name());
    }
    let model = fit_detail_model(&anim, &rig, &train, &DetailOptions { model: ModelChoice::Fixed(ModelKind::Gp), ..DetailOptions::default() }).unwrap();
    let bytes = model_to_bytes(&model, BasisStorage::Inline);
    let p = std::path::Path::new("m.skdetail");
    // Kept in a stage, the basis is the blend shapes: the payload reads back with them only.
    let shapes = model.basis.shapes();
    let in_stage = model_to_bytes(&model, BasisStorage::BlendShapes);
    assert!(in_stage.len() + 4 * shapes.len() * model.vertex_count * 3 <= bytes.len(), "the stage payload still holds the basis");
    assert!(model_from_bytes(&in_stage, p, Some(&shapes)).unwrap() == model);
    let e = model_from_bytes(&in_stage, p, None).unwrap_err().to_string();
    assert!(e.contains("blend shapes"), "{e}");
    let e = model_from_bytes(&in_stage, p, Some(&shapes[1..])).unwrap_err().to_string();
    assert!(e.contains("basis shapes"), "{e}");
    // A flipped byte anywhere in the payload fails the checksum.
    let mut corrupt = bytes.clone();
    corrupt[bytes.len() / 2] ^= 0x40;
    let e = model_from_bytes(&corrupt, p, None).unwrap_err().to_string();
    assert!(e.contains("m.skdetail") && e.contains("corrupt"), "{e}");
    let e = model_from_bytes(&bytes[..bytes.len() - 100], p, None).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    let e = model_from_bytes(b"not a model at all, just text", p, None).unwrap_err().to_string();
    assert!(e.contains("SKDETAIL"), "{e}");
    // The layout a stage's payload is checked by before its blend shapes are read comes from the
    // same parser, and refuses what it refuses.
    let layout = model_layout(&in_stage, p).unwrap();
    assert_eq!((layout.vertex_count, layout.shape_count, layout.kind, layout.history), (model.vertex_count, model.basis.component_count() + 1, ModelKind::Gp, model.features.history));
    assert!(layout.joint_names == model.joint_names && layout.storage == BasisStorage::BlendShapes);
    for bad in [&corrupt[..], &bytes[..bytes.len() - 100], b"not a model at all, just text"] {
        assert_eq!(model_layout(bad, p).unwrap_err().to_string(), model_from_bytes(bad, p, None).unwrap_err().to_string());
    }
    // Another version is refused by number, versions 1 and 2 with the way out.
    for (version, expected) in [(9u32, "version 9"), (1, "convert the input again"), (2, "convert the input again")] {
        let mut other = bytes.clone();
        other[8..12].copy_from_slice(&version.to_le_bytes());
        let e = model_from_bytes(&other, p, None).unwrap_err().to_string();
        assert!(e.contains(expected), "{e}");
    }
    // A rig with another vertex count or joint list is refused.
    let path = dir.path().join("gp.skdetail");
    let mut fewer = rig.clone();
    fewer.rest_positions.pop();
    fewer.weights.joint_indices.truncate(fewer.weights.joint_indices.len() - 2);
    fewer.weights.weights.truncate(fewer.weights.weights.len() - 2);
    let e = read_model_for_rig(&path, &fewer).unwrap_err().to_string();
    assert!(e.contains("128 vertices") && e.contains("127"), "{e}");
    let mut renamed = rig.clone();
    renamed.skeleton.joint_names[2] = "elbow".into();
    let e = read_model_for_rig(&path, &renamed).unwrap_err().to_string();
    assert!(e.contains("joint 2") && e.contains("elbow"), "{e}");
    assert!(model.predict(&renamed, &[1]).is_err());
}

#[test]
fn a_matrix_of_no_rows_and_absurd_columns_is_refused() {
    // Found by the fuzzer (tests/fuzz_readers.rs): 0 x 2^61 holds no bytes, so the size check
    // passed, and allocating the matrix overflowed inside faer (a panic).
    let (anim, rig) = character(40);
    let train: Vec<usize> = (0..40).collect();
    let options = DetailOptions { model: ModelChoice::Fixed(ModelKind::Linear), ..DetailOptions::default() };
    let model = fit_detail_model(&anim, &rig, &train, &options).unwrap();
    let skelcache::detail::Regressor::Linear(ridge) = &model.regressor else { panic!("a linear model") };
    let p = ridge.gram_inverse.nrows();
    let bytes = model_to_bytes(&model, BasisStorage::Inline);
    let mut payload = payload_of_model_file(&bytes).unwrap().to_vec();
    // The payload ends with the Gram inverse (rows, columns, p x p numbers), lambda and the leverage.
    let dims = payload.len() - 16 - 8 * p * p - 16;
    assert_eq!(payload[dims..dims + 8], (p as u64).to_le_bytes());
    payload[dims..dims + 8].copy_from_slice(&0u64.to_le_bytes());
    payload[dims + 8..dims + 16].copy_from_slice(&(1u64 << 61).to_le_bytes());
    let e = model_from_bytes(&model_file_of_payload(&payload), std::path::Path::new("wide.skdetail"), None).unwrap_err().to_string();
    assert!(e.contains("wide.skdetail") && e.contains("ridge Gram inverse: a 0 x 2305843009213693952 matrix does not fit"), "{e}");
}

#[test]
fn bad_training_requests_are_refused_with_the_reason() {
    let (anim, rig) = character(20);
    let options = DetailOptions { model: ModelChoice::Fixed(ModelKind::Linear), ..DetailOptions::default() };
    let frames: Vec<usize> = (0..10).collect();
    let e = fit_detail_model(&anim, &rig, &[1, 2, 25, 3], &options).unwrap_err().to_string();
    assert!(e.contains("frame 25") && e.contains("20 frames"), "{e}");
    let e = fit_detail_model(&anim, &rig, &[1, 2, 2, 3], &options).unwrap_err().to_string();
    assert!(e.contains("frame 2 is listed twice"), "{e}");
    let e = fit_detail_model(&anim, &rig, &[1, 2], &options).unwrap_err().to_string();
    assert!(e.contains("at least 3"), "{e}");
    let mut other = rig.clone();
    other.rest_positions.truncate(100);
    other.weights.joint_indices.truncate(200);
    other.weights.weights.truncate(200);
    let e = fit_detail_model(&anim, &other, &frames, &options).unwrap_err().to_string();
    assert!(e.contains("128 vertices") && e.contains("100"), "{e}");
    let e = fit_pca(Mat::<f64>::zeros(4, 6).as_ref(), BasisSize::Count(0)).unwrap_err().to_string();
    assert!(e.contains("at least 1 component"), "{e}");
    // A NaN joint transform is named by frame and joint, not a panic.
    let mut broken = rig.clone();
    broken.joint_world[5 * JOINTS + 2][(0, 0)] = f64::NAN;
    let model = fit_detail_model(&anim, &rig, &frames, &options).unwrap();
    let e = model.predict(&broken, &[5]).unwrap_err().to_string();
    assert!(e.contains("frame 5") && e.contains("joint"), "{e}");
}

/// mean + sum_k c_k b_k, one row in f64: the reference the library's matrix product is checked against.
fn reconstruct_row(basis: &skelcache::detail::PcaBasis, coefficients: &[f64]) -> Vec<f64> {
    let mut y = basis.mean.clone();
    for (c, b) in coefficients.iter().zip(&basis.components) {
        for (&v, o) in b.points.iter().zip(&b.offsets) {
            for a in 0..3 {
                y[3 * v as usize + a] += c * o[a] as f64;
            }
        }
    }
    y
}

#[test]
fn reconstruct_all_into_equals_row_by_row_reconstruction() {
    use skelcache::detail::PcaBasis;
    // Dense components, and a mesh of more points than one gathered block (4,096) whose
    // components overlap in chains, leave gaps and share no points with others.
    let value = |i: usize| ((i * 7919) % 101) as f32 / 50.0 - 1.0;
    let dense = |k: usize, v: usize| (0..k).map(|c| BlendShape::from_dense(&(0..v).map(|p| [0, 1, 2].map(|a| value(c * 3 * v + 3 * p + a))).collect::<Vec<_>>())).collect::<Vec<_>>();
    let v = 10_000;
    let sparse: Vec<BlendShape> = [(0..3000), (2500..6000), (6000..6001), (7000..10_000), (0..10_000), (8000..8100)]
        .into_iter()
        .enumerate()
        .map(|(c, range)| {
            let points: Vec<u32> = range.filter(|p| p % 7 != c).map(|p| p as u32).collect();
            let offsets: Vec<[f32; 3]> = points.iter().map(|&p| [0, 1, 2].map(|a| value(c * 31 + 3 * p as usize + a))).collect();
            BlendShape::from_points(&points, &offsets)
        })
        .collect();
    for (vertices, components) in [(12, dense(5, 12)), (v, sparse)] {
        let (k, d) = (components.len(), 3 * vertices);
        let basis = PcaBasis { dimension: d, mean: (0..d).map(|j| j as f64 * 0.1).collect(), components, singular_values: vec![1.0; k], energy_kept: 1.0 };
        let coefficients: Vec<Vec<f64>> = (0..9).map(|f| (0..k).map(|c| ((f * 3 + c) as f64).sin()).collect()).collect();
        let mut all = vec![0.0f32; coefficients.len() * d];
        basis.reconstruct_all_into(&coefficients, &mut all);
        for (row, c) in all.chunks_exact(d).zip(&coefficients) {
            for (a, b) in row.iter().zip(reconstruct_row(&basis, c)) {
                assert!((*a as f64 - b).abs() <= 1e-5 * b.abs().max(1.0), "{vertices} vertices: {a} vs {b}");
            }
        }
    }
}

#[test]
fn dual_quaternion_residuals_bake_back_to_the_input() {
    // The residual inverts the transform that dual-quaternion skinning applies, so skinning the
    // rest mesh plus it gives the input back, as it does under linear blend skinning.
    let (anim, mut rig) = character(30);
    for method in [SkinningMethod::Linear, SkinningMethod::DualQuaternion] {
        rig.method = method;
        for f in [0, 7, 29] {
            let offsets: Vec<[f32; 3]> = frame_residuals(&anim, &rig, f, ResidualSpace::Rest).unwrap().iter().map(|o| o.map(|x| x as f32)).collect();
            let back = skin_with_offsets(&rig, f, Some(&offsets), ResidualSpace::Rest);
            let worst = back.iter().zip(anim.frame(f)).map(|(a, x)| (0..3).map(|k| (a[k] - x[k]).abs()).fold(0.0f32, f32::max)).fold(0.0, f32::max);
            assert!(worst < 1e-5, "{method:?} frame {f}: {worst}");
        }
    }
}

#[test]
fn dual_quaternion_skinning_moves_a_vertex_rigidly_between_two_joints() {
    // Independent check of the blend: half-way between a joint at rest and one turned by 90
    // degrees about z, a vertex turns by 45 degrees (linear blend shrinks it instead).
    let (_, mut rig) = character(2);
    let v = 0;
    let turn = Transform::from(Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).to_homogeneous());
    let matrices = vec![Transform::identity(), turn];
    rig.weights = SkinWeights { influences: 2, joint_indices: vec![0, 1], weights: vec![0.5, 0.5] };
    let p = [1.0f32, 0.0, 0.0];
    let dq = skin(&[p], &rig.weights, &matrices, SkinningMethod::DualQuaternion)[v];
    let half = std::f32::consts::FRAC_1_SQRT_2;
    assert!((dq[0] - half).abs() < 1e-6 && (dq[1] - half).abs() < 1e-6 && dq[2].abs() < 1e-6, "{dq:?}");
    let lbs = skin(&[p], &rig.weights, &matrices, SkinningMethod::Linear)[v];
    assert!((lbs[0] - 0.5).abs() < 1e-6 && (lbs[1] - 0.5).abs() < 1e-6, "{lbs:?}");
}

#[test]
fn blend_shape_weights_lie_inside_the_unit_range_and_rebuild_the_pca() {
    let (anim, rig) = character(60);
    let frames: Vec<usize> = (0..60).collect();
    let y = residual_matrix(&anim, &rig, &frames, ResidualSpace::Rest).unwrap();
    let pca = fit_pca(y.as_ref(), BasisSize::Count(4)).unwrap();
    let shapes = ShapeBasis::from_pca(pca.basis.clone(), &pca.coefficients);
    let scale = y.col_iter().flat_map(|c| c.iter().copied()).fold(0.0f64, |m, x| m.max(f64::from(x).abs()));
    for i in 0..frames.len() {
        let c: Vec<f64> = (0..4).map(|k| pca.coefficients[(i, k)]).collect();
        let w = shapes.weights_of(&c);
        for (k, &x) in w.iter().enumerate() {
            assert!(x >= WEIGHT_MARGIN - 1e-9 && x <= 1.0 - WEIGHT_MARGIN + 1e-9, "frame {i} shape {k}: weight {x}");
        }
        let mut rebuilt = vec![0.0f32; y.ncols()];
        shapes.reconstruct_all_into(&[w], &mut rebuilt);
        let reference = reconstruct_row(&pca.basis, &c);
        let worst = rebuilt.iter().zip(&reference).map(|(a, b)| (*a as f64 - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-5 * scale, "frame {i}: {worst} against offsets up to {scale}");
    }
    // Each component's extreme training weights sit exactly at the margins.
    for k in 0..4 {
        let w: Vec<f64> = (0..frames.len()).map(|i| shapes.weights_of(&(0..4).map(|j| pca.coefficients[(i, j)]).collect::<Vec<_>>())[k]).collect();
        let (lo, hi) = w.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        assert!((lo - WEIGHT_MARGIN).abs() < 1e-9 && (hi - (1.0 - WEIGHT_MARGIN)).abs() < 1e-9, "shape {k}: {lo}..{hi}");
    }
}

#[test]
fn the_predicted_regional_basis_is_no_bigger_and_as_good_on_held_out_frames() {
    let (anim, rig) = character(100);
    let (train, test) = every5(100);
    let held_out = |basis: BasisSize, offset_tolerance: f64| {
        let options = DetailOptions { model: ModelChoice::Fixed(ModelKind::Gp), basis, offset_tolerance, ..DetailOptions::default() };
        let model = fit_detail_model(&anim, &rig, &train, &options).unwrap();
        let (meshes, _) = model.predict_positions(&rig, &test).unwrap();
        let e: f64 = test.iter().enumerate().map(|(i, &f)| meshes[i].iter().zip(anim.frame(f)).map(|(a, x)| (0..3).map(|k| ((a[k] - x[k]) as f64).powi(2)).sum::<f64>()).sum::<f64>()).sum();
        // What a stage stores: the (shape, vertex) offsets that are not zero.
        let stored: usize = model.basis.shapes().iter().map(|s| s.offsets.iter().filter(|o| o.iter().any(|&x| x != 0.0)).count()).sum();
        (stored, e.sqrt())
    };
    let (energy_stored, energy_error) = held_out(BasisSize::Energy(0.999), 0.0);
    let (predicted_stored, predicted_error) = held_out(BasisSize::Predicted, 0.0);
    assert!(predicted_stored < energy_stored, "predicted: {predicted_stored} offsets stored, the energy rule {energy_stored}");
    // This character's residual is exactly rank 8 and noise-free: the global basis predicts it to
    // 1e-5 of skinning's error, and the regional one, which leaves out each region's last 1e-5 of
    // energy, to below 1e-3 of it (on the built-in character both land within 1 %: BENCHMARKS.md).
    let coarse = {
        let skinned: f64 = test.iter().map(|&f| skin(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f), SkinningMethod::Linear).iter().zip(anim.frame(f)).map(|(a, x)| (0..3).map(|k| ((a[k] - x[k]) as f64).powi(2)).sum::<f64>()).sum::<f64>()).sum();
        skinned.sqrt()
    };
    assert!(energy_error < 1e-4 * coarse && predicted_error < 1e-3 * coarse, "held-out error {predicted_error} (energy rule {energy_error}) against skinning's {coarse}");
    // Dropping the offsets shorter than a millionth of the diagonal does not move the result.
    let (_, sparse_error) = held_out(BasisSize::Predicted, 1e-6);
    assert!((sparse_error - predicted_error).abs() < 1e-3 * predicted_error.max(1e-9) + 1e-6 * anim.diagonal(), "{sparse_error} vs {predicted_error}");
}

/// The rest-space residual matrix of the test character's first `frames` frames, and its joint regions.
fn regional_residuals(frames: usize) -> (Mat<f32>, Vec<Vec<usize>>) {
    let (anim, rig) = character(frames);
    let all: Vec<usize> = (0..frames).collect();
    (residual_matrix(&anim, &rig, &all, ResidualSpace::Rest).unwrap(), skelcache::detail::model::joint_regions(&rig))
}

#[test]
fn a_regional_basis_is_rebuilt_point_by_point_as_the_dense_product_would() {
    // Regional components move their region's points only: the reconstruction takes the sparse
    // path, checked here against the plain f64 sum mean + sum_k w_k shape_k.
    let (y, regions) = regional_residuals(60);
    assert!(regions.len() >= 3);
    let pca = skelcache::detail::pca::fit_regional_pca(y.as_ref(), &regions, &vec![BasisSize::Count(2); regions.len()]).unwrap();
    let shapes = ShapeBasis::from_pca(pca.basis.clone(), &pca.coefficients);
    let k = shapes.component_count();
    let weights: Vec<Vec<f64>> = (0..5).map(|f| (0..k).map(|c| 0.1 + 0.8 * (((f * 7 + c * 3) % 11) as f64 / 10.0)).collect()).collect();
    let mut rebuilt = vec![0.0f32; weights.len() * y.ncols()];
    shapes.reconstruct_all_into(&weights, &mut rebuilt);
    let scale = shapes.basis.mean.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-12);
    for (f, w) in weights.iter().enumerate() {
        let reference = reconstruct_row(&shapes.basis, w);
        let worst = rebuilt[f * y.ncols()..(f + 1) * y.ncols()].iter().zip(&reference).map(|(a, b)| (*a as f64 - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-5 * scale, "frame {f}: {worst}");
    }
}

#[test]
fn the_live_predictor_gives_the_weights_and_confidence_of_a_bake_frame_by_frame() {
    use skelcache::detail::live::LivePredictor;
    let (anim, mut rig) = character(40);
    let train: Vec<usize> = (0..40).collect();
    // Frames 20-21 bent beyond the training motion: the confidence must follow there too.
    for f in [20, 21] {
        let world = chain_world(f, &[0.0, 2.0, -2.0, 2.0]);
        rig.joint_world[f * JOINTS..(f + 1) * JOINTS].copy_from_slice(&world);
    }
    let frames = [0, 1, 13, 20, 21, 22, 39];
    let p = std::path::Path::new("stage.usdc");
    for kind in [ModelKind::Sgplvm, ModelKind::Gp, ModelKind::Linear, ModelKind::None] {
        let model = fit_detail_model(&anim, &rig, &train, &DetailOptions { model: ModelChoice::Fixed(kind), ..DetailOptions::default() }).unwrap();
        let live = LivePredictor::from_payload(&model_to_bytes(&model, BasisStorage::BlendShapes), &rig.skeleton.parents, p).unwrap();
        let bake = model.predict(&rig, &frames).unwrap();
        for (i, &f) in frames.iter().enumerate() {
            // Frame t and t-1, clamped at frame 0 as the bake clamps them.
            let local: Vec<Vec<Transform>> = (0..2).map(|h| rig.joint_local_of_frame(f - h.min(f))).collect();
            let one = live.predict(&local).unwrap();
            let apart = one.weights.iter().zip(&bake.weights[i]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            // The variance is a difference of near-equal sums (kernel variance minus the
            // explained part): one frame on its own sums in another order than a bake's matrix product.
            assert!(apart < 1e-9 && (one.confidence - bake.confidence[i]).abs() < 1e-6, "{} frame {f}: weights {apart:e} apart, confidence {} vs {}", kind.name(), one.confidence, bake.confidence[i]);
        }
    }
    // Another hierarchy, or another look-back, is refused with the reason.
    let model = fit_detail_model(&anim, &rig, &train, &DetailOptions { model: ModelChoice::Fixed(ModelKind::Linear), ..DetailOptions::default() }).unwrap();
    let payload = model_to_bytes(&model, BasisStorage::BlendShapes);
    let flat = vec![None; rig.skeleton.joint_count()];
    let e = LivePredictor::from_payload(&payload, &flat, p).err().unwrap().to_string();
    assert!(e.contains("stage.usdc") && e.contains("hierarchy"), "{e}");
    let live = LivePredictor::from_payload(&payload, &rig.skeleton.parents, p).unwrap();
    let e = live.predict(&[rig.joint_local_of_frame(3)]).unwrap_err().to_string();
    assert!(e.contains("2 frames, 1 were given"), "{e}");
}

#[test]
fn a_validation_split_from_the_gram_matrices_is_the_pca_of_its_training_rows() {
    // The split's PCA is computed from the regions' Gram matrices alone; here it is checked against
    // the PCA fitted to the training rows' values, with the test rows projected by hand (the
    // difference of each test row to the training mean, dotted with each component).
    let (y, regions) = regional_residuals(60);
    let sizes = vec![BasisSize::Count(3); regions.len()];
    let train: Vec<usize> = (0..60).filter(|i| i % 5 != 4).collect();
    let test: Vec<usize> = (0..60).filter(|i| i % 5 == 4).collect();
    let grams = skelcache::detail::pca::RegionGrams::new(y.as_ref(), &regions).unwrap();
    let split = grams.split(&train, &test, &sizes).unwrap();
    let train_rows = Mat::from_fn(train.len(), y.ncols(), |i, j| y[(train[i], j)]);
    let direct = skelcache::detail::pca::fit_regional_pca(train_rows.as_ref(), &regions, &sizes).unwrap();
    let k = direct.basis.component_count();
    assert_eq!(split.coefficients.ncols(), k);
    assert_eq!(split.component_regions, direct.component_regions);
    let d = y.ncols();
    let scale = (0..k).map(|c| direct.basis.singular_values[c]).fold(0.0, f64::max);
    for c in 0..k {
        // An eigenvector's sign is arbitrary: align the split's component with the direct one.
        let dot: f64 = (0..train.len()).map(|i| split.coefficients[(i, c)] * direct.coefficients[(i, c)]).sum();
        let sign = dot.signum();
        for i in 0..train.len() {
            assert!((sign * split.coefficients[(i, c)] - direct.coefficients[(i, c)]).abs() < 1e-6 * scale, "train row {i}, component {c}");
        }
        for (t, &s) in test.iter().enumerate() {
            let component = direct.basis.components[c].dense(d / 3);
            let by_hand: f64 = (0..d).map(|j| component.as_flattened()[j] as f64 * (f64::from(y[(s, j)]) - direct.basis.mean[j])).sum();
            assert!((sign * split.test_coefficients[t][c] - by_hand).abs() < 1e-5 * scale, "test row {s}, component {c}: {} vs {by_hand}", split.test_coefficients[t][c]);
        }
    }
    for (r, region) in regions.iter().enumerate() {
        let by_hand: f64 = test
            .iter()
            .map(|&s| region.iter().flat_map(|&v| 3 * v..3 * v + 3).map(|j| (f64::from(y[(s, j)]) - direct.basis.mean[j]).powi(2)).sum::<f64>())
            .sum();
        assert!((split.test_base[r] - by_hand).abs() < 1e-9 * by_hand.max(1e-12) + 1e-12, "region {r}: {} vs {by_hand}", split.test_base[r]);
    }
}

#[test]
fn long_motions_train_on_evenly_spaced_runs_of_consecutive_frames() {
    use skelcache::detail::model::training_subset;
    let frames: Vec<usize> = (10..2010).collect();
    let picked = training_subset(&frames, 400);
    assert_eq!(picked.len(), 400);
    assert_eq!((picked[0], *picked.last().unwrap()), (10, 2009), "the subset spans the motion");
    assert!(picked.windows(2).all(|w| w[0] < w[1]), "in order, no repeats");
    // Runs of 4 consecutive frames (the sgplvm's transitions), spaced evenly.
    for run in picked.chunks(4) {
        assert!(run.windows(2).all(|w| w[1] == w[0] + 1), "{run:?}");
    }
    let gaps: Vec<usize> = picked.chunks(4).collect::<Vec<_>>().windows(2).map(|w| w[1][0] - w[0][0]).collect();
    assert!(gaps.iter().max().unwrap() - gaps.iter().min().unwrap() <= 1, "{gaps:?}");
    // Short motions, and 0 (no cap), keep every frame.
    assert_eq!(training_subset(&frames[..300], 400), frames[..300].to_vec());
    assert_eq!(training_subset(&frames, 0), frames);
}

#[test]
fn rest_offsets_follow_the_capped_inverse_on_either_side_of_the_floor() {
    // Well-conditioned blends skip the SVD: on random blends whose smallest singular value is
    // 0.05-1.0 of the largest, the offset is still V diag(1 / max(s, floor s_max)) U^T w.
    use skelcache::detail::residuals::{rest_offset, REST_OFFSET_FLOOR};
    let mut state = 3u64;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut exact, mut capped) = (0, 0);
    for _ in 0..400 {
        let u = Rotation3::from_euler_angles(6.0 * next(), 6.0 * next(), 6.0 * next());
        let v = Rotation3::from_euler_angles(6.0 * next(), 6.0 * next(), 6.0 * next());
        let largest = 0.5 + next();
        let ratio = 0.05 + 0.95 * next();
        let sigma = Vector3::new(largest, largest * (ratio + (1.0 - ratio) * next()), largest * ratio);
        let a = u.matrix() * nalgebra::Matrix3::from_diagonal(&sigma) * v.matrix().transpose();
        let w = Vector3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 0.01;
        let floor = REST_OFFSET_FLOOR * largest;
        let expected = v.matrix() * Vector3::from_fn(|i, _| (u.matrix().transpose() * w)[i] / sigma[i].max(floor));
        let r = rest_offset(&a, w).unwrap();
        assert!((r - expected).norm() < 1e-10 * (1.0 + expected.norm()), "ratio {ratio}: {r:?} against {expected:?}");
        if ratio >= REST_OFFSET_FLOOR { exact += 1 } else { capped += 1 }
    }
    assert!(exact > 100 && capped > 10, "{exact} exact and {capped} capped blends");
}

#[test]
fn rest_offsets_of_a_collapsing_blend_are_capped_and_rigid_ones_exact() {
    use skelcache::detail::residuals::{rest_offset, REST_OFFSET_FLOOR};
    // Half-way between a joint at rest and one turned by theta about z, linear blend skinning
    // gives A = (I + Rz(theta)) / 2 = cos(theta/2) Rz(theta/2) in the xy plane and 1 along z.
    for theta in [0.5f64, 2.0, 3.0] {
        let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), theta);
        let a = (nalgebra::Matrix3::identity() + turn.matrix()) * 0.5;
        let w = Vector3::new(0.01, -0.004, 0.002);
        let r = rest_offset(&a, w).unwrap();
        // Independent: undo the half turn, divide the xy part by its singular value, capped at
        // the floor times the largest singular value (1, along z).
        let back = Rotation3::from_axis_angle(&Vector3::z_axis(), -theta / 2.0) * w;
        let sigma = (theta / 2.0).cos().max(REST_OFFSET_FLOOR);
        let expected = Vector3::new(back.x / sigma, back.y / sigma, back.z);
        assert!((r - expected).norm() < 1e-12, "theta {theta}: {r:?} vs {expected:?}");
        if (theta / 2.0).cos() >= REST_OFFSET_FLOOR {
            // Above the floor the offset is the exact inverse: A r is the world residual.
            assert!((a * r - w).norm() < 1e-12, "theta {theta}");
        } else {
            // At 3 rad the exact inverse would be 14 times w; the cap keeps it within 1 / floor.
            assert!(r.norm() <= w.norm() / REST_OFFSET_FLOOR + 1e-12 && r.norm() > 2.0 * w.norm());
        }
    }
    // A rigid transform is inverted exactly, a zero one refused.
    let rigid = *Rotation3::from_euler_angles(0.3, -1.2, 2.5).matrix();
    let w = Vector3::new(0.02, 0.01, -0.03);
    assert!((rest_offset(&rigid, w).unwrap() - rigid.transpose() * w).norm() < 1e-12);
    assert!(rest_offset(&nalgebra::Matrix3::zeros(), w).is_none());
}

#[test]
fn differences_and_root_motion_features_match_the_motion_and_the_live_path() {
    use skelcache::detail::features::{joint_features_of_local, HistoryEncoding};
    let (_, rig) = character(12);
    let t = 7;
    let frames = joint_features(&rig, &[t], &FeatureSpec { history: 3, ..FeatureSpec::default() }).unwrap();
    let spec = FeatureSpec { history: 3, encoding: HistoryEncoding::Differences, root_motion: true, ..FeatureSpec::default() };
    let got = joint_features(&rig, &[t], &spec).unwrap();
    let w = 3 * (JOINTS - 1);
    assert_eq!(got.len(), 3 * w + 9);
    // Backward differences of the plain frames' rotations.
    for k in 0..w {
        let (a, b, c) = (frames[k], frames[w + k], frames[2 * w + k]);
        assert!((got[k] - a).abs() < 1e-12 && (got[w + k] - (a - b)).abs() < 1e-12 && (got[2 * w + k] - (a - 2.0 * b + c)).abs() < 1e-12);
    }
    // The root of `chain_world`: at 0.3 sin(0.05 f), 0, 0.01 f, turned by 0.02 f about y.
    let position = |f: f64| Vector3::new(0.3 * (0.05 * f).sin(), 0.0, 0.01 * f);
    let now = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.02 * t as f64);
    let f = t as f64;
    let velocity = now.inverse() * (position(f) - position(f - 1.0));
    let acceleration = now.inverse() * (position(f) - 2.0 * position(f - 1.0) + position(f - 2.0));
    let root = &got[3 * w..];
    for k in 0..3 {
        assert!((root[k] - velocity[k]).abs() < 1e-9, "velocity {k}: {} vs {}", root[k], velocity[k]);
        assert!((root[6 + k] - acceleration[k]).abs() < 1e-9, "acceleration {k}");
    }
    assert!(root[3].abs() < 1e-9 && (root[4] + 0.02).abs() < 1e-9 && root[5].abs() < 1e-9, "turn {:?}", &root[3..6]);
    // The live path (a DCC's local transforms) gives the same vector.
    let local: Vec<Vec<Transform>> = (0..3).map(|h| rig.joint_local_of_frame(t - h)).collect();
    assert_eq!(joint_features_of_local(&rig.skeleton, &local, &spec).unwrap(), got);
}

#[test]
fn a_region_wider_than_a_block_has_the_singular_values_of_the_centred_matrix() {
    // RegionGrams and the components go through a region a few thousand columns at a time: a
    // region of 3,000 points (9,000 values) takes three blocks, whose sums must be the whole's.
    let (n, points) = (12, 3000);
    let mut state = 7u64;
    let mut random = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64) - 0.5
    };
    let y = Mat::<f32>::from_fn(n, 3 * points, |_, _| random() as f32);
    let fit = fit_pca(y.as_ref(), BasisSize::Count(n)).unwrap();
    let centred = nalgebra::DMatrix::<f64>::from_fn(n, 3 * points, |i, j| {
        f64::from(y[(i, j)]) - (0..n).map(|r| f64::from(y[(r, j)])).sum::<f64>() / n as f64
    });
    let reference = centred.clone().svd(false, false).singular_values;
    assert_eq!(fit.basis.singular_values.len(), n - 1, "a centred 12-row matrix has rank 11");
    for (k, s) in fit.basis.singular_values.iter().enumerate() {
        assert!((s - reference[k]).abs() < 1e-9 * reference[0], "singular value {k}: {s} against {}", reference[k]);
    }
    // Every row is rebuilt from all of its components.
    for i in 0..n {
        for j in (0..3 * points).step_by(997) {
            let rebuilt: f64 = fit.basis.mean[j]
                + (0..n - 1).map(|k| fit.coefficients[(i, k)] * f64::from(fit.basis.components[k].dense(points)[j / 3][j % 3])).sum::<f64>();
            assert!((rebuilt - f64::from(y[(i, j)])).abs() < 1e-5, "row {i}, value {j}: {rebuilt} against {}", y[(i, j)]);
        }
    }
}
