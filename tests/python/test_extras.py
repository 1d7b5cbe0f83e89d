"""Each optional package missing, one at a time (blocked in sys.modules, as if not installed): the
command that needs it stops with one line naming the extra (skelcache/_extras.py), exit 1, never
an internal error or a traceback. test_install.py checks the same in a venv that really lacks them."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

SMALL = ROOT / "fixtures" / "synth_small"
USD_HINT = "needs usd-core (a dependency of skelcache, missing here): pip install usd-core"


def extra_hint(extra: str) -> str:
    return f"needs the '{extra}' extra: pip install 'skelcache[{extra}]'"


def run_without(modules: list[str], args: list[str], cwd) -> subprocess.CompletedProcess[str]:
    script = (
        "import sys\n"
        f"for name in {modules!r}:\n"
        "    sys.modules[name] = None  # import raises ModuleNotFoundError, as when not installed\n"
        "from skelcache.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    return subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def work(tmp_path_factory, small_rig):
    folder = tmp_path_factory.mktemp("extras")
    shutil.copy(small_rig, folder / "rig.usda")
    (folder / "shot.abc").write_bytes(b"Ogawa" + bytes(64))
    (folder / "shots.toml").write_text('[[shot]]\nname = "a"\ninput = "a.pc2"\n')
    return folder


CASES = {
    "alembic3d, reading": (["alembic3d"], ["info", "shot.abc"], "reading shot.abc " + extra_hint("alembic")),
    "alembic3d, writing": (["alembic3d"], ["--quiet", "bake", "rig.usda", "-o", "baked.abc"], "writing baked.abc " + extra_hint("alembic")),
    "imath": (["imath"], ["info", "shot.abc"], None),
    "jsonschema": (["jsonschema"], ["batch", "run", "shots.toml"], "checking the batch manifest {work}/shots.toml " + extra_hint("batch")),
    "matplotlib": (["matplotlib"], ["--quiet", "report", "rig.usda", "-o", "report.html"], "writing the report report.html " + extra_hint("report")),
    "PIL": (["PIL"], ["--quiet", "report", "rig.usda", "-o", "report.html"], "writing the report report.html " + extra_hint("report")),
    "pxr, writing": (["pxr"], ["--quiet", "convert", str(SMALL / "character.pc2"), "--topology", str(SMALL / "character.obj"), "-o", "rig2.usda"], "writing rig2.usda " + USD_HINT),
    "pxr, reading": (["pxr"], ["info", "rig.usda"], "reading rig.usda " + USD_HINT),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_missing_optional_package_is_one_line_naming_its_extra(work, case):
    modules, args, expected = CASES[case]
    done = run_without(modules, args, work)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1, done.stderr
    assert "internal error" not in lines[0] and "Traceback" not in done.stderr, done.stderr
    if expected is None:  # imath comes with alembic3d: the file may fail first, never as internal
        assert lines[0].startswith("skelcache: error: ") and "shot.abc" in lines[0], lines[0]
    else:
        assert lines[0] == f"skelcache: error: {expected.format(work=work)}", lines[0]
    assert not (work / "baked.abc").exists() and not (work / "report.html").exists() and not (work / "rig2.usda").exists()
