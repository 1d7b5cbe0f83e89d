//! Retargeting a motion capture (BVH) onto the character's skeleton.
//!
//! Each character joint gets a role (hips, spine, chest, neck, head, upper arms, forearms, hands,
//! thighs, shins, feet) found in the capture by name. A capture joint's rotation is taken relative
//! to its own rest frame (BVH rests unrotated) and applied in the character joint's rest frame,
//! with a fixed rest correction that turns the character's rest bone onto the capture's rest bone
//! (the T-pose arms onto a capture's hanging arms), then a swing that lays the bone exactly along
//! the capture's bone on that frame (a capture's bone may span joints the character does not
//! have, such as a second spine joint). The hips' translation is scaled by the ratio of leg lengths.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use crate::error::{Error, Result};
use crate::formats::bvh::BvhMotion;
use crate::model::Transform;
use crate::synth::skeleton::{self, *};

/// The character's joints and, in order of preference, the names their role has in captures
/// (lower case, without a `prefix:`, spaces, dots, dashes or underscores). `{s}` stands for the
/// side (`left`/`l` or `right`/`r`). Order matters: "leftarm" before "leftshoulder", which is the
/// upper arm in some captures but the collar bone in Mixamo-style ones.
const ROLES: [(usize, &[&str]); JOINT_COUNT] = [
    (PELVIS, &["hips", "pelvis", "root", "hip"]),
    (SPINE, &["spine", "lowerback", "abdomen", "chest"]),
    (CHEST, &["spine2", "chest2", "spine1", "upperchest", "chest", "thorax"]),
    (NECK, &["neck", "neck1"]),
    (HEAD, &["head"]),
    (L_SHOULDER, &["{s}arm", "{s}upperarm", "{s}humerus", "{s}shoulder"]),
    (L_ELBOW, &["{s}forearm", "{s}lowerarm", "{s}elbow", "{s}radius"]),
    (L_WRIST, &["{s}hand", "{s}wrist"]),
    (R_SHOULDER, &["{s}arm", "{s}upperarm", "{s}humerus", "{s}shoulder"]),
    (R_ELBOW, &["{s}forearm", "{s}lowerarm", "{s}elbow", "{s}radius"]),
    (R_WRIST, &["{s}hand", "{s}wrist"]),
    (L_HIP, &["{s}upleg", "{s}thigh", "{s}upperleg", "{s}femur", "{s}hip"]),
    (L_KNEE, &["{s}leg", "{s}lowerleg", "{s}shin", "{s}knee", "{s}tibia"]),
    (L_ANKLE, &["{s}foot", "{s}ankle"]),
    (R_HIP, &["{s}upleg", "{s}thigh", "{s}upperleg", "{s}femur", "{s}hip"]),
    (R_KNEE, &["{s}leg", "{s}lowerleg", "{s}shin", "{s}knee", "{s}tibia"]),
    (R_ANKLE, &["{s}foot", "{s}ankle"]),
];

/// Rest direction of the bone of each character joint: towards its first child, or for the end
/// joints the way the head, hands and feet point.
pub fn rest_aim(j: usize) -> Vector3<f64> {
    let child = match j {
        PELVIS => Some(SPINE),
        HEAD => return Vector3::y(),
        L_WRIST => return Vector3::x(),
        R_WRIST => return -Vector3::x(),
        L_ANKLE | R_ANKLE => return Vector3::z(),
        _ => (0..JOINT_COUNT).find(|&c| JOINTS[c].1 == Some(j)),
    };
    let child = child.expect("every inner joint has a child");
    (bind_position(child) - bind_position(j)).normalize()
}

/// A capture joint's name in the form `ROLES` uses.
fn normalised(name: &str) -> String {
    let base = name.rsplit(':').next().unwrap_or(name);
    base.chars().filter(|c| c.is_ascii_alphanumeric()).collect::<String>().to_ascii_lowercase()
}

