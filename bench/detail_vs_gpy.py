"""Training time of skelcache's sgplvm against GPy's GPLVM on the same residual matrix.

    python bench/detail_vs_gpy.py                 # builds a 400 x 30000 matrix from a smooth latent process
    python bench/detail_vs_gpy.py --npy R.npy [--features F.npy]

Both models: Q=4, RBF kernel, SCG, 100 iterations. GPy fits the GPLVM alone (one GP); ours fits the
shared GPLVM (residual GP + feature GP + GPDM dynamics) and its back-mapping, i.e. strictly more work.
Prints both times, their ratio and our prediction throughput at 10,000 vertices.
Needs GPy==1.15.0 (pip install GPy==1.15.0) and cargo.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def smooth_latent_matrix(frames, dims, seed=0):
    """Residuals and joint features that are two smooth functions of one 4-D latent trajectory."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 24.0
    freqs = rng.uniform(0.2, 1.5, size=(4, 3))
    phases = rng.uniform(0, 2 * np.pi, size=(4, 3))
    latent = np.stack([np.sin(2 * np.pi * freqs[q] * t[:, None] + phases[q]).sum(1) for q in range(4)], 1)
    hidden = np.sin(latent @ rng.normal(size=(4, 24)) + rng.uniform(0, 2 * np.pi, 24))
    residuals = hidden @ (rng.normal(size=(24, dims)) * 0.01) + 1e-4 * rng.normal(size=(frames, dims))
    angles = np.tanh(latent @ rng.normal(size=(4, 18)) * 0.5)
    previous = np.vstack([angles[:1], angles[:-1]])
    features = np.hstack([angles, previous])
    return residuals.astype(np.float32), features.astype(np.float32)


def time_gpy(y, iterations):
    import GPy

    start = time.perf_counter()
    model = GPy.models.GPLVM(y.astype(np.float64), 4, kernel=GPy.kern.RBF(4))
    model.optimize("scg", max_iters=iterations, messages=False)
    return time.perf_counter() - start, float(model.log_likelihood())


def run_ours(npy, features, iterations):
    env = dict(os.environ)
    env.setdefault("CARGO_TARGET_DIR", str(ROOT / "target"))
    cmd = ["cargo", "run", "--quiet", "--release", "--example", "bench_detail", "--", str(npy), "--iterations", str(iterations)]
    if features is not None:
        cmd += ["--features", str(features)]
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"bench_detail failed:\n{out.stderr}")
    values = dict(re.findall(r"(\w+)=([^\s]+)", out.stdout))
    return values, out.stdout


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--npy", type=Path, help="N x D residual matrix (float32); default: built")
    parser.add_argument("--features", type=Path, help="N x P joint features of the same frames")
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--dims", type=int, default=30000)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--skip-gpy", action="store_true")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        npy, features = args.npy, args.features
        if npy is None:
            y, f = smooth_latent_matrix(args.frames, args.dims)
            npy, features = Path(tmp) / "residuals.npy", Path(tmp) / "features.npy"
            np.save(npy, y)
            np.save(features, f)
        y = np.load(npy)
        print(f"matrix: {y.shape[0]} x {y.shape[1]} ({'given' if args.npy else 'smooth latent process'})")
        ours, raw = run_ours(npy, features, args.iterations)
        print(raw.rstrip())
        ours_seconds = float(ours["train_seconds"])
        print(f"skelcache sgplvm (Q=4, SCG {args.iterations}): {ours_seconds:.3f} s")
        if not args.skip_gpy:
            gpy_seconds, loglik = time_gpy(y, args.iterations)
            print(f"GPy {__import__('GPy').__version__} GPLVM (Q=4, RBF, SCG {args.iterations}): {gpy_seconds:.3f} s (log likelihood {loglik:.1f})")
            print(f"ratio GPy / skelcache: {gpy_seconds / ours_seconds:.1f}x (target 30x)")
        print(f"prediction throughput at 10,000 vertices: {float(ours['predict_fps']):.0f} frames/s (target > 1,000)")


if __name__ == "__main__":
    main()
