"""Progress as a user and a farm log see it: a bar per phase in its units on a terminal, one line
per phase when stderr is not one, nothing under --quiet or --json (src/progress.rs)."""

from __future__ import annotations

import json
import os
import pty
import re
import fcntl
import select
import struct
import termios
import time

import pytest

from conftest import ROOT, console_script, run

SMALL = ROOT / "fixtures" / "synth_small"
CONVERT_PHASES = ["read", "rig fit", "detail training", "detail prediction", "measure rig", "measure rig+detail", "write"]
BAKE_PHASES = ["read", "model", "detail prediction", "skinning", "write"]
LINE = re.compile(r"skelcache: (?P<name>[a-z +]+): (?:(?P<done>\d+)(?:/(?P<len>\d+))? (?P<unit>frames|iterations) )?in (?P<seconds>\d+\.\d\d) s")


def convert_args(out) -> list[str]:
    return ["convert", str(SMALL / "character.pc2"), "--topology", str(SMALL / "character.obj"), "--skeleton", str(SMALL / "truth.json"), "-o", str(out)]


def phase_lines(stderr: str) -> list[re.Match]:
    lines = [line for line in stderr.strip().splitlines() if not line.startswith("skelcache: warning: ")]
    matches = [LINE.fullmatch(line) for line in lines]
    assert all(matches), stderr  # the phases' lines and warnings only: no bar drawn into a log
    return matches


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    out = tmp_path_factory.mktemp("progress") / "rig.usda"
    result = run(console_script(), *convert_args(out))
    assert result.returncode == 0, result.stderr
    return out, result


def test_convert_logs_one_line_per_phase_in_its_units(rig):
    _, result = rig
    lines = phase_lines(result.stderr)
    assert [m["name"] for m in lines] == CONVERT_PHASES
    by_name = {m["name"]: m for m in lines}
    assert by_name["read"]["done"] == "40" and by_name["read"]["unit"] == "frames"
    for name in ("detail prediction", "measure rig", "measure rig+detail"):
        assert (by_name[name]["done"], by_name[name]["len"], by_name[name]["unit"]) == ("40", None, "frames"), by_name[name].group(0)
    # The fit's alternations and the optimiser's steps, counted as they ran.
    assert by_name["rig fit"]["unit"] == "iterations" and int(by_name["rig fit"]["done"]) >= 3
    assert by_name["detail training"]["unit"] == "iterations" and int(by_name["detail training"]["done"]) >= 1
    # The phases' times are the command's, less what is outside them.
    seconds = sum(float(m["seconds"]) for m in lines)
    assert 0 < seconds < 120


def test_bake_logs_one_line_per_phase(rig, tmp_path):
    stage, _ = rig
    result = run(console_script(), "bake", str(stage), "-o", str(tmp_path / "baked.pc2"))
    assert result.returncode == 0, result.stderr
    lines = phase_lines(result.stderr)
    assert [m["name"] for m in lines] == BAKE_PHASES
    assert all(m["done"] == "40" for m in lines if m["name"] in ("read", "detail prediction", "skinning"))


@pytest.mark.parametrize("flag", ["--quiet", "--json"])
def test_quiet_and_json_print_no_progress(rig, tmp_path, flag):
    stage, _ = rig
    args = ["--quiet", *convert_args(tmp_path / "rig.usda")] if flag == "--quiet" else [*convert_args(tmp_path / "rig.usda"), "--json"]
    result = run(console_script(), *args)
    # Warnings stay (they are about the result); no phase line, no bar.
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 0 and all(line.startswith("skelcache: warning: ") for line in lines), result.stderr
    if flag == "--json":
        assert json.loads(result.stdout)["frames"] == 40
    baked = run(console_script(), "bake", str(stage), "-o", str(tmp_path / "baked.pc2"), flag)
    assert baked.returncode == 0 and baked.stderr == "", baked.stderr


def test_a_failing_command_prints_its_error_and_no_phase_after_it(tmp_path):
    """A phase that fails leaves no line of its own: the error is the last line."""
    bad = tmp_path / "bad.pc2"
    bad.write_bytes(b"POINTCACHE2\0" + bytes(20))
    result = run(console_script(), "convert", str(bad), "--topology", str(SMALL / "character.obj"), "-o", str(tmp_path / "rig.usda"))
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [line for line in result.stderr.strip().splitlines() if line.startswith("skelcache: error: ")], result.stderr
    assert str(bad) in result.stderr


def test_on_a_terminal_each_phase_draws_a_bar_that_keeps_moving(tmp_path):
    """The same convert on a pseudo-terminal: bars named by phase, in their units, redrawn with
    no gap over a second (the steady tick), and cleared at the end."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: the console script on a terminal 160 columns wide
        fcntl.ioctl(1, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))
        os.execv(console_script()[0], [console_script()[0], *convert_args(tmp_path / "rig.usda")])
    chunks, last, gaps = [], time.monotonic(), []
    while True:
        ready, _, _ = select.select([fd], [], [], 30)
        if not ready:
            break
        try:
            data = os.read(fd, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        now = time.monotonic()
        gaps.append(now - last)
        last = now
        chunks.append(data.decode(errors="replace"))
    _, status = os.waitpid(pid, 0)
    screen = "".join(chunks)
    assert os.waitstatus_to_exitcode(status) == 0, screen[-2000:]
    for name, unit in (("rig fit", "iterations"), ("detail training", "iterations"), ("measure rig", "frames")):
        assert re.search(rf"{re.escape(name)} .*\d+ {unit}", screen), (name, screen[-3000:])
    # Drawing starts at once and no second passes without a redraw while the command runs.
    assert max(gaps[1:], default=0) < 1.0, gaps
