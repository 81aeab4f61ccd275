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
from devtools import CHROMIUM_FLAGS

from starfx.engine.imaging.imageio import read_image
from starfx.report.compare import load_variants

BIG_STARS = """\
extends: default
nodes:
  render:
    params: {size_fraction: 0.5, strength: 1.5}
"""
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
seen.right_tag = comparer.querySelector(".tag-right").textContent;
seen.fit_width = stage.querySelector("img.left").getBoundingClientRect().width;
document.querySelector(".zoombar .zoom-actual").click();
seen.actual_width = stage.querySelector("img.left").getBoundingClientRect().width;
report(seen);
"""
# Zooms one picture of the pair with the wheel, pans another by dragging, and reads back
# every view's transform (they must agree), the zoom label, and the comparer's split.
ZOOM_CHECK = r"""
const views = Array.from(document.querySelectorAll('.view[data-group="demo"]'));
// Each view's zoom, its offsets in widths of the view: what stays the same when in sync.
const transforms = () => views.map((view) => {
  const transform = view.querySelector(".zoom").style.transform || "translate(0px, 0px) scale(1)";
  const found = transform.match(/translate\(([-\d.e]+)px, ([-\d.e]+)px\) scale\(([-\d.e]+)\)/);
  const [x, y, scale] = found.slice(1).map(Number);
  const width = view.clientWidth;
  return [scale, x / width, y / width].map((v) => v.toFixed(4)).join(" ");
});
const seen = { views: views.length, start: transforms() };
const first = views[0].getBoundingClientRect();
views[0].dispatchEvent(new WheelEvent("wheel", { deltaY: -600, bubbles: true, cancelable: true,
  clientX: first.left + first.width / 3, clientY: first.top + first.height / 3 }));
seen.zoomed = transforms();
seen.level = document.querySelector('.zoombar[data-group="demo"] .zoom-level').textContent;
const comparer = document.querySelector(".comparer");
const split = () => comparer.querySelector(".stage").style.getPropertyValue("--split");
seen.split_before = split();
const other = views[views.length - 1];
const box = other.getBoundingClientRect();
const at = (x, y, type, buttons) => other.dispatchEvent(new PointerEvent(type,
  { bubbles: true, clientX: box.left + x, clientY: box.top + y, buttons, pointerId: 7 }));
at(200, 150, "pointerdown", 1);
at(120, 90, "pointermove", 1);
at(120, 90, "pointerup", 0);
seen.panned = transforms();
seen.split_after = split();
document.querySelector('.zoombar[data-group="demo"] .zoom-fit').click();
seen.fitted = transforms();
report(seen);
"""
# Picks the original photo on the comparer's right and reports what the comparer shows.
ORIGINAL_CHECK = """
const comparer = document.querySelector(".comparer");
const pick = comparer.querySelector(".pick-right");
const names = Array.from(pick.options).map((o) => o.text);
pick.selectedIndex = names.indexOf("original");
pick.dispatchEvent(new Event("change"));
const right = comparer.querySelector("img.right");
right.addEventListener("load", () => report({ names, src: right.getAttribute("src"),
  tag: comparer.querySelector(".tag-right").textContent, width: right.naturalWidth }));
