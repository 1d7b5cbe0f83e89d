"""pxr's own bake of a rig stage, the reference `bake_vs_pxr.py` times: open the stage, bake the
skinning into its session layer (UsdSkel.BakeSkinning over the stage's range) and export that
layer; optionally the flattened stage too. Imports nothing but pxr, so that run as a process

    python bench/pxr_bake.py STAGE OUT_SESSION.usdc

it pays only Python's and pxr's start-up, as `skelcache bake` pays its own."""
import sys
import time

from pxr import Gf, Usd, UsdSkel


def pxr_bake(stage_path, out_session, out_flat=None):
    """Bakes and exports; returns the phase times (seconds), the range and the stage."""
    t0 = time.perf_counter()
    stage = Usd.Stage.Open(stage_path)
    root_layer = stage.GetRootLayer()
    session = stage.GetSessionLayer()
    session.timeCodesPerSecond = root_layer.timeCodesPerSecond
    session.framesPerSecond = root_layer.framesPerSecond
    stage.SetEditTarget(Usd.EditTarget(session))
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    t1 = time.perf_counter()
    if not UsdSkel.BakeSkinning(UsdSkel.Root(stage.GetDefaultPrim()), Gf.Interval(start, end)):
        sys.exit("UsdSkel.BakeSkinning returned False")
    t2 = time.perf_counter()
    session.Export(out_session)
    t3 = time.perf_counter()
    if out_flat is not None:
        stage.Export(out_flat)
    t4 = time.perf_counter()
    return {"open": t1 - t0, "bake": t2 - t1, "session_export": t3 - t2, "flat_export": t4 - t3,
            "start": start, "end": end, "stage": stage}


if __name__ == "__main__":
    pxr_bake(sys.argv[1], sys.argv[2])
