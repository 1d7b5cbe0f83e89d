//! The DIF residual space: the detail as differential coordinates (`detail::laplacian`). The
//! residual of vertex `v` is the input's differential coordinate minus the skinned mesh's, turned
//! into the vertex's rest frame: `r_v = R_v^T (L x - L s)_v`, with `s` the skinned mesh and `R_v`
//! the rotation of the vertex's blended skinning transform (the polar factor of the blended matrix
//! under linear blend skinning, the blended rotation under dual-quaternion skinning), so that the
//! detail turns with the character. A residual is a 3-vector per vertex like the other spaces',
//! so the basis and the regressors are unchanged.
//!
//! Reconstruction: the mesh `y` with `min |L y - (L s + R r)|^2 + eps |y - s|^2`: a small pull of
//! every vertex towards its skinned position rather than anchors, because it needs no choice of
//! anchor vertices (and loses no vertex's detail to one) and keeps `L^T L + eps I` positive
//! definite on every piece of a multi-piece mesh. That matrix is the rig's own: it is factored once
//! (sparse Cholesky) and each frame is three solves. The differential coordinates do not see
//! where a piece sits, so the mean of the input's offset from skinning over each connected piece
//! is not carried (y keeps s's), and the smoothest offsets are damped by `eps / (mu + eps)`
//! (`mu`: their eigenvalue of `L^T L`); `DIF_REGULARISATION` is small beside the `mu` of a
//! mesh's smoothest non-constant modes.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::detail::laplacian::UniformLaplacian;
use crate::error::{Error, Result};
use crate::math::skinning::JointSkinning;
use crate::model::{MeshAnimation, Rig, Topology};
use crate::rig::rigid::nearest_rotation;

/// The `eps` of the reconstruction (dimensionless: the uniform Laplacian's entries are too).
pub const DIF_REGULARISATION: f64 = 1e-8;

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
    points.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect()
}

/// The DIF space of one mesh: its Laplacian.
#[derive(Debug, Clone, PartialEq)]
pub struct DifferentialSpace {
    pub laplacian: UniformLaplacian,
}

impl DifferentialSpace {
    /// The space of `animation`'s faces (an error naming it when it has none).
    pub fn of_animation(animation: &MeshAnimation) -> Result<Self> {
        let topology = dif_topology(animation)?;
        Ok(DifferentialSpace { laplacian: UniformLaplacian::new(topology, animation.vertex_count, &animation.name)? })
    }

    /// DIF residuals of `input` (V points) against frame `f` of `rig`: `R_v^T (L (x - s))_v`, V vectors.
    pub fn residuals(&self, rig: &Rig, f: usize, input: &[[f32; 3]]) -> Vec<[f64; 3]> {
        let (skinned, rotations) = skinned_frame(rig, f);
        let offset: Vec<Vector3<f64>> = vectors(input).iter().zip(&skinned).map(|(x, s)| x - s).collect();
        self.laplacian.apply(&offset).iter().zip(&rotations).map(|(d, r)| (r.transpose() * d).into()).collect()
    }

    /// The factored reconstruction of this mesh, with `eps` (`DIF_REGULARISATION` by default).
    pub fn reconstruction(&self, eps: f64) -> Result<DifReconstruction> {
        let factor = self
            .laplacian
            .normal_matrix(eps)?
            .sp_cholesky(Side::Lower)
            .map_err(|e| Error::invalid("DIF reconstruction", format!("L^T L + {eps:e} I is not positive definite ({e})")))?;
        Ok(DifReconstruction { laplacian: self.laplacian.clone(), factor })
    }
}

/// `L^T L + eps I` of one mesh, factored: meshes from DIF residuals.
#[derive(Debug)]
pub struct DifReconstruction {
    laplacian: UniformLaplacian,
    factor: Llt<usize, f64>,
}

impl DifReconstruction {
    /// Frame `f` of `rig` with DIF `residuals` (V): `y = s + u` with
    /// `(L^T L + eps I) u = L^T (R r)`, the normal equations of the least squares above written
    /// for the offset from skinning (small, so that the positions' magnitude costs no precision).
    pub fn reconstruct(&self, rig: &Rig, f: usize, residuals: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let (skinned, rotations) = skinned_frame(rig, f);
        let turned: Vec<Vector3<f64>> = vectors(residuals).iter().zip(&rotations).map(|(r, rot)| rot * r).collect();
        let rhs = self.laplacian.apply_transpose(&turned);
        let mut u = Mat::from_fn(rhs.len(), 3, |v, k| rhs[v][k]);
        self.factor.solve_in_place(u.as_mut());
        skinned.iter().enumerate().map(|(v, s)| [(s.x + u[(v, 0)]) as f32, (s.y + u[(v, 1)]) as f32, (s.z + u[(v, 2)]) as f32]).collect()
    }
}
