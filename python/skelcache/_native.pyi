"""Type stubs of the native module built from the Rust crate (src/python/mod.rs)."""

import os
from typing import Any, Callable, Literal, Optional

import numpy as np
import numpy.typing as npt

__version__: str

class SkelcacheError(ValueError):
    """A skelcache error; the message names the file, frame, vertex or byte offset."""

def read(
    path: str,
    topology: Optional[str] = None,
    fps: Optional[float] = None,
    clip: Optional[str] = None,
    prim: Optional[str] = None,
) -> dict[str, Any]:
    """Reads a point cache: positions (F, V, 3) float32, face_vertex_counts / face_vertex_indices
    int32 or None, fps, start_frame, name, up_axis, meters_per_unit, pieces."""

def write(
    path: str,
    positions: npt.ArrayLike,
    face_vertex_counts: Optional[npt.ArrayLike] = None,
    face_vertex_indices: Optional[npt.ArrayLike] = None,
    fps: float = 30.0,
    start_frame: float = 0.0,
) -> None:
    """Writes a point cache in the format of the path's extension, atomically."""

def read_gltf(path: str, fps: Optional[float] = None, clip: Optional[str] = None) -> dict[str, Any]:
    """read()'s dict plus clips, clip and truth (joint_names, parents, bind_transforms,
    rest_positions, joint_indices, weights, joint_world, skinning_method) or None."""

def register_reader(format_name: str, reader: Callable[[str, dict[str, Any]], dict[str, Any]]) -> None:
    """Registers a Python reader for "alembic" or "usd"; its exceptions become errors naming the file."""

def run_cli(argv: list[str]) -> int:
    """Runs the skelcache command line (argv[0] is the program name); returns the exit code."""

PathLike = str | os.PathLike[str]
Model = Literal["auto", "sgplvm", "gp", "linear", "none"]
Rotation = Literal["exp", "quat", "euler"]
Space = Literal["rest", "world", "dif"]
Holdout = Literal["none", "every5", "last20"]

# The flows (src/python/flows.rs). Every option is keyword-only and spelled as the command line's
# flag; an unknown one raises SkelcacheError naming it. Reports are the flows' report structs as
# dicts (the JSON of `skelcache ... --json`). quiet=False shows progress bars on a terminal.

def convert(
    input: PathLike, output: PathLike, *,
    topology: Optional[PathLike] = None, fps: Optional[float] = None, clip: Optional[str] = None, prim: Optional[str] = None,
    skeleton: Optional[PathLike] = None, keep_weights: bool = False,
    bones: int = 20, target_error: Optional[float] = None, influences: int = 4, iterations: int = 3,
    smoothness: float = 1e-6, seed: int = 1, dual_quaternion: bool = False,
    translation_tolerance: float = 0.05, translation_floor: float = 0.02, constant_bone_lengths: bool = False,
    model: Model = "auto", rotation: Rotation = "exp", space: Space = "rest", history: int = 2,
    history_encoding: Literal["frames", "differences"] = "frames", root_motion: bool = False, gp_relevance: bool = False,
    basis: str | float = "predicted", latent_dimension: int = 4, multiresolution: Optional[float] = None, detail_frames: int = 400,
    report: Optional[PathLike] = None, quiet: bool = True,
) -> dict[str, Any]:
    """Fits the rig, trains the detail model and writes the rig stage (`skelcache convert`)."""

def evaluate(
    input: PathLike, *,
    topology: Optional[PathLike] = None, fps: Optional[float] = None, clip: Optional[str] = None, prim: Optional[str] = None,
    skeleton: Optional[PathLike] = None, keep_weights: bool = False,
    bones: int = 20, target_error: Optional[float] = None, influences: int = 4, iterations: int = 3,
    smoothness: float = 1e-6, seed: int = 1, dual_quaternion: bool = False,
    translation_tolerance: float = 0.05, translation_floor: float = 0.02, constant_bone_lengths: bool = False,
    model: Model = "auto", rotation: Rotation = "exp", space: Space = "rest", history: int = 2,
    history_encoding: Literal["frames", "differences"] = "frames", root_motion: bool = False, gp_relevance: bool = False,
    basis: str | float = "predicted", latent_dimension: int = 4, multiresolution: Optional[float] = None, detail_frames: int = 400,
    holdout: Holdout = "none", regions: Optional[PathLike] = None, quiet: bool = True,
) -> dict[str, Any]:
    """Fits the rig and the detail model and measures them (`skelcache evaluate`)."""