/// The capture joint that plays each character joint's role, or an error naming the roles that
/// no joint plays.
pub fn map_joints(motion: &BvhMotion, path: &Path) -> Result<[usize; JOINT_COUNT]> {
    let names: Vec<String> = motion.skeleton.joint_names.iter().map(|n| normalised(n)).collect();
    let mut mapped = [usize::MAX; JOINT_COUNT];
    let mut missing = Vec::new();
    for (j, candidates) in ROLES {
        let sides: &[&str] = match JOINTS[j].0.as_bytes()[0] {
            b'l' if JOINTS[j].0.starts_with("l_") => &["left", "l"],
            b'r' if JOINTS[j].0.starts_with("r_") => &["right", "r"],
            _ => &[""],
        };
        let parent = JOINTS[j].1.map(|p| mapped[p]);
        let found = candidates.iter().flat_map(|c| sides.iter().map(move |s| c.replace("{s}", s))).find_map(|wanted| {
            // Below the parent's capture joint, and not a joint another role took.
            (0..names.len()).find(|&b| {
                names[b] == wanted && !mapped.contains(&b) && parent.is_none_or(|p| p != usize::MAX && is_below(motion, b, p))
            })
        });
        match found {
            Some(b) => mapped[j] = b,
            None => missing.push(format!("{} (a joint named like {})", JOINTS[j].0, candidates[0].replace("{s}", sides[0]))),
        }
    }
    if !missing.is_empty() {
        return Err(Error::invalid(
            path.display().to_string(),
            format!(
                "cannot retarget this capture: no joint plays the role of {} (its joints: {})",
                missing.join(", "),
                motion.skeleton.joint_names.join(", ")
            ),
        ));
    }
    Ok(mapped)
}

/// Whether capture joint `b` is a strict descendant of `ancestor`.
fn is_below(motion: &BvhMotion, b: usize, ancestor: usize) -> bool {
    let mut at = motion.skeleton.parents[b];
    while let Some(p) = at {
        if p == ancestor {
            return true;
        }
        at = motion.skeleton.parents[p];
    }
    false
}

/// The rotation of least angle taking direction `a` to direction `b` (both unit).
fn swing(a: &Vector3<f64>, b: &Vector3<f64>) -> Rotation3<f64> {
    let axis = a.cross(b);
    // atan2 stays exact for nearly parallel directions, where acos of the dot product fails.
    let angle = axis.norm().atan2(a.dot(b));
    match Unit::try_new(axis, 1e-12) {
        Some(axis) => Rotation3::from_axis_angle(&axis, angle),
        None if a.dot(b) > 0.0 => Rotation3::identity(),
        None => {
            // Opposite directions: half a turn about any axis across them.
            let across = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
            Rotation3::from_axis_angle(&Unit::new_normalize(a.cross(&across)), std::f64::consts::PI)
        }
    }
}

fn origin(t: &Transform) -> Vector3<f64> {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])
}

fn rotation_of(t: &Transform) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(t.fixed_view::<3, 3>(0, 0).into_owned())
}

/// The capture's joint motion on the character's skeleton.
pub struct Retargeted {
    /// `frames x JOINT_COUNT` world transforms, frame-major.
    pub joint_world: Vec<Transform>,
    pub fps: f64,
    pub frames: usize,
    /// The capture joint that drives each character joint.
    pub mapping: [usize; JOINT_COUNT],
}

