"""Nothing lost, nothing wrong with exit 0 (issue 18): outputs never replace a file a stage reads,
frame ranges stay inside the stage, a stop by a signal leaves neither temporaries nor a final file,
and every refusal is one line that names what is wrong."""

from __future__ import annotations

import hashlib
import json
import os
import resource
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, console_script, run, rust_binary

SMALL = ROOT / "fixtures" / "synth_small"
CACHE, MESH, TRUTH = SMALL / "character.pc2", SMALL / "character.obj", SMALL / "truth.json"


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_error_line(result, *words):
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skelcache: error: "), result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert "Traceback" not in result.stderr
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Hidden temporaries (ours: `.NAME.tmp-PID...`, and anything a writer put beside them)."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def rig(tmp_path_factory, skelcache_cli) -> Path:
    folder = tmp_path_factory.mktemp("reliability")
    out = folder / "rig.usda"
    result = run(skelcache_cli, "--quiet", "convert", str(CACHE), "--topology", str(MESH), "--skeleton", str(TRUTH), "-o", str(out))
    assert result.returncode == 0, result.stderr
    return out


# 1. An input is never overwritten through a stage's layers.


@pytest.mark.parametrize("arc", ["sublayer", "reference", "payload"])
@pytest.mark.parametrize("command", ["bake", "resolve"])
def test_a_layer_the_stage_composes_is_an_input(skelcache_cli, rig, tmp_path, arc, command):
    local = tmp_path / "rig.usda"
    local.write_bytes(rig.read_bytes())
    before = digest(local)
    edit = tmp_path / "edit.usda"
    if arc == "sublayer":
        edit.write_text("#usda 1.0\n(\n    subLayers = [@./rig.usda@]\n)\n")
    else:
        keyword = {"reference": "references", "payload": "payload"}[arc]
        edit.write_text(f'#usda 1.0\n\ndef "Character" (\n    prepend {keyword} = @./rig.usda@\n)\n{{\n}}\n')
    result = run(skelcache_cli, "--quiet", command, str(edit), "-o", str(local))
    one_error_line(result, "refusing to write", str(local))
    assert digest(local) == before


def test_a_hard_link_to_the_rig_is_the_rig(skelcache_cli, rig, tmp_path):
    local = tmp_path / "rig.usda"
    local.write_bytes(rig.read_bytes())
    before = digest(local)
    os.link(local, tmp_path / "alias.usda")
    one_error_line(run(skelcache_cli, "--quiet", "bake", str(local), "-o", str(tmp_path / "alias.usda")), "refusing to write")
    (tmp_path / "link.usda").symlink_to(local)
    one_error_line(run(skelcache_cli, "--quiet", "bake", str(tmp_path / "link.usda"), "-o", str(local)), "refusing to write")
    assert digest(local) == before


# 5. --frames inside the stage's range.


@pytest.mark.parametrize("frames", ["0:99999", "1e9:2e9", "-50:3"])
def test_frames_outside_the_stage_are_refused_before_any_work(skelcache_cli, rig, tmp_path, frames):
    out = tmp_path / "out.pc2"
    start = time.monotonic()
    result = run(skelcache_cli, "--quiet", "bake", str(rig), "--frames", frames, "-o", str(out))
    one_error_line(result, "--frames", "outside", rig.name)
    assert not out.exists() and time.monotonic() - start < 60


def test_frames_inside_the_stage_bake_exactly_those_frames(skelcache_cli, rig, tmp_path):
    out = tmp_path / "out.pc2"
    result = run(skelcache_cli, "--quiet", "bake", str(rig), "--frames", "3:7", "-o", str(out))
    assert result.returncode == 0, result.stderr
    samples = np.frombuffer(out.read_bytes()[28:32], dtype="<i4")[0]
    assert samples == 5


# 6. Signals: stop, remove the temporaries, 130 / 143, nothing under the final name.


