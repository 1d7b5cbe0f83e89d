"""skelcache: point-cached mesh animation to an editable UsdSkel rig with learned detail, and back.

The Python API over the native module (``skelcache._native``, built from the Rust crate):

    import skelcache
    anim = skelcache.read("shot.pc2", topology="shot.obj")
    anim["positions"]            # (frames, vertices, 3) float32
    skelcache.write("copy.mdd", anim["positions"], fps=anim["fps"])

Every error of skelcache (bad input, bad request) raises ``skelcache.SkelcacheError``, a
``ValueError`` whose message names the file, frame, vertex or byte offset.

Formats read here and not in Rust register themselves with the native module on import, so that
``read`` and the ``skelcache`` console script see them too: Alembic (.abc) through alembic3d, USD
(.usd, .usda, .usdc, .usdz) through pxr (skelcache.usd). Importing the package registers the
detail-model schema and the validators with pxr (skelcache.usd.plugin).
"""

from __future__ import annotations

import os
import sys


def _stop_quietly_while_starting() -> None:
    """The console script stops on SIGINT / SIGTERM as the binary does (exit 130 / 143, one line),
    also while Python is still importing, before the native command line takes the signals over
    (src/cli/signals.rs). Nothing is written yet then, so there is nothing to remove."""
    import signal

    def stop(signum, _frame):
        name = "interrupted (SIGINT)" if signum == signal.SIGINT else "terminated (SIGTERM)"
        os.write(2, f"\nskelcache: {name}: unfinished outputs removed\n".encode())
        os._exit(128 + signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


# Only in the console script's own process: the `skelcache` script, or python -m skelcache (argv[0] is
# "-m" while runpy imports the package).
if os.path.basename(sys.argv[0]) in ("skelcache", "-m") and __name__ == "skelcache":
    _stop_quietly_while_starting()

from typing import Any, Optional, TypedDict  # noqa: E402

import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from . import _native  # noqa: E402
from ._native import SkelcacheError  # noqa: E402

__all__ = [
    "Animation",
    "GltfAnimation",
    "GltfClip",
    "MeshPiece",
    "SkelcacheError",
    "SkinTruth",
    "bake",
    "convert",
    "evaluate",
    "fit_pose",
    "read",
    "read_gltf",
    "report",
    "resolve",
    "validate",
    "write",
]

__version__: str = _native.__version__

PathLike = str | os.PathLike[str]


class MeshPiece(TypedDict):
    """A run of vertices that came from one source mesh (a glTF primitive, a USD prim)."""

    name: str
    first_vertex: int
    vertex_count: int


class Animation(TypedDict):
    """A point cache: what ``read`` returns."""

    positions: npt.NDArray[np.float32]  # (frames, vertices, 3)
    face_vertex_counts: Optional[npt.NDArray[np.int32]]  # (faces,), None without topology
    face_vertex_indices: Optional[npt.NDArray[np.int32]]  # (sum of counts,)
    fps: float
    start_frame: float  # time of the first sample, in frames
    name: str
    up_axis: Optional[str]  # "Y", "Z" or None when the file does not say
    meters_per_unit: Optional[float]
    pieces: list[MeshPiece]


class GltfClip(TypedDict):
    name: str
    duration: float  # seconds from the first to the last key


class SkinTruth(TypedDict):
    """A glTF skin as ground truth. Transforms are 4x4, row-major as numpy indexes them, acting
    on column vectors (p' = m @ p, translation in the last column), like glTF's matrices."""

    joint_names: list[str]
    parents: npt.NDArray[np.int64]  # (J,), -1 for roots; a parent comes before its children
    bind_transforms: npt.NDArray[np.float64]  # (J, 4, 4) world bind pose (inverse of the inverse bind matrices)
    rest_positions: npt.NDArray[np.float32]  # (V, 3) mesh in the bind pose
    joint_indices: npt.NDArray[np.int32]  # (V, K)
    weights: npt.NDArray[np.float32]  # (V, K)
    joint_world: npt.NDArray[np.float64]  # (F, J, 4, 4) world joint transforms per frame
    skinning_method: str


class GltfAnimation(Animation):
    clips: list[GltfClip]
    clip: str  # the clip that was evaluated
    truth: Optional[SkinTruth]  # None for an animation without a skin (morph targets only)


def _read_usd(path: str, options: dict[str, Any]) -> dict[str, Any]:
    """The reader registered for format "usd": the pxr reader of skelcache.usd, imported when
    first needed. Without pxr (an install with --no-deps), one line says so."""
    from ._extras import explained

    with explained(f"reading {path}"):
        from .bridge import pxr_diagnostics
        from .usd import read_point_cache

        with pxr_diagnostics():
            return read_point_cache(path, prim=options.get("prim"))


def _register_readers() -> None:
    """Hands the readers written in Python, and the bridge to pxr and alembic3d, to the native
    module (idempotent)."""
    from . import alembic
    from .bridge import Bridge

    _native.register_reader("alembic", alembic.reader)
    _native.register_reader("usd", _read_usd)
    _native.register_bridge(Bridge())


_register_readers()

# The detail-model schema and the validators (skelcache.usd.plugin), registered with pxr before a
# stage is opened: a later registration silently does nothing.
from . import usd as _usd  # noqa: E402,F401


def read(
    path: PathLike,
    *,
    topology: Optional[PathLike] = None,
    fps: Optional[float] = None,
    clip: Optional[str] = None,
    prim: Optional[str] = None,
) -> Animation:
    """Reads a point cache of any supported format, checked (same vertex count on every frame,
    finite positions, at least 2 frames, faces that fit).

    ``topology``: the mesh giving the faces of a PC2 or MDD cache. ``fps`` and ``clip``: the
    sampling rate and the clip of a glTF animation. ``prim``: the mesh to read in a USD or
    Alembic file (found automatically when absent).
    """
    return _native.read(
        os.fspath(path),
        topology=None if topology is None else os.fspath(topology),
        fps=fps,
        clip=clip,
        prim=prim,
    )


def write(
    path: PathLike,
    positions: npt.ArrayLike,
    face_vertex_counts: Optional[npt.ArrayLike] = None,
    face_vertex_indices: Optional[npt.ArrayLike] = None,
    *,
    fps: float = 30.0,
    start_frame: float = 0.0,
) -> None:
    """Writes a point cache (the format named by the extension; a folder for an OBJ sequence),
    atomically: the file appears whole or not at all. ``positions`` is (frames, vertices, 3)."""
    _native.write(
        os.fspath(path),
        positions,
        face_vertex_counts,
        face_vertex_indices,
        fps=fps,
        start_frame=start_frame,
    )


def read_gltf(path: PathLike, *, fps: Optional[float] = None, clip: Optional[str] = None) -> GltfAnimation:
    """Evaluates a glTF 2.0 animation (.gltf, .glb) into a point cache, with the file's clips and,
    for a skinned mesh, its skin as ground truth."""
    return _native.read_gltf(os.fspath(path), fps=fps, clip=clip)




# The flows: typed functions of the native module over the core's own request structs (keyword
# options spelled as the command line's flags, bones=12 for --bones 12; defaults those of the
# core), returning the report structs as dicts. Their signatures are in _native.pyi.
from ._native import bake, convert, evaluate, fit_pose, report, resolve  # noqa: E402


def validate(stage: PathLike) -> dict[str, Any]:
    """Validates a stage (UsdValidation plus skelcache's checks): a dict with ``ok``, ``errors``,
    ``warnings`` and ``problems`` (each with its prim and a fix)."""
    from .usd.validate import validate_stage

    return validate_stage(stage).as_dict()
