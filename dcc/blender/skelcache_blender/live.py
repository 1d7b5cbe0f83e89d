"""Live detail: on every frame change and every pose edit of an armature whose toggle is on, the
stage's detail model predicts the detail blend-shape weights from the armature's joint rotations
(skelcache._native.DetailPredictor: the features, model and numbers of `skelcache bake`) and sets
the mesh's shape-key values.

The model looks back on earlier frames (frames t, t-1, ... : its history). They are evaluated from
the action at those frames, not remembered from an earlier visit: scrubbing backwards or jumping
gives the same values as playing forwards, and the look-back is clamped at the action's first frame
as a bake clamps it at the stage's first frame. On a frame change frame t comes from the action
too, before Blender evaluates the frame (the mesh is evaluated once, with the new values); on a
pose edit it is the pose as it is now, so a bone rotated but not yet keyed shows its detail at once."""

from __future__ import annotations

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .pose import RigLink, action_frames, action_of

# Confidence below this: the pose has left the training motion (flow/bake.rs's LOW_CONFIDENCE).
LOW_CONFIDENCE = 0.5

# What an armature's live update needs, parsed once (the model's GP, the joints, the shape-key
# order), by the armature's session id.
_rigs: dict = {}
# The last prediction per armature name: frame, confidence (shown by the panel).
last_prediction: dict = {}
_updating = False


def rig_link(armature) -> RigLink:
    info = armature["skelcache"]
    # Copied out (np.array of a list): numpy would share an ID property's memory, which an undo frees.
    return RigLink(armature, list(info["joints"]), list(info["parents"]), np.array(list(info["bind"]), dtype=np.float64))


def detail_mesh(armature):
    mesh = armature.get("skelcache_mesh")
    if mesh is None or mesh.name not in bpy.data.objects:
        raise ValueError(f"{armature.name}: the mesh imported with this armature is gone (import the rig again)")
    return mesh


class LiveRig:
    """An armature, its mesh's detail model and the mesh's shape keys in the model's order."""

    def __init__(self, armature, mesh):
        from skelcache import _native

        info = mesh["skelcache_model"]
        self.model = _native.DetailPredictor(bytes(info["payload"]), list(info["parents"]), info["source"])
        self.link = rig_link(armature)
        blocks = mesh.data.shape_keys.key_blocks if mesh.data.shape_keys else []
        index = {block.name: i for i, block in enumerate(blocks)}
        names = [info["mean_shape"], *info["shapes"]]
        missing = [n for n in names if n not in index]
        if missing:
            raise ValueError(f"{mesh.name}: the detail shape keys {', '.join(missing[:3])} are gone (import the rig again)")
        self.mean = index[names[0]]
        self.shapes = np.array([index[n] for n in names[1:]])


def live_rig(armature, mesh) -> LiveRig:
    """The armature's LiveRig, parsed again when its mesh, model or shape keys changed."""
    key = (mesh.session_uid, mesh.get("skelcache_model_id"), len(mesh.data.shape_keys.key_blocks) if mesh.data.shape_keys else 0)
    known = _rigs.get(armature.session_uid)
    if known is None or known[0] != key:
        known = _rigs[armature.session_uid] = (key, LiveRig(armature, mesh))
    return known[1]


def joint_history(armature, link: RigLink, history: int, frame: int, pose_bones, from_action: bool) -> np.ndarray:
    """(history, J, 4, 4) local transforms at frames t, t-1, ... : earlier frames from the action,
    clamped at its first frame; frame t from the action too when `from_action` (a frame change,
    whose pose the action gives), else the pose as it is (an edit, keyed or not); the rest pose
    when the armature shows it."""
    if armature.data.pose_position == "REST":
        rest = link.local_transforms(armature, np.tile(np.eye(4), (len(link.joints), 1, 1)))
        return np.stack([rest] * history)
    action, channels = action_of(armature)
    first = action_frames(action)[0] if action is not None else None
    frames = []
    for h in range(history):
        f = frame - h if first is None else max(frame - h, first)
        pose_now = f == frame and not (from_action and action is not None)
        frames.append(link.local_transforms(armature, link.basis(pose_bones, channels, None if pose_now else f)))
    return np.stack(frames)


