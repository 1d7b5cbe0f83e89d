//! Joint features of a frame: the local rotation of every non-root joint at frames t, t-1, ...
//! (the paper's exponential map by default), normalised per dimension with a stored mean and scale.
//! Roots' rotations are left out so that the features do not change when the whole character
//! turns or moves; their motion can enter as velocities in their own frame, which do not change
//! either (`FeatureSpec::root_motion`). The look-back frames can enter as they are (the paper) or as
//! backward differences (`HistoryEncoding`).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

use crate::error::{Error, Result};
use crate::model::{Rig, Skeleton, Transform};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RotationRepresentation {
    /// axis * angle (3 values).
    #[default]
    ExpMap,
    /// (w, x, y, z) on the w >= 0 hemisphere (4 values).
    Quaternion,
    /// Roll, pitch, yaw in radians (3 values).
    Euler,
}

impl RotationRepresentation {
    pub fn width(self) -> usize {
        match self {
            RotationRepresentation::Quaternion => 4,
            _ => 3,
        }
    }

    /// The token of the detail-model prim's `skelcache:rotationFeature`.
    pub fn usd_token(self) -> &'static str {
        match self {
            RotationRepresentation::ExpMap => "expMap",
            RotationRepresentation::Quaternion => "quaternion",
            RotationRepresentation::Euler => "euler",
        }
    }

    pub fn from_usd_token(token: &str) -> Option<Self> {
        [RotationRepresentation::ExpMap, RotationRepresentation::Quaternion, RotationRepresentation::Euler].into_iter().find(|r| r.usd_token() == token)
    }

    pub fn name(self) -> &'static str {
        match self {
            RotationRepresentation::ExpMap => "expmap",
            RotationRepresentation::Quaternion => "quaternion",
            RotationRepresentation::Euler => "euler",
        }
    }

    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "expmap" => Ok(RotationRepresentation::ExpMap),
            "quaternion" => Ok(RotationRepresentation::Quaternion),
            "euler" => Ok(RotationRepresentation::Euler),
            other => Err(Error::usage(format!("unknown rotation representation '{other}' (expmap, quaternion, euler)"))),
        }
    }
}

/// How the look-back frames t-1, t-2, ... enter a feature vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HistoryEncoding {
    /// Each frame's rotations as they are (the paper).
    #[default]
    Frames,
    /// Backward differences of the rotation values: r_t, r_t - r_t-1, r_t - 2 r_t-1 + r_t-2, ...
    /// Each is normalised on its own, so a velocity is not a small difference between two large,
    /// nearly equal blocks of the distance a kernel sees.
    Differences,
}

impl HistoryEncoding {
    pub fn name(self) -> &'static str {
        match self {
            HistoryEncoding::Frames => "frames",
            HistoryEncoding::Differences => "differences",
        }
    }
}

/// What goes into a frame's feature vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureSpec {
    pub rotation: RotationRepresentation,
    /// Number of frames looked at: 2 = frames t and t-1 (the paper's choice).
    pub history: usize,
    pub encoding: HistoryEncoding,
    /// Each root's linear and angular velocity (from 2 history frames) and linear acceleration
    /// (from 3), in the root's own frame at t: what drives flesh that the joint rotations miss
    /// (a walk's bounce).
    pub root_motion: bool,
}

impl Default for FeatureSpec {
    fn default() -> Self {
        FeatureSpec { rotation: RotationRepresentation::ExpMap, history: 2, encoding: HistoryEncoding::Frames, root_motion: false }
    }
}

/// Per-dimension mean and scale of the training features.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureNormalisation {
    pub mean: Vec<f64>,
    pub scale: Vec<f64>,
}

/// Joints that contribute features: every joint with a parent.
pub fn feature_joints(skeleton: &Skeleton) -> Vec<usize> {
    (0..skeleton.joint_count()).filter(|&j| skeleton.parents[j].is_some()).collect()
}

/// Length of one frame's feature vector.
pub fn feature_dimension(skeleton: &Skeleton, spec: &FeatureSpec) -> usize {
    let roots = skeleton.joint_count() - feature_joints(skeleton).len();
    feature_joints(skeleton).len() * spec.rotation.width() * spec.history + if spec.root_motion { roots * root_motion_width(spec.history) } else { 0 }
}

