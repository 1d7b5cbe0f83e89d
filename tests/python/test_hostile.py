"""Hostile input, second pass (issue 33): what an input file or a manifest's path can carry into a
shell line, a farm's command file, a terminal or a page is refused or escaped for that context."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

from conftest import DATA, run, rust_binary


def small_manifest(folder: Path, name: str = "m.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "x.pc2").write_bytes(b"")
    manifest = folder / name
    manifest.write_text('shot = [{ name = "a", input = "x.pc2" }]\n')
    return manifest


def test_a_cuecmd_export_refuses_a_path_with_a_line_break(skelcache_cli, tmp_path):
    # cuecmd runs its file line by line: a newline in the manifest's path would be a command of its own.
    manifest = small_manifest(tmp_path / "shots\ntouch injected #")
    out = tmp_path / "shots.cuecmd"
    result = run(skelcache_cli, "batch", "export", str(manifest), "--cuecmd", str(out))
    assert result.returncode == 1 and "control character" in result.stderr, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not out.exists()


def test_a_cuecmd_line_runs_as_one_command_with_shell_characters_in_the_path(skelcache_cli, tmp_path):
    manifest = small_manifest(tmp_path / "a;b $(touch x) `touch y` 'q\"")
    out = tmp_path / "shots.cuecmd"
    assert run(skelcache_cli, "batch", "export", str(manifest), "--cuecmd", str(out)).returncode == 0
    (line,) = out.read_text().splitlines()
    assert shlex.split(line)[-4:] == ["run", str(manifest), "--task", "0"]


def test_an_openjd_export_refuses_a_path_openjd_reads_as_a_format_string(skelcache_cli, tmp_path):
    manifest = small_manifest(tmp_path, "x{{Foo}}.toml")
    out = tmp_path / "job.yaml"
    result = run(skelcache_cli, "batch", "export", str(manifest), "--openjd", str(out))
    assert result.returncode == 1 and "'{{'" in result.stderr, result.stderr
    assert not out.exists()


def test_names_from_a_file_reach_the_terminal_escaped(tmp_path):
    gltf = json.loads((DATA / "gltf" / "CesiumMan.gltf").read_text())
    for i, node in enumerate(gltf["nodes"]):
        node["name"] = f"joint\x1b[2J{i}\r\x07"
    path = tmp_path / "evil\x1b[31m.gltf"
    path.write_text(json.dumps(gltf))
    for args in (["info", str(path)], ["info", str(tmp_path / "missing\x1b[31m.pc2")]):
        result = subprocess.run([str(rust_binary()), *args], capture_output=True, text=True)
        text = result.stdout + result.stderr
        assert not any(c in text for c in "\x1b\r\x07"), text
        assert "\\u{1b}" in text
    assert "joint\\u{1b}[2J3\\u{d}\\u{7}" in subprocess.run([str(rust_binary()), "info", str(path)], capture_output=True, text=True).stdout


def test_the_python_console_script_escapes_its_own_errors(skelcache_cli, tmp_path):
    result = run(skelcache_cli, "batch", "run", str(tmp_path / "no\x1b]0;title\x07such.toml"))
    assert result.returncode != 0 and "\x1b" not in result.stderr and "\\u{1b}" in result.stderr, result.stderr
