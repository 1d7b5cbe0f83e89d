"""The report's plots (matplotlib): per-frame errors, the detail model's confidence, the error per
joint. Each is drawn from the report document's own arrays (the figures flow::report computed),
once, and saved as SVG for the page and, when asked, as PNG. Lines carry ids (`gid`) and are
drawn unsimplified, so that a test can read each line's points back from the page."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams.update({"path.simplify": False, "svg.fonttype": "none", "svg.hashsalt": "skelcache", "font.size": 9})

from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

COARSE, HYBRID, EDIT = "#d62728", "#1f77b4", "#9467bd"


def _times(start: float, count: int) -> list[float]:
    return [start + i for i in range(count)]


def _log_axis(axis) -> None:
    """A log scale labelled in plain numbers: matplotlib's default labels go through mathtext,
    which costs more than the rest of the plot."""
    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(NullFormatter())


def error_plot(doc: dict) -> Figure | None:
    """Coarse and hybrid error per frame, RMS and max, % of the diagonal (log scale)."""
    coarse, hybrid = doc.get("coarse"), doc.get("hybrid")
    if coarse is None or hybrid is None:
        return None
    t = _times(doc["start_frame"], doc["frames"])
    fig = Figure(figsize=(8.0, 3.2))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.15, top=0.9, wspace=0.25)
    rms, peak = fig.subplots(1, 2, sharex=True)
    for ax, key, title in ((rms, "per_frame_rmse_pct", "RMS error per frame"), (peak, "per_frame_max_pct", "largest vertex error per frame")):
        which = "rmse" if key == "per_frame_rmse_pct" else "max"
        (line,) = ax.plot(t, coarse[key], color=COARSE, lw=1.0, label="coarse (skinning)")
        line.set_gid(f"coarse-{which}")
        (line,) = ax.plot(t, hybrid[key], color=HYBRID, lw=1.0, label="hybrid (skinning + detail)")
        line.set_gid(f"hybrid-{which}")
        ax.set_yscale("log")
        _log_axis(ax.yaxis)
        ax.set_title(title)
        ax.set_xlabel("frame")
        ax.set_ylabel("% of the diagonal")
        ax.grid(True, which="both", alpha=0.3)
    rms.legend(loc="best", fontsize=8)
    return fig


def confidence_plot(doc: dict) -> Figure | None:
    """The detail model's per-frame confidence for the bake, and for the edit; the frames below
    the threshold (those that leave the training motion) shaded."""
    series = []
    if doc.get("confidence"):
        series.append(("bake", doc["start_frame"], doc["confidence"], HYBRID))
    edit = doc.get("edit")
    if edit and edit.get("confidence"):
        series.append(("edit", edit["start_frame"], edit["confidence"], EDIT))
    if not series:
        return None
    fig = Figure(figsize=(8.0, 2.6))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.17, top=0.88)
    ax = fig.subplots()
    threshold = series[0][2]["threshold"]
    for name, start, confidence, colour in series:
        values = confidence["per_frame"]
        t = _times(start, len(values))
        (line,) = ax.plot(t, values, color=colour, lw=1.2, label=f"{name}: confidence")
        line.set_gid(f"{name}-confidence")
        for low in confidence["low_frames"]:
            ax.axvspan(low["frame"] - 0.5, low["frame"] + 0.5, color=colour, alpha=0.15, lw=0)
    ax.axhline(threshold, color="0.4", ls="--", lw=0.8, label=f"{threshold}: leaves the training motion")
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel("frame")
    ax.set_ylabel("confidence")
    ax.set_title("detail model confidence per frame (shaded: below the threshold)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return fig


def joint_plot(doc: dict) -> Figure | None:
    """RMS error of each joint's region (the vertices it moves most), coarse and hybrid."""
    joints = doc.get("joints") or []
    if not joints:
        return None
    names = [j["joint"] for j in joints]
    height = 0.9 + 0.22 * len(names)
    fig = Figure(figsize=(8.0, height))
    # Room on the left for the longest joint name (about 0.07 in per character at 9 pt).
    fig.subplots_adjust(left=min(0.45, (0.25 + 0.07 * max(map(len, names))) / 8.0), right=0.98, bottom=0.55 / height, top=1 - 0.35 / height)
    ax = fig.subplots()
    y = list(range(len(names)))
    ax.barh([v + 0.2 for v in y], [j["coarse_rmse_pct"] for j in joints], height=0.4, color=COARSE, label="coarse", gid="joint-coarse")
    ax.barh([v - 0.2 for v in y], [j["hybrid_rmse_pct"] for j in joints], height=0.4, color=HYBRID, label="hybrid", gid="joint-hybrid")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xscale("log")
    _log_axis(ax.xaxis)
    ax.set_xlabel("RMS error of the joint's region, % of the diagonal")
    ax.set_title("which joints carry the error")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


PLOTS = (("errors", error_plot), ("confidence", confidence_plot), ("joints", joint_plot))


def figures(doc: dict) -> list[tuple[str, Figure]]:
    return [(name, fig) for name, make in PLOTS if (fig := make(doc)) is not None]


def svg_of(fig: Figure) -> str:
    out = io.StringIO()
    fig.savefig(out, format="svg")
    text = out.getvalue()
    # Inline in HTML: the XML prologue and DOCTYPE go.
    return text[text.index("<svg") :]


def png_of(fig: Figure, dpi: int = 120) -> bytes:
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=dpi)
    return out.getvalue()