def predict(armature, depsgraph=None, frame: int | None = None, from_action: bool = False) -> tuple[np.ndarray, float]:
    """The detail weights (shapes 1..k) and confidence of `armature`'s pose at the current frame."""
    rig = live_rig(armature, detail_mesh(armature))
    evaluated = armature.evaluated_get(depsgraph) if depsgraph is not None else armature
    frame = bpy.context.scene.frame_current if frame is None else frame
    return rig.model.predict(joint_history(armature, rig.link, rig.model.history, frame, evaluated.pose.bones, from_action))


def apply(armature, depsgraph=None, from_action: bool = False) -> None:
    """Predicts the current frame and sets the mesh's shape-key values."""
    mesh = detail_mesh(armature)
    rig = live_rig(armature, mesh)
    weights, confidence = predict(armature, depsgraph, from_action=from_action)
    blocks = mesh.data.shape_keys.key_blocks
    values = np.empty(len(blocks), dtype=np.float32)
    blocks.foreach_get("value", values)
    new = values.copy()
    new[rig.shapes] = weights
    new[rig.mean] = 1.0
    if not np.array_equal(new, values):
        blocks.foreach_set("value", new)
        mesh.data.shape_keys.update_tag()
        mesh.update_tag()
    last_prediction[armature.name] = {"frame": bpy.context.scene.frame_current, "confidence": float(confidence)}


def live_armatures(scene):
    return [o for o in scene.objects if o.type == "ARMATURE" and getattr(o, "skelcache_live", False) and "skelcache" in o]


def _update(scene, depsgraph, armatures, from_action: bool = False) -> None:
    global _updating
    if _updating:
        return
    _updating = True
    try:
        for armature in armatures:
            try:
                apply(armature, depsgraph, from_action)
            except Exception as e:  # a broken rig must not break every frame change: say it once
                last_prediction[armature.name] = {"frame": scene.frame_current, "confidence": None, "error": str(e)}
    finally:
        _updating = False


@persistent
def on_frame_change(scene, depsgraph=None):
    # Before the new frame is evaluated: the shape keys are set from the action at that frame, so
    # Blender evaluates the mesh once, with them (after the evaluation it would be twice).
    _update(scene, None, live_armatures(scene), from_action=True)


@persistent
def on_depsgraph_update(scene, depsgraph):
    live = live_armatures(scene)
    if not live:
        return
    touched = set()
    for update in depsgraph.updates:
        original = getattr(update.id, "original", update.id)
        for armature in live:
            data = armature.animation_data
            if original == armature or original == armature.data or (data is not None and original == data.action):
                touched.add(armature.name)
    _update(scene, depsgraph, [a for a in live if a.name in touched])


def set_live(armature, on: bool) -> None:
    """Turns live detail on (the shape keys' own action set aside, the values predicted) or off
    (the action given back)."""
    mesh = detail_mesh(armature)
    key = mesh.data.shape_keys
    if on:
        if key.animation_data and key.animation_data.action is not None:
            action = key.animation_data.action
            action.use_fake_user = True
            mesh["skelcache_shape_action"] = action
            key.animation_data.action = None
        apply(armature)
    else:
        action = mesh.get("skelcache_shape_action")
        if action is not None:
            key.animation_data_create().action = action
            del mesh["skelcache_shape_action"]
        last_prediction.pop(armature.name, None)


def register():
    bpy.app.handlers.frame_change_pre.append(on_frame_change)
    bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)


def unregister():
    for handlers, handler in ((bpy.app.handlers.frame_change_pre, on_frame_change), (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update)):
        if handler in handlers:
            handlers.remove(handler)
    _rigs.clear()
