"""The review report (skelcache report, convert --report, bake --report, batch's per-shot reports
and index), rendered in headless Chromium (tests/python/chromium.py): the page loads offline with
no console error, the player draws, scrubbing to frame N shows the bake's frame N (read back from
the page against the bake's own PC2 file, parsed here with numpy), and the plots' data are the
evaluate JSON's per-frame figures (evaluate fits its own rig in memory; the report measures the
stage as written and baked)."""

from __future__ import annotations

import json
import re
import struct
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest

import skelcache
import skelcache.examples
from conftest import ROOT, run, rust_binary

chromium = pytest.importorskip("chromium", reason="tests/python/chromium.py")
websocket = pytest.importorskip("websocket", reason="websocket-client (requirements-dev.txt)")
from PIL import Image  # noqa: E402  (matplotlib's dependency)

SMALL = ROOT / "fixtures" / "synth_small"
# Few enough for the small character (530 vertices) to be decimated in the player.
PLAYER_VERTICES = 200


def read_pc2(path: Path) -> np.ndarray:
    """A PC2 file parsed here (docs: 12-byte magic, version, points, start, rate, samples)."""
    data = path.read_bytes()
    magic, _version, points, _start, _rate, samples = struct.unpack("<12siiffi", data[:32])
    assert magic == b"POINTCACHE2\0"
    return np.frombuffer(data, dtype="<f4", offset=32).reshape(samples, points, 3)


@pytest.fixture(scope="module")
def shot(small_rig, tmp_path_factory, skelcache_cli):
    """The small built-in character's rig, an edit over it, their bakes, its evaluation and its
    report (with --png), written by the command line."""
    out = tmp_path_factory.mktemp("report")
    edit = out / "edit.usda"
    skelcache.examples.write_example_edit(small_rig, edit, joint="l_shoulder", degrees=60.0, slowdown=1.5)
    skelcache.bake(small_rig, out / "baked.pc2")
    skelcache.bake(edit, out / "edit_baked.pc2")
    evaluation = skelcache.evaluate(SMALL / "character.pc2", topology=SMALL / "character.obj", skeleton=SMALL / "truth.json")
    report = out / "report.html"
    done = run(skelcache_cli, "report", str(small_rig), "--input", str(SMALL / "character.pc2"), "--topology", str(SMALL / "character.obj"),
               "--edit", str(edit), "-o", str(report), "--png", str(out / "png"), "--player-vertices", str(PLAYER_VERTICES), "--json")
    assert done.returncode == 0, done.stderr
    return {"dir": out, "rig": small_rig, "edit": edit, "report": report, "summary": json.loads(done.stdout), "evaluation": evaluation}


@pytest.fixture(scope="module")
def page(shot):
    browser = chromium.Chromium(width=1280, height=900)
    try:
        browser.open(shot["report"].as_uri())
        for _ in range(200):
            if browser.evaluate("!!(window.skelcachePlayer && window.skelcachePlayer.ready)"):
                break
            browser.call("Runtime.evaluate", expression="new Promise(r => setTimeout(r, 50))", awaitPromise=True)
        yield browser
    finally:
        browser.close()


def test_the_page_loads_offline_with_no_console_error(shot, page):
    assert page.evaluate("!!window.skelcachePlayer && window.skelcachePlayer.ready") is True
    assert page.console_errors() == []
    text = shot["report"].read_text()
    # Everything inline: no script, stylesheet or image fetched from anywhere.
    assert not re.search(r"""<(script|img|link)[^>]+(src|href)=["'](?!data:)""", text)
    assert shot["summary"]["decimated"] is True and shot["summary"]["player_vertices"] <= PLAYER_VERTICES


def test_the_player_draws_the_mesh(page):
    page.evaluate("window.skelcachePlayer.setFrame(0)")
    shot0 = np.asarray(Image.open(BytesIO(page.screenshot("#player"))).convert("RGB")).astype(int)
    background = np.array([0xF3, 0xF3, 0xF3])
    drawn = np.any(np.abs(shot0 - background) > 8, axis=2)
    # The meshes cover part of the view, not none of it and not all of it, and are shaded.
    assert 0.01 < drawn.mean() < 0.6, drawn.mean()
    assert shot0[drawn].std() > 10
    # Another frame moves the pixels where the mesh is.
    page.evaluate("window.skelcachePlayer.setFrame(window.skelcachePlayer.frameCount - 1)")
    last = np.asarray(Image.open(BytesIO(page.screenshot("#player"))).convert("RGB")).astype(int)
    assert np.any(np.abs(last - shot0) > 30, axis=2).mean() > 0.002
    # Overlaid, the input is drawn over the bake: one panel fewer covers less of the view.
    page.evaluate("window.skelcachePlayer.setOverlay(true)")
    overlaid = np.asarray(Image.open(BytesIO(page.screenshot("#player"))).convert("RGB")).astype(int)
    page.evaluate("window.skelcachePlayer.setOverlay(false)")
    assert 0.002 < np.any(np.abs(overlaid - background) > 8, axis=2).mean() < np.any(np.abs(last - background) > 8, axis=2).mean()
    assert page.console_errors() == []