def stop_installed(pid: int) -> bool:
    """Whether process `pid` catches SIGTERM (Linux's SigCgt mask): skelcache's stop is installed.
    Python catches SIGINT itself from its start, SIGTERM only once skelcache's handler is in."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True  # gone: nothing to wait for
    caught = next((int(line.split()[1], 16) for line in status.splitlines() if line.startswith("SigCgt:")), 0)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def start_and_stop(command: list[str], folder: Path, output: Path, sig: int, after: float):
    """Starts `command`, and `after` seconds once its stop is installed (an interpreter still
    starting has only Python's default handlers, however loaded the machine), sends `sig`."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=folder)
    deadline = time.monotonic() + 60
    while not stop_installed(process.pid) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(after)
    finished_early = process.poll() is not None
    if not finished_early:
        process.send_signal(sig)
    _, stderr = process.communicate(timeout=120)
    return finished_early, process.returncode, stderr


@pytest.fixture(scope="module")
def long_rig(tmp_path_factory, skelcache_cli) -> Path:
    """A rig with enough frames that a bake to USD takes a few seconds (the stop must land inside it)."""
    folder = tmp_path_factory.mktemp("long")
    synth = folder / "synth"
    assert run(skelcache_cli, "--quiet", "synth", "--out", str(synth), "--frames", "240").returncode == 0
    out = folder / "rig.usdc"
    result = run(skelcache_cli, "--quiet", "convert", str(synth / "character.pc2"), "--topology", str(synth / "character.obj"),
                 "--skeleton", str(synth / "truth.json"), "--model", "linear", "-o", str(out))
    assert result.returncode == 0, result.stderr
    return out


def shape(path: Path):
    """What a whole output looks like: a file's size, a folder's names and sizes."""
    if path.is_dir():
        return sorted((p.name, p.stat().st_size) for p in path.iterdir())
    return path.stat().st_size


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("output", ["baked.usdc", "baked.abc", "baked.pc2", "baked.glb", "baked_frames"])
def test_a_stopped_bake_leaves_nothing_unfinished(skelcache_cli, long_rig, tmp_path, sig, code, output):
    reference = tmp_path / "reference" / output
    reference.parent.mkdir()
    assert run(skelcache_cli, "--quiet", "bake", str(long_rig), "-o", str(reference)).returncode == 0
    work = tmp_path / "work"
    work.mkdir()
    target = work / output
    stops = 0
    for after in (0.1, 0.5, 0.9):
        early, returncode, stderr = start_and_stop([*skelcache_cli, "--quiet", "bake", str(long_rig), "-o", str(target)], work, target, sig, after)
        if early:
            break  # the bake beat the signal: later points would too
        assert "Traceback" not in stderr and "internal error" not in stderr, stderr
        assert leftovers(work) == [], f"temporaries left after a stop at {after} s"
        if returncode == 0:
            # The bake finished between the poll and the signal: its output must be whole.
            assert shape(target) == shape(reference), f"a partial {output} from a bake that exited 0"
            break
        stops += 1
        assert returncode == code, stderr
        # A stop after the output was renamed into place finds it whole; before, absent.
        if target.exists():
            assert shape(target) == shape(reference), f"a partial {output} after a stop at {after} s"
            subprocess.run(["rm", "-rf", str(target)], check=True)
    assert stops >= 1, "every bake finished before the first signal: make the rig longer"


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_resolve_and_the_rust_binary_leave_nothing(skelcache_cli, long_rig, tmp_path, sig, code):
    layer = tmp_path / "weights.usda"
    early, returncode, stderr = start_and_stop([*skelcache_cli, "--quiet", "resolve", str(long_rig), "-o", str(layer)], tmp_path, layer, sig, 1.0)
    if not early:
        assert returncode == code, stderr
        assert leftovers(tmp_path) == []
        if layer.exists():
            # The stop landed after the layer was renamed into place (while Python finalised): it is whole.
            from pxr import Sdf

            assert Sdf.Layer.FindOrOpen(str(layer)) is not None, "a partial layer after a stop"
    pc2 = tmp_path / "binary.pc2"
    early, returncode, stderr = start_and_stop([str(rust_binary()), "--quiet", "synth", "--out", str(tmp_path / "synth"), "--frames", "2000"], tmp_path, pc2, sig, 1.0)
    assert not early and returncode == code, stderr
    assert not (tmp_path / "synth").exists() and leftovers(tmp_path) == []


def test_a_closed_pipe_ends_the_console_script_quietly(skelcache_cli):
    process = subprocess.Popen([*skelcache_cli, "--help"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()  # the reader went away (`skelcache ... | head -0`)
    _, stderr = process.communicate(timeout=60)
    assert b"internal error" not in stderr and b"Traceback" not in stderr


def fsize_limited(limit: int):
    """A preexec_fn: files larger than `limit` bytes cannot be written (EFBIG, "File too large",
    as a full disk gives ENOSPC), SIGXFSZ ignored so the write fails instead of killing."""
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.parametrize("command,output", [("bake", "b.abc"), ("bake", "b.usdc"), ("bake", "b.usda"), ("bake", "b.exr"),
                                            ("bake", "b.pc2"), ("bake", "b.glb"), ("bake", "frames"),
                                            ("convert", "rig.usdc"), ("convert", "rig.usda"), ("resolve", "weights.usda")])
def test_a_write_the_file_system_refuses_is_one_line_with_the_os_reason(skelcache_cli, rig, tmp_path, command, output):
    """Issue 33: a write that fails (a full disk; here a file size limit below each output's size) is one line naming the output and the OS's reason, exit 1: no abort of Alembic's C++
    writer ("terminate called", SIGABRT), no empty reason from pxr, no temporary left behind."""
    out = tmp_path / "out"
    out.mkdir()
    target = out / output
    if command == "convert":
        args = ["convert", str(CACHE), "--topology", str(MESH), "--skeleton", str(TRUTH), "--model", "linear", "-o", str(target)]
    else:
        args = [command, str(rig), "-o", str(target)]
    # The small rig's weights layer is 5.5 kB, an OBJ frame about 25 kB, the others 250 kB or more.
    limit = {"resolve": 4 << 10, "frames": 8 << 10}.get(command if command == "resolve" else output, 64 << 10)
    result = subprocess.run([*skelcache_cli, "--quiet", *args], capture_output=True, text=True, timeout=300,
                            preexec_fn=fsize_limited(limit), env=dict(os.environ, RUST_BACKTRACE="0"))
    assert "terminate called" not in result.stderr and result.returncode != -signal.SIGABRT, result.stderr
    line = one_error_line(result, str(target), "File too large")
    assert line.rstrip() != f"skelcache: error: {target}:", line
    assert list(out.iterdir()) == [], f"left behind: {sorted(p.name for p in out.iterdir())}"
    # The same command without the limit writes the output (the limit is what failed it).
    assert run(skelcache_cli, "--quiet", *args).returncode == 0 and target.exists()


def test_a_failed_write_the_os_does_not_explain_keeps_the_writers_reason(tmp_path):
    """When a Python write beside the temporary succeeds (the disk was not the cause), the writer's
    own reason stands: pxr's, whose message starts with a newline, by its first error's words; any
    other exception as it was. Either way the temporary and pxr's own beside it are removed."""
    from skelcache._atomic import replacing

    class ErrorException(RuntimeError):  # pxr's Tf.ErrorException, by name
        pass

    target = tmp_path / "x.usdc"
    pxr_text = ("\n\tError in 'pxr::ArFilesystemWritableAsset::Write' at line 78 in file a.cpp : 'Error occurred writing file: Input/output error'"
                "\n\tError in 'pxr::WriteToAsset' at line 242 in file b.cpp : 'Failed writing usdc data'")
    for raised, expected in [(ErrorException(pxr_text), f"{target}: Error occurred writing file: Input/output error"),
                             (RuntimeError("boom"), "boom")]:
        with pytest.raises((OSError, RuntimeError)) as caught:
            with replacing(target) as tmp:
                tmp.write_bytes(b"partial")
                (tmp.parent / f"{tmp.stem}.Ab12Cd").write_bytes(b"pxr's own temporary")
                raise raised
        assert str(caught.value) == expected
        assert list(tmp_path.iterdir()) == []


# 7. Messages that help.


def test_a_path_that_is_not_utf8_is_named(skelcache_cli, tmp_path):
    name = os.fsdecode(b"shot_\xff.pc2")
    path = tmp_path / name
    path.write_bytes(b"POINTCACHE2\0")  # a truncated header
    result = run(skelcache_cli, "info", str(path))
    line = one_error_line(result)
    assert "shot_" in line and "codec" not in line


def test_a_usda_syntax_error_keeps_pxrs_line_and_column(skelcache_cli, tmp_path):
    path = tmp_path / "broken.usda"
    path.write_text('#usda 1.0\ndef Mesh "m" {\n    int x = \n}\n')
    line = one_error_line(run(skelcache_cli, "info", str(path)), "broken.usda")
    assert "broken.usda:4:" in line or "broken.usda:3:" in line, line


def test_a_missing_or_read_only_output_folder_is_named(skelcache_cli, rig, tmp_path):
    missing = tmp_path / "no" / "such" / "out.usdc"
    line = one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(missing)), "does not exist")
    assert str(missing.parent) in line and ".tmp-" not in line
    line = one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(tmp_path / "no" / "out.pc2")), "does not exist")
    assert ".tmp-" not in line
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        line = one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(locked / "out.usdc")), "out.usdc")
        assert "ermission" in line
    finally:
        locked.chmod(0o700)


