"""Batch and farm (issue 16): a manifest of shots from the shipped data runs end to end, a broken
shot fails alone, finished shots are skipped, a killed run leaves nothing partial and resumes, and
the same shots run as OpenJD tasks and on a local Ray cluster with the same bytes."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import BONE_ANIM, DATA, ROOT, console_script, run

SMALL = ROOT / "fixtures" / "synth_small"


def manifest_text(broken: Path) -> str:
    return f'''
[defaults]
output_dir = "{{manifest_dir}}/out/{{shot}}"
convert = {{ bones = 8, model = "linear" }}
bake = {{ outputs = ["{{output_dir}}/{{shot}}.pc2"] }}

[[shot]]
name = "builtin_seed1"
input = "synth1/character.pc2"
topology = "synth1/character.obj"
skeleton = "synth1/truth.json"

[[shot]]
name = "builtin_seed2"
input = "synth2/character.pc2"
topology = "synth2/character.obj"
skeleton = "synth2/truth.json"
bake = {{ outputs = ["{{output_dir}}/{{shot}}.pc2", "{{output_dir}}/{{shot}}.usdc"] }}

[[shot]]
name = "fox_walk"
input = "{DATA / 'gltf' / 'Fox.glb'}"
clip = "Walk"

[[shot]]
name = "fox_run"
input = "{DATA / 'gltf' / 'Fox.glb'}"
clip = "Run"

[[shot]]
name = "cesium"
input = "{DATA / 'gltf' / 'CesiumMan.gltf'}"

[[shot]]
name = "bone_anim"
input = "{BONE_ANIM}"
convert = {{ bones = 4 }}

[[shot]]
name = "broken"
input = "{broken}"
topology = "synth1/character.obj"
'''


def digest(path: Path) -> str:
    if path.is_dir():
        return hashlib.sha256(b"".join(digest(p).encode() for p in sorted(path.iterdir()))).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def shots(tmp_path_factory, skelcache_cli) -> Path:
    folder = tmp_path_factory.mktemp("batch")
    for seed in (1, 2):
        assert run(skelcache_cli, "--quiet", "synth", "--small", "--seed", str(seed), "--out", str(folder / f"synth{seed}")).returncode == 0
    broken = folder / "broken.pc2"
    broken.write_bytes((folder / "synth1" / "character.pc2").read_bytes()[:100])  # truncated
    (folder / "shots.toml").write_text(manifest_text(broken))
    return folder / "shots.toml"


def summary_of(result) -> dict:
    assert result.returncode in (0, 1), result.stderr
    return json.loads(result.stdout)


def by_name(summary: dict) -> dict:
    return {s["shot"]: s for s in summary["shots"]}


def test_a_manifest_runs_a_broken_shot_fails_alone_and_finished_shots_are_skipped(skelcache_cli, shots):
    first = run(skelcache_cli, "--quiet", "batch", "run", str(shots), "--jobs", "2", "--json")
    summary = summary_of(first)
    assert first.returncode == 1 and not summary["succeeded"]
    results = by_name(summary)
    assert len(results) == 7
    assert results["broken"]["status"] == "failed" and "broken.pc2" in results["broken"]["error"]
    for name, result in results.items():
        if name != "broken":
            assert result["status"] == "ok", result
            assert result["hybrid_rmse_pct"] <= result["coarse_rmse_pct"]
            assert all(Path(o).exists() for o in result["outputs"])
            assert Path(result["log"]).exists()
    assert json.loads((shots.parent / "logs" / "shots" / "summary.json").read_text())["failed"] == 1
    # A review report per shot, and the index of them all: failed shots first, then the worst hybrid error.
    index = (shots.parent / "logs" / "shots" / "index.html").read_text()
    listed = sorted((index.index(f">{name}<"), name) for name in results)
    ok = sorted((n for n in results if n != "broken"), key=lambda n: -results[n]["hybrid_rmse_pct"])
    assert [name for _, name in listed] == ["broken", *ok]
    for name in ok:
        assert Path(results[name]["report"]).stat().st_size > 100_000
        assert f'href="../../out/{name}/{Path(results[name]["report"]).name}"' in index
    rigs = {name: Path(r["outputs"][0]).stat().st_mtime_ns for name, r in results.items() if name != "broken"}

    # Second run: every finished shot is skipped (its rig is not rewritten), the broken one fails again.
    summary = summary_of(run(skelcache_cli, "--quiet", "batch", "run", str(shots), "--json"))
    again = by_name(summary)
    assert {n for n, r in again.items() if r["status"] == "skipped"} == set(rigs)
    assert all(Path(again[n]["outputs"][0]).stat().st_mtime_ns == t for n, t in rigs.items())

    # Fixed: only it runs.
    broken = Path(results["broken"]["outputs"][0]).parents[2] / "broken.pc2"
    shutil.copy(shots.parent / "synth1" / "character.pc2", broken)
    fixed = run(skelcache_cli, "--quiet", "batch", "run", str(shots), "--json")
    summary = summary_of(fixed)
    assert fixed.returncode == 0 and summary["ok"] == 1 and summary["skipped"] == 6

    # A changed option re-runs that shot only.
    text = shots.read_text().replace('name = "cesium"\n', 'name = "cesium"\nconvert = { bones = 6 }\n')
    shots.write_text(text)
    summary = summary_of(run(skelcache_cli, "--quiet", "batch", "run", str(shots), "--json"))
    assert {n for n, r in by_name(summary).items() if r["status"] == "ok"} == {"cesium"}


def test_a_bad_manifest_is_refused_before_anything_runs(skelcache_cli, tmp_path):
    cases = {
        'shot = [{ name = "a", input = "x.pc2", convert = { bonez = 3 } }]': ["shot 'a'", "convert", "bonez"],
        'shot = [{ name = "a", input = "missing.pc2" }]': ["shot 'a'", "input", "missing.pc2"],
        'shot = [{ name = "a", input = "x.pc2" }, { name = "a", input = "x.pc2" }]': ["shot 'a'", "earlier shot"],
        'shot = [{ name = "a", input = "x.pc2", convert = { bones = "many" } }]': ["shot 'a'", "convert.bones"],
        'shot = [{ name = "a", input = "x.pc2", rig = "{nope}.usda" }]': ["shot 'a'", "rig", "nope"],
        'defaults = { outputdir = "x" }\nshot = [{ name = "a", input = "x.pc2" }]': ["outputdir"],
        # Templates are names only: no attribute, index, conversion or format spec of str.format.
        'shot = [{ name = "a", input = "x.pc2", output_dir = "{shot.__class__}" }]': ["shot 'a'", "output_dir", "unknown template {shot.__class__}"],
        'shot = [{ name = "a", input = "x.pc2", rig = "{shot:>99999999999}.usda" }]': ["shot 'a'", "rig", "unknown template {shot:>99999999999}"],
        'shot = [{ name = "a", input = "x.pc2", rig = "{shot!r}.usda" }]': ["shot 'a'", "unknown template {shot!r}"],
        'shot = [{ name = "a", input = "x.pc2", rig = "{shot.usda" }]': ["shot 'a'", "rig", "brace"],
        'shot = [{ name = "a", input = "x.pc2", bake = { frames = [5, 2] } }]': ["shot 'a'", "bake.frames", "[5, 2]"],
        'shot = [{ name = "a", input = "x.pc2", bake = { frames = [0, nan] } }]': ["shot 'a'", "bake.frames", "finite"],
        "shot = " + "[" * 100_000 + "]" * 100_000: ["nest too deeply"],
    }
    (tmp_path / "x.pc2").write_bytes(b"")
    for text, words in cases.items():
        path = tmp_path / "m.toml"
        path.write_text(text)
        result = run(skelcache_cli, "--quiet", "batch", "run", str(path))
        assert result.returncode == 1, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and all(w in lines[0] for w in words), (text, lines)
        assert not (tmp_path / "out").exists() and not (tmp_path / "logs").exists()


def test_a_manifest_with_a_byte_order_mark_reads_as_without(skelcache_cli, tmp_path):
    (tmp_path / "x.pc2").write_bytes(b"")
    for name, text in (("m.toml", 'shot = [{ name = "a", input = "x.pc2" }]'), ("m.json", '{"shot": [{"name": "a", "input": "x.pc2"}]}')):
        (tmp_path / name).write_text("\ufeff" + text, encoding="utf-8")
        done = run(skelcache_cli, "batch", "export", str(tmp_path / name), "--cuecmd", str(tmp_path / f"{name}.cuecmd"))
        assert done.returncode == 0, done.stderr
        assert "--task 0" in (tmp_path / f"{name}.cuecmd").read_text()


def test_a_task_checks_its_shot_and_names_another_shots_error(tmp_path):
    from skelcache.batch import ManifestError, load

    (tmp_path / "x.pc2").write_bytes(b"")
    good = [f'{{ name = "s{i}", input = "x.pc2" }}' for i in range(3)]
    (tmp_path / "m.toml").write_text(f"shot = [{', '.join(good)}]\n")
    assert load(tmp_path / "m.toml", 1) == load(tmp_path / "m.toml")
    # Another shot whose field has the wrong type: the task's load still names it.
    broken = good[:2] + ['{ name = "s2", input = 7 }']
    (tmp_path / "m.toml").write_text(f"shot = [{', '.join(broken)}]\n")
    with pytest.raises(ManifestError, match="shot 's2': input"):
        load(tmp_path / "m.toml", 0)


def test_a_killed_batch_leaves_nothing_partial_and_the_next_run_completes(skelcache_cli, shots, tmp_path):
    folder = tmp_path / "killed"
    shutil.copytree(shots.parent / "synth1", folder / "synth1")
    shutil.copytree(shots.parent / "synth2", folder / "synth2")
    manifest = folder / "shots.toml"
    text = shots.read_text().split('[[shot]]\nname = "broken"')[0]
    manifest.write_text(text.replace('bones = 8, model = "linear"', 'bones = 8, model = "gp"'))
    process = subprocess.Popen([*skelcache_cli, "--quiet", "batch", "run", str(manifest), "--jobs", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stamps = lambda: sorted(folder.glob("out/*/.*.skelcache-shot.json"))  # noqa: E731
    deadline = time.monotonic() + 240
    while not stamps() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    assert process.poll() is None, "the batch ended before a shot finished"
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr
    finished = {p.parent.name for p in stamps()}
    assert 1 <= len(finished) < 6
    hidden = [p for p in folder.rglob(".*") if ".tmp-" in p.name]
    assert hidden == [], hidden
    for shot_dir in (folder / "out").iterdir():
        if shot_dir.name not in finished:
            assert not any(p.suffix in (".usdc", ".pc2") for p in shot_dir.iterdir()), f"{shot_dir.name}: an output of an unfinished shot"
    resumed = summary_of(run(skelcache_cli, "--quiet", "batch", "run", str(manifest), "--json"))
    assert resumed["succeeded"]
    assert {s["shot"] for s in resumed["shots"] if s["status"] == "skipped"} == finished


def test_the_openjd_template_checks_and_runs_a_task(skelcache_cli, shots, tmp_path):
    openjd = Path(sys.executable).with_name("openjd")
    template = tmp_path / "job.yaml"
    cuecmd = tmp_path / "shots.cuecmd"
    result = run(skelcache_cli, "--quiet", "batch", "export", str(shots), "--openjd", str(template), "--cuecmd", str(cuecmd))
    assert result.returncode == 0, result.stderr
    checked = subprocess.run([str(openjd), "check", str(template)], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    # Task 4 (cesium) with --force, so that the task really converts.
    lines = cuecmd.read_text().splitlines()
    assert len(lines) == 7 and all("--task" in line for line in lines)
    logs = shots.parent / "logs" / "shots"
    (logs / "cesium.result.json").unlink(missing_ok=True)
    ran = subprocess.run([str(openjd), "run", str(template), "--job-param", f"Manifest={shots}", "--step", "Shots", "--task-param", "Shot=4"],
                         capture_output=True, text=True, timeout=600)
    assert ran.returncode == 0, ran.stdout + ran.stderr
    result = json.loads((logs / "cesium.result.json").read_text())
    assert result["shot"] == "cesium" and result["status"] in ("ok", "skipped")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_env(tmp_path_factory) -> dict:
    """Ray's token authentication with a token of the test's own ($HOME/.ray/auth_token)."""
    home = tmp_path_factory.mktemp("ray_home")
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", HOME=str(home))
    made = subprocess.run([str(Path(sys.executable).with_name("ray")), "get-auth-token", "--generate"], capture_output=True, text=True, env=env, timeout=120)
    assert made.returncode == 0, made.stderr
    return env


@pytest.fixture(scope="module")
def ray_cluster(ray_env):
    ray = Path(sys.executable).with_name("ray")
    port = free_port()
    env = ray_env
    started = subprocess.run([str(ray), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
                              "--include-dashboard", "false", "--disable-usage-stats"], capture_output=True, text=True, env=env, timeout=180)
    assert started.returncode == 0, started.stdout + started.stderr
    yield f"127.0.0.1:{port}"
    subprocess.run([str(ray), "stop", "--force"], capture_output=True, env=env, timeout=120)


def test_the_ray_engine_gives_the_local_engines_bytes_and_retries_a_lost_worker(skelcache_cli, shots, ray_cluster, ray_env, tmp_path):
    folder = tmp_path / "ray"
    shutil.copytree(shots.parent / "synth1", folder / "synth1")
    shutil.copytree(shots.parent / "synth2", folder / "synth2")
    manifest = folder / "shots.toml"
    manifest.write_text(shots.read_text().split('[[shot]]\nname = "broken"')[0])
    process = subprocess.Popen([*skelcache_cli, "--quiet", "batch", "run", str(manifest), "--engine", "ray", "--address", ray_cluster, "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ray_env)
    # Kill the Ray worker that runs the first shot's process, while it runs.
    killed = None
    deadline = time.monotonic() + 180
    while killed is None and time.monotonic() < deadline and process.poll() is None:
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                status = Path(f"/proc/{pid}/status").read_text()
            except OSError:
                continue
            if b"--task" in cmdline and str(manifest).encode() in cmdline:
                parent = int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))
                os.kill(parent, signal.SIGKILL)
                killed = parent
                break
        time.sleep(0.05)
    stdout, stderr = process.communicate(timeout=600)
    assert killed is not None, "no shot process was seen"
    assert process.returncode == 0, stderr
    summary = json.loads(stdout)
    assert summary["engine"] == "ray" and summary["ok"] == 6
    # The same bytes as the local engine's run of the same manifest.
    local = tmp_path / "local"
    shutil.copytree(folder / "synth1", local / "synth1")
    shutil.copytree(folder / "synth2", local / "synth2")
    (local / "shots.toml").write_text(manifest.read_text())
    assert summary_of(run(skelcache_cli, "--quiet", "batch", "run", str(local / "shots.toml"), "--jobs", "2", "--json"))["succeeded"]
    for shot in summary["shots"]:
        for output in shot["outputs"][1:]:  # the baked caches
            twin = local / Path(output).relative_to(folder)
            assert digest(Path(output)) == digest(twin), output


def test_the_python_api_returns_the_summary(tmp_path):
    import skelcache.batch

    manifest = tmp_path / "two.json"
    manifest.write_text(json.dumps({
        "defaults": {"convert": {"bones": 6, "model": "linear"}, "bake": {"outputs": ["{output_dir}/{shot}.mdd"]}},
        "shot": [{"name": "fox", "input": str(DATA / "gltf" / "Fox.glb"), "clip": "Survey"},
                 {"name": "cesium", "input": str(DATA / "gltf" / "CesiumMan.gltf")}],
    }))
    summary = skelcache.batch.run(manifest, jobs=2)
    assert summary["succeeded"] and summary["ok"] == 2
    assert [s["shot"] for s in summary["shots"]] == ["fox", "cesium"]
    assert all(Path(o).exists() for s in summary["shots"] for o in s["outputs"])
    assert skelcache.batch.run(manifest)["skipped"] == 2
    assert skelcache.batch.load(manifest).shots[1].rig == tmp_path / "out" / "cesium" / "cesium_rig.usdc"


def test_no_shot_writes_over_an_input_of_any_shot(skelcache_cli, tmp_path):
    """Issue 33: an output (bake output, rig, report) over an input of any shot is refused when the
    manifest loads, with one line naming the shot, the output and the input, before anything is
    written: the shot's own input, another shot's, the same file by a hard link, a folder holding
    an input, a file an input's glob matches."""
    for name in ("character.pc2", "character.obj", "truth.json"):
        shutil.copy(SMALL / name, tmp_path / name)
    shutil.copy(SMALL / "skinning.pc2", tmp_path / "other.pc2")
    os.link(tmp_path / "character.pc2", tmp_path / "hardlink.pc2")
    (tmp_path / "seq").mkdir()
    (tmp_path / "seq" / "f_0001.obj").write_bytes((SMALL / "character.obj").read_bytes())
    before = {p.name: digest(p) for p in tmp_path.iterdir() if p.is_file()}
    small = 'topology = "character.obj"\nskeleton = "truth.json"\nconvert = { bones = 6, model = "linear" }\n'
    cases = {
        # A shot's bake output is its own input: today it converts, then bakes over character.pc2, exit 0.
        f'[[shot]]\nname = "hero"\ninput = "character.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/character.pc2"] }}\n':
            ["shot 'hero'", "bake.outputs", f"refusing to write {tmp_path / 'character.pc2'}", "the shot's own input",
             f"({tmp_path / 'character.pc2'})"],
        # Across two shots: the second bakes over the first's input.
        f'[[shot]]\nname = "a"\ninput = "character.pc2"\n{small}\n'
        f'[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/character.pc2"] }}\n':
            ["shot 'b'", "bake.outputs", str(tmp_path / "character.pc2"), "the input of shot 'a'"],
        # Another shot's topology, through a path that only names the same file after resolving.
        f'[[shot]]\nname = "a"\ninput = "character.pc2"\n{small}\n'
        f'[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/seq/../character.obj"] }}\n':
            ["shot 'b'", "bake.outputs", "the topology of shot 'a'", str(tmp_path / "character.obj")],
        # The same file under another name (a hard link): os.path.samefile's test.
        f'[[shot]]\nname = "hero"\ninput = "character.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/hardlink.pc2"] }}\n':
            ["shot 'hero'", "bake.outputs", str(tmp_path / "hardlink.pc2"), "the same file as the shot's own input",
             str(tmp_path / "character.pc2")],
        # The rig over the edit layer another shot bakes.
        f'[[shot]]\nname = "a"\ninput = "character.pc2"\n{small}\n'
        f'[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}bake = {{ edit = "{{manifest_dir}}/out/a/a_rig.usdc" }}\n':
            ["shot 'a'", "rig", str(tmp_path / "out" / "a" / "a_rig.usdc"), "the bake.edit of shot 'b'"],
        # An OBJ-sequence bake into the folder holding the input.
        f'[[shot]]\nname = "hero"\ninput = "character.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}"] }}\n':
            ["shot 'hero'", "bake.outputs", "a folder holding the shot's own input"],
        # A report (beside the rig) inside another shot's OBJ-sequence folder, and a glob's match.
        f'[[shot]]\nname = "a"\ninput = "seq"\n\n[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}rig = "{{manifest_dir}}/seq/b.usdc"\n':
            ["shot 'b'", "rig", "inside the input of shot 'a', a folder", str(tmp_path / "seq")],
        # A glob's matches in the folder an OBJ-sequence bake replaces, and a glob that would read its frames.
        f'[[shot]]\nname = "a"\ninput = "seq/f_*.obj"\n\n[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/seq"] }}\n':
            ["shot 'b'", "bake.outputs", "a folder holding the input of shot 'a'", str(tmp_path / "seq" / "f_0001.obj")],
        f'[[shot]]\nname = "a"\ninput = "s*/frame_*.obj"\n\n[[shot]]\nname = "b"\ninput = "other.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/seq2"] }}\n':
            ["shot 'b'", "bake.outputs", str(tmp_path / "seq2"), "the input of shot 'a', the pattern", "s*/frame_*.obj", "matches the OBJ frames it would hold"],
    }
    for text, words in cases.items():
        manifest = tmp_path / "m.toml"
        manifest.write_text(text)
        result = run(skelcache_cli, "--quiet", "batch", "run", str(manifest), "--jobs", "1")
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 1 and len(lines) == 1, (text, result.returncode, result.stderr)
        assert all(w in lines[0] for w in words), (text, lines[0])
        assert "Traceback" not in result.stderr
        assert {p.name: digest(p) for p in tmp_path.iterdir() if p.is_file() and p.name != "m.toml"} == before
        assert not (tmp_path / "out").exists() and not (tmp_path / "logs").exists(), text

    # Outputs beside the inputs, not over them, still load.
    import skelcache.batch

    manifest = tmp_path / "ok.toml"
    manifest.write_text(f'[[shot]]\nname = "hero"\ninput = "character.pc2"\n{small}bake = {{ outputs = ["{{manifest_dir}}/character_baked.pc2", "{{manifest_dir}}/baked_seq"] }}\n'
                        f'[[shot]]\nname = "seq"\ninput = "seq/f_*.obj"\nrig = "{{manifest_dir}}/seq_rig.usda"\n')
    assert [s.name for s in skelcache.batch.load(manifest).shots] == ["hero", "seq"]