@pytest.mark.parametrize("frame", [0, 17, 39])
def test_scrubbing_to_a_frame_shows_that_frame_of_the_bake(shot, page, frame):
    # As a user scrubs: the slider's value set and its input event sent.
    page.evaluate(f"(() => {{ const s = document.getElementById('scrub'); s.value = '{frame}'; s.dispatchEvent(new Event('input')); }})()")
    assert page.evaluate("window.skelcachePlayer.frame()") == frame
    doc = page.evaluate("window.skelcacheReport")
    ids = np.array(page.evaluate("window.skelcachePlayer.vertexIds"))
    tolerance = 0.5 * np.array(doc["player"]["step"]) + 1e-6
    expected = {"bake": read_pc2(shot["dir"] / "baked.pc2"), "input": read_pc2(SMALL / "character.pc2"), "edit": read_pc2(shot["dir"] / "edit_baked.pc2")}
    for name, frames in expected.items():
        shown = np.array(page.evaluate(f"window.skelcachePlayer.positions('{name}')")).reshape(-1, 3)
        assert page.evaluate(f"window.skelcachePlayer.shownFrame('{name}')") == frame
        off = np.abs(shown - frames[frame][ids])
        assert np.all(off <= tolerance), (name, off.max(axis=0), tolerance)
    # The bake is coloured by each vertex's error against the input, on the document's colour map.
    colours = np.array(page.evaluate("window.skelcachePlayer.colours('bake')")).reshape(-1, 3)
    error = 100 * np.linalg.norm(expected["bake"][frame][ids] - expected["input"][frame][ids], axis=1) / doc["diagonal"]
    t = np.clip(error / doc["player"]["error_scale_pct"], 0, 1) * (len(doc["colour_map"]) - 1)
    table = np.array(doc["colour_map"])
    reference = np.stack([np.interp(t, np.arange(len(table)), table[:, k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(colours, reference, atol=0.06)


def svg_line_points(page, gid: str) -> np.ndarray:
    d = page.evaluate(f"document.querySelector('g#{gid} path').getAttribute('d')")
    return np.array([[float(x), float(y)] for x, y in re.findall(r"([-\d.]+)\s+([-\d.]+)", d)])


def test_the_plots_data_are_the_evaluate_figures(shot, page):
    doc = page.evaluate("window.skelcacheReport")
    evaluation = shot["evaluation"]
    for part in ("coarse", "hybrid"):
        for key in ("per_frame_rmse_pct", "per_frame_max_pct"):
            # The stage stores rotations as quatf and scales as half: the bake of the stage
            # differs from evaluate's in-memory rig by float rounding only (7e-5 relative here).
            np.testing.assert_allclose(doc[part][key], evaluation[part][key], rtol=5e-4)
        np.testing.assert_allclose(doc[part]["rmse_pct"], evaluation[part]["rmse_pct"], rtol=5e-4)
    np.testing.assert_allclose(doc["confidence"]["per_frame"], evaluation["confidence"]["per_frame"], atol=1e-8)
    # Each plotted line draws its data: one point per frame, the SVG's y an affine function of
    # log10 of the value (the axis is logarithmic), x of the frame.
    for gid, values in (("hybrid-rmse", doc["hybrid"]["per_frame_rmse_pct"]), ("coarse-max", doc["coarse"]["per_frame_max_pct"])):
        points = svg_line_points(page, gid)
        assert len(points) == doc["frames"]
        for column, data in ((0, np.arange(doc["frames"])), (1, np.log10(values))):
            fit = np.polyfit(data, points[:, column], 1)
            assert np.abs(np.polyval(fit, data) - points[:, column]).max() < 0.05
    confidence = svg_line_points(page, "bake-confidence")
    assert len(confidence) == doc["frames"]


def test_heat_maps_show_the_per_vertex_error_of_the_worst_frames(shot, page):
    doc = page.evaluate("window.skelcacheReport")
    bake, truth = read_pc2(shot["dir"] / "baked.pc2"), read_pc2(SMALL / "character.pc2")
    lo, hi = truth[0].min(axis=0), truth[0].max(axis=0)
    diagonal = np.linalg.norm(hi - lo)
    per_frame = 100 * np.sqrt((np.linalg.norm(bake - truth, axis=2) ** 2).mean(axis=1)) / diagonal
    hybrid = [m for m in doc["heat_maps"] if m["kind"] == "hybrid" and m["side"] == "front"]
    assert hybrid[0]["frame"] == int(np.argmax(per_frame))
    for m in hybrid:
        error = 100 * np.linalg.norm(bake[m["frame"]] - truth[m["frame"]], axis=1) / diagonal
        np.testing.assert_allclose(m["max_pct"], error.max(), rtol=1e-4)
    images = page.evaluate("Array.from(document.querySelectorAll('#heat-maps img')).map(i => [i.naturalWidth, i.src.slice(0, 22)])")
    assert len(images) == len(doc["heat_maps"]) == 12  # 3 frames, coarse and hybrid, front and back
    assert all(w > 0 and src == "data:image/png;base64," for w, src in images)


def test_the_edit_and_its_frames_outside_the_training_motion(shot, page):
    doc = page.evaluate("window.skelcacheReport")
    edit = doc["edit"]
    assert edit["frames"] == len(read_pc2(shot["dir"] / "edit_baked.pc2"))
    baked = skelcache.bake(shot["edit"], shot["dir"] / "edit_again.pc2")
    assert [x["frame"] for x in edit["confidence"]["low_frames"]] == [x["frame"] for x in baked["low_confidence"]]
    assert page.evaluate("document.querySelector('g#edit-confidence path') !== null")


def test_png_plots_stage_size_and_skeleton(shot, page):
    pngs = sorted(Path(p).name for p in shot["summary"]["png"])
    assert pngs == ["confidence.png", "errors.png", "joints.png"]
    for name in pngs:
        image = Image.open(shot["dir"] / "png" / name)
        assert image.format == "PNG" and image.size[0] > 500
    doc = page.evaluate("window.skelcacheReport")
    # The per-part sizes agree with what convert measured while writing the stage.
    converted = skelcache.convert(SMALL / "character.pc2", shot["dir"] / "again.usda", topology=SMALL / "character.obj", skeleton=SMALL / "truth.json",
                                  report=shot["dir"] / "convert_report.html")
    measured, written = doc["stage_bytes"], converted["stage_bytes"]
    # convert counts the model's payload alone, the measure also the prim's weightOffset and
    # weightScale (a double per predicted shape each) and the mesh's extent (two float3).
    assert measured["model"] == written["model"] + 2 * 8 * (doc["model"]["blend_shapes"] - 1)
    assert measured["mesh_weights"] == written["mesh_weights"] + 24
    for part in ("skeleton_animation", "blend_shapes"):
        assert measured[part] == written[part], part
    assert doc["stage_bytes"]["stage"] == shot["rig"].stat().st_size
    assert page.evaluate("document.querySelectorAll('#skeleton li').length") == doc["bones"] == 17
    # convert --report: the same figures, measured on the stage convert wrote.
    assert converted["report"]["bytes"] == (shot["dir"] / "convert_report.html").stat().st_size
    assert converted["report"]["worst_frames"] == shot["summary"]["worst_frames"]


def test_bake_writes_a_report_without_an_input(shot, skelcache_cli):
    out = shot["dir"] / "bake_report.html"
    done = run(skelcache_cli, "bake", str(shot["edit"]), "-o", str(shot["dir"] / "edit3.pc2"), "--report", str(out), "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)["report"]
    assert report["output"] == str(out) and out.stat().st_size == report["bytes"]
    doc = json.loads(re.search(r'<script type="application/json" id="skelcache-report">(.*?)</script>', out.read_text(), re.S).group(1))
    assert doc["coarse"] is None and doc["heat_maps"] == []
    assert doc["frames"] == len(read_pc2(shot["dir"] / "edit_baked.pc2"))


def test_bad_requests_are_refused_naming_the_problem(shot, skelcache_cli, tmp_path):
    wrong = tmp_path / "wrong.html"
    # An input that is not the cache the rig came from (the edit's bake: 60 frames, not 40).
    done = run(skelcache_cli, "report", str(shot["rig"]), "--input", str(shot["dir"] / "edit_baked.pc2"), "--topology", str(SMALL / "character.obj"), "-o", str(wrong))
    assert done.returncode == 1 and "frames" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not wrong.exists()
    # Only an HTML file, and so never over the stage or the cache it reads.
    done = run(skelcache_cli, "report", str(shot["rig"]), "-o", str(shot["rig"]))
    assert done.returncode == 1 and ".html" in done.stderr and shot["rig"].stat().st_size > 0
    # --png names a folder.
    done = run(skelcache_cli, "report", str(shot["rig"]), "-o", str(wrong), "--png", str(shot["report"]))
    assert done.returncode == 1 and "not a folder" in done.stderr and not wrong.exists(), done.stderr
    # The bare Rust binary has no pxr: it says what to run instead.
    done = run([str(rust_binary())], "report", str(shot["rig"]), "-o", str(wrong))
    assert done.returncode == 1 and "report needs USD" in done.stderr and not wrong.exists(), done.stderr
    # A missing stage is named.
    done = run(skelcache_cli, "report", str(tmp_path / "missing.usda"), "-o", str(wrong))
    assert done.returncode == 1 and "missing.usda" in done.stderr and not wrong.exists()


def test_the_python_api_writes_the_same_report_and_raises_on_bad_input(shot, tmp_path):
    out = tmp_path / "api.html"
    summary = skelcache.report(shot["rig"], out, input=SMALL / "character.pc2", topology=SMALL / "character.obj", player_vertices=PLAYER_VERTICES)
    assert summary["worst_frames"] == shot["summary"]["worst_frames"] and out.stat().st_size == summary["bytes"]
    with pytest.raises(skelcache.SkelcacheError, match="40 frames"):
        skelcache.report(shot["rig"], tmp_path / "bad.html", input=shot["dir"] / "edit_baked.pc2", topology=SMALL / "character.obj")
    assert not (tmp_path / "bad.html").exists()


def wait_for_player(browser) -> bool:
    for _ in range(200):
        if browser.evaluate("!!(window.skelcachePlayer && window.skelcachePlayer.ready)"):
            return True
        browser.call("Runtime.evaluate", expression="new Promise(r => setTimeout(r, 50))", awaitPromise=True)
    return False


def test_a_stage_path_that_opens_a_comment_in_a_script_keeps_the_page_whole(shot, skelcache_cli, tmp_path):
    # "<!--<script>" inside a <script> element puts the HTML parser in its escaped states, where the
    # element no longer ends at "</script>": the page's own JSON would swallow the player.
    hostile = tmp_path / "<!--<script>"
    hostile.mkdir()
    stage = hostile / "rig.usda"
    stage.write_bytes(shot["rig"].read_bytes())
    out = tmp_path / "report.html"
    done = run(skelcache_cli, "report", str(stage), "-o", str(out), "--player-vertices", str(PLAYER_VERTICES))
    assert done.returncode == 0, done.stderr
    browser = chromium.Chromium(width=800, height=600)
    try:
        browser.open(out.as_uri())
        assert wait_for_player(browser)
        assert browser.evaluate("JSON.parse(document.getElementById('skelcache-report').textContent).stage") == str(stage)
        assert browser.console_errors() == []
    finally:
        browser.close()


def test_the_batch_index_links_only_to_relative_paths(tmp_path):
    from skelcache.batch.index import write_index

    logs = tmp_path / "logs"
    logs.mkdir()
    report = logs / "javascript:alert(document.domain).html"
    report.write_text("<p id='landed'>report</p>")
    summary = {"manifest": str(tmp_path / "m.toml"), "ok": 1, "skipped": 0, "failed": 0, "crashed": 0, "seconds": 1.0,
               "shots": [{"shot": "a", "status": "ok", "report": str(report), "coarse_rmse_pct": 0.1, "hybrid_rmse_pct": 0.01}]}
    write_index(logs / "index.html", summary)
    browser = chromium.Chromium(width=800, height=600)
    try:
        browser.open((logs / "index.html").as_uri())
        assert browser.evaluate("document.querySelector('#shots a').protocol") == "file:"
        assert browser.evaluate("decodeURIComponent(document.querySelector('#shots a').href)") == "file://" + str(report)
    finally:
        browser.close()
