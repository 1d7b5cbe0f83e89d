"""Batch and farm: convert, bake and validate whole shot lists from a manifest.

    import skelcache.batch
    summary = skelcache.batch.run("shots.toml", jobs=2)      # as `skelcache batch run shots.toml --jobs 2`
    summary["shots"][0]["status"]                           # "ok", "skipped", "failed" or "crashed"

Every shot runs in a process of its own (`skelcache batch run MANIFEST --task I`), whichever the
engine: this machine N at a time (`local`), a Ray cluster (`ray`, one task per shot, Ray retrying a
lost worker), or a farm scheduling the exported tasks (`export_openjd`, `export_cuecmd`). A shot
that fails or crashes fails alone; a shot finished with the same input bytes and options (its
stamp, skelcache.batch.shot) is skipped unless forced. Logs and `summary.json` go to the log folder.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Optional, Sequence

from .. import _native
from .._atomic import replacing
from .._extras import require
from .index import write_index
from .._terminal import shown
from .manifest import Manifest, ManifestError, Shot, load
from .shot import finished, fingerprint, report_path, run_shot, write_result

__all__ = ["run", "run_task", "export_openjd", "export_cuecmd", "load", "Manifest", "ManifestError", "Shot"]


def default_logs(manifest: Manifest) -> Path:
    return manifest.path.parent / "logs" / manifest.path.stem


def shot_command(manifest: Manifest, index: int, force: bool, logs: Path) -> list[str]:
    """The process that runs one shot: this Python's console script, so every engine runs the
    same skelcache."""
    command = [sys.executable, "-m", "skelcache", "--quiet", "batch", "run", str(manifest.path), "--task", str(index), "--logs", str(logs)]
    return command + (["--force"] if force else [])


def run_task(manifest: str | Path | Manifest, task: int, *, force: bool = False, logs: Optional[str | Path] = None) -> dict[str, Any]:
    """Runs shot `task` in this process; returns (and records in the log folder) its result."""
    m = manifest if isinstance(manifest, Manifest) else load(manifest, task)
    if not 0 <= task < len(m.shots):
        raise ManifestError(f"{m.path}: --task {task}: the manifest has shots 0 to {len(m.shots) - 1}")
    shot = m.shots[task]
    log_dir = Path(logs) if logs else default_logs(m)
    print_ = fingerprint(shot)  # the inputs are read once: for the skip, and for the new stamp
    done = None if force else finished(shot, print_)
    if done is not None:
        result = {**done, "status": "skipped"}
    else:
        try:
            result = run_shot(shot, print_)
        except Exception as e:  # the shot's own error: recorded, the shot fails alone
            text = str(e).strip().splitlines()
            result = {"status": "failed", "error": text[0] if text else type(e).__name__, "outputs": [str(o) for o in shot.outputs()]}
    result = {"shot": shot.name, "task": task, **result}
    write_result(log_dir, shot, result)
    return result


def _die_with_parent() -> None:
    """In a shot's process: end when the process that started it ends (a Ray worker killed)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_in_process(command: list[str], log: Path, track: bool = True, outputs: Sequence[str | Path] = ()) -> int:
    """Runs a shot's process, its output into `log`; returns its exit code. A process killed
    outright (SIGKILL, the OOM killer) removes nothing: the temporaries it left beside `outputs`
    are removed here."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "wb") as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        if track:
            _native.track_child(process.pid)
        try:
            code = process.wait()
        finally:
            if track:
                _native.untrack_child(process.pid)
    if code < 0:
        remove_temporaries(outputs, process.pid)
    return code


def remove_temporaries(outputs: Sequence[str | Path], pid: int) -> None:
    """The temporaries process `pid` writes beside each of `outputs`: `.NAME.tmp-PID` (the Rust
    writers), `.STEM.tmp-PID.EXT` (the Python ones) and what pxr saves through beside those."""
    for output in map(Path, outputs):
        prefixes = (f".{output.name}.tmp-{pid}", f".{output.stem}.tmp-{pid}")
        try:
            entries = list(os.scandir(output.parent))
        except OSError:
            continue
        for entry in entries:
            # A prefix then a digit is another process's (pid 12 is not pid 123).
            if any(entry.name.startswith(p) and not entry.name[len(p):len(p) + 1].isdigit() for p in prefixes):
                shutil.rmtree(entry.path, ignore_errors=True) if entry.is_dir(follow_symlinks=False) else Path(entry.path).unlink(missing_ok=True)


def _written(shot: Shot) -> list[str]:
    return [str(file) for _, file in shot.written()]


def _collect(shot: Shot, logs: Path, code: int, seconds: float) -> dict[str, Any]:
    """The result the shot's process recorded, or what is known of a crash."""
    try:
        result = json.loads(report_path(logs, shot).read_text())
    except (OSError, ValueError):
        lines = [line for line in (logs / f"{shot.name}.log").read_text(errors="replace").splitlines() if line.strip()] if (logs / f"{shot.name}.log").exists() else []
        result = {"shot": shot.name, "task": shot.index, "status": "crashed", "error": f"exit {code}" + (f": {lines[-1]}" if lines else ""), "outputs": [str(o) for o in shot.outputs()]}
    result.setdefault("wall_seconds", round(seconds, 3))
    result["log"] = str(logs / f"{shot.name}.log")
    return result


