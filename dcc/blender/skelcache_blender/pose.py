"""The joints' local transforms in the rig stage's own terms (a SkelAnimation's: each joint relative
to its parent, a root relative to the skeleton) from a Blender armature's pose, at the current
frame or at any frame of its action.

Blender deforms a vertex bound to bone j by M_j L_j^-1 (M: the bone's pose matrix, L: its rest
matrix, both in armature space, which the USD importer makes the skeleton's space), UsdSkel by
W_j B_j^-1 (W: the joint's skeleton-space transform, B: its bind transform). Equal deformations
give W_j = M_j L_j^-1 B_j, and with Blender's bone chain M_j = M_p L_p^-1 L_j P_j (P_j the bone's
own channels, `matrix_basis`) a joint's local transform is

    W_p^-1 W_j = B_p^-1 L_j P_j L_j^-1 B_j        (a root: L_j P_j L_j^-1 B_j)

which needs the bone's own channels only: a frame of the action is evaluated from its F-curves
without evaluating the scene. L is read as the armature is now (a bone moved or lengthened in edit
mode moves its pivot, as Blender shows it); B comes from the stage. Constraints, drivers and NLA
strips are not followed: the bones' own channels (the action, or the pose) are the edit."""

from __future__ import annotations

import math
import re

import numpy as np

_CHANNEL = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(location|rotation_quaternion|rotation_euler|rotation_axis_angle|scale)$')


def action_of(armature):
    """The armature's action and its F-curves of bone channels, {(bone, channel): {index: fcurve}};
    (None, {}) without an action."""
    data = armature.animation_data
    action = data.action if data else None
    if action is None:
        return None, {}
    fcurves = None
    if hasattr(data, "action_slot"):  # Blender 4.4+: slotted actions
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, data.action_slot)
        fcurves = bag.fcurves if bag else []
    else:
        fcurves = action.fcurves
    channels: dict = {}
    for fcurve in fcurves:
        match = _CHANNEL.match(fcurve.data_path)
        if match and not fcurve.mute:
            bone = match.group(1).replace('\\"', '"').replace("\\\\", "\\")
            channels.setdefault((bone, match.group(2)), {})[fcurve.array_index] = fcurve
    return action, channels


def unfollowed(armature) -> list[str]:
    """What moves the armature's bones beyond their own channels, which live detail and the edit
    layer do not follow (the panel says so)."""
    out = []
    constrained = [b.name for b in armature.pose.bones if b.constraints]
    if constrained:
        out.append(f"bone constraints ({', '.join(constrained[:3])}{', ...' if len(constrained) > 3 else ''})")
    data = armature.animation_data
    if data and data.drivers:
        out.append("drivers")
    if data and any(not t.mute for t in data.nla_tracks):
        out.append("NLA strips")
    return out


def action_frames(action) -> tuple[int, int]:
    """The whole frames of an action's range (its manual range when set, else its keys')."""
    start, end = action.frame_range
    return int(math.ceil(start - 1e-6)), int(math.floor(end + 1e-6))


def _quaternion_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / (np.linalg.norm(q) or 1.0)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _axis_rotation(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _rotation_matrix(mode: str, quaternion, euler, axis_angle) -> np.ndarray:
    if mode == "QUATERNION":
        return _quaternion_matrix(quaternion)
    if mode == "AXIS_ANGLE":
        angle, axis = axis_angle[0], np.asarray(axis_angle[1:], dtype=np.float64)
        axis = axis / (np.linalg.norm(axis) or 1.0)
        return _quaternion_matrix([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])
    # Euler 'XYZ' turns about X first, then Y, then Z (Blender's eulO_to_mat3).
    m = np.eye(3)
    for axis in mode:
        m = _axis_rotation(axis, euler["XYZ".index(axis)]) @ m
    return m


def basis_matrix(mode: str, location, quaternion, euler, axis_angle, scale) -> np.ndarray:
    """A bone's channels as its matrix_basis, in float64: translation, rotation, then scale."""
    m = np.eye(4)
    m[:3, :3] = _rotation_matrix(mode, quaternion, euler, axis_angle) * np.asarray(scale, dtype=np.float64)
    m[:3, 3] = location
    return m


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """Inverses of (..., 4, 4) affine transforms in closed form: numpy's LAPACK inverse wakes
    OpenBLAS's threads, which costs milliseconds a call on a busy machine, per frame."""
    a = m[..., :3, :3]
    cofactor = np.stack([np.cross(a[..., :, 1], a[..., :, 2]), np.cross(a[..., :, 2], a[..., :, 0]), np.cross(a[..., :, 0], a[..., :, 1])], axis=-2)
    det = np.einsum("...i,...i->...", cofactor[..., 0, :], a[..., :, 0])
    out = np.zeros_like(m)
    out[..., :3, :3] = cofactor / det[..., None, None]
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", out[..., :3, :3], m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b over stacks of 4x4 transforms (einsum: no BLAS for these small products either)."""
    return np.einsum("...ij,...jk->...ik", a, b)


class RigLink:
    """A rig stage's joints (in the order the detail model knows them) tied to an imported
    armature's bones: bind transforms and parents from the stage, rest matrices from the armature
    as it is now. It keeps no reference to the armature, which an undo replaces."""

    def __init__(self, armature, joints: list[str], parents: list[int], bind: np.ndarray):
        missing = [j for j in joints if j not in armature.pose.bones]
        if missing:
            raise ValueError(f"{armature.name}: the rig's joints {', '.join(missing[:5])} are not bones of the armature (renamed or deleted?)")
        self.joints = joints
        self.parents = parents
        self.bind = np.array(bind, dtype=np.float64).reshape(-1, 4, 4)
        bind_inverse = affine_inverse(self.bind)
        self.parent_bind_inverse = np.array([bind_inverse[p] if p >= 0 else np.eye(4) for p in parents])

    def rest(self, armature) -> np.ndarray:
        bones = armature.data.bones
        return np.array([np.array(bones[j].matrix_local, dtype=np.float64) for j in self.joints])

    def local_transforms(self, armature, basis: np.ndarray) -> np.ndarray:
        """(J, 4, 4) local transforms of the joints from their bones' (J, 4, 4) basis matrices."""
        rest = self.rest(armature)
        own = compose(compose(compose(rest, basis), affine_inverse(rest)), self.bind)
        return compose(self.parent_bind_inverse, own)

    def basis(self, pose_bones, channels: dict, frame: float | None) -> np.ndarray:
        """(J, 4, 4) basis matrices: `pose_bones`' channels (the pose now), with those the action
        keys evaluated at `frame` instead unless `frame` is None."""
        out = np.empty((len(self.joints), 4, 4))
        for k, name in enumerate(self.joints):
            bone = pose_bones[name]
            values = {}
            for channel in ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale"):
                current = list(getattr(bone, channel))
                curves = channels.get((name, channel)) if frame is not None else None
                if curves:
                    current = [curves[i].evaluate(frame) if i in curves else v for i, v in enumerate(current)]
                values[channel] = current
            out[k] = basis_matrix(bone.rotation_mode, values["location"], values["rotation_quaternion"],
                                  values["rotation_euler"], values["rotation_axis_angle"], values["scale"])
        return out