if (right.complete && right.naturalWidth) right.dispatchEvent(new Event("load"));
"""
# What the page shows of the three variants: heat maps, the star table, the variants.
PAGE_CHECK = """
const heat = Array.from(document.images).filter((i) => i.src.endsWith("difference.png"));
const rows = Array.from(document.querySelectorAll("table.stars tr")).slice(1);
report({
  heat_maps: heat.length,
  heat_loaded: heat.filter((i) => i.naturalWidth > 0).length,
  star_rows: rows.length,
  star_columns: document.querySelectorAll("table.stars th").length,
  rejected_cells: Array.from(document.querySelectorAll("table.stars td.rejected"))
    .map((c) => c.textContent),
});
"""
STRICT = "strict=default+highlights.max_elongation=1.05"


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


@pytest.fixture(scope="module")
def compared_three(tmp_path_factory) -> Compared:
    """The demo under three variants: the default, the star filter, and an inline variant
    whose highlight test rejects some lamps; with progress shown."""
    folder = tmp_path_factory.mktemp("compare-three")
    out, cache = folder / "out", folder / "cache"
    pipelines = ["-p", "default", "-p", "star-filter", "-p", STRICT]
    done = starfx("compare", *pipelines, "-o", str(out), "--cache", str(cache), cwd=folder)
    assert done.returncode == 0, done.stderr
    (out / "terminal.txt").write_text(done.stdout)
    (out / "progress.txt").write_text(done.stderr)
    return Compared(out, cache)


def test_the_terminal_gets_a_summary_table_and_one_labelled_bar(compared_three):
    lines = (compared_three.out / "terminal.txt").read_text().splitlines()
    assert lines[0].split() == ["variant", "pairs", "ok", "stars", "computed", "changes"]
    rows = {line.split()[0]: line.split() for line in lines[1:]}
    assert list(rows) == ["default", "star-filter", "strict"]
    assert rows["default"][1:3] == ["1/1", "12"] and "reference" in rows["default"]
    assert rows["strict"][2] == "9", "three lamps fail the strict elongation test"
    assert rows["star-filter"][3:6] == ["1", "of", "8"], "only its render is computed"
    assert rows["strict"][-1] == "highlights.max_elongation=1.05", "what it changes"
    progress = (compared_three.out / "progress.txt").read_text()
    assert "compare strict" in progress and "compare default" in progress
    assert not re.search(r"starfx:\s+\d+%\|", progress), "no bar per variant"


def test_an_inline_variant_is_its_pipeline_with_its_overrides(compared_three):
    variants = {v["name"]: v for v in compared_three.json()["variants"]}
    assert variants["strict"]["overrides"] == ["highlights.max_elongation=1.05"]
    assert Path(variants["strict"]["pipeline"]).name == "default.yaml"
    assert (
        compared_three.manifest("strict")["nodes"]["highlights"]["params"]["max_elongation"] == 1.05
    )


def test_the_star_table_says_what_each_variant_made_of_each_light(compared_three):
    pair = compared_three.json()["pairs"]["demo"]
    rows = pair["stars"]
    assert len(rows) == 12
    lost = [row for row in rows if "rejected" in row["variants"]["strict"]]
    assert len(lost) == 3 and all(
        row["variants"]["strict"]["rejected"] == "elongated" for row in lost
    )
    assert all("luminance" in row["variants"]["default"] for row in rows)
    assert [row["variants"]["default"]["luminance"] for row in rows] == sorted(
        (row["variants"]["default"]["luminance"] for row in rows), reverse=True
    )
    assert pair["variants"]["default"]["difference"] is None, "the reference has no heat map"
    heat = pair["variants"]["star-filter"]["difference"]
    assert heat["largest"] > 0.1 and (compared_three.out / heat["path"]).is_file()
    assert (compared_three.out / pair["original"]).is_file()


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
    # The original and the results side by side (3), the flip/slide pair (2), the variant's
    # heat map (1), render's preview in each variant (2).
    assert len(links.images) == 8
    for target in links.images + [link for link in links.links if not link.startswith("#")]:
        path = (compared.out / target).resolve()
        assert path.is_file() and path.is_relative_to(compared.out.resolve()), target
        assert not path.is_relative_to(compared.cache.resolve()), target
    previews = {Path(src).name for src in links.images if src.startswith("previews/")}
    assert previews == {"original.png", "difference.png", "render.preview.png"}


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


@pytest.mark.slow
def test_zoom_and_pan_stay_in_sync_across_the_pairs_pictures(compared_three, tmp_path):
    seen = in_browser(compared_three.out / "compare.html", ZOOM_CHECK, tmp_path / "profile")
    assert seen["views"] == 1 + 3 + 1 + 2, "original, results, comparer, heat maps"
    assert len(set(seen["start"])) == 1
    zoomed, panned = seen["zoomed"], seen["panned"]
    assert len(set(zoomed)) == 1 and zoomed[0] != seen["start"][0], "every view zoomed alike"
    scale = float(zoomed[0].split()[0])
    assert scale > 1.5 and seen["level"] == f"{round(scale * 100)}%"
    assert len(set(panned)) == 1 and panned[0] != zoomed[0], "a drag pans every view alike"
    assert seen["split_after"] == seen["split_before"], "zoomed, a drag pans, not splits"
    assert set(seen["fitted"]) == {"1.0000 0.0000 0.0000"}


@pytest.mark.slow
def test_the_original_photo_can_be_flipped_in(compared_three, tmp_path):
    seen = in_browser(compared_three.out / "compare.html", ORIGINAL_CHECK, tmp_path / "profile")
    assert seen["names"] == ["default", "star-filter", "strict", "original"]
    assert seen["src"] == "previews/demo/original.png" and seen["tag"] == "original"
    assert seen["width"] == read_image(compared_three.out / "default" / "demo.png").pixels.shape[1]


@pytest.mark.slow
def test_heat_maps_and_the_star_table_render_for_three_variants(compared_three, tmp_path):
    page = compared_three.out / "compare.html"
    seen = in_browser(page, PAGE_CHECK, tmp_path / "profile")
    assert seen["heat_maps"] == seen["heat_loaded"] == 2
    assert seen["star_rows"] == 12 and seen["star_columns"] == 4
    assert seen["rejected_cells"] == ["none: elongated"] * 3
    screenshot = compared_three.out / "compare-three.png"  # kept beside the page, to look at
    chromium(
        f"--screenshot={screenshot}",
        "--window-size=1400,3200",
        page.as_uri(),
        profile=tmp_path / "profile",
    )
    pixels = read_image(screenshot).pixels[:, :, :3].astype(np.float64)
    assert pixels.shape[:2] == (3200, 1400) and pixels.std() > 20


def test_variant_names_are_the_file_stems_made_unique():
    names = [variant.name for variant in load_variants(["default", "default", "star-filter"], [])]
    assert names == ["default", "default-2", "star-filter"]


def test_compare_needs_two_pipelines(tmp_path):
    done = starfx("compare", "-p", "default", "-o", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 2 and "two or more pipelines" in done.stderr
    assert not (tmp_path / "out").exists(), "refused before any work"
