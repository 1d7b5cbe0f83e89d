//! Skinning: rest positions and per-joint skinning matrices to deformed positions, by linear blend
//! skinning or dual-quaternion skinning (which blends rigid motions without the candy-wrapper
//! collapse of blended matrices).
//!
//! Both methods move a vertex by one affine transform of its own, `x = A p + t`, that depends on
//! its weights and the joints' matrices but not on where the vertex is: the weighted sum of the
//! matrices (linear blend), or the rotation and translation of the normalised blend of the
//! joints' dual quaternions. `VertexTransform` is that transform, and it is the one definition of
//! skinning here: skinning applies it, detail offsets are added before it (rest space, as UsdSkel
//! applies blend shapes) or after it (world space), and the residuals invert it
//! (`detail::residuals`), so a residual computed from an input always bakes back to the input,
//! whichever the method.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::model::{Rig, SkinWeights, SkinningMethod, Transform};

/// Where detail offsets live: added to the rest mesh before skinning (turning with the
/// character, a native UsdSkel blend shape), or to the skinned mesh after it (the paper's choice),
/// or as differential coordinates in each vertex's rest frame (the paper's DIF space), from which
/// `detail::differential` reconstructs the mesh with its faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ResidualSpace {
    #[default]
    Rest,
    World,
    Dif,
}

impl ResidualSpace {
    pub fn name(self) -> &'static str {
        match self {
            ResidualSpace::Rest => "rest",
            ResidualSpace::World => "world",
            ResidualSpace::Dif => "dif",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "rest" => Some(ResidualSpace::Rest),
            "world" => Some(ResidualSpace::World),
            "dif" => Some(ResidualSpace::Dif),
            _ => None,
        }
    }
}

/// The transform skinning applies to one vertex: `x = linear * p + translation` (`linear` is a
/// rotation under dual-quaternion skinning).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VertexTransform {
    pub linear: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl VertexTransform {
    pub fn apply(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.linear * p + self.translation
    }

    /// The `p` with `apply(p) == x`; None when the transform is singular (weights that collapse
    /// the vertex's neighbourhood).
    pub fn solve(&self, x: Vector3<f64>) -> Option<Vector3<f64>> {
        let inverse = self.linear.try_inverse().filter(|m| m.iter().all(|c| c.is_finite()))?;
        Some(inverse * (x - self.translation))
    }
}

/// One frame's joint transforms, prepared for one skinning method.
pub enum JointSkinning {
    /// The affine rows of each matrix (world * bind^-1).
    Linear(Vec<[[f64; 4]; 3]>),
    /// Each matrix as a unit dual quaternion (real, dual).
    DualQuaternion(Vec<(Quaternion<f64>, Quaternion<f64>)>),
}

impl JointSkinning {
    /// `matrices`: per joint, world * bind^-1.
    pub fn new(matrices: &[Transform], method: SkinningMethod) -> Self {
        match method {
            SkinningMethod::Linear => {
                JointSkinning::Linear(matrices.iter().map(|m| std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))).collect())
            }
            SkinningMethod::DualQuaternion => JointSkinning::DualQuaternion(matrices.iter().map(dual_quaternion_of).collect()),
        }
    }

    /// The rig's joints at frame `f`, by the rig's method.
    pub fn of_frame(rig: &Rig, f: usize) -> Self {
        JointSkinning::new(&rig.skinning_matrices(f), rig.method)
    }

    /// The transform of vertex `v` under `weights` (influences naming no joint are ignored).
    pub fn vertex_transform(&self, weights: &SkinWeights, v: usize) -> VertexTransform {
        self.blend(weights.of_vertex(v))
    }

    /// The transform of a vertex with these (joint, weight) influences.
    pub fn blend(&self, influences: impl Iterator<Item = (usize, f32)> + Clone) -> VertexTransform {
        match self {
            JointSkinning::Linear(affine) => {
                let mut a = [[0.0f64; 4]; 3];
                for (j, w) in influences {
                    if let (true, Some(m)) = (w != 0.0, affine.get(j)) {
                        for (row, source) in a.iter_mut().zip(m) {
                            for (x, s) in row.iter_mut().zip(source) {
                                *x += w as f64 * s;
                            }
                        }
                    }
                }
                VertexTransform {
                    linear: Matrix3::from_fn(|r, c| a[r][c]),
                    translation: Vector3::new(a[0][3], a[1][3], a[2][3]),
                }
            }
            JointSkinning::DualQuaternion(dq) => {
                // Every influence is flipped into the hemisphere of the heaviest one, so that a
                // rotation and its negation (the same rigid motion) blend as one.
                let heaviest = influences.clone().filter(|(j, _)| *j < dq.len()).max_by(|a, b| a.1.total_cmp(&b.1));
                let pivot = heaviest.map_or(Quaternion::identity(), |(j, _)| dq[j].0);
                let mut real = Quaternion::new(0.0, 0.0, 0.0, 0.0);
                let mut dual = Quaternion::new(0.0, 0.0, 0.0, 0.0);
                for (j, w) in influences {
                    if let (true, Some(&(r, d))) = (w != 0.0, dq.get(j)) {
                        let s = if r.dot(&pivot) < 0.0 { -(w as f64) } else { w as f64 };
                        real += r * s;
                        dual += d * s;
                    }
                }
                let norm = real.norm();
                if !(norm > 1e-12) {
                    return VertexTransform { linear: Matrix3::identity(), translation: Vector3::zeros() };
                }
                let (real, dual) = (real / norm, dual / norm);
                let rotation = UnitQuaternion::new_unchecked(real);
                VertexTransform { linear: rotation.to_rotation_matrix().into_inner(), translation: (dual * real.conjugate()).imag() * 2.0 }
            }
        }
    }
}

