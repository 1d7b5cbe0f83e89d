"""An example edit, written the way a DCC writes one: an override layer over the rig stage.

    python -m skelcache.examples edit RIG.usda EDIT.usda [--joint l_shoulder] [--degrees 60] [--slowdown 1.5]

The layer sublayers the rig with a layer offset that slows the whole performance down by
`slowdown` (USD's own retiming: time codes scale on composition), and overrides the rotations of
`joint` with an extra rotation of `degrees` about its local Z axis (for the built-in character,
facing +Z, that raises the left arm). `skelcache bake EDIT.usda -o OUT` then bakes the edited motion,
the detail following it."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ._native import SkelcacheError


def write_example_edit(rig: str | os.PathLike, out: str | os.PathLike, joint: str = "l_shoulder", degrees: float = 60.0, slowdown: float = 1.5) -> Path:
    from pxr import Gf, Sdf, Usd, UsdSkel

    from ._atomic import replacing, save_layer
    from .usd.layers import _animation_path, _new_layer_over

    rig, out = Path(rig), Path(out)
    if slowdown <= 0:
        raise SkelcacheError(f"--slowdown {slowdown}: must be positive")
    with replacing(out) as tmp:
        layer_stage, composed = _new_layer_over(rig, out, tmp)
        layer_stage.GetRootLayer().subLayerOffsets[0] = Sdf.LayerOffset(0.0, slowdown)
        start, end = composed.GetStartTimeCode(), composed.GetEndTimeCode()
        frames = int(math.floor((end - start) * slowdown + 1e-9)) + 1
        layer_stage.SetStartTimeCode(start * slowdown)
        layer_stage.SetEndTimeCode(start * slowdown + frames - 1)
        anim_path = _animation_path(composed, rig)
        anim = UsdSkel.Animation(composed.GetPrimAtPath(anim_path))
        joints = [str(j) for j in anim.GetJointsAttr().Get()]
        matches = [k for k, j in enumerate(joints) if j.rsplit("/", 1)[-1] == joint]
        if not matches:
            names = ", ".join(j.rsplit("/", 1)[-1] for j in joints)
            raise SkelcacheError(f"{rig}: no joint named {joint!r} (the rig has {names})")
        k = matches[0]
        extra = Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 0, 1), degrees).GetQuat())
        source = anim.GetRotationsAttr()
        target = layer_stage.OverridePrim(anim_path).CreateAttribute("rotations", Sdf.ValueTypeNames.QuatfArray)
        # Stronger samples hide every weaker one: author every (retimed) frame.
        for f in range(frames):
            t = start * slowdown + f
            values = list(source.Get(t / slowdown))
            values[k] = values[k] * extra
            target.Set(values, t)
        save_layer(layer_stage.GetRootLayer(), out)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m skelcache.examples", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    edit = sub.add_parser("edit", help="write the example edit layer over a rig stage")
    edit.add_argument("rig")
    edit.add_argument("out")
    edit.add_argument("--joint", default="l_shoulder")
    edit.add_argument("--degrees", type=float, default=60.0)
    edit.add_argument("--slowdown", type=float, default=1.5)
    args = parser.parse_args(argv)
    try:
        path = write_example_edit(args.rig, args.out, args.joint, args.degrees, args.slowdown)
    except Exception as e:  # one line, never a traceback
        print(f"skelcache: error: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}", file=sys.stderr)
        return 1
    print(f"{args.rig} -> {path}: {args.joint} rotated by {args.degrees} degrees, motion slowed {args.slowdown}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