def test_the_summary_names_what_a_shot_did_not_carry(tmp_path, skelcache_cli):
    """A shot of a studio's asset (tests/python/assets.py) whose meshes' normals are dropped and
    whose second bake output (a PC2) merges the meshes: the summary, in JSON and text, is "ok" with
    each of those warnings, naming the prim and the attribute or the meshes."""
    from assets import build_asset

    build_asset(tmp_path / "asset.usda", SMALL)
    manifest = tmp_path / "shots.toml"
    manifest.write_text('''
[defaults]
output_dir = "{manifest_dir}/out/{shot}"
convert = { bones = 8, model = "linear" }
bake = { outputs = ["{output_dir}/{shot}.usdc", "{output_dir}/{shot}.pc2"] }

[[shot]]
name = "hero"
input = "asset.usda"
''')
    done = run(skelcache_cli, "--quiet", "batch", "run", str(manifest), "--json")
    assert done.returncode == 0, done.stderr
    (shot,) = json.loads(done.stdout)["shots"]
    assert shot["status"] == "ok"
    assert any("/Asset/Geo/Body.normals is not carried" in w for w in shot["warnings"]), shot["warnings"]
    assert any("hero.pc2: the 2 meshes are merged" in w for w in shot["warnings"]), shot["warnings"]
    assert not any("hero.usdc" in w for w in shot["warnings"])
    text = run(skelcache_cli, "batch", "run", str(manifest), "--force")
    assert text.returncode == 0 and "warning: " in text.stderr and "Shirt.normals is not carried" in text.stderr, text.stderr