# 8. Minor.


def test_a_bake_into_a_folder_removes_only_its_own_frames(skelcache_cli, rig, tmp_path):
    """Issue 33: `mkdir e3; cp character.obj e3/scan_0001.obj; skelcache bake rig.usda -o e3` is
    refused naming the folder and the file, which stays; a folder of an earlier bake's frames is
    replaced by the new frames."""
    folder = tmp_path / "e3"
    folder.mkdir()
    (folder / "scan_0001.obj").write_bytes(MESH.read_bytes())
    line = one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(folder)), str(folder), "scan_0001.obj", "refusing")
    assert "did not write" in line
    assert sorted(p.name for p in folder.iterdir()) == ["scan_0001.obj"]
    assert digest(folder / "scan_0001.obj") == digest(MESH)
    assert leftovers(tmp_path) == []
    (folder / "scan_0001.obj").unlink()
    assert run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(folder)).returncode == 0
    first = sorted(p.name for p in folder.iterdir())
    assert len(first) == 40 and all(n.startswith("frame_") for n in first)
    # Again, fewer frames: the earlier bake's frames all go, and only they.
    assert run(skelcache_cli, "--quiet", "bake", str(rig), "--frames", "0:9", "-o", str(folder)).returncode == 0
    assert sorted(p.name for p in folder.iterdir()) == first[:10]
    assert leftovers(tmp_path) == []