/// Retargets the first `frames` frames (all if fewer) of `motion` (read from `path`, named in errors).
///
/// Inputs: the parsed capture, the frame limit. Output: the character's world joint transforms on
/// every frame, the capture's rate.
pub fn retarget(motion: &BvhMotion, path: &Path, frames: usize) -> Result<Retargeted> {
    let mapping = map_joints(motion, path)?;
    let frames = frames.min(motion.frame_count());
    if frames < 2 {
        return Err(Error::invalid(path.display().to_string(), format!("the capture has {} frames; synth needs at least 2", motion.frame_count())));
    }
    let rest: Vec<Vector3<f64>> = motion.skeleton.bind_transforms.iter().map(origin).collect();
    let children = |b: usize| (0..rest.len()).filter(move |&c| motion.skeleton.parents[c] == Some(b));
    // Where each joint's bone points in the capture: the mapped child, else its first child joint,
    // else its end site (both carried rigidly by the joint).
    let aim_of = |j: usize| -> Result<Aim> {
        let b = mapping[j];
        if let Some(child) = (0..JOINT_COUNT).find(|&c| JOINTS[c].1 == Some(j) && j != PELVIS) {
            return Ok(Aim::Joint(mapping[child]));
        }
        if j == PELVIS {
            return Ok(Aim::Joint(mapping[SPINE]));
        }
        match (children(b).next(), motion.end_sites[b]) {
            (Some(c), _) => Ok(Aim::Local(motion.offsets[c])),
            (None, Some(end)) => Ok(Aim::Local(end)),
            (None, None) => Err(Error::invalid(
                path.display().to_string(),
                format!("joint {} has neither a child nor an End Site, so where it points is unknown", motion.skeleton.joint_names[b]),
            )),
        }
    };
    let aims: Vec<Aim> = (0..JOINT_COUNT).map(aim_of).collect::<Result<_>>()?;

    // The capture's rest axes: up is +Y (BVH's convention, and the floor's normal), left the
    // horizontal direction from the right thigh to the left, forward their cross product; a
    // capture that rests facing another way than +Z is turned to face +Z.
    let across = rest[mapping[L_HIP]] - rest[mapping[R_HIP]];
    let left = Vector3::new(across.x, 0.0, across.z).try_normalize(1e-12).ok_or_else(|| {
        Error::invalid(path.display().to_string(), "the capture's rest pose has its thighs one above the other: which way it faces is unknown".to_string())
    })?;
    let up = Vector3::y();
    let axes = Matrix3::from_columns(&[left, up, left.cross(&up)]);
    let to_character = Rotation3::from_matrix_unchecked(axes.transpose());
    let in_character = |r: &Rotation3<f64>| to_character * r * to_character.inverse();

    let aim_rest = |j: usize| -> Vector3<f64> {
        let d = match aims[j] {
            Aim::Joint(a) => rest[a] - rest[mapping[j]],
            Aim::Local(offset) => offset,
        };
        (to_character * d).normalize()
    };
    if let Some(j) = (0..JOINT_COUNT).filter(|&j| j != PELVIS).find(|&j| !aim_rest(j).iter().all(|x| x.is_finite())) {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("joint {} (the {}) has a bone of zero length in the rest pose, so where it points is unknown", motion.skeleton.joint_names[mapping[j]], JOINTS[j].0),
        ));
    }
    // Fixed rest correction of each joint: the character's rest bone onto the capture's.
    let correction: Vec<Rotation3<f64>> =
        (0..JOINT_COUNT).map(|j| if j == PELVIS { Rotation3::identity() } else { swing(&rest_aim(j), &aim_rest(j)) }).collect();

    let leg = |hip: usize, knee: usize, ankle: usize| (rest[mapping[knee]] - rest[mapping[hip]]).norm() + (rest[mapping[ankle]] - rest[mapping[knee]]).norm();
    let capture_leg = 0.5 * (leg(L_HIP, L_KNEE, L_ANKLE) + leg(R_HIP, R_KNEE, R_ANKLE));
    let character_leg = (bind_position(L_KNEE) - bind_position(L_HIP)).norm() + (bind_position(L_ANKLE) - bind_position(L_KNEE)).norm();
    if capture_leg <= 0.0 {
        return Err(Error::invalid(path.display().to_string(), "the capture's legs have no length".to_string()));
    }
    let scale = character_leg / capture_leg;
    // The hips' rest height above the capture's lowest rest point: how high they are when the
    // capture stands on its floor, y = 0.
    let lowest = (0..rest.len())
        .flat_map(|b| std::iter::once(rest[b]).chain(motion.end_sites[b].map(|e| rest[b] + e)))
        .map(|p| (to_character * p).y)
        .fold(f64::INFINITY, f64::min);
    let hips_height = (to_character * rest[mapping[PELVIS]]).y - lowest;

    let mut joint_world = Vec::with_capacity(frames * JOINT_COUNT);
    let mut start = Vector3::zeros();
    for f in 0..frames {
        let capture = motion.world_transforms(f);
        let mut world_rotation = [Rotation3::identity(); JOINT_COUNT];
        for j in 0..JOINT_COUNT {
            let b = mapping[j];
            let carried = in_character(&rotation_of(&capture[b])) * correction[j];
            world_rotation[j] = if j == PELVIS {
                carried
            } else {
                let now = match aims[j] {
                    Aim::Joint(a) => to_character * (origin(&capture[a]) - origin(&capture[b])),
                    Aim::Local(offset) => to_character * (rotation_of(&capture[b]) * offset),
                };
                swing(&(carried * rest_aim(j)), &now.normalize()) * carried
            };
        }
        let hips = to_character * origin(&capture[mapping[PELVIS]]);
        if f == 0 {
            start = hips;
        }
        let root_position = Vector3::new(
            (hips.x - start.x) * scale,
            bind_position(PELVIS).y + (hips.y - hips_height) * scale,
            (hips.z - start.z) * scale,
        );
        let local: Vec<_> = (0..JOINT_COUNT)
            .map(|j| match JOINTS[j].1 {
                Some(p) => (world_rotation[p].inverse() * world_rotation[j]).to_homogeneous(),
                None => world_rotation[j].to_homogeneous(),
            })
            .collect();
        let root = skeleton::translation(&root_position) * local[PELVIS];
        joint_world.extend(world_from_local(&JOINTS, &root, &local));
    }
    // A frame time written with few digits (0.033333) stands for a whole rate.
    let fps = 1.0 / motion.frame_time;
    let fps = if (fps - fps.round()).abs() < 1e-4 * fps { fps.round() } else { fps };
    Ok(Retargeted { joint_world, fps, frames, mapping })
}

#[derive(Clone, Copy)]
enum Aim {
    /// Towards another capture joint.
    Joint(usize),
    /// Along a fixed offset in the joint's own frame (a child joint's or the end site's).
    Local(Vector3<f64>),
}