class _Progress:
    """A bar over shots with an ETA on a terminal's stderr; silent otherwise."""

    def __init__(self, total: int, quiet: bool):
        self.total, self.done, self.start = total, 0, time.monotonic()
        self.show = not quiet and sys.stderr.isatty()
        self.lock = threading.Lock()
        self._draw()

    def step(self) -> None:
        with self.lock:
            self.done += 1
            self._draw()

    def _draw(self) -> None:
        if not self.show:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        filled = int(30 * self.done / max(self.total, 1))
        sys.stderr.write(f"\rbatch [{'#' * filled}{'-' * (30 - filled)}] {self.done}/{self.total} shots  ETA {int(eta) // 60}:{int(eta) % 60:02d} ")
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _local(manifest: Manifest, jobs: int, force: bool, logs: Path, progress: _Progress) -> list[dict[str, Any]]:
    def one(shot: Shot) -> dict[str, Any]:
        report_path(logs, shot).unlink(missing_ok=True)
        start = time.monotonic()
        code = run_in_process(shot_command(manifest, shot.index, force, logs), logs / f"{shot.name}.log", outputs=_written(shot))
        result = _collect(shot, logs, code, time.monotonic() - start)
        progress.step()
        return result

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(one, manifest.shots))


def _ray(manifest: Manifest, force: bool, logs: Path, address: Optional[str], progress: _Progress) -> list[dict[str, Any]]:
    ray = require("ray", "--engine ray")
    # Ray's driver prints cluster events (a worker died, ...) on stdout, which holds the summary
    # under --json: they go to stderr while Ray runs.
    sys.stdout.flush()
    stdout = os.dup(1)
    os.dup2(2, 1)
    ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        # A lost worker (killed, its node gone) is retried by Ray; a shot's own failure is a result.
        remote = ray.remote(max_retries=3, num_cpus=1)(_ray_shot)
        # The old reports go before any task starts: a fast task's new report must not be deleted.
        for shot in manifest.shots:
            report_path(logs, shot).unlink(missing_ok=True)
        pending = {remote.remote(shot_command(manifest, shot.index, force, logs), str(logs), shot.name, _written(shot)): shot for shot in manifest.shots}
        results: dict[str, dict[str, Any]] = {}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            shot = pending.pop(ready[0])
            try:
                code, seconds = ray.get(ready[0])
            except Exception as e:  # retries exhausted
                code, seconds = -1, 0.0
                (logs / f"{shot.name}.log").write_text(f"ray: {str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__}\n")
            results[shot.name] = _collect(shot, logs, code, seconds)
            progress.step()
        return [results[s.name] for s in manifest.shots]
    finally:
        ray.shutdown()
        sys.stdout.flush()
        os.dup2(stdout, 1)
        os.close(stdout)


def _ray_shot(command: list[str], logs: str, name: str, outputs: list[str]) -> tuple[int, float]:
    """A Ray task: the shot's process, run where Ray put the task (the files are shared)."""
    start = time.monotonic()
    code = run_in_process(command, Path(logs) / f"{name}.log", track=False, outputs=outputs)
    return code, time.monotonic() - start