/// Values per root of `FeatureSpec::root_motion`: linear and angular velocity from 2 frames, the
/// linear acceleration from 3.
fn root_motion_width(history: usize) -> usize {
    match history {
        0 | 1 => 0,
        2 => 6,
        _ => 9,
    }
}

/// The rotation part of a local transform in the chosen representation (any scale or shear is
/// removed by taking the closest rotation).
pub fn rotation_values(linear: &Matrix3<f64>, representation: RotationRepresentation, out: &mut Vec<f64>) {
    let rotation = Rotation3::from_matrix_eps(linear, 1e-12, 100, Rotation3::identity());
    match representation {
        RotationRepresentation::ExpMap => {
            let v = rotation.scaled_axis();
            out.extend_from_slice(&[v.x, v.y, v.z]);
        }
        RotationRepresentation::Quaternion => {
            let q = UnitQuaternion::from_rotation_matrix(&rotation);
            let s = if q.w < 0.0 { -1.0 } else { 1.0 };
            out.extend_from_slice(&[s * q.w, s * q.i, s * q.j, s * q.k]);
        }
        RotationRepresentation::Euler => {
            let (r, p, y) = rotation.euler_angles();
            out.extend_from_slice(&[r, p, y]);
        }
    }
}

/// Raw (unnormalised) features of `frames` of `rig`, `frames.len() x feature_dimension` row-major.
/// The history of frame t uses rig frames t-1, t-2, ... clamped at frame 0.
pub fn joint_features(rig: &Rig, frames: &[usize], spec: &FeatureSpec) -> Result<Vec<f64>> {
    if spec.history == 0 {
        return Err(Error::usage("feature history must be at least 1 frame"));
    }
    let joints = feature_joints(&rig.skeleton);
    if feature_dimension(&rig.skeleton, spec) == 0 {
        return Err(Error::invalid("detail features", "the skeleton has no joint below a root and the roots' motion is not a feature: there is no motion to learn from"));
    }
    let count = rig.frame_count();
    let mut out = Vec::with_capacity(frames.len() * feature_dimension(&rig.skeleton, spec));
    for &t in frames {
        if t >= count {
            return Err(Error::invalid("detail features", format!("frame {t} requested but the rig has {count} frames")));
        }
        let local: Vec<Vec<Transform>> = (0..spec.history).map(|h| rig.joint_local_of_frame(t.saturating_sub(h))).collect();
        push_frame_features(&rig.skeleton, &local, &joints, spec, &format!("frame {t}"), &mut out)?;
    }
    Ok(out)
}

/// Raw features of one frame from the local transforms of its `history` frames (`local[0]` frame
/// t, `local[1]` frame t-1, ...; each one transform per joint of `skeleton`), as `joint_features`
/// computes them from a rig: a DCC's current pose, evaluated frame by frame.
pub fn joint_features_of_local(skeleton: &Skeleton, local: &[Vec<Transform>], spec: &FeatureSpec) -> Result<Vec<f64>> {
    if local.len() != spec.history {
        return Err(Error::usage(format!("the detail features look at {} frames, {} were given", spec.history, local.len())));
    }
    let joints = feature_joints(skeleton);
    let mut out = Vec::with_capacity(feature_dimension(skeleton, spec));
    for (h, frame) in local.iter().enumerate() {
        if frame.len() != skeleton.joint_count() {
            return Err(Error::usage(format!("history frame {h} has {} joint transforms, the skeleton has {} joints", frame.len(), skeleton.joint_count())));
        }
    }
    push_frame_features(skeleton, local, &joints, spec, "the current pose", &mut out)?;
    Ok(out)
}