def test_manifest_paths_resolve_links_as_pathlib_does(tmp_path, monkeypatch):
    from skelcache.batch.manifest import _PathResolver

    (tmp_path / "real" / "sub").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "real" / "far").symlink_to(tmp_path / "elsewhere")
    (tmp_path / "real" / "file_link").symlink_to(tmp_path / "real" / "sub")
    monkeypatch.chdir(tmp_path)
    resolve = _PathResolver()
    for path in ("link/sub/x", "link/far/../x", "link/./sub//y", "link/file_link", str(tmp_path / "link"), "missing/a/b", "/"):
        assert resolve(path) == Path(path).resolve(), path


def test_a_shot_process_killed_outright_leaves_no_temporary(tmp_path):
    from skelcache.batch import run_in_process

    output = tmp_path / "shot.pc2"
    kept = tmp_path / ".shot.pc2.tmp-1"  # another process's, whose pid is a prefix of none
    kept.write_bytes(b"")
    script = ("import os, signal, sys; folder = sys.argv[1]; pid = os.getpid()\n"
              "for name in (f'.shot.pc2.tmp-{pid}', f'.shot.tmp-{pid}.usdc', f'.shot.tmp-{pid}.usdc.XXXXXX'):\n"
              "    open(os.path.join(folder, name), 'w').close()\n"
              "os.mkdir(os.path.join(folder, f'.shot.pc2.tmp-{pid}.d'))\n"
              "os.kill(pid, signal.SIGKILL)\n")
    code = run_in_process([sys.executable, "-c", script, str(tmp_path)], tmp_path / "shot.log", track=False,
                          outputs=[output, tmp_path / "shot.usdc"])
    assert code == -signal.SIGKILL
    assert sorted(p.name for p in tmp_path.iterdir()) == [".shot.pc2.tmp-1", "shot.log"]