def test_an_obj_sequence_with_a_hole_is_refused(skelcache_cli, tmp_path):
    folder = tmp_path / "seq"
    folder.mkdir()
    triangle = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    for frame in (1, 2, 3, 5, 6):
        (folder / f"shot.{frame:04d}.obj").write_text(triangle)
    one_error_line(run(skelcache_cli, "info", str(folder)), "missing", "shot.0003.obj", "shot.0005.obj")
    # A constant step is a sequence (every other frame rendered).
    for frame in (3, 5):
        (folder / f"shot.{frame:04d}.obj").unlink()
    (folder / "shot.0002.obj").rename(folder / "shot.0004.obj")
    for frame in (1, 6):
        (folder / f"shot.{frame:04d}.obj").unlink()
    (folder / "shot.0008.obj").write_text(triangle)
    assert run(skelcache_cli, "info", str(folder)).returncode == 0


@pytest.mark.parametrize("flags,words", [
    (["--target-error", "nan"], ["--target-error", "nan"]),
    (["--target-error", "-1"], ["--target-error"]),
    (["--fps", "-24"], ["--fps", "-24"]),
    (["--fps", "0"], ["--fps"]),
])
def test_numbers_that_mean_nothing_are_refused_by_name(skelcache_cli, flags, words):
    result = run(skelcache_cli, "evaluate", str(CACHE), "--topology", str(MESH), *flags)
    assert result.returncode == 2, result.stderr
    for word in words:
        assert word in result.stderr


@pytest.mark.parametrize("keyword,value", [
    ("target_error", -1.0), ("target_error", float("nan")), ("translation_floor", -0.5), ("translation_tolerance", float("inf")),
])
def test_the_python_functions_refuse_them_by_name_too(keyword, value):
    # The command line's parsers refuse these before a fit; the Python functions pass them to the
    # fit itself, which must refuse them as well rather than fit with them.
    import skelcache

    with pytest.raises(skelcache.SkelcacheError, match=keyword):
        skelcache.evaluate(CACHE, topology=MESH, model="none", **{keyword: value})


def test_a_bad_output_is_refused_before_the_bake(skelcache_cli, rig, tmp_path):
    start = time.monotonic()
    one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(tmp_path / "out.xyz")), "out.xyz", ".pc2")
    folder = tmp_path / "out.pc2"
    folder.mkdir()
    one_error_line(run(skelcache_cli, "--quiet", "bake", str(rig), "-o", str(folder)), "existing folder")
    assert list(folder.iterdir()) == []
    assert time.monotonic() - start < 30


def test_a_nan_rotation_names_the_file_the_joint_and_the_time(skelcache_cli, rig, tmp_path):
    from pxr import Gf, Usd, UsdSkel, Vt

    stage_path = tmp_path / "nan.usda"
    stage_path.write_bytes(rig.read_bytes())
    stage = Usd.Stage.Open(str(stage_path))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    attr = anim.GetRotationsAttr()
    time_code = attr.GetTimeSamples()[3]
    rotations = list(attr.Get(time_code))
    rotations[2] = Gf.Quatf(float("nan"), 0, 0, 0)
    attr.Set(Vt.QuatfArray(rotations), time_code)
    stage.Save()
    joint = str(anim.GetJointsAttr().Get()[2]).rsplit("/", 1)[-1]
    line = one_error_line(run(skelcache_cli, "--quiet", "bake", str(stage_path), "-o", str(tmp_path / "out.pc2")), "nan.usda", "not finite", f"time {time_code:g}")
    assert joint in line
    assert not (tmp_path / "out.pc2").exists()


def test_validate_names_a_syntax_error_that_quotes_bytes_that_are_not_utf8(skelcache_cli, tmp_path):
    path = tmp_path / "broken.usda"
    path.write_bytes(b'#usda 1.0\ndef Mesh "m" {\n    int x = \xff\xfe\n}\n')
    result = run(skelcache_cli, "validate", str(path))
    assert result.returncode == 2, result.stdout + result.stderr
    assert "internal error" not in result.stdout + result.stderr and "broken.usda" in result.stdout
