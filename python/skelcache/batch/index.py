"""The batch's index page (`index.html` in the log folder): every shot of a run, the worst hybrid
error first and failed shots before all, each linking to its review report (skelcache.review)."""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any
from urllib.parse import quote

from .._atomic import replacing


def _order(shot: dict[str, Any]) -> tuple[int, float]:
    if "hybrid_rmse_pct" not in shot:
        return (0, 0.0)
    return (1, -float(shot["hybrid_rmse_pct"]))


def relative_link(target: str | Path, folder: Path) -> str:
    """An href from `folder` to `target` that a browser can only read as a relative path: each
    segment percent-encoded (a ':' would make `javascript:...` a scheme) and a leading './'."""
    parts = os.path.relpath(target, folder).split(os.sep)
    href = "/".join(quote(part, safe="") for part in parts)
    return href if parts[0] == ".." else "./" + href


def write_index(path: Path, summary: dict[str, Any]) -> Path:
    rows = []
    for shot in sorted(summary["shots"], key=_order):
        name = html.escape(shot["shot"])
        report = shot.get("report")
        if report and Path(report).exists():
            name = f'<a href="{html.escape(relative_link(report, path.parent))}">{name}</a>'
        if "hybrid_rmse_pct" in shot:
            figures = (
                f'<td class="n">{shot["coarse_rmse_pct"]:.4f} %</td><td class="n">{shot["hybrid_rmse_pct"]:.4f} %</td>'
                f'<td class="n">{shot.get("low_confidence_frames", 0)}</td><td></td>'
            )
        else:
            figures = f'<td></td><td></td><td></td><td>{html.escape(str(shot.get("error", "")))}</td>'
        rows.append(f'<tr><td>{name}</td><td>{html.escape(shot["status"])}</td>{figures}</tr>')
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>skelcache batch: {html.escape(Path(summary["manifest"]).name)}</title>
<style>body {{ font: 14px/1.45 system-ui, sans-serif; margin: 16px 24px; }} table {{ border-collapse: collapse; }}
td, th {{ padding: 3px 12px 3px 0; text-align: left; }} td.n, th.n {{ text-align: right; font-variant-numeric: tabular-nums; }}</style></head>
<body><h1>skelcache batch: {html.escape(summary["manifest"])}</h1>
<p>{summary["ok"]} ok, {summary["skipped"]} skipped, {summary["failed"]} failed, {summary["crashed"]} crashed in {summary["seconds"]:.1f} s. Shots by hybrid error, worst first (failed shots at the top).</p>
<table id="shots"><tr><th>shot</th><th>status</th><th class="n">coarse RMS</th><th class="n">hybrid RMS</th><th class="n">low-confidence frames</th><th>error</th></tr>
{"".join(rows)}</table></body></html>
"""
    with replacing(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return path
