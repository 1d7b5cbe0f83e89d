"""The Python readers fuzzed, as tests/fuzz_readers.rs fuzzes the Rust ones: Alembic (alembic3d)
and USD point caches (pxr), from valid files (the synth_small fixture written as .abc, .usda and
.usdc by skelcache itself, a .usda layer over a .usdc, and the shipped Bone_Anim.abc) mutated with
a fixed seed: bit flips, truncations, deleted and repeated ranges, splices from the other seeds,
4- and 8-byte words set to extremes (Ogawa and usdc keep offsets and counts in them), and for
.usda its tokens and lines. Every input is read through skelcache.read in a worker process (a
crash of the C++ under the readers is a finding, and must not take pytest down with it) and must
either read or raise SkelcacheError naming the file, not calling itself internal, and raise the
worker's peak memory by no more than `memory_bound` of the file's size. A sample also
goes through the console script (`skelcache info`), which must fail with its own one-line message
naming the file and no traceback."""

from __future__ import annotations

import json
import os
import queue
import random
import re
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import skelcache
from conftest import BONE_ANIM, ROOT, run

SEED = 0x5EED0018
FIXTURE = ROOT / "fixtures" / "synth_small"
WORKER = Path(__file__).with_name("fuzz_worker.py")
# A read that takes longer than this is reported as a hang.
READ_TIMEOUT_S = 60
# The worker's address space is limited to this over what it holds after importing, so that a
# runaway allocation fails at once (pxr reports it as an error) instead of filling the machine's
# memory; what stays under it is measured against `memory_bound`. (Not tighter: glibc reserves
# 64 MB of address space per thread's arena, and pxr crashes where a reservation fails.)
ADDRESS_SPACE_HEADROOM = 4 << 30

# Words of 4 or 8 bytes that break offsets, sizes and counts.
EXTREME_WORDS = [0, 1, 2, 0x7F, 0xFF, 0xFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 1 << 32, (1 << 63) - 1, (1 << 64) - 1]
EXTREME_NUMBERS = ["0", "-0", "-1", "1e39", "-1e39", "1e309", "nan", "inf", "-inf", "2147483648", "99999999999999999999", "0.5"]
USDA_WORDS = [
    "point3f[]", "int[]", "float3[]", "double", "token", "def", "over", "class", "Mesh", "Xform", "Scope",
    "points.timeSamples", "faceVertexIndices", "faceVertexCounts", "timeSamples", "@missing.usda@", "@base.usdc@",
    "</Character>", "subLayers", "references", "payload", "(", ")", "[", "]", "{", "}", ":", ",", "=", '"',
    "framesPerSecond", "timeCodesPerSecond", "startTimeCode", "endTimeCode",
]


@dataclass
class Case:
    path: Path
    mutations: list[str] = field(default_factory=list)


