"""Builds the Blender extension zip: the add-on (skelcache_blender/), its manifest with the
skelcache wheel named in `wheels`, and the wheel itself (made by `maturin build --release`).

    python dcc/blender/build_extension.py WHEEL -o skelcache-blender.zip

The wheel must be the abi3 build for CPython 3.11 or older (Blender 4.2-5.0 run Python 3.11) on
x86-64 Linux, the manifest's platform; anything else is refused, as Blender would refuse it later."""

from __future__ import annotations

import argparse
import re
import sys
import zipfile
from pathlib import Path

ADDON = Path(__file__).resolve().parent / "skelcache_blender"
# Blender's own Python, the oldest the wheel may ask for.
BLENDER_PYTHON = (3, 11)


def check_wheel(wheel: Path) -> None:
    match = re.fullmatch(r"skelcache-[^-]+-cp3(\d+)-abi3-(manylinux[^.]*x86_64)\.whl", wheel.name)
    if not match:
        raise SystemExit(f"{wheel}: not skelcache's abi3 wheel for x86-64 Linux (maturin build --release makes it)")
    if (3, int(match.group(1))) > BLENDER_PYTHON:
        raise SystemExit(f"{wheel}: built for CPython 3.{match.group(1)}+, Blender runs {BLENDER_PYTHON[0]}.{BLENDER_PYTHON[1]}")


def manifest_with_wheel(wheel: Path) -> str:
    text = (ADDON / "blender_manifest.toml").read_text()
    line = f'wheels = ["./wheels/{wheel.name}"]\n'
    # Top-level keys come before the first table.
    at = text.index("\n[permissions]")
    return text[:at] + "\n" + line + text[at:]


def build(wheel: Path, out: Path) -> None:
    check_wheel(wheel)
    tmp = out.with_name(f".{out.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("blender_manifest.toml", manifest_with_wheel(wheel))
        for source in sorted(ADDON.glob("*.py")):
            archive.write(source, source.name)
        archive.write(wheel, f"wheels/{wheel.name}")
    tmp.replace(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("wheel", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args(argv)
    build(args.wheel, args.output)
    print(f"{args.output}: the skelcache extension with {args.wheel.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
