"""The install a studio does, not the checkout's: the built wheel in a fresh venv with pip and no
extra step, and a bare usd-core environment (a DCC's, usdview's, a CI job's pxr) that knows
skelcache only by the schema folder on PXR_PLUGINPATH_NAME.

Slow by nature (two venvs, usd-core from PyPI through pip's cache): one module, each venv made
once. The wheel is $SKELCACHE_WHEEL (what `make test` built with `make wheel`), else built here
by maturin into the same cargo target directory as the setup's build, so that it is a relink."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from conftest import ROOT

USD_CORE = next(line.split("==")[1].strip() for line in (ROOT / "requirements.txt").read_text().splitlines() if line.startswith("usd-core=="))


def _run(command: list, timeout: float = 600, **kwargs) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    # The venvs are apart from the checkout's: nothing of this process's Python leaks in.
    for name in ("PYTHONPATH", "VIRTUAL_ENV", "PXR_PLUGINPATH_NAME", "SKELCACHE_SCHEMAS"):
        env.pop(name, None)
    env.update(kwargs.pop("env", {}))
    return subprocess.run([str(c) for c in command], capture_output=True, text=True, timeout=timeout, env=env, **kwargs)


def _venv(folder: Path, *packages: str) -> Path:
    venv.EnvBuilder(with_pip=True).create(folder)
    python = folder / "bin" / "python"
    installed = _run([python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *packages])
    assert installed.returncode == 0, installed.stdout + installed.stderr
    return python


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    if os.environ.get("SKELCACHE_WHEEL"):
        return Path(os.environ["SKELCACHE_WHEEL"])
    out = tmp_path_factory.mktemp("wheel")
    maturin = Path(sys.executable).with_name("maturin")
    target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
    built = _run([maturin, "build", "--release", "--quiet", "-i", sys.executable, "-o", out], cwd=ROOT, timeout=1200,
                 env={"CARGO_TARGET_DIR": target, "VIRTUAL_ENV": str(Path(sys.executable).parents[1])})
    assert built.returncode == 0, built.stderr[-3000:]
    (found,) = out.glob("skelcache-*.whl")
    return found


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv holding the wheel and what pip resolves for it (numpy, usd-core): its python."""
    return _venv(tmp_path_factory.mktemp("wheel-venv") / "venv", str(wheel))


@pytest.fixture(scope="module")
def converted(installed, tmp_path_factory) -> dict[str, Path]:
    """synth -> convert (PC2) -> bake to a USD point cache -> convert that USD -> bake it, all by
    the installed console script."""
    work = tmp_path_factory.mktemp("installed-run")
    skelcache = installed.with_name("skelcache")
    paths = {"rig": work / "rig.usdc", "cache": work / "cache.usdc", "rig2": work / "rig2.usda", "baked": work / "baked.pc2"}
    steps = [
        ["synth", "--small", "--out", work / "character"],
        ["convert", work / "character/character.pc2", "--topology", work / "character/character.obj", "--bones", "8", "-o", paths["rig"]],
        ["bake", paths["rig"], "-o", paths["cache"]],
        ["convert", paths["cache"], "--bones", "8", "-o", paths["rig2"]],
        ["bake", paths["rig2"], "-o", paths["baked"]],
    ]
    for step in steps:
        done = _run([skelcache, "--quiet", *step], cwd=work)
        assert done.returncode == 0, (step, done.stderr)
    return paths


def test_the_wheel_is_manylinux_abi3_and_carries_what_is_built_beside_the_code(wheel):
    import zipfile

    names = set(zipfile.ZipFile(wheel).namelist())
    for part in ("skelcache/review/player.bundle.js", "skelcache/usd/plugins/schema/plugInfo.json",
                 "skelcache/usd/plugins/schema/generatedSchema.usda", "skelcache/usd/plugins/validators/plugInfo.json",
                 "skelcache/batch/batch-manifest.schema.json"):
        assert part in names, part
    assert re.fullmatch(r"skelcache-[^-]+-cp311-abi3-manylinux_\d+_\d+_x86_64(\.manylinux\w+)*\.whl", wheel.name), wheel.name


def test_the_installed_wheel_converts_and_bakes_usd(installed, converted):
    import skelcache  # the checkout's, to read the results back independently of the venv's

    for name in ("rig", "cache", "rig2", "baked"):
        assert converted[name].stat().st_size > 0, name
    baked = skelcache.read(converted["baked"])
    source = skelcache.read(converted["cache"])
    assert baked["positions"].shape == source["positions"].shape
    # The second rig reproduces the USD cache it was converted from (its baked error is small).
    diagonal = float(((source["positions"][0].max(0) - source["positions"][0].min(0)) ** 2).sum() ** 0.5)
    rms = float(((baked["positions"] - source["positions"]) ** 2).sum(-1).mean() ** 0.5)
    assert rms < 0.02 * diagonal, (rms, diagonal)


