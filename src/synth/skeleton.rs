//! The character's skeleton: 17 joints in a T-pose (Y up, metres, facing +Z, its left on +X),
//! bind transforms that are pure translations, and forward kinematics from per-joint Euler angles.

use nalgebra::{Matrix4, Rotation3, Vector3};

use crate::model::{Skeleton, Transform};

pub const PELVIS: usize = 0;
pub const SPINE: usize = 1;
pub const CHEST: usize = 2;
pub const NECK: usize = 3;
pub const HEAD: usize = 4;
pub const L_SHOULDER: usize = 5;
pub const L_ELBOW: usize = 6;
pub const L_WRIST: usize = 7;
pub const R_SHOULDER: usize = 8;
pub const R_ELBOW: usize = 9;
pub const R_WRIST: usize = 10;
pub const L_HIP: usize = 11;
pub const L_KNEE: usize = 12;
pub const L_ANKLE: usize = 13;
pub const R_HIP: usize = 14;
pub const R_KNEE: usize = 15;
pub const R_ANKLE: usize = 16;
pub const JOINT_COUNT: usize = 17;

/// A joint of a synthetic skeleton: (name, parent, bind position in world space).
pub type JointDef = (&'static str, Option<usize>, [f64; 3]);

/// Parents come before children.
pub const JOINTS: [JointDef; JOINT_COUNT] = [
    ("pelvis", None, [0.0, 1.00, 0.0]),
    ("spine", Some(PELVIS), [0.0, 1.12, 0.0]),
    ("chest", Some(SPINE), [0.0, 1.30, 0.0]),
    ("neck", Some(CHEST), [0.0, 1.50, 0.0]),
    ("head", Some(NECK), [0.0, 1.58, 0.0]),
    ("l_shoulder", Some(CHEST), [0.17, 1.44, 0.0]),
    ("l_elbow", Some(L_SHOULDER), [0.44, 1.44, 0.0]),
    ("l_wrist", Some(L_ELBOW), [0.69, 1.44, 0.0]),
    ("r_shoulder", Some(CHEST), [-0.17, 1.44, 0.0]),
    ("r_elbow", Some(R_SHOULDER), [-0.44, 1.44, 0.0]),
    ("r_wrist", Some(R_ELBOW), [-0.69, 1.44, 0.0]),
    ("l_hip", Some(PELVIS), [0.09, 0.94, 0.0]),
    ("l_knee", Some(L_HIP), [0.09, 0.52, 0.0]),
    ("l_ankle", Some(L_KNEE), [0.09, 0.09, 0.0]),
    ("r_hip", Some(PELVIS), [-0.09, 0.94, 0.0]),
    ("r_knee", Some(R_HIP), [-0.09, 0.52, 0.0]),
    ("r_ankle", Some(R_KNEE), [-0.09, 0.09, 0.0]),
];

pub fn bind_position(j: usize) -> Vector3<f64> {
    Vector3::from(JOINTS[j].2)
}

pub fn translation(t: &Vector3<f64>) -> Transform {
    Matrix4::new_translation(t)
}

/// The bind skeleton: world bind transforms are the T-pose joint positions, unrotated.
pub fn bind_skeleton() -> Skeleton {
    skeleton_of(&JOINTS)
}

/// The bind skeleton of any joint table: bind transforms are the joint positions, unrotated.
pub fn skeleton_of(joints: &[JointDef]) -> Skeleton {
    Skeleton {
        joint_names: joints.iter().map(|j| j.0.to_string()).collect(),
        parents: joints.iter().map(|j| j.1).collect(),
        bind_transforms: joints.iter().map(|j| translation(&Vector3::from(j.2))).collect(),
    }
}

/// World transforms of every joint of `joints` from the root's world transform and every
/// joint's local rotation (4x4; `rotations[root]` is unused): a joint's local transform is its
/// bind offset from the parent followed by its rotation, so identity rotations give the bind pose.
///
/// Inputs: `joints` (J), `root` the first joint's world transform, `rotations` (J).
/// Output: J world transforms.
pub fn world_from_local(joints: &[JointDef], root: &Transform, rotations: &[Matrix4<f64>]) -> Vec<Transform> {
    let mut world: Vec<Transform> = Vec::with_capacity(joints.len());
    for (j, (_, parent, position)) in joints.iter().enumerate() {
        let transform = match parent {
            None => *root,
            Some(p) => world[*p] * translation(&(Vector3::from(*position) - Vector3::from(joints[*p].2))) * rotations[j],
        };
        world.push(transform);
    }
    world
}

/// Rotation from Euler angles applied Z first, then X, then Y (R = Ry * Rx * Rz): for a limb that
/// Z lowers or raises, X swings forward or back, Y twists or turns.
pub fn euler(angles: [f64; 3]) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), angles[1])
        * Rotation3::from_axis_angle(&Vector3::x_axis(), angles[0])
        * Rotation3::from_axis_angle(&Vector3::z_axis(), angles[2])
}

/// One frame of skeletal motion: where the root is and how every joint is turned.
#[derive(Debug, Clone)]
pub struct Pose {
    /// World position of the pelvis joint.
    pub root_position: Vector3<f64>,
    /// Heading of the whole body about +Y (0 faces +Z).
    pub root_yaw: f64,
    /// Local Euler angles (see `euler`) of every joint; the root's tilt the pelvis after the heading.
    pub angles: [[f64; 3]; JOINT_COUNT],
}

/// World transforms of every joint for `pose`: the local transform of a joint is its bind offset
/// from the parent followed by its rotation, so the angles all zero give the bind pose.
pub fn forward_kinematics(pose: &Pose) -> Vec<Transform> {
    let rotations: Vec<Matrix4<f64>> = pose.angles.iter().map(|a| euler(*a).to_homogeneous()).collect();
    let heading = Rotation3::from_axis_angle(&Vector3::y_axis(), pose.root_yaw).to_homogeneous();
    let root = translation(&pose.root_position) * heading * rotations[PELVIS];
    world_from_local(&JOINTS, &root, &rotations)
}

/// Origin of a world transform.
pub fn origin(t: &Transform) -> Vector3<f64> {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])
}
