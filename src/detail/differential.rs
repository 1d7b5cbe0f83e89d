//! The DIF residual space: the detail as differential coordinates (`detail::laplacian`). The
//! residual of vertex `v` is the input's differential coordinate minus the skinned mesh's, plus the
//! mean offset from skinning of the vertex's connected piece (which the coordinates cannot hold),
//! turned into the vertex's rest frame: `r_v = R_v^T ((L (x - s))_v + mean over v's piece of
//! (x - s))`, with `s` the skinned mesh and `R_v` the rotation of the vertex's blended skinning
//! transform (the polar factor of the blended matrix under linear blend skinning, the blended
//! rotation under dual-quaternion skinning), so that the detail turns with the character. A
//! residual is a 3-vector per vertex like the other spaces', so the basis and the regressors are
//! unchanged. Without the piece's mean, a piece's swing as a whole (a skirt's) would be lost: on
//! the small synthetic character with its true rig, up to 0.28 % of the diagonal, beside 8e-6 %
//! for the rest of the round trip (at eps 1e-8).
//!
//! Reconstruction, with `t = R r` (the residuals turned back) and `P` the mean over each piece:
//! `y = s + u + P t`, `u` the least-squares offset with the coordinates `(I - P) t`:
//! `min |L u - (I - P) t|^2 + eps |u|^2`. `L` is symmetric and annihilates what is constant on a
//! piece (`L P = P L = 0`), so on the round trip `(I - P) t = L (x - s)` and `P t = P (x - s)`,
//! `u -> (x - s) - P (x - s)` as `eps -> 0`, and `y -> x`. A small pull of every vertex towards
//! its skinned position (`eps`) rather than anchors: it needs no choice of anchor vertices (and
//! loses no vertex's detail to one) and keeps `L^T L + eps I` positive
//! definite. That matrix is the rig's own: it is factored once (sparse Cholesky) and each frame is
//! three solves. The smoothest offsets are damped by `eps / (mu + eps)` (`mu`: their eigenvalue
//! of `L^T L`): exact in the limit `eps -> 0`, which prediction errors forbid (`DIF_REGULARISATION`).

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::detail::laplacian::UniformLaplacian;
use crate::error::{Error, Result};
use crate::math::skinning::JointSkinning;
use crate::model::{MeshAnimation, Rig, Topology};
use crate::rig::mesh_graph::connected_components;
use crate::rig::point;
use crate::rig::rigid::nearest_rotation;

/// The `eps` of the reconstruction (dimensionless: the uniform Laplacian's entries are too). Not
/// near 0: `L^T L` is nearly singular on a mesh's smoothest offsets, so a reconstruction that
/// trusts the coordinates there turns a model's small errors in them into large smooth ones
/// (held-out every5 on the built-in character, gp: hybrid 0.83 % of the diagonal at 1e-8, 0.35 %
/// at 1e-5, 0.098 % at 3e-4, 0.089 % at 1e-3, 0.093 % at 3e-3, 0.106 % at 1e-2, coarse 0.187 %);
/// the pull towards skinning is the price in the round trip (`examples/bench_dif.rs`).
pub const DIF_REGULARISATION: f64 = 1e-3;

/// The faces DIF residuals need, or an error naming the animation.
pub fn dif_topology(animation: &MeshAnimation) -> Result<&Topology> {
    match &animation.topology {
        Some(t) if t.face_count() > 0 => Ok(t),
        _ => Err(Error::invalid(
            &animation.name,
            "--space dif needs the mesh's faces (the Laplacian of its topology), and this input has none: give --topology MESH.obj",
        )),
    }
}

/// Frame `f` of `rig` per vertex: the skinned positions (V) and the rotations of the vertices'
/// blended skinning transforms (V).
fn skinned_frame(rig: &Rig, f: usize) -> (Vec<Vector3<f64>>, Vec<Matrix3<f64>>) {
    let joints = JointSkinning::of_frame(rig, f);
    rig.rest_positions
        .par_iter()
        .enumerate()
        .map(|(v, p)| {
            let transform = joints.vertex_transform(&rig.weights, v);
            let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            (transform.apply(p), nearest_rotation(&transform.linear))
        })
        .unzip()
}