/// Appends one frame's features from the local transforms of its `history` frames (`local[0]`
/// frame t): the rotations of `joints`, encoded as `spec.encoding` says, then the roots' motion.
/// The one definition behind `joint_features` and `joint_features_of_local`.
fn push_frame_features(skeleton: &Skeleton, local: &[Vec<Transform>], joints: &[usize], spec: &FeatureSpec, at: &str, out: &mut Vec<f64>) -> Result<()> {
    let mut frames = Vec::with_capacity(local.len());
    for (h, frame) in local.iter().enumerate() {
        let mut values = Vec::new();
        push_rotations(frame, joints, &skeleton.joint_names, spec.rotation, &format!("{at}, look-back {h}"), &mut values)?;
        frames.push(values);
    }
    match spec.encoding {
        HistoryEncoding::Frames => frames.iter().for_each(|f| out.extend_from_slice(f)),
        HistoryEncoding::Differences => {
            // Order-k backward difference: sum_i (-1)^i C(k, i) r_{t-i}.
            for k in 0..frames.len() {
                let mut binomial = 1.0;
                let mut difference = vec![0.0; frames[0].len()];
                for (i, frame) in frames.iter().enumerate().take(k + 1) {
                    let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                    difference.iter_mut().zip(frame).for_each(|(d, r)| *d += sign * binomial * r);
                    binomial = binomial * (k - i) as f64 / (i + 1) as f64;
                }
                out.extend_from_slice(&difference);
            }
        }
    }
    if spec.root_motion {
        for root in (0..skeleton.joint_count()).filter(|&j| skeleton.parents[j].is_none()) {
            push_root_motion(local, root, &skeleton.joint_names[root], at, out)?;
        }
    }
    Ok(())
}

/// Appends the motion of `root` over the look-back frames in its own frame at t: velocity
/// R_t^T (p_t - p_t-1) and angular velocity log(R_t^T R_t-1) from 2 frames, acceleration
/// R_t^T (p_t - 2 p_t-1 + p_t-2) from 3 (per frame, unscaled: the normalisation sets the units).
fn push_root_motion(local: &[Vec<Transform>], root: usize, name: &str, at: &str, out: &mut Vec<f64>) -> Result<()> {
    if let Some(h) = local.iter().position(|f| !f[root].iter().all(|v| v.is_finite())) {
        return Err(Error::invalid("detail features", format!("{at}, look-back {h}: root {name} has a non-finite transform")));
    }
    if local.len() < 2 {
        return Ok(());
    }
    let rotation = |m: &Transform| Rotation3::from_matrix_eps(&m.fixed_view::<3, 3>(0, 0).into_owned(), 1e-12, 100, Rotation3::identity());
    let position = |m: &Transform| m.fixed_view::<3, 1>(0, 3).into_owned();
    let (now, before) = (&local[0][root], &local[1][root]);
    let inverse = rotation(now).inverse();
    let velocity = inverse * (position(now) - position(before));
    let turn = (inverse * rotation(before)).scaled_axis();
    out.extend_from_slice(&[velocity.x, velocity.y, velocity.z, turn.x, turn.y, turn.z]);
    if let Some(earlier) = local.get(2).map(|f| &f[root]) {
        let acceleration = inverse * (position(now) - 2.0 * position(before) + position(earlier));
        out.extend_from_slice(&[acceleration.x, acceleration.y, acceleration.z]);
    }
    Ok(())
}

/// Appends the rotations of `joints` in one frame's `local` transforms; `at` names the frame.
fn push_rotations(local: &[Transform], joints: &[usize], names: &[String], rotation: RotationRepresentation, at: &str, out: &mut Vec<f64>) -> Result<()> {
    for &j in joints {
        let m = local[j].fixed_view::<3, 3>(0, 0).into_owned();
        if !m.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("detail features", format!("{at}: joint {} has a non-finite transform", names[j])));
        }
        rotation_values(&m, rotation, out);
    }
    Ok(())
}

impl FeatureNormalisation {
    /// Mean and standard deviation of each dimension of `raw` (`p` values per row); a constant
    /// dimension keeps scale 1 so that it normalises to 0 instead of dividing by zero.
    pub fn fit(raw: &[f64], p: usize) -> Self {
        let n = (raw.len() / p.max(1)).max(1) as f64;
        let mut mean = vec![0.0; p];
        for row in raw.chunks_exact(p) {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v / n;
            }
        }
        let mut scale = vec![0.0; p];
        for row in raw.chunks_exact(p) {
            for k in 0..p {
                scale[k] += (row[k] - mean[k]).powi(2) / n;
            }
        }
        for s in &mut scale {
            *s = if s.sqrt() > 1e-9 { s.sqrt() } else { 1.0 };
        }
        FeatureNormalisation { mean, scale }
    }

    pub fn dimension(&self) -> usize {
        self.mean.len()
    }

    pub fn apply(&self, raw: &mut [f64]) {
        let p = self.dimension();
        for row in raw.chunks_exact_mut(p) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = (*v - m) / s;
            }
        }
    }
}
