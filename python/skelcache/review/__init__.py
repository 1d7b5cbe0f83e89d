"""The review report (`skelcache report`, `convert --report`, `bake --report`, one per shot in
`batch`): one self-contained HTML file. flow::report (Rust) computes the figures, the heat-map
images and the player's data; this package lays them out: plots (plots.py), the stage's size per
part (stage_size.py), the page (page.py) with the three.js player bundled at build time
(web/, `make player`) inlined, so that the file opens offline, from file://."""

from __future__ import annotations

import json
from pathlib import Path

from .._atomic import replacing

PLAYER_BUNDLE = Path(__file__).with_name("player.bundle.js")


def player_bundle() -> str:
    if not PLAYER_BUNDLE.exists():
        raise FileNotFoundError(f"{PLAYER_BUNDLE}: the report's player is not built (run `make player`, part of `make setup`)")
    return PLAYER_BUNDLE.read_text(encoding="utf-8")


def write_report(output: str, png_dir: str | None, stage: str, document_json: str, blobs: dict[str, bytes]) -> list[str]:
    """Writes the report page at `output` (atomically) and the plots as PNG into `png_dir`;
    returns the PNG files written."""
    from . import page, plots
    from .stage_size import stage_part_bytes

    doc = json.loads(document_json)
    doc["stage_bytes"] = stage_part_bytes(stage)
    bundle = player_bundle()
    figures = plots.figures(doc)
    svgs = {name: plots.svg_of(fig) for name, fig in figures}
    written = []
    if png_dir is not None:
        folder = Path(png_dir)
        if folder.exists() and not folder.is_dir():
            raise NotADirectoryError(f"--png {folder}: not a folder")
        folder.mkdir(parents=True, exist_ok=True)
        for name, fig in figures:
            target = folder / f"{name}.png"
            with replacing(target) as tmp:
                tmp.write_bytes(plots.png_of(fig))
            written.append(str(target))
    html = page.render(doc, svgs, blobs, bundle)
    with replacing(output) as tmp:
        tmp.write_text(html, encoding="utf-8")
    return written