def run(
    manifest: str | Path,
    *,
    jobs: Optional[int] = None,
    force: bool = False,
    engine: str = "local",
    address: Optional[str] = None,
    logs: Optional[str | Path] = None,
    quiet: bool = True,
) -> dict[str, Any]:
    """Runs every shot of `manifest`; returns the summary (also written to the log folder's
    summary.json): per shot its status, seconds, error, outputs, log and conversion errors."""
    m = load(manifest)
    log_dir = Path(logs).resolve() if logs else default_logs(m)
    log_dir.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    progress = _Progress(len(m.shots), quiet)
    if engine == "local":
        shots = _local(m, jobs or os.cpu_count() or 1, force, log_dir, progress)
    elif engine == "ray":
        shots = _ray(m, force, log_dir, address, progress)
    else:
        raise ManifestError(f"engine {engine!r}: give 'local' or 'ray'")
    counts = {status: sum(s["status"] == status for s in shots) for status in ("ok", "skipped", "failed", "crashed")}
    summary = {"manifest": str(m.path), "engine": engine, "seconds": round(time.monotonic() - start, 3), **counts,
               "succeeded": all(s["status"] in ("ok", "skipped") for s in shots), "logs": str(log_dir), "shots": shots}
    with replacing(log_dir / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    write_index(log_dir / "index.html", summary)
    return summary


def _skelcache_command() -> list[str]:
    """The command a farm task runs: this environment's console script."""
    script = Path(sys.executable).with_name("skelcache")
    return [str(script)] if script.exists() else [sys.executable, "-m", "skelcache"]


def export_openjd(manifest: str | Path, out: str | Path) -> Path:
    """An Open Job Description job template (2023-09): one step, one task per shot, each task
    `skelcache batch run MANIFEST --task I`. JSON is YAML, and openjd reads either."""
    m = load(manifest)
    out = Path(out)
    command = _skelcache_command()
    if "{{" in str(m.path) or "}}" in str(m.path):
        # OpenJD reads "{{" in a job's name and a parameter's default as a format string and has
        # no escape for it: the template would fail `openjd check`.
        raise ManifestError(f"{m.path}: an Open Job Description template cannot name a manifest whose path holds '{{{{' or '}}}}'; rename it")
    # OpenJD joins a PATH parameter's default to the template's folder and refuses one outside
    # it: a manifest elsewhere is given at submission (`-p Manifest=...`).
    relative = os.path.relpath(m.path, out.resolve().parent)
    manifest_parameter = {"name": "Manifest", "type": "PATH", "objectType": "FILE", "dataFlow": "IN"}
    if not relative.startswith(".."):
        manifest_parameter["default"] = relative
    template = {
        "specificationVersion": "jobtemplate-2023-09",
        "name": f"skelcache batch {m.path.stem}",
        "parameterDefinitions": [manifest_parameter],
        "steps": [{
            "name": "Shots",
            "parameterSpace": {"taskParameterDefinitions": [{"name": "Shot", "type": "INT", "range": f"0-{len(m.shots) - 1}"}]},
            "script": {"actions": {"onRun": {
                "command": command[0],
                "args": [*command[1:], "--quiet", "batch", "run", "{{Param.Manifest}}", "--task", "{{Task.Param.Shot}}"],
            }}},
        }],
    }
    with replacing(out) as tmp:
        tmp.write_text("# skelcache batch: an Open Job Description job template (JSON, which is YAML)\n" + json.dumps(template, indent=2) + "\n")
    return out


def export_cuecmd(manifest: str | Path, out: str | Path) -> Path:
    """The command file OpenCue's cuecmd runs: one shot's command per line, each a frame."""
    m = load(manifest)
    command = _skelcache_command()
    for text in (*command, str(m.path)):
        # shlex quotes every shell character but a line break: cuecmd runs the file line by line,
        # so a newline would start a command of its own.
        if any(ord(c) < 32 or ord(c) == 127 for c in text):
            raise ManifestError(f"{text!r}: a cuecmd command file holds one command per line, and this path holds a control character (a line break or another); rename it")
    lines = [shlex.join([*command, "--quiet", "batch", "run", str(m.path), "--task", str(shot.index)]) for shot in m.shots]
    out = Path(out)
    with replacing(out) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return out


def format_summary(summary: dict[str, Any]) -> str:
    rows = []
    for s in summary["shots"]:
        warnings = s.get("warnings") or []
        rows.append(f"{s['shot']:<24} {s['status']:<8} {s.get('wall_seconds', 0):>8.1f} s  "
                    + (f"coarse {s['coarse_rmse_pct']:.4f}%  hybrid {s['hybrid_rmse_pct']:.4f}%" if "hybrid_rmse_pct" in s else s.get("error", ""))
                    + (f"  {len(warnings)} warning(s)" if warnings else ""))
        rows += [f"    warning: {w}" for w in warnings]
    head = f"{summary['manifest']}: {summary['ok']} ok, {summary['skipped']} skipped, {summary['failed']} failed, {summary['crashed']} crashed in {summary['seconds']:.1f} s (logs: {summary['logs']})"
    return "\n".join(shown(row) for row in [head, *rows])


def main(request: dict[str, Any]) -> int:
    """`skelcache batch ...` (src/cli/batch.rs hands its arguments here)."""
    if request["command"] == "export":
        for key, export in (("openjd", export_openjd), ("cuecmd", export_cuecmd)):
            if request.get(key):
                print(shown(f"{request['manifest']} -> {export(request['manifest'], request[key])}"), file=sys.stderr)
        return 0
    if request.get("task") is not None:
        if request.get("engine") != "local":
            raise ManifestError("--task runs one shot in this process: it takes no --engine")
        result = run_task(request["manifest"], int(request["task"]), force=bool(request.get("force")), logs=request.get("logs"))
        if request.get("json"):
            print(json.dumps(result, indent=2))
        elif result["status"] == "failed":
            print(shown(f"skelcache: error: shot {result['shot']}: {result['error']}"), file=sys.stderr)
        return 0 if result["status"] in ("ok", "skipped") else 1
    summary = run(request["manifest"], jobs=request.get("jobs"), force=bool(request.get("force")), engine=request.get("engine", "local"),
                  address=request.get("address"), logs=request.get("logs"), quiet=bool(request.get("quiet")))
    print(json.dumps(summary, indent=2) if request.get("json") else format_summary(summary), file=sys.stdout if request.get("json") else sys.stderr)
    return 0 if summary["succeeded"] else 1