/// A rigid transform as a unit dual quaternion (real part: rotation; dual part: half the
/// translation times the rotation). The matrix's rotation block is orthonormalised first.
pub fn dual_quaternion_of(matrix: &Transform) -> (Quaternion<f64>, Quaternion<f64>) {
    let r: Matrix3<f64> = matrix.fixed_view::<3, 3>(0, 0).into_owned();
    let real = UnitQuaternion::from_matrix(&r).into_inner();
    let t = Vector3::new(matrix[(0, 3)], matrix[(1, 3)], matrix[(2, 3)]);
    let dual = Quaternion::from_imag(t) * real * 0.5;
    (real, dual)
}

fn vector(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Skinning with per-joint `matrices` (world * bind^-1), overwriting the rest positions in
/// `points` with the skinned ones.
pub fn skin_in_place(points: &mut [[f32; 3]], weights: &SkinWeights, matrices: &[Transform], method: SkinningMethod) {
    let joints = JointSkinning::new(matrices, method);
    points.par_iter_mut().enumerate().for_each(|(v, p)| {
        let x = joints.vertex_transform(weights, v).apply(vector(p));
        *p = [x.x as f32, x.y as f32, x.z as f32];
    });
}

/// Skinning by either method.
pub fn skin(rest: &[[f32; 3]], weights: &SkinWeights, matrices: &[Transform], method: SkinningMethod) -> Vec<[f32; 3]> {
    let mut points = rest.to_vec();
    skin_in_place(&mut points, weights, matrices, method);
    points
}

/// Frame `f` of the rig's mesh, written over `points`, which hold the frame's detail offsets in
/// `space` (rest: added to the rest mesh before skinning; world: added after it). DIF offsets are
/// not per vertex: `flow::skinned_copy` reconstructs them with the mesh's faces and
/// `detail::apply_offsets` refuses them, so none reach here.
pub fn skin_offsets_in_place(rig: &Rig, f: usize, points: &mut [[f32; 3]], space: ResidualSpace) {
    let joints = JointSkinning::of_frame(rig, f);
    points.par_iter_mut().zip(&rig.rest_positions).enumerate().for_each(|(v, (p, rest))| {
        let transform = joints.vertex_transform(&rig.weights, v);
        let x = match space {
            ResidualSpace::Rest => transform.apply(vector(rest) + vector(p)),
            ResidualSpace::World => transform.apply(vector(rest)) + vector(p),
            ResidualSpace::Dif => unreachable!("DIF offsets are reconstructed by detail::differential, not added per vertex"),
        };
        *p = [x.x as f32, x.y as f32, x.z as f32];
    });
}

/// The rig's mesh at frame `f` with detail `offsets` in `space` (or none).
pub fn skin_with_offsets(rig: &Rig, f: usize, offsets: Option<&[[f32; 3]]>, space: ResidualSpace) -> Vec<[f32; 3]> {
    let mut points = offsets.map_or_else(|| vec![[0.0; 3]; rig.rest_positions.len()], |o| o.to_vec());
    skin_offsets_in_place(rig, f, &mut points, space);
    points
}

/// Every frame of the rig's mesh, one after the other (`frames x V`), with detail offsets in
/// `space` (`frames x V`, or none): computed in the offsets' own buffer, so that no second
/// frame-sized array is allocated.
pub fn skin_all_with_offsets(rig: &Rig, offsets: Option<Vec<[f32; 3]>>, space: ResidualSpace) -> Vec<[f32; 3]> {
    let v = rig.rest_positions.len();
    let mut points = offsets.unwrap_or_else(|| vec![[0.0; 3]; v * rig.frame_count()]);
    points.par_chunks_mut(v.max(1)).enumerate().for_each(|(f, frame)| {
        skin_offsets_in_place(rig, f, frame, space);
        crate::progress::advance("frames", 1);
    });
    points
}

/// The rig's mesh at frame `f`, by the rig's skinning method.
pub fn skin_frame(rig: &Rig, f: usize) -> Vec<[f32; 3]> {
    skin_with_offsets(rig, f, None, ResidualSpace::Rest)
}