def test_the_installed_package_registers_its_schema_and_validators(installed, converted):
    script = (
        "import json, sys\n"
        "import skelcache\n"
        "from skelcache.usd.plugin import SCHEMA_DIR\n"
        "from pxr import Usd, UsdValidation\n"
        "stage = Usd.Stage.Open(sys.argv[1])\n"
        "models = [p for p in stage.Traverse() if p.GetTypeName() == 'SkelcacheDetailModel']\n"
        "registry = UsdValidation.ValidationRegistry()\n"
        "ours = [registry.GetOrLoadValidatorByName(m.name) for m in registry.GetValidatorMetadataForKeyword('SkelcacheValidators')]\n"
        "print(json.dumps({'schema_dir': str(SCHEMA_DIR), 'known': [bool(p.GetPrimTypeInfo().GetSchemaType()) for p in models],\n"
        "                  'validators': sorted(str(v.GetMetadata().name) for v in ours)}))\n"
    )
    done = _run([installed, "-c", script, converted["rig2"]])
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    site = Path(out["schema_dir"])
    assert site.is_relative_to(installed.parents[1]) and (site / "plugInfo.json").is_file(), site
    assert out["known"] == [True], out
    declared = json.loads((ROOT / "python/skelcache/usd/plugins/validators/plugInfo.json").read_text())["Plugins"][0]["Info"]["Validators"]
    assert out["validators"] == sorted(f"skelcache.usd.validators:{name}" for name in declared if name != "keywords"), out
    validated = _run([installed.with_name("skelcache"), "validate", converted["rig2"]])
    assert validated.returncode == 0, validated.stdout + validated.stderr


@pytest.mark.parametrize(
    "args, extra",
    [
        (["info", "{work}/shot.abc"], "alembic"),
        (["report", "{rig}", "-o", "{work}/report.html"], "report"),
        (["batch", "run", "{work}/shots.toml"], "batch"),
    ],
)
def test_a_missing_extra_is_one_line_naming_it(installed, converted, tmp_path, args, extra):
    """The wheel's venv has no extra: what needs one says which, in one line, exit 1."""
    (tmp_path / "shot.abc").write_bytes(b"Ogawa" + bytes(64))
    (tmp_path / "shots.toml").write_text('[[shot]]\nname = "a"\ninput = "a.pc2"\n')
    argv = [a.format(work=tmp_path, rig=converted["rig"]) for a in args]
    done = _run([installed.with_name("skelcache"), *argv])
    # The report bakes the stage before it draws: those phases' lines come first (not a terminal).
    lines = [line for line in done.stderr.strip().splitlines() if not re.fullmatch(r"skelcache: [a-z +]+: (\d+ \w+ )?in \d+\.\d\d s", line)]
    assert done.returncode == 1 and len(lines) == 1, done.stderr
    assert lines[0].startswith("skelcache: error: ") and f"needs the '{extra}' extra: pip install 'skelcache[{extra}]'" in lines[0], lines[0]
    assert "internal error" not in lines[0] and "Traceback" not in done.stderr


def test_a_bare_usd_core_validates_a_rig_stage_with_only_the_schema_path(installed, converted, tmp_path_factory):
    """A pxr that cannot import skelcache, with the installed schema folder on its plugin path:
    every validator loads (ours are not on that path), the rig stage validates without an
    error, and the detail-model prim is its registered type; without the path it is not."""
    bare = _venv(tmp_path_factory.mktemp("bare-usd") / "venv", f"usd-core=={USD_CORE}")
    schema = _run([installed, "-c", "from skelcache.usd.plugin import SCHEMA_DIR; print(SCHEMA_DIR)"]).stdout.strip()
    script = (
        "import importlib.util, json, sys\n"
        "from pxr import Tf, Usd, UsdValidation\n"
        "assert importlib.util.find_spec('skelcache') is None, 'skelcache is importable here'\n"
        "validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()\n"
        "stage = Usd.Stage.Open(sys.argv[1])\n"
        "errors = UsdValidation.ValidationContext(validators).Validate(stage)\n"
        "model = next(p for p in stage.Traverse() if p.GetTypeName() == 'SkelcacheDetailModel')\n"
        "registered = Tf.Type.FindByName('SkelcacheSchemaDetailModel')\n"
        "print(json.dumps({'validators': len(validators), 'prims': len(list(stage.Traverse())),\n"
        "                  'errors': [e.GetMessage() for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error],\n"
        "                  'known': not registered.isUnknown and model.IsA(registered),\n"
        "                  'schema_type': str(model.GetPrimTypeInfo().GetSchemaType().typeName)}))\n"
    )
    with_path = _run([bare, "-c", script, converted["rig2"]], env={"PXR_PLUGINPATH_NAME": schema})
    assert with_path.returncode == 0, with_path.stderr
    assert "Traceback" not in with_path.stderr and "skelcache.usd.validators" not in with_path.stderr, with_path.stderr
    out = json.loads(with_path.stdout)
    assert out["validators"] > 0 and out["prims"] > 3 and out["errors"] == [], out
    assert out["known"] and out["schema_type"] == "SkelcacheSchemaDetailModel", out
    # The control: without the schema path the same pxr does not know the type.
    without = _run([bare, "-c", script, converted["rig2"]])
    assert without.returncode == 0, without.stderr
    assert json.loads(without.stdout)["known"] is False
