"""``starfx tune`` in headless Chromium, used as a photographer would: move a render slider,
click a small light and turn its star off, save; then ``starfx run`` honours the save."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import copy_demo_pair, run_starfx
from devtools import Browser

pytestmark = pytest.mark.slow

LOOK = ("color", "luminance", "render")
STEREO = ("features", "calibration", "disparity", "filtering", "highlights")


@pytest.fixture
def served(demo_run, tmp_path):
    """``starfx tune`` on a shoot of the demo pair, as a process; its URL."""
    shoot = copy_demo_pair(demo_run, tmp_path / "shoot", "demo")
    cache, out = demo_run.out.parent / "cache", tmp_path / "out"
    command = [sys.executable, "-m", "starfx", "tune", str(shoot), "-o", str(out)]
    command += ["--cache", str(cache), "--port", "0"]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    line = process.stderr.readline()
    found = re.search(r"open (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
    assert found, line
    yield found.group(1), shoot, out, cache
    process.terminate()
    assert process.wait(timeout=30) == 0, "Ctrl-C or a terminate ends it cleanly"


def _centre(browser: Browser, selector: str) -> tuple[float, float]:
    """Where the element shows, scrolled into view as a person would scroll to it."""
    box = browser.evaluate(
        f"(() => {{ const e = document.querySelector('{selector}'); e.scrollIntoView();"
        " const r = e.getBoundingClientRect();"
        " return [r.left + r.width / 2, r.top + r.height / 2]; })()"
    )
    return box[0], box[1]


def test_slider_click_a_light_off_save_and_the_run_honours_it(served, tmp_path):
    url, shoot, out, cache = served
    browser = Browser(tmp_path / "profile")
    try:
        browser.open(url)
        browser.wait_for("document.body.dataset.previews === '1'")
        first = browser.evaluate("document.querySelector('#preview').src")
        # Move render's size slider as a person drags it: the preview changes.
        browser.evaluate(
            "(() => { const s = document.querySelector("
            "'input[data-node=render][data-param=size_fraction]');"
            " s.value = 0.45; s.dispatchEvent(new Event('input')); })()"
        )
        browser.wait_for("document.body.dataset.previews === '2'")
        assert browser.evaluate("document.querySelector('#preview').src") != first
        assert "computed: render" in browser.evaluate(
            "document.querySelector('#status').textContent"
        )
        pair_button = "document.querySelector('#pairs button').textContent"
        assert browser.evaluate(pair_button) == "demo •", "marked: edits not saved yet"
        # Click the smallest light that has a star, the most glint-like, where it shows.
        light = browser.evaluate(
            "(() => { const p = starfxTune.preview;"
            " const lit = p.lights.filter(l => l.luminance > 0);"
            " lit.sort((a, b) => a.radius_px - b.radius_px); const l = lit[0];"
            " const r = document.querySelector('#preview').getBoundingClientRect();"
            " const k = r.width / p.width * p.scale;"
            " return {x: l.x, y: l.y, sx: r.left + l.x * k, sy: r.top + l.y * k}; })()"
        )
        browser.click(light["sx"], light["sy"])
        browser.wait_for("!document.querySelector('#light-actions').hidden")
        record = browser.evaluate("document.querySelector('#light-record').textContent")
        assert "luminance" in record and "depth from" in record
        browser.click(*_centre(browser, "#star-off"))
        browser.wait_for("document.body.dataset.previews === '3'")
        lights = browser.evaluate("starfxTune.preview.lights")
        turned = [each for each in lights if each.get("by_hand") == "off"]
        assert len(turned) == 1 and turned[0]["luminance"] == 0
        assert abs(turned[0]["x"] - light["x"]) < 0.01
        browser.click(*_centre(browser, "#save-pair"))
        saved = browser.wait_for("document.body.dataset.saved")
        assert browser.evaluate(pair_button) == "demo"
        shot = browser.screenshot(tmp_path / "tune.png")
        browser.open(url)  # the tab closed and opened again: the server serves it, saved edits in
        browser.wait_for("document.body.dataset.previews === '1'")
        edits = browser.evaluate("document.querySelector('#edits-count').textContent")
        assert edits.startswith("1 light edits")
        assert browser.evaluate("starfxTune.params.render.size_fraction") == 0.45
    finally:
        browser.close()
    path = out / "starfx-overrides" / "demo.yaml"
    assert saved == str(path) and path.is_file()
    assert "star: 'off'" in path.read_text() or "star: off" in path.read_text()
    picture = cv2.imread(str(shot))
    assert picture is not None and picture.shape[1] >= 1000 and float(np.std(picture)) > 20
    run = run_starfx(str(shoot), "--quiet", out=out, cache=cache)
    assert run.returncode == 0, run.stderr
    manifest = run.manifest()
    assert manifest["overrides"]["file"] == str(path)
    assert {n: manifest["nodes"][n]["cached"] for n in STEREO} == dict.fromkeys(STEREO, True)
    assert {n: manifest["nodes"][n]["cached"] for n in LOOK} == dict.fromkeys(LOOK, False)
    row = next(r for r in manifest["highlights"] if r.get("by_hand") == "off")
    assert abs(row["x"] - light["x"]) < 0.01 and row["luminance"] == 0.0
    assert json.loads((out / "run.json").read_text())["pairs"]["demo"]["status"] == "ok"
