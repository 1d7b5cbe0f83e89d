"""The build runs on any x86-64 CPU (src/cpu.rs): the Rust binary on an emulated CPU without AVX
(qemu-x86_64 -cpu Nehalem, Debian's qemu-user, `make qemu`) fits and trains as on this one. A
build for x86-64-v3 dies there with an illegal instruction at its first AVX2 instruction."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

from conftest import ROOT, rust_binary

SMALL = ROOT / "fixtures" / "synth_small"
# A gp detail model: its training runs the RBF kernels that are compiled twice.
EVALUATE = ["evaluate", str(SMALL / "character.pc2"), "--topology", str(SMALL / "character.obj"), "--skeleton", str(SMALL / "truth.json"), "--model", "gp", "--json"]


def evaluate(prefix: list[str], **env: str) -> dict:
    done = subprocess.run([*prefix, str(rust_binary()), *EVALUATE], capture_output=True, text=True, timeout=600, env=dict(os.environ, **env))
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def test_the_binary_runs_on_a_cpu_without_avx_and_agrees_with_this_one():
    qemu = shutil.which("qemu-x86_64")
    if qemu is None:
        pytest.fail("qemu-x86_64 is not installed (make qemu: Debian's qemu-user)")
    old = evaluate([qemu, "-cpu", "Nehalem"])
    here = evaluate([], SKELCACHE_CPU="baseline")
    fast = evaluate([])
    assert old["bones"] == here["bones"] == fast["bones"]
    # Other kernels (faer's SSE against AVX2, ours baseline against AVX2 + FMA) round
    # differently; the fit and the trained model are the same to well within their error (the
    # GP's hyperparameter search carries a rounding difference further: 3 % of 0.01 % measured).
    for run in (old, fast):
        for part, rel in (("coarse", 0.02), ("hybrid", 0.06)):
            assert run[part]["rmse_pct"] == pytest.approx(here[part]["rmse_pct"], rel=rel), (part, run[part], here[part])