def test_the_ray_engine_keeps_the_report_of_a_task_that_finishes_at_once(skelcache_cli, tmp_path, monkeypatch):
    # A stand-in for Ray that runs each task the moment it is submitted: the fastest a skipped
    # shot can finish. Its report must survive the engine's removal of the old ones.
    import types

    import skelcache.batch as batch

    assert run(skelcache_cli, "--quiet", "synth", "--small", "--out", str(tmp_path / "synth")).returncode == 0
    manifest = tmp_path / "m.toml"
    manifest.write_text('shot = [{ name = "a", input = "synth/character.pc2", topology = "synth/character.obj", convert = { bones = 4, model = "none" } }]\n')
    assert batch.run(manifest)["ok"] == 1
    done = {}

    def remote(**_):
        def wrap(function):
            def submit(*args):
                ref = object()
                done[ref] = function(*args)
                return ref
            return types.SimpleNamespace(remote=submit)
        return wrap

    fake = types.SimpleNamespace(init=lambda **_: None, shutdown=lambda: None, remote=remote,
                                 wait=lambda refs, num_returns: (refs[:1], refs[1:]), get=lambda ref: done[ref])
    monkeypatch.setitem(sys.modules, "ray", fake)
    summary = batch.run(manifest, engine="ray")
    assert [s["status"] for s in summary["shots"]] == ["skipped"], summary["shots"]
