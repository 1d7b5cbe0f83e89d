"""The report's HTML: everything inline (plots as SVG, heat maps as PNG data, the player's script
and data), so that the one file opens offline. The figures come from the report document
(flow::report); the page adds no number of its own."""

from __future__ import annotations

import base64
import html
import io
import json

from PIL import Image

STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1180px; padding: 12px 24px; color: #222; }
h1 { font-size: 22px; margin-bottom: 2px; } h2 { font-size: 17px; margin-top: 28px; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 6px 0; } td, th { padding: 2px 10px 2px 0; text-align: left; vertical-align: top; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; }
.muted { color: #666; } .note { background: #fff6dd; border-left: 3px solid #e0b030; padding: 4px 10px; margin: 6px 0; }
.plots svg { max-width: 100%; height: auto; display: block; margin: 6px 0; }
.heat { display: flex; flex-wrap: wrap; gap: 10px; } .heat figure { margin: 0; } .heat figcaption { font-size: 12px; }
.bar { height: 12px; width: 300px; border: 1px solid #ccc; display: inline-block; vertical-align: middle; }
ul.tree, ul.tree ul { list-style: none; padding-left: 18px; margin: 0; } ul.tree li { white-space: nowrap; }
#player { position: relative; width: 100%; height: 520px; background: #f3f3f3; border: 1px solid #ddd; }
#player canvas { display: block; width: 100%; height: 100%; }
#player-labels { position: absolute; top: 6px; left: 0; right: 0; pointer-events: none; font-size: 13px; }
#player-labels span { position: absolute; transform: translateX(-50%); white-space: nowrap; }
.controls { display: flex; gap: 10px; align-items: center; margin: 6px 0; } .controls input[type=range] { flex: 1; }
.size td.n { min-width: 80px; }
"""


def _e(text) -> str:
    return html.escape(str(text))


def _pct(x) -> str:
    return "" if x is None else f"{x:.4f} %"


def _gradient(colour_map) -> str:
    stops = ", ".join(f"rgb({round(r * 255)},{round(g * 255)},{round(b * 255)})" for r, g, b in colour_map)
    return f"linear-gradient(to right, {stops})"


def _png_data(rgba: bytes, width: int, height: int) -> str:
    out = io.BytesIO()
    Image.frombytes("RGBA", (width, height), rgba).convert("RGB").save(out, format="PNG", optimize=False, compress_level=6)
    return "data:image/png;base64," + base64.b64encode(out.getvalue()).decode()


def _summary(doc: dict) -> str:
    rows = [
        ("stage", _e(doc["stage"])),
        ("input", _e(doc["input"]) if doc.get("input") else '<span class="muted">none given: no error figures (give --input CACHE)</span>'),
        ("frames", f'{doc["frames"]} at {doc["fps"]:g} fps, from {doc["start_frame"]:g}'),
        ("vertices", f'{doc["vertices"]:,}'),
        ("diagonal", f'{doc["diagonal"]:.4g} (frame 0\'s bounding box: the scale of every error figure)'),
        ("rig", f'{doc["bones"]} bones, depth {doc["depth"]}, {doc["roots"]} root(s), {doc["influences"]} influences, {_e(doc["method"])} skinning'),
    ]
    if doc.get("coarse"):
        c, h = doc["coarse"], doc["hybrid"]
        rows.append(("coarse error", f'RMS {_pct(c["rmse_pct"])}, max {_pct(c["max_pct"])} (skinning only)'))
        rows.append(("hybrid error", f'RMS {_pct(h["rmse_pct"])}, max {_pct(h["max_pct"])} (skinning + predicted detail, as baked)'))
    model = doc.get("model")
    if model:
        first, last = model["training_range"]
        rows.append((
            "detail model",
            f'{_e(model["kind"])}: {model["blend_shapes"]} blend shapes, features {_e(model["rotation_feature"])} over {model["history"]} frame(s), '
            f'{_e(model["residual_space"])}-space residuals; trained on frames {first:g}-{last:g} to RMS {_pct(model["training_rmse_pct"])}',
        ))
    else:
        rows.append(("detail model", '<span class="muted">none (skinning only, or the stage\'s authored weights)</span>'))
    body = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def _stage_size(doc: dict) -> str:
    sizes = doc["stage_bytes"]
    labels = {
        "skeleton_animation": "skeleton and animation",
        "mesh_weights": "mesh and skin weights",
        "blend_shapes": "detail blend shapes and weights",
        "model": "detail model payload",
    }
    total = max(sum(sizes[k] for k in labels), 1)
    rows = "".join(
        f'<tr><td>{label}</td><td class="n">{sizes[key] / 1e6:.3f} MB</td>'
        f'<td><span class="bar" style="width:{300 * sizes[key] / total:.0f}px;background:#1f77b4"></span></td></tr>'
        for key, label in labels.items()
    )
    cache = 32 + 12 * doc["vertices"] * doc["frames"]
    return (
        f'<table class="size">{rows}<tr><th>files on disk</th><td class="n">{sizes["stage"] / 1e6:.3f} MB</td>'
        f'<td class="muted">{100 * sizes["stage"] / cache:.1f} % of the frames as a float32 point cache ({cache / 1e6:.2f} MB)</td></tr></table>'
    )


def _tree(doc: dict) -> str:
    joints = doc["skeleton"]
    children: dict[int | None, list[int]] = {}
    for j, joint in enumerate(joints):
        children.setdefault(joint["parent"], []).append(j)

    def node(j: int) -> str:
        joint = joints[j]
        kids = children.get(j, [])
        sub = f"<ul>{''.join(node(k) for k in kids)}</ul>" if kids else ""
        return f'<li>{"&#9492; " if joint["parent"] is not None else ""}<b>{_e(joint["name"])}</b> <span class="muted">depth {joint["depth"]}, {joint["vertices"]} vertices</span>{sub}</li>'

    return f'<p>{len(joints)} bones, depth {doc["depth"]}</p><ul class="tree">{"".join(node(r) for r in children.get(None, []))}</ul>'


def _joints_table(doc: dict) -> str:
    joints = doc.get("joints") or []
    if not joints:
        return ""
    rows = "".join(
        f'<tr><td>{_e(j["joint"])}</td><td class="n">{j["vertices"]}</td><td class="n">{_pct(j["coarse_rmse_pct"])}</td><td class="n">{_pct(j["coarse_max_pct"])}</td>'
        f'<td class="n">{_pct(j["hybrid_rmse_pct"])}</td><td class="n">{_pct(j["hybrid_max_pct"])}</td></tr>'
        for j in sorted(joints, key=lambda j: -j["hybrid_rmse_pct"])
    )
    return (
        '<table><tr><th>joint</th><th class="n">vertices</th><th class="n">coarse RMS</th><th class="n">coarse max</th>'
        f'<th class="n">hybrid RMS</th><th class="n">hybrid max</th></tr>{rows}</table>'
    )


def _heat_maps(doc: dict, blobs: dict[str, bytes]) -> str:
    maps = doc.get("heat_maps") or []
    if not maps:
        return '<p class="muted">No input cache given: the per-vertex error needs --input CACHE.</p>'
    out = []
    for kind, title in (("hybrid", "hybrid (skinning + detail)"), ("coarse", "coarse (skinning only)")):
        row = [m for m in maps if m["kind"] == kind]
        if not row:
            continue
        scale = row[0]["scale_pct"]
        frames = list(dict.fromkeys(m["frame"] for m in row))
        figures = "".join(
            "<figure>"
            + "".join(
                f'<img alt="{kind} error at frame {m["time"]:g}, {m["side"]}" src="{_png_data(blobs[m["image"]], m["width"], m["height"])}" width="{m["width"]}" height="{m["height"]}">'
                for m in row
                if m["frame"] == f
            )
            + f'<figcaption>frame {first["time"]:g} (front, back): RMS {_pct(first["rmse_pct"])}, max {_pct(first["max_pct"])}</figcaption></figure>'
            for f in frames
            for first in [next(m for m in row if m["frame"] == f)]
        )
        out.append(
            f'<h3>{title}</h3><div>0 <span class="bar" style="background:{_gradient(doc["colour_map"])}"></span> {_pct(scale)} of the diagonal</div>'
            f'<div class="heat">{figures}</div>'
        )
    return "".join(out)


def _confidence_notes(doc: dict) -> str:
    notes = []
    for name, part in (("bake", doc), ("edit", doc.get("edit") or {})):
        confidence = part.get("confidence")
        if not confidence:
            continue
        low = confidence["low_frames"]
        if low:
            frames = ", ".join(f'{x["frame"]:g}' for x in low[:40]) + (" ..." if len(low) > 40 else "")
            worst = min(x["confidence"] for x in low)
            notes.append(
                f'<p class="note">{name}: {len(low)} frame(s) leave the training motion (confidence below {confidence["threshold"]}, lowest {worst:.2f}): '
                f"their detail is extrapolated. Frames: {frames}</p>"
            )
        else:
            notes.append(f"<p>{name}: every frame inside the training motion (confidence at least {confidence['threshold']}).</p>")
        outside = confidence["weights_outside"]
        if outside:
            notes.append(f'<p class="note">{name}: {len(outside)} frame(s) have blend-shape weights outside [0, 1] (a DCC that clamps them shows less detail).</p>')
    return "".join(notes)


def _player(doc: dict) -> str:
    p = doc["player"]
    note = (
        f'<p class="note">The player shows {p["vertices"]:,} of the {p["of"]:,} vertices (vertex clustering), so that the page stays small; '
        "every figure and heat map above uses every vertex.</p>"
        if p["decimated"]
        else f'<p class="muted">The player shows all {p["vertices"]:,} vertices.</p>'
    )
    colouring = (
        f'The bake is coloured by each vertex\'s error against the input (0 <span class="bar" style="width:160px;background:{_gradient(doc["colour_map"])}"></span> '
        f'{_pct(p["error_scale_pct"])} of the diagonal).'
        if any(s["name"] == "input" for s in p["sequences"])
        else "No input cache: the bake is shown in grey."
    )
    return f"""{note}<p class="muted">{colouring} Drag to orbit, scroll to zoom.</p>
<div class="controls"><button id="play" type="button">play</button>
<input id="scrub" type="range" min="0" max="0" value="0" step="1"><span id="frame-label">frame</span>
<label><input id="overlay" type="checkbox"> overlay</label></div>
<div id="player"><div id="player-labels"></div></div>"""


def render(doc: dict, svgs: dict[str, str], blobs: dict[str, bytes], bundle: str) -> str:
    # Inside <script> the HTML parser ends the element at "</script" and switches states at
    # "<!--": no '<' may reach it. Every '<' is inside a JSON string, where \u003c means the same.
    data = json.dumps(doc).replace("<", "\\u003c")
    player_blobs = "".join(
        f'<script type="application/octet-stream" id="blob:{_e(name)}">{base64.b64encode(data_).decode()}</script>\n'
        for name, data_ in blobs.items()
        if name.startswith("player/")
    )
    plot = lambda name: f'<div class="plots">{svgs[name]}</div>' if name in svgs else ""  # noqa: E731
    title = _e(doc["stage"].rsplit("/", 1)[-1])
    edit = doc.get("edit")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>skelcache report: {title}</title>
<meta name="viewport" content="width=device-width, initial-scale=1"><style>{STYLE}</style></head>
<body>
<h1>skelcache report: {title}</h1>
<p class="muted">{"Edit: " + _e(edit["stage"]) + f" ({edit['frames']} frames)." if edit else ""}</p>
<section id="summary"><h2>Summary</h2>{_summary(doc)}</section>
<section id="errors"><h2>Error per frame</h2>{plot("errors") or '<p class="muted">No input cache given: no error figures.</p>'}</section>
<section id="confidence"><h2>Detail model confidence</h2>{plot("confidence") or '<p class="muted">No detail model: no confidence.</p>'}{_confidence_notes(doc)}</section>
<section id="heat-maps"><h2>Per-vertex error at the worst frames</h2>{_heat_maps(doc, blobs)}</section>
<section id="joints"><h2>Error per joint</h2>{plot("joints")}{_joints_table(doc)}</section>
<section id="skeleton"><h2>Skeleton</h2>{_tree(doc)}</section>
<section id="stage-size"><h2>Stage size per part</h2>{_stage_size(doc)}</section>
<section id="player-section"><h2>Player</h2>{_player(doc)}</section>
<script type="application/json" id="skelcache-report">{data}</script>
{player_blobs}<script>{bundle}</script>
</body></html>
"""
