"""``starfx compare``: variants share one cache, compare.json says what differs, compare.html
works in a real browser (headless Chromium) from the file system."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from conftest import PAPER_NODES

from starfx.engine.imageio import read_image
from starfx.report.compare import load_variants

BIG_STARS = """\
extends: default
nodes:
  render:
    params: {size_fraction: 0.5, strength: 1.5}
"""
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
# Once every image has loaded or failed: how many there are, and those the browser could not
# decode (naturalWidth 0).
IMAGE_CHECK = """
const images = Array.from(document.images);
const broken = images.filter((i) => !(i.complete && i.naturalWidth > 0));
report({ total: images.length, broken: broken.map((i) => i.getAttribute("src")) });
"""
# Works the first flip/slide widget as a person would, reporting what it shows after each step.
COMPARER_CHECK = """
const comparer = document.querySelector(".comparer");
const stage = comparer.querySelector(".stage");
const split = () => stage.style.getPropertyValue("--split");
const seen = { start: split() };
comparer.querySelector(".flip").click();
seen.flipped = split();
comparer.querySelector(".flip").click();
seen.flipped_back = split();
document.dispatchEvent(new KeyboardEvent("keydown", { key: "f" }));
seen.key_f = split();
const slider = comparer.querySelector(".split");
slider.value = 30;
slider.dispatchEvent(new Event("input"));
seen.slid = split();
const pick = comparer.querySelector(".pick-right");
pick.selectedIndex = 0;
pick.dispatchEvent(new Event("change"));
seen.right_src = stage.querySelector("img.right").getAttribute("src");
seen.right_tag = stage.querySelector(".tag-right").textContent;
seen.fit_width = stage.querySelector("img.left").getBoundingClientRect().width;
comparer.querySelector(".actual").click();
seen.actual_width = stage.querySelector("img.left").getBoundingClientRect().width;
report(seen);
"""


@dataclass
class Compared:
    out: Path
    cache: Path

    def json(self) -> dict:
        return json.loads((self.out / "compare.json").read_text())

    def manifest(self, variant: str, pair: str = "demo") -> dict:
        return json.loads((self.out / variant / f"{pair}.json").read_text())


def starfx(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "starfx", *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> Compared:
    """The demo compared under the default pipeline and a variant changing only ``render``,
    from an empty cache."""
    folder = tmp_path_factory.mktemp("compare")
    (folder / "big-stars.yaml").write_text(BIG_STARS)
    out, cache = folder / "out", folder / "cache"
    pipelines = ["-p", "default", "-p", "big-stars.yaml"]
    folders = ["-o", str(out), "--cache", str(cache)]
    done = starfx("compare", *pipelines, *folders, "-j", "1", "--quiet", cwd=folder)
    assert done.returncode == 0, done.stderr
    return Compared(out, cache)


def test_the_second_variant_reuses_the_seven_shared_nodes(compared):
    first, second = compared.manifest("default"), compared.manifest("big-stars")
    assert set(first["nodes"]) == set(second["nodes"]) == PAPER_NODES
    assert not any(record["cached"] for record in first["nodes"].values()), "an empty cache"
    reused = [name for name, record in second["nodes"].items() if record["cached"]]
    assert len(reused) == 7 and set(reused) == PAPER_NODES - {"render"}
    for name in reused:
        assert second["nodes"][name]["key"] == first["nodes"][name]["key"]
    assert second["nodes"]["render"]["key"] != first["nodes"]["render"]["key"]


def test_compare_json_marks_exactly_render_as_differing_with_its_params(compared):
    comparison = compared.json()
    assert [v["name"] for v in comparison["variants"]] == ["default", "big-stars"]
    differing = [name for name, node in comparison["nodes"].items() if node["key"] == "differs"]
    assert differing == ["render"]
    render = comparison["nodes"]["render"]
    assert render["params_differ"] == ["size_fraction", "strength"]
    assert render["param_values"] == {
        "size_fraction": {"default": 0.3, "big-stars": 0.5},
        "strength": {"default": 1.0, "big-stars": 1.5},
    }
    assert all(
        node["params_differ"] == []
        for name, node in comparison["nodes"].items()
        if name != "render"
    )
    assert comparison["pairs"]["demo"]["differing_nodes"] == ["render"]


def test_compare_json_measures_each_variant_against_the_first(compared):
    results = compared.json()["pairs"]["demo"]["variants"]
    images = {}
    for variant, result in results.items():
        manifest = compared.manifest(variant)
        luminances = [record["luminance"] for record in manifest["highlights"]]
        assert result["status"] == "ok" and result["seconds"] == manifest["seconds"]
        assert result["highlights"] == len(manifest["highlights"]) > 0
        assert result["luminance_mean"] == pytest.approx(np.mean(luminances))
        assert result["luminance_max"] == pytest.approx(np.max(luminances))
        images[variant] = read_image(compared.out / result["image"]).pixels.astype(np.float64)
    assert results["default"]["identical"] is True and results["default"]["psnr_db"] is None
    mse = np.mean(((images["big-stars"] - images["default"]) / 255.0) ** 2)
    assert results["big-stars"]["identical"] is False
    assert results["big-stars"]["psnr_db"] == pytest.approx(10 * np.log10(1 / mse), abs=1e-6)
    assert results["big-stars"]["computed"] == ["render"]


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images: list[str] = []
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        if tag == "img":
            self.images.append(attributes["src"])
        if tag == "a":
            self.links.append(attributes["href"])


def page_links(page: Path) -> _Links:
    links = _Links()
    links.feed(page.read_text())
    return links


def test_the_page_links_only_files_inside_out(compared):
    page = compared.out / "compare.html"
    links = page_links(page)
    assert not re.search(r"https?://|//[a-z]", page.read_text()), "nothing from the network"
    # Results side by side (2), the flip/slide pair (2), render's preview in each variant (2).
    assert len(links.images) == 6
    for target in links.images + [link for link in links.links if not link.startswith("#")]:
        path = (compared.out / target).resolve()
        assert path.is_file() and path.is_relative_to(compared.out.resolve()), target
        assert not path.is_relative_to(compared.cache.resolve()), target
    previews = {Path(src).name for src in links.images if src.startswith("previews/")}
    assert previews == {"render.preview.png"}


def chromium(*args: str, profile: Path) -> subprocess.CompletedProcess:
    command = ["chromium", *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    return done


def in_browser(page: Path, check: str, profile: Path) -> dict:
    """Load a copy of ``page`` in Chromium, run ``check`` once it has loaded, and return what
    the check passed to ``report``."""
    script = (
        '<script>window.addEventListener("load", () => {'
        "const report = (found) => { const out = document.createElement('pre');"
        "out.id = 'check'; out.textContent = JSON.stringify(found);"
        f"document.body.appendChild(out); }};\n{check}\n}});</script>"
    )
    checked = page.with_name(f"{page.stem}.check.html")  # beside it: the same relative links
    checked.write_text(page.read_text().replace("</body>", script + "</body>"))
    dom = chromium(
        "--window-size=1400,1000",
        "--virtual-time-budget=10000",
        "--dump-dom",
        checked.as_uri(),
        profile=profile,
    )
    found = re.search(r'<pre id="check">(.*?)</pre>', dom.stdout, re.DOTALL)
    assert found, dom.stdout[-2000:]
    return json.loads(found.group(1))


@pytest.mark.slow
def test_every_image_loads_in_headless_chromium(compared, tmp_path):
    page = compared.out / "compare.html"
    report = in_browser(page, IMAGE_CHECK, tmp_path / "profile")
    assert report["total"] == len(page_links(page).images) > 0
    assert report["broken"] == []


@pytest.mark.slow
def test_the_image_check_sees_a_broken_image(compared, tmp_path):
    page = tmp_path / "out" / "compare.html"
    shutil.copytree(compared.out, page.parent)
    text = page.read_text()
    page.write_text(text.replace('src="default/demo.png"', 'src="default/missing.png"', 1))
    report = in_browser(page, IMAGE_CHECK, tmp_path / "profile")
    assert report["broken"] == ["default/missing.png"]


@pytest.mark.slow
def test_flip_slide_and_pickers_work_in_chromium(compared, tmp_path):
    seen = in_browser(compared.out / "compare.html", COMPARER_CHECK, tmp_path / "profile")
    assert seen["start"] == "50%" and seen["slid"] == "30%"
    assert {seen["flipped"], seen["flipped_back"]} == {"0%", "100%"}, "flip shows each whole"
    assert seen["key_f"] == seen["flipped"], "F flips too"
    assert seen["right_src"] == "default/demo.png" and seen["right_tag"] == "default"
    result_width = read_image(compared.out / "default" / "demo.png").pixels.shape[1]
    assert seen["actual_width"] == result_width, "1:1 shows the result's own pixels"
    assert seen["fit_width"] < 1400, "fitted to the window"


@pytest.mark.slow
def test_a_screenshot_of_the_page_is_not_blank(compared, tmp_path):
    screenshot = tmp_path / "compare.png"
    chromium(
        f"--screenshot={screenshot}",
        "--window-size=1400,1000",
        (compared.out / "compare.html").as_uri(),
        profile=tmp_path / "profile",
    )
    pixels = read_image(screenshot).pixels[:, :, :3].astype(np.float64)
    assert pixels.shape[:2] == (1000, 1400)
    assert pixels.std() > 20, "a page, not a flat colour"
    background = np.all(np.abs(pixels - pixels[-1, 0]) < 8, axis=2)
    assert background.mean() < 0.7, "the first screen shows more than the page background"


def test_variant_names_are_the_file_stems_made_unique():
    names = [variant.name for variant in load_variants(["default", "default", "star-filter"], [])]
    assert names == ["default", "default-2", "star-filter"]


def test_compare_needs_two_pipelines(tmp_path):
    done = starfx("compare", "-p", "default", "-o", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 2 and "two or more pipelines" in done.stderr
    assert not (tmp_path / "out").exists(), "refused before any work"
