"""Reads every path listed in the file argv[1] with skelcache.read, printing one JSON line before
each read ({"begin": path}) and one after it (its outcome, and by how much the read raised the
process's peak resident memory), for test_fuzz_readers.py. It runs in a process of its own, so
that a crash in the C++ libraries under the readers is seen (the last "begin" without an outcome)
instead of taking pytest down. With argv[2], the process's address space is limited to that many
bytes over what it holds after importing: an allocation past it fails at once (pxr reports it as
an error) instead of filling the machine's memory."""

from __future__ import annotations

import json
import resource
import sys

import skelcache


def virtual_size() -> int | None:
    """The process's address space in bytes (Linux; None elsewhere: then it is not limited)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def peak_resident() -> int:
    # ru_maxrss is in kilobytes on Linux.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def outcome(path: str) -> dict:
    try:
        skelcache.read(path)
        return {"path": path, "error": None}
    except skelcache.SkelcacheError as e:
        return {"path": path, "error": "SkelcacheError", "message": str(e)}
    except BaseException as e:  # what the test is looking for: any other exception
        return {"path": path, "error": type(e).__name__, "message": str(e)}


def main() -> None:
    with open(sys.argv[1], encoding="utf-8") as f:
        paths = f.read().splitlines()
    size = virtual_size()
    if len(sys.argv) > 2 and size is not None:
        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        resource.setrlimit(resource.RLIMIT_AS, (size + int(sys.argv[2]), hard))
    for path in paths:
        print(json.dumps({"begin": path}), flush=True)
        before = peak_resident()
        result = outcome(path)
        result["peak_growth"] = peak_resident() - before
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
