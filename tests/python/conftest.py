"""Shared paths and helpers of the Python tests. Data paths are relative to the project root:
the third-party test data lives in ../shared/data beside the project (see its PROVENANCE.md)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# SKELCACHE_DATA overrides it for a checkout that does not sit beside shared/ (a git worktree).
DATA = Path(os.environ.get("SKELCACHE_DATA", ROOT / ".." / "shared" / "data"))
BONE_ANIM = DATA / "dembones" / "Bone_Anim.abc"


def console_script() -> list[str]:
    """The installed `skelcache` console script of the running environment."""
    script = Path(sys.executable).with_name("skelcache")
    if script.exists():
        return [str(script)]
    found = shutil.which("skelcache")
    if found is None:
        pytest.fail("the skelcache console script is not installed in this environment (run `make setup`)")
    return [found]


def rust_binary() -> Path:
    """The Rust `skelcache` binary: $SKELCACHE_BIN (set by `make test`), else the newest build."""
    if os.environ.get("SKELCACHE_BIN"):
        return Path(os.environ["SKELCACHE_BIN"])
    targets = [Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    targets.append(ROOT / "target")
    for target in targets:
        for profile in ("release", "debug"):
            binary = target / profile / "skelcache"
            if binary.exists():
                return binary
    pytest.fail("the Rust skelcache binary is not built (run `make setup`)")


def run(command: list[str], *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, RUST_BACKTRACE="0")
    return subprocess.run([*command, *args], capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="session")
def skelcache_cli() -> list[str]:
    return console_script()


@pytest.fixture(scope="session")
def small_rig(tmp_path_factory) -> Path:
    """The small synthetic character converted (with its own skeleton) to a rig stage with a real
    detail model: read-only, copy it to edit it."""
    import skelcache

    small = ROOT / "fixtures" / "synth_small"
    out = tmp_path_factory.mktemp("small_rig") / "rig.usda"
    skelcache.convert(small / "character.pc2", out, topology=small / "character.obj", skeleton=small / "truth.json")
    return out
