"""Type stubs of the native module built from the Rust crate (src/python.rs)."""

from typing import Any, Callable, Optional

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

def run_json(argv: list[str]) -> str:
    """Runs a subcommand given with --json (argv without the program name); returns its JSON report.
    Raises SkelcacheError with the one-line message on failure."""

def register_bridge(bridge: Any) -> None:
    """Registers the object through which the core reaches pxr and alembic3d (skelcache.bridge.Bridge)."""

def frame_bounds(positions: np.ndarray) -> np.ndarray:
    """Per-frame bounds (F, 2, 3) [min, max] of positions (F, V, 3) float32."""
