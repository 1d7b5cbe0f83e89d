"""The Alembic archive writer's process (skelcache.alembic.write_alembic starts it with this file's
path). Alembic's C++ writer ends the process that runs it when a write fails (a full disk:
std::ios_failure thrown where nothing catches it, so std::terminate and SIGABRT): here that ends
only this process, and the command that started it says why.

On stdin: one JSON line, {"path": the archive to write, "scene": a USD layer holding the baked
scene, "times": the time codes to sample}; the archive is alembic_scene.write_archive of that
scene. Exit 0 when the archive is written whole; otherwise one line on stderr and a non-zero exit."""

import json
import sys


def main() -> int:
    from pxr import Usd

    from skelcache.alembic_scene import write_archive

    header = json.loads(sys.stdin.buffer.readline())
    stage = Usd.Stage.Open(header["scene"])
    if stage is None:
        raise RuntimeError(f"cannot open the baked scene {header['scene']}")
    write_archive(stage, header["path"], [float(t) for t in header["times"]])
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # one line for the command that started this process
        text = str(e).strip().splitlines()
        print(f"{type(e).__name__}: {text[0] if text else ''}", file=sys.stderr)
        sys.exit(1)