def mutate_bytes(rng: random.Random, data: bytearray, donors: list[bytes], log: list[str]) -> None:
    """One generic mutation, as tests/fuzz/mutate.rs does them for the Rust readers."""
    if not data:
        data.extend(rng.randbytes(rng.randint(1, 16)))
        log.append("bytes into the empty file")
        return
    n = len(data)
    kind = rng.randrange(8)
    if kind <= 1:
        at, bit = rng.randrange(n), rng.randrange(8)
        data[at] ^= 1 << bit
        log.append(f"flip bit {bit} of byte {at}")
    elif kind == 2:
        keep = rng.choice([rng.randrange(min(n, 64)), n - 1 - rng.randrange(min(n, 64)), rng.randrange(n)])
        del data[keep:]
        log.append(f"truncate to {keep} of {n} bytes")
    elif kind == 3:
        at = rng.randrange(n)
        length = rng.randint(1, min(16 if rng.random() < 0.7 else n // 2 + 1, n - at))
        del data[at : at + length]
        log.append(f"delete {length} bytes at {at}")
    elif kind == 4:
        at = rng.randrange(n)
        length = rng.randint(1, min(16 if rng.random() < 0.7 else n // 2 + 1, n - at))
        to = rng.randrange(n + 1)
        data[to:to] = data[at : at + length]
        log.append(f"repeat {length} bytes from {at} at {to}")
    elif kind == 5:
        donor = rng.choice(donors)
        start = rng.randrange(len(donor))
        piece = donor[start : start + rng.randint(1, 64)]
        to = rng.randrange(n + 1)
        data[to : to + len(piece)] = piece
        log.append(f"overwrite {len(piece)} bytes at {to} with a donor's from {start}")
    elif kind == 6 and n >= 8:
        width = rng.choice([4, 8])
        at = rng.randrange(n // width) * width if rng.random() < 0.75 else rng.randrange(n - width + 1)
        value = rng.choice(EXTREME_WORDS + [n, n + 1, n - 1]) & ((1 << (8 * width)) - 1)
        data[at : at + width] = value.to_bytes(width, "little")
        log.append(f"{width}-byte word at {at} = {value}")
    else:
        at = rng.randrange(n + 1)
        data[at:at] = rng.randbytes(rng.randint(1, 16))
        log.append(f"random bytes in at {at}")


def mutate_text(rng: random.Random, data: bytearray, log: list[str]) -> None:
    """One mutation of .usda text by its tokens and lines."""
    text = data.decode("utf-8", "replace")
    lines = text.split("\n")
    i = rng.randrange(len(lines))
    kind = rng.randrange(5)
    if kind <= 1:
        tokens = lines[i].split(" ")
        k = rng.randrange(len(tokens))
        word = rng.choice(USDA_WORDS if rng.random() < 0.5 else EXTREME_NUMBERS)
        log.append(f"line {i + 1}: token {tokens[k][:30]!r} = {word!r}")
        tokens[k] = word
        lines[i] = " ".join(tokens)
    elif kind == 2:
        log.append(f"delete line {i + 1}")
        del lines[i]
    elif kind == 3:
        log.append(f"repeat line {i + 1}")
        lines.insert(i, lines[i])
    else:
        j = rng.randrange(len(lines))
        log.append(f"swap lines {i + 1} and {j + 1}")
        lines[i], lines[j] = lines[j], lines[i]
    data[:] = "\n".join(lines).encode("utf-8")


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    """The valid files: the fixture's first four frames as skelcache writes them, a layer over one."""
    anim = skelcache.read(FIXTURE / "character.pc2", topology=FIXTURE / "character.obj")
    folder = tmp_path_factory.mktemp("fuzz_seeds")
    out = {}
    for ext in ("abc", "usda", "usdc"):
        path = folder / f"small.{ext}"
        skelcache.write(path, anim["positions"][:4], anim["face_vertex_counts"], anim["face_vertex_indices"], fps=30.0)
        out[ext] = path.read_bytes()
    # A layer that takes the animation from base.usdc (a valid copy beside every input) and
    # overrides two frames' points.
    out["layered.usda"] = (
        "#usda 1.0\n(\n    subLayers = [@base.usdc@]\n)\n\n"
        'over "Character"\n{\n    over "Body"\n    {\n'
        "        point3f[] points.timeSamples = {\n            1: [(0, 1, 0), (1, 0, 0)],\n            2: [(0, 2, 0)],\n        }\n"
        "    }\n}\n"
    ).encode()
    out["bone.abc"] = BONE_ANIM.read_bytes()
    return out


# (seed, inputs, mutation: bytes or text), 5,000 inputs in all.
PLAN = [("abc", 1500, "bytes"), ("bone.abc", 100, "bytes"), ("usda", 1500, "text"), ("usdc", 1500, "bytes"), ("layered.usda", 400, "text")]


def make_cases(seeds: dict[str, bytes], folder: Path) -> list[Case]:
    (folder / "base.usdc").write_bytes(seeds["usdc"])
    donors = list(seeds.values())
    cases = []
    for name, count, style in PLAN:
        ext = name.rsplit(".", 1)[-1]
        for i in range(count):
            rng = random.Random(f"{SEED}:{name}:{i}")
            data = bytearray(seeds[name])
            case = Case(folder / f"{name.split('.')[0]}-{i}.{ext}")
            for _ in range(rng.choice([1, 1, 1, 2, 2, 3])):
                if style == "text" and rng.random() < 0.6:
                    mutate_text(rng, data, case.mutations)
                else:
                    mutate_bytes(rng, data, donors, case.mutations)
            case.path.write_bytes(bytes(data))
            cases.append(case)
    return cases


def forward_lines(stream, lines: queue.Queue) -> None:
    """The worker's output, line by line, then None at its end (read apart, so that the test can
    wait for a line with a timeout)."""
    for line in stream:
        lines.put(line)
    lines.put(None)


def memory_bound(size: int) -> int:
    """The peak memory a read of a `size`-byte file may add: 64 times the file (its decoded
    points as float64 and the copies numpy and pxr make of them) and 256 MiB for what pxr
    loads the first time it opens a layer of a format."""
    return 64 * size + (256 << 20)


def read_in_workers(paths: list[Path], folder: Path) -> dict[str, dict]:
    """The worker's outcome for every path. A path that killed or hung its worker gets the error
    "crash" or "hang", and a new worker goes on from the next one; so it does after a read that
    raised the peak memory past its bound, so that the next reads are measured from a low peak."""
    outcomes: dict[str, dict] = {}
    pending = [str(p) for p in paths]
    env = dict(os.environ, RUST_BACKTRACE="0")
    while pending:
        listing = folder / "pending.txt"
        listing.write_text("\n".join(pending) + "\n", encoding="utf-8")
        command = [sys.executable, str(WORKER), str(listing), str(ADDRESS_SPACE_HEADROOM)]
        with open(folder / "worker.stderr", "w") as stderr:
            worker = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, text=True, env=env)
            lines: queue.Queue[str | None] = queue.Queue()
            threading.Thread(target=forward_lines, args=(worker.stdout, lines), daemon=True).start()
            current = None
            while True:
                try:
                    line = lines.get(timeout=READ_TIMEOUT_S)
                except queue.Empty:
                    worker.kill()
                    outcomes[current or pending[0]] = {"error": "hang", "message": f"no answer in {READ_TIMEOUT_S} s"}
                    break
                if line is None:
                    code = worker.wait()
                    if current is not None:
                        outcomes[current] = {"error": "crash", "message": f"the reading process died (exit code {code})"}
                    break
                message = json.loads(line)
                if "begin" in message:
                    current = message["begin"]
                    continue
                outcomes[message["path"]] = message
                current = None
                if message["peak_growth"] > memory_bound(Path(message["path"]).stat().st_size):
                    worker.kill()
                    break
            worker.wait()
        pending = [p for p in pending if p not in outcomes]
    return outcomes


def problem_of(path: Path, outcome: dict) -> str | None:
    growth, bound = outcome.get("peak_growth", 0), memory_bound(path.stat().st_size)
    if growth > bound:
        return f"the read raised the peak memory by {growth >> 20} MiB, over the {bound >> 20} MiB allowed for {path.stat().st_size} bytes"
    error = outcome.get("error")
    if error is None:
        return None
    message = outcome.get("message", "")
    if error != "SkelcacheError":
        return f"{error}: {message}"
    if path.name not in message:
        return f"the error does not name the file: {message}"
    if "internal error" in message:
        return f"an internal error for bad input: {message}"
    # A reason, not an empty one ("file: ", "...: '") nor a decoding error of the message itself.
    last = message.rsplit(": ", 1)[-1]
    if sum(c.isalnum() for c in last) < 2 or "codec can't decode" in message:
        return f"the error gives no reason: {message!r}"
    return None


def test_mutated_alembic_and_usd_files_are_refused_cleanly(seeds, tmp_path):
    cases = make_cases(seeds, tmp_path)
    outcomes = read_in_workers([c.path for c in cases], tmp_path)
    failures = []
    for case in cases:
        problem = problem_of(case.path, outcomes[str(case.path)])
        if problem:
            failures.append(f"{case.path.name}: {problem}\n  mutations: {'; '.join(case.mutations)}")
    accepted = sum(1 for c in cases if outcomes[str(c.path)].get("error") is None)
    print(f"fuzz: seed {SEED:#x}, {len(cases)} inputs, {accepted} read, {len(cases) - accepted} refused, {len(failures)} failed")
    assert len(cases) >= 5000
    # The mutations are not all refused: some inputs still read, so the reading code is reached.
    assert 0 < accepted < len(cases)
    assert not failures, f"{len(failures)} of {len(cases)} inputs failed (inputs in {tmp_path}):\n" + "\n".join(failures[:15])


def test_the_console_script_refuses_mutated_files_in_one_line(seeds, tmp_path, skelcache_cli):
    # Every 200th input of the same plan: the refused ones must say so as the command line does.
    cases = make_cases(seeds, tmp_path)[::200]
    refused = 0
    for case in cases:
        result = run(skelcache_cli, "info", str(case.path))
        assert result.returncode in (0, 1), f"{case.path.name}: exit {result.returncode}\n{result.stderr}"
        assert "Traceback" not in result.stderr and "panicked" not in result.stderr, f"{case.path.name}:\n{result.stderr}"
        if result.returncode == 1:
            refused += 1
            last = result.stderr.strip().splitlines()[-1]
            assert last.startswith("skelcache: error:") and case.path.name in last and "internal error" not in last, (
                f"{case.path.name} ({'; '.join(case.mutations)}):\n{result.stderr}"
            )
    assert refused > 0


def test_a_crate_file_whose_table_of_contents_does_not_fit_is_refused_before_pxr_reads_it(seeds, tmp_path):
    # Found by the fuzzer: a few bytes inserted before a .usdc's table of contents move it, and
    # pxr took the bytes now at its offset as the section count: it allocated and zeroed
    # 184,746,755 sections (5.9 GB, 20 s) before it found the file too short.
    data = bytearray(seeds["usdc"])
    toc = int.from_bytes(data[16:24], "little")
    cases = {
        "count.usdc": (toc, (50_000_000).to_bytes(8, "little"), f"claims 50000000 sections, the file has room for 6 (at byte {toc})"),
        "offset.usdc": (16, (1 << 40).to_bytes(8, "little"), "its table of contents at byte 1099511627776 is outside"),
        "section.usdc": (toc + 8 + 16 + 8, (1 << 30).to_bytes(8, "little"), "section 'TOKENS' runs from byte"),
    }
    for name, (at, word, expected) in cases.items():
        bad = bytearray(data)
        bad[at : at + 8] = word
        path = tmp_path / name
        path.write_bytes(bytes(bad))
        with pytest.raises(skelcache.SkelcacheError) as refused:
            skelcache.read(path)
        assert f"{path}: corrupt USD crate file" in str(refused.value) and expected in str(refused.value), str(refused.value)


def test_pxr_errors_are_given_with_their_cause(seeds, tmp_path):
    # Found by the fuzzer: the reason was pxr's last error (its bare "Failed to open layer", or a
    # lone "'"), a Python codec error when pxr quoted bytes of the file that are not UTF-8, and
    # nothing at all for a corrupt value, which pxr reports only when it is read.
    text = seeds["usda"]
    points = text.index(b"point3f[] points.timeSamples")
    cases = {
        # A stray byte in a value: pxr's first error names the line and column.
        "syntax.usda": (text[:points] + b"point3f[] points.timeSamples = {\n ]" + text[points + 40 :], re.compile(r"syntax\.usda:\d+:\d+: ")),
        "bytes.usda": (text[:points] + b"\xcc\xff" + text[points:], re.compile(r"quotes bytes that are not UTF-8")),
        # A bit of a compressed value flipped: pxr opens the stage, and fails reading the points.
        "value.usdc": (seeds["usdc"][:296] + bytes([seeds["usdc"][296] ^ 0x80]) + seeds["usdc"][297:], re.compile(r"pxr cannot read the stage's data: \w")),
    }
    for name, (data, expected) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(skelcache.SkelcacheError) as refused:
            skelcache.read(path)
        message = str(refused.value)
        assert message.startswith(f"{path}: ") and expected.search(message) and "codec" not in message, message
