"""``starfx compare`` for a photographer: ``--vary`` makes one variant per value of a param, the
tables list stars and what each variant changes (PSNR only with ``--rank psnr``), and the page
shows the results large, zooming together, in a real browser (headless Chromium)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import copy_demo_pair
from devtools import Browser

from starfx.engine.imaging.imageio import read_image
from starfx.report.ranking import RANKS

VARIED = ["strength=1", "strength=2"]
# Each view's zoom as scale and offsets in widths of the view (what agrees when in sync), of
# the views that show.
TRANSFORMS = r"""
Array.from(document.querySelectorAll('.view[data-group="demo"]')).map((view) => {
  if (!view.clientWidth) return "hidden";
  const transform = view.querySelector(".zoom").style.transform || "translate(0px, 0px) scale(1)";
  const found = transform.match(/translate\(([-\d.e]+)px, ([-\d.e]+)px\) scale\(([-\d.e]+)\)/);
  const [x, y, scale] = found.slice(1).map(Number);
  return [scale, x / view.clientWidth, y / view.clientWidth].map((v) => v.toFixed(3)).join(" ");
})
"""


def starfx(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "starfx", *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def varied(demo_run, tmp_path_factory) -> Path:
    """The demo pair compared under one pipeline with ``--vary``, on the demo run's cache."""
    folder = tmp_path_factory.mktemp("vary")
    shoot = copy_demo_pair(demo_run, folder / "shoot", "demo")
    cache = demo_run.out.parent / "cache"
    out = folder / "out"
    for rank in ("given", "psnr"):  # the second is all from the cache: only the tables change
        done = starfx(
            "compare", str(shoot), "-p", "default", "--vary", "render.strength=1,2",
            "-o", str(out), "--cache", str(cache), "--quiet", "--rank", rank, cwd=folder,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        (out / f"terminal-{rank}.txt").write_text(done.stdout)
        (out / f"compare-{rank}.html").write_text((out / "compare.html").read_text())
    return out


def test_vary_makes_one_named_variant_per_value_of_the_first_pipeline(varied):
    comparison = json.loads((varied / "compare.json").read_text())
    assert [v["name"] for v in comparison["variants"]] == VARIED
    assert [v["changes"] for v in comparison["variants"]] == [[], ["render.strength=2.0"]]
    for name, strength in zip(VARIED, (1.0, 2.0), strict=True):
        manifest = json.loads((varied / name / "demo.json").read_text())
        assert manifest["status"] == "ok"
        assert manifest["nodes"]["render"]["params"]["strength"] == strength
        assert (varied / name / "demo.png").is_file()


def test_the_tables_list_stars_and_changes_and_psnr_only_when_ranked_by_it(varied):
    plain = (varied / "terminal-given.txt").read_text().splitlines()
    assert plain[0].split() == ["variant", "pairs", "ok", "stars", "computed", "changes"]
    assert plain[2].split()[-1] == "render.strength=2.0"
    ranked = (varied / "terminal-psnr.txt").read_text().splitlines()
    assert "PSNR" in ranked[0].split() and re.search(r"\d+\.\d dB", ranked[2])
    page = (varied / "compare-given.html").read_text()
    assert "PSNR" not in page and "V_S" not in page.partition("engineering figures")[0]
    assert re.search(r"<td>12</td>", page), "the stars of each variant"
    assert "PSNR vs reference" in (varied / "compare-psnr.html").read_text()


def test_the_page_shows_the_results_large_with_its_zoom_script(varied):
    page = (varied / "compare-given.html").read_text()
    assert '<div class="viewer"' in page and "one at a time" in page and "side by side" in page
    assert re.search(r'class="frames" style="--columns: 2"', page), "two abreast at most"
    assert page.count("--aspect: 1.50000") >= 3, "each view fitted in the shape of the photo"
    assert 'addEventListener("click"' in page and 'addEventListener("wheel"' in page
    assert not re.search(r"https?://|//[a-z]", page), "nothing from the network"


@pytest.mark.parametrize(
    "vary, said",
    [
        ("render.strength", "expected NODE.PARAM=V1,V2"),
        ("render.strenght=1,2", "unknown param 'strenght'"),
        ("render.strength=1,-3", "value -3"),
        ("nosuch.strength=1,2", "no node 'nosuch'"),
    ],
)
def test_a_bad_vary_is_one_line_and_exit_2_before_any_work(vary, said, tmp_path):
    out = tmp_path / "out"
    done = starfx("compare", "-p", "default", "--vary", vary, "-o", str(out), cwd=tmp_path)
    assert done.returncode == 2 and said in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and f"--vary {vary}" in done.stderr
    assert not out.exists(), "refused before any work"


def test_vary_and_more_pipelines_combine(tmp_path):
    from starfx.report.compare import load_variants

    variants = load_variants(
        ["default", "star-filter"], ["render.saturation=0.5"], ["render.strength=1,1.5"]
    )
    assert [v.name for v in variants] == ["strength=1", "strength=1.5", "star-filter"]
    assert all(v.pipeline.nodes["render"].params["saturation"] == 0.5 for v in variants)
    assert variants[2].pipeline.nodes["render"].params["strength"] == 1.0


def test_vary_values_split_at_the_commas_outside_brackets_and_quotes():
    from starfx.report.compare import _split_values

    assert _split_values("1,1.5,[2, 3],{a: 1, b: 2},'x,y'") == [
        "1", "1.5", "[2, 3]", "{a: 1, b: 2}", "'x,y'"
    ]  # fmt: skip


@pytest.mark.slow
def test_in_chromium_the_results_are_large_and_a_click_zooms_every_one(varied, tmp_path):
    browser = Browser(tmp_path / "profile", 1400, 1000)
    try:
        browser.open((varied / "compare-given.html").as_uri())
        browser.wait_for("Array.from(document.images).every((i) => i.complete)")
        widths = browser.evaluate(
            "Array.from(document.querySelectorAll('.frame .view'))"
            ".map((v) => v.getBoundingClientRect().width)"
        )
        assert len(widths) == 3 and min(widths) > 600, "side by side, each half the window"
        one = browser.evaluate(
            "(() => { const viewer = document.querySelector('.viewer'); viewer.show(1);"
            " const view = viewer.querySelector('.frame.active .view');"
            " view.scrollIntoView(); const box = view.getBoundingClientRect();"
            " return [box.left + box.width * 0.2, box.top + box.height * 0.2, box.width,"
            " box.height, window.innerHeight]; })()"
        )
        x, y, width, height, window_height = one
        assert width > 1000 and height <= window_height, "one at a time: fitted to the window"
        browser.click(x, y)
        transforms = browser.evaluate(TRANSFORMS)
        shown = [t for t in transforms if t != "hidden"]
        assert shown and float(shown[0].split()[0]) >= 2, "zoomed in where clicked"
        assert len(set(shown)) == 1, "the shown view and the others alike"
        browser.screenshot(varied / "one-at-a-time.png")
        screenshot = read_image(varied / "one-at-a-time.png").pixels
        assert screenshot.std() > 20
        browser.evaluate("document.querySelector('.viewer .zoom-fit').click()")
        browser.evaluate("document.querySelector('.viewer .mode-side').click()")
        browser.evaluate("window.scrollTo(0, 0)")
        browser.screenshot(varied / "side-by-side.png")
    finally:
        browser.close()


def test_rank_orders_the_variants_as_given_by_stars_or_by_psnr():
    from starfx.report.ranking import ranked

    figures = {
        "a": {"stars": 1, "identical": True, "psnr_db": None},
        "b": {"stars": 5, "identical": False, "psnr_db": 30.0},
        "c": {"stars": 3, "identical": False, "psnr_db": 40.0},
        "d": {"stars": 0, "identical": True, "psnr_db": None},
    }
    comparison = {"variants": [{"name": name} for name in figures], "reference": "a"}
    orders = {rank: ranked({**comparison, "rank": rank}, figures) for rank in RANKS}
    assert orders == {
        "given": ["a", "b", "c", "d"],
        "stars": ["b", "c", "a", "d"],
        "psnr": ["a", "d", "c", "b"],
    }