fn vectors(points: &[[f32; 3]]) -> Vec<Vector3<f64>> {
    points.iter().map(point).collect()
}

/// The DIF space of one mesh: its Laplacian and its connected pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct DifferentialSpace {
    pub laplacian: UniformLaplacian,
    /// The connected piece of each vertex (along edges; a vertex on no face is a piece of its own).
    pub piece: Vec<usize>,
    pub piece_sizes: Vec<usize>,
}

impl DifferentialSpace {
    /// `P x`: each vertex's piece's mean of `x` (V vectors).
    fn piece_means(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut sums = vec![Vector3::zeros(); self.piece_sizes.len()];
        for (p, x) in self.piece.iter().zip(x) {
            sums[*p] += x;
        }
        sums.iter_mut().zip(&self.piece_sizes).for_each(|(s, &n)| *s /= n as f64);
        self.piece.iter().map(|&p| sums[p]).collect()
    }
}

impl DifferentialSpace {
    /// The space of `animation`'s faces (an error naming it when it has none).
    pub fn of_animation(animation: &MeshAnimation) -> Result<Self> {
        let topology = dif_topology(animation)?;
        let laplacian = UniformLaplacian::new(topology, animation.vertex_count, &animation.name)?;
        let (piece, count) = connected_components(&laplacian.neighbours);
        let mut piece_sizes = vec![0; count];
        piece.iter().for_each(|&p| piece_sizes[p] += 1);
        Ok(DifferentialSpace { laplacian, piece, piece_sizes })
    }

    /// DIF residuals of `input` (V points) against frame `f` of `rig`:
    /// `R_v^T ((L (x - s))_v + (P (x - s))_v)`, V vectors.
    pub fn residuals(&self, rig: &Rig, f: usize, input: &[[f32; 3]]) -> Vec<[f64; 3]> {
        let (skinned, rotations) = skinned_frame(rig, f);
        let offset: Vec<Vector3<f64>> = vectors(input).iter().zip(&skinned).map(|(x, s)| x - s).collect();
        let means = self.piece_means(&offset);
        self.laplacian.apply(&offset).iter().zip(&means).zip(&rotations).map(|((d, m), r)| (r.transpose() * (d + m)).into()).collect()
    }

    /// The factored reconstruction of this mesh, with `eps` (`DIF_REGULARISATION` by default).
    pub fn reconstruction(&self, eps: f64) -> Result<DifReconstruction> {
        let factor = self
            .laplacian
            .normal_matrix(eps)?
            .sp_cholesky(Side::Lower)
            .map_err(|e| Error::invalid("DIF reconstruction", format!("L^T L + {eps:e} I is not positive definite ({e})")))?;
        Ok(DifReconstruction { space: self.clone(), factor })
    }
}

/// `L^T L + eps I` of one mesh, factored: meshes from DIF residuals.
#[derive(Debug)]
pub struct DifReconstruction {
    space: DifferentialSpace,
    factor: Llt<usize, f64>,
}

impl DifReconstruction {
    /// Frame `f` of `rig` with DIF `residuals` (V): `y = s + u + P t` with `t = R r` and
    /// `(L^T L + eps I) u = L^T (I - P) t = L t`, the normal equations of the least squares above,
    /// for the offset from skinning (small, so that the positions' magnitude costs no precision).
    pub fn reconstruct(&self, rig: &Rig, f: usize, residuals: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let (skinned, rotations) = skinned_frame(rig, f);
        let turned: Vec<Vector3<f64>> = vectors(residuals).iter().zip(&rotations).map(|(r, rot)| rot * r).collect();
        let rhs = self.space.laplacian.apply(&turned);
        let mut u = Mat::from_fn(rhs.len(), 3, |v, k| rhs[v][k]);
        self.factor.solve_in_place(u.as_mut());
        let means = self.space.piece_means(&turned);
        skinned.iter().zip(&means).enumerate().map(|(v, (s, m))| std::array::from_fn(|k| (s[k] + u[(v, k)] + m[k]) as f32)).collect()
    }
}