def bake(
    stage: PathLike, output: PathLike, *, frames: Optional[tuple[float, float]] = None,
    no_detail: bool = False, confidence_primvar: bool = False, glb_rig: bool = False, over: bool = False, report: Optional[PathLike] = None,
    quiet: bool = True,
) -> dict[str, Any]:
    """Bakes a composed (possibly edited) rig stage, detail included, into a point cache."""

def report(
    stage: PathLike, output: PathLike, *, input: Optional[PathLike] = None,
    topology: Optional[PathLike] = None, fps: Optional[float] = None, clip: Optional[str] = None, prim: Optional[str] = None,
    edit: Optional[PathLike] = None, png: Optional[PathLike] = None, player_vertices: Optional[int] = None, quiet: bool = True,
) -> dict[str, Any]:
    """Writes the review report of a rig stage (HTML, self-contained), measured against `input`."""

def resolve(stage: PathLike, output: PathLike, *, frames: Optional[tuple[float, float]] = None, quiet: bool = True) -> dict[str, Any]:
    """Writes the blend-shape weights predicted for the stage's motion as an override layer."""

def fit_pose(
    rig: PathLike, input: PathLike, output: PathLike, *,
    topology: Optional[PathLike] = None, fps: Optional[float] = None, clip: Optional[str] = None, prim: Optional[str] = None,
    quiet: bool = True,
) -> dict[str, Any]:
    """Solves a new performance of the rig's mesh onto the fixed rig, as a layer over it."""

def register_bridge(bridge: Any) -> None:
    """Registers the object through which the core reaches pxr and alembic3d (skelcache.bridge.Bridge)."""

def frame_bounds(positions: np.ndarray) -> np.ndarray:
    """Per-frame bounds (F, 2, 3) [min, max] of positions (F, V, 3) float32."""

def model_layout(payload: bytes, source: str) -> dict[str, Any]:
    """The layout of a detail model's bytes (a stage's skelcache:payload), read by the parser a bake
    uses: vertex_count, joint_names, model_type, history, shape_count (shape 0 included) and
    basis_in_blend_shapes. A corrupt payload raises SkelcacheError naming `source` and the byte."""

class DetailPredictor:
    """A stage's detail model predicting one frame at a time from a DCC's pose (live detail, the
    Blender add-on): the features, model and numbers of `skelcache bake` and `resolve`."""

    def __init__(self, model: bytes, parents: list[int], source: str) -> None:
        """`model`: the stage's skelcache:payload (model-file bytes); `parents`: each joint's parent
        index in the model's joint order (-1 for a root); `source` names the model in messages.
        A corrupt payload or another hierarchy raises SkelcacheError."""
    @property
    def joint_names(self) -> list[str]:
        """The model's joints, in the order predict() takes them."""
    @property
    def history(self) -> int:
        """Frames per feature vector: frame t and the history - 1 frames before it."""
    @property
    def shape_count(self) -> int:
        """Detail blend shapes, shape 0 (weight 1 on every frame) included."""
    @property
    def vertex_count(self) -> int: ...
    @property
    def model_type(self) -> Literal["sgplvm", "gp", "linear", "none"]: ...
    def predict(self, joint_local: npt.ArrayLike) -> tuple[np.ndarray, float]:
        """Weights of shapes 1..k (float64) and the confidence (1 inside the training motion, towards
        0 beyond it) of one frame, from joint_local (history, joints, 4, 4) float64: each joint's
        transform relative to its parent (a root's relative to the skeleton) at frames t, t-1, ...
        (frame t first; clamp the look-back at the motion's first frame as bake does)."""
