"""``OUT/compare.html``: one self-contained page from a comparison (``compare.json``).

Everything the page shows is a relative link inside OUT (results, and previews copied there), its
style and script are inline, and it loads nothing from the network, so it opens from the file
system and can be moved or zipped with its folder.
"""

from __future__ import annotations

import json
from functools import cache
from html import escape
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import quote

from starfx.report.ranking import psnr_text, ranked, variant_totals

ORIGINAL = "original"  # the base photo, as a picture to flip the results against


@cache
def _asset(name: str) -> str:
    """The page's style or script, from ``starfx/report/assets/``."""
    return files("starfx.report").joinpath("assets", name).read_text(encoding="utf-8")


def compare_page(comparison: dict[str, Any]) -> str:
    names = [variant["name"] for variant in comparison["variants"]]
    title = "starfx compare: " + " vs ".join(names)
    pairs = comparison["pairs"]
    sections = "\n".join(_pair_section(pair, result, comparison) for pair, result in pairs.items())
    navigation = " ".join(f'<a href="#pair-{_attr(pair)}">{escape(pair)}</a>' for pair in pairs)
    return f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{escape(title)}</title>
<style>{_asset("compare.css")}</style>
</head>
<body>
<header>
<h1>{escape(title)}</h1>
<p class="lede">{len(pairs)} pair{"s" if len(pairs) != 1 else ""}, {len(names)} variants of the
pipeline, one shared cache; what each changes is against <b>{escape(comparison["reference"])}</b>.
Pairs: {navigation}</p>
{_variants_table(comparison)}
<details class="engineering"><summary>engineering: the nodes the variants share, and why the
others differ</summary>
{_nodes_summary(comparison)}
</details>
</header>
<main>
{sections}
</main>
<script>{_asset("compare.js")}</script>
</body>
</html>
"""


def _variants_table(comparison: dict[str, Any]) -> str:
    """The variants, in the order of the comparison's rank: what each changes, its stars, the
    pairs it rendered (PSNR only when ranked by it), its pipeline and run summary."""
    figures = variant_totals(comparison)
    by_psnr = comparison.get("rank") == "psnr"
    variants = {variant["name"]: variant for variant in comparison["variants"]}
    rows = []
    for name in ranked(comparison, figures):
        v, shown = variants[name], figures[name]
        psnr = f"<td>{psnr_text(name, shown, comparison['reference'])}</td>" if by_psnr else ""
        rows.append(
            f'<tr><td><b>{escape(name)}</b></td><td class="changes">{_changes(v, comparison)}</td>'
            f"<td>{shown['stars']}</td><td>{shown['ok']} of {shown['pairs']}</td>{psnr}"
            f"<td><code>{escape(Path(v['pipeline']).name)}</code></td>"
            f'<td><a href="{_url(v["folder"] + "/run.json")}">{escape(v["folder"])}/run.json</a>'
            "</td></tr>"
        )
    psnr_head = "<th>PSNR vs reference</th>" if by_psnr else ""
    return (
        '<table class="variants"><tr><th>variant</th><th>what it changes</th><th>stars</th>'
        f"<th>pairs rendered</th>{psnr_head}<th>pipeline</th><th>run summary</th></tr>"
        f"{''.join(rows)}</table>"
    )


def _changes(variant: dict[str, Any], comparison: dict[str, Any]) -> str:
    if variant["name"] == comparison["reference"]:
        return '<span class="dim">the reference</span>'
    changes = variant.get("changes", [])
    return " ".join(f"<code>{escape(c)}</code>" for c in changes) or "nothing"


def _nodes_summary(comparison: dict[str, Any]) -> str:
    nodes = comparison["nodes"]
    shared = [name for name, node in nodes.items() if node["key"] == "shared"]
    differing = [
        f"<b>{escape(name)}</b> ({escape('; '.join(node['why']))})"
        for name, node in nodes.items()
        if node["key"] == "differs"
    ]
    return (
        '<p><span class="badge shared">shared</span> computed once for all variants: '
        f"{escape(', '.join(shared) or 'none')}</p>"
        '<p><span class="badge differs">differs</span> '
        f"{', '.join(differing) or 'none: the variants compute the same results'}</p>"
    )


def _differences_table(comparison: dict[str, Any], node_names: list[str]) -> str:
    """Each differing node: why, and every differing param's value in each variant."""
    names = [variant["name"] for variant in comparison["variants"]]
    head = "".join(f"<th>{escape(name)}</th>" for name in names)
    rows = []
    for node_name in node_names:
        node = comparison["nodes"][node_name]
        impl_differs = len(set(node["impl"].values())) > 1
        values = {**({"impl": node["impl"]} if impl_differs else {}), **node["param_values"]}
        values = values or {"impl": node["impl"]}  # changed only upstream: name what runs
        span = f' rowspan="{len(values)}"' if len(values) > 1 else ""
        first = (
            f"<td{span}><b>{escape(node_name)}</b></td>"
            f"<td{span}>{escape('; '.join(node['why']))}</td>"
        )
        for param, by_variant in values.items():
            cells = "".join(
                _value_cell(by_variant.get(name, "-"), by_variant.get(names[0], "-"))
                for name in names
            )
            rows.append(f"<tr>{first}<td><code>{escape(param)}</code></td>{cells}</tr>")
            first = ""
    return (
        '<table class="differences"><tr><th>node</th><th>why its key differs</th>'
        f"<th>param</th>{head}</tr>{''.join(rows)}</table>"
    )


def _value_cell(value: Any, reference: Any) -> str:
    """A param's value; marked when it is not the reference variant's."""
    marked = ' class="changed"' if value != reference else ""
    return f"<td{marked}><code>{escape(_shown(value))}</code></td>"


def _pair_section(pair: str, result: dict[str, Any], comparison: dict[str, Any]) -> str:
    variants = result["variants"]
    reference = comparison["reference"]
    shown = [(name, v["display"]) for name, v in variants.items() if v["display"]]
    if result.get("original"):
        shown.append((ORIGINAL, result["original"]))
    size = result.get("size")
    figures = [(name, _result_figure(pair, name, v, size)) for name, v in variants.items()]
    if result.get("original"):
        before = _view_figure(pair, result["original"], "the photo", "before", size)
        figures.insert(0, ("before", before))
    differences = [
        _view_figure(
            pair,
            v["difference"]["path"],
            f"{name}: difference from {reference}",
            f"{name} against {reference}: black unchanged, white a change of"
            f" {v['difference']['largest']:.3g} of full scale",
            size,
        )
        for name, v in variants.items()
        if v.get("difference")
    ]
    return f"""<section class="pair" id="pair-{_attr(pair)}">
<h2>{escape(pair)}</h2>
{_overrides_note(result.get("overrides"))}
{_stats_table(variants, reference, comparison.get("rank") == "psnr")}
{_viewer(pair, figures)}
{_comparer(pair, shown) if len(shown) >= 2 else ""}
{_differences_grid(differences)}
<details class="engineering"><summary>engineering: each light's star in each variant, the
nodes that differ, their previews</summary>
{_star_table(result.get("stars", []), list(variants), reference)}
<h3>What differs for this pair</h3>
{
        _differences_table(comparison, result["differing_nodes"])
        if result["differing_nodes"]
        else "<p>Nothing: every node has the same key in every variant.</p>"
    }
{_previews(result)}
</details>
<p class="links">Contact sheets (before and after, every node preview): {_sheet_links(variants)}</p>
</section>"""


def _viewer(pair: str, figures: list[tuple[str, str]]) -> str:
    """The photo and every variant's result, large: side by side, or one at a time (the
    buttons, or keys 1 to 9 and the arrows, pick which); they zoom together."""
    picks = "".join(
        f'<button class="pick{" active" if i == 0 else ""}" type="button" data-index="{i}">'
        f"<kbd>{i + 1}</kbd> {escape(label)}</button>"
        for i, (label, _) in enumerate(figures)
    )
    frames = "".join(
        f'<div class="frame{" active" if i == 0 else ""}" data-index="{i}">{figure}</div>'
        for i, (_, figure) in enumerate(figures)
    )
    columns = min(2, len(figures))
    return f"""<div class="viewer" data-group="{_attr(pair)}" data-mode="side">
<div class="viewerbar">
<button class="mode mode-side active" type="button" data-mode="side">side by side</button>
<button class="mode mode-one" type="button" data-mode="one">one at a time</button>
<span class="picks">{picks}</span>
{_zoombar(pair)}
</div>
<div class="frames" style="--columns: {columns}">{frames}</div>
</div>"""


def _overrides_note(notice: str | None) -> str:
    """A pair's overrides file decides for every variant: said above its results."""
    if not notice:
        return ""
    return f'<p class="overrides">Every variant: {escape(notice)}.</p>'


def _stats_table(variants: dict[str, Any], reference: str, by_psnr: bool) -> str:
    """Per variant: its stars and status (PSNR only when ranked by it); the engineering
    figures (highlights, V_S, the nodes computed, time) folded away below."""
    rows, details = [], []
    for name, v in variants.items():
        status = (
            "ok"
            if v["status"] == "ok"
            else f'<span class="failed">failed: {escape(v["error"] or "")}</span>'
        )
        psnr = f"<td>{_psnr(name, v, reference)}</td>" if by_psnr else ""
        rows.append(
            f"<tr><td><b>{escape(name)}</b></td><td>{v['stars']}</td>{psnr}"
            f'<td class="status">{status}</td></tr>'
        )
        computed = len(v["computed"])
        nodes = computed + len(v["cached"])
        details.append(
            f"<tr><td><b>{escape(name)}</b></td>"
            f"<td>{v['highlights']}</td><td>{_number(v['luminance_mean'])}</td>"
            f"<td>{_number(v['luminance_max'])}</td>"
            f'<td title="{_attr(", ".join(v["computed"]))}">{computed} of {nodes}'
            f"{': ' + escape(', '.join(v['computed'])) if 0 < computed < nodes else ''}</td>"
            f"<td>{v['seconds']:.2f} s</td>"
            f'<td><a href="{_url(v["manifest"])}">manifest</a></td></tr>'
        )
    psnr_head = "<th>PSNR vs reference</th>" if by_psnr else ""
    return (
        f'<table class="stats"><tr><th>variant</th><th>stars</th>{psnr_head}<th>status</th></tr>'
        f"{''.join(rows)}</table>"
        '<details class="engineering"><summary>engineering figures</summary>'
        '<table class="figures"><tr><th>variant</th><th>highlights</th>'
        "<th>star luminance V<sub>S</sub> mean</th><th>max</th>"
        "<th>nodes computed (rest from the cache)</th><th>time</th><th></th></tr>"
        f"{''.join(details)}</table></details>"
    )


def _psnr(name: str, v: dict[str, Any], reference: str) -> str:
    if name == reference:
        return "reference"
    if v["identical"]:
        return "identical"
    return "-" if v["psnr_db"] is None else f"{v['psnr_db']:.1f} dB"


def _result_figure(
    pair: str, name: str, variant: dict[str, Any], size: list[int] | None = None
) -> str:
    if not variant["display"]:
        return (
            f'<figure><div class="missing">no result: {escape(variant["error"] or "failed")}'
            f"</div><figcaption>{escape(name)}</figcaption></figure>"
        )
    return _view_figure(pair, variant["display"], f"{name}: result", name, size)


def _view_figure(
    pair: str, path: str, alt: str, caption: str, size: list[int] | None = None
) -> str:
    """A picture in a view that zooms and pans with every other view of the pair, fitted to
    the window (the shape of the results, ``size``), and a link to it at full size."""
    shape = f' style="--aspect: {size[0] / max(1, size[1]):.5f}"' if size else ""
    return (
        f'<figure><div class="view" data-group="{_attr(pair)}"{shape}><div class="zoom">'
        f'<img src="{_url(path)}" alt="{_attr(alt)}"></div></div>'
        f'<figcaption>{escape(caption)}<a href="{_url(path)}">full size</a></figcaption></figure>'
    )


def _zoombar(pair: str) -> str:
    return (
        f'<div class="zoombar" data-group="{_attr(pair)}">zoom'
        '<button class="zoom-out" type="button">&minus;</button>'
        '<button class="zoom-in" type="button">+</button>'
        '<button class="zoom-fit" type="button">fit</button>'
        '<button class="zoom-actual" type="button">1:1</button>'
        '<span class="zoom-level">100%</span>'
        '<span class="hint">click or wheel to zoom into a spot, drag to pan, click again to'
        " fit: every picture of the pair follows</span></div>"
    )


def _differences_grid(figures: list[str]) -> str:
    if not figures:
        return ""
    return (
        "<h3>Where each variant differs from the reference</h3>"
        f'<div class="grid" style="grid-template-columns: repeat({len(figures)},'
        f' minmax(0, 1fr))">{"".join(figures)}</div>'
    )


def _star_table(rows: list[dict[str, Any]], names: list[str], reference: str) -> str:
    """Each light some variant starred: its star in every variant, or why it has none."""
    if not rows:
        return ""
    head = "".join(f"<th>{escape(name)}</th>" for name in names)
    body = []
    for row in rows:
        cells = []
        for name in names:
            cell = row["variants"].get(name, {"missing": True})
            classes = []
            if "luminance" not in cell:
                classes.append("rejected")
            if cell != row["variants"].get(reference):
                classes.append("changed")
            shown = f' class="{" ".join(classes)}"' if classes else ""
            cells.append(f"<td{shown}>{escape(_star_cell(cell))}</td>")
        body.append(f"<tr><td>{row['x']:.0f}, {row['y']:.0f}</td>{''.join(cells)}</tr>")
    return (
        f"<h3>Stars ({len(rows)} lights starred by some variant)</h3>"
        f'<table class="stars"><tr><th>light at x, y (px)</th>{head}</tr>{"".join(body)}</table>'
    )


def _star_cell(cell: dict[str, Any]) -> str:
    if "luminance" in cell:
        depth = "no depth" if cell["disparity"] is None else f"d {cell['disparity']:.1f} px"
        return f"V_S {cell['luminance']:.3g} · {cell['color_class']} · {depth}"
    if "rejected" in cell:
        return f"none: {cell['rejected']}"
    return "none: no region there"


def _linked_figure(path: str, alt: str, caption: str) -> str:
    """An image that opens at full size when clicked."""
    return (
        f'<figure><a href="{_url(path)}"><img src="{_url(path)}" alt="{_attr(alt)}"></a>'
        f"<figcaption>{escape(caption)}</figcaption></figure>"
    )


def _comparer(pair: str, shown: list[tuple[str, str]]) -> str:
    """Two pictures stacked (results, or the original photo): a slider uncovers the right one
    over the left, or Flip swaps; it zooms and pans with the pair's other views."""

    def options(selected: int) -> str:
        return "".join(
            f'<option value="{_attr(_url(path))}"{" selected" if i == selected else ""}>'
            f"{escape(name)}</option>"
            for i, (name, path) in enumerate(shown)
        )

    (left_name, left), (right_name, right) = shown[0], shown[1]
    return f"""<h3>Flip or slide</h3>
<div class="comparer">
<div class="controls">
<label>left <select class="pick-left">{options(0)}</select></label>
<label>right <select class="pick-right">{options(1)}</select></label>
<input class="split" type="range" min="0" max="100" value="50" aria-label="split">
<button class="flip" type="button" title="or press F">Flip</button>
<span class="hint">drag on the picture, or press F to flip; pick {ORIGINAL} to see the photo</span>
</div>
<div class="view" data-group="{_attr(pair)}"><div class="zoom stage" style="--split: 50%">
<img class="left" src="{_url(left)}" alt="left: {_attr(left_name)}">
<img class="right" src="{_url(right)}" alt="right: {_attr(right_name)}">
<div class="divider"></div>
</div>
<span class="tag tag-left">{escape(left_name)}</span>
<span class="tag tag-right">{escape(right_name)}</span>
</div>
</div>"""


def _previews(result: dict[str, Any]) -> str:
    """Every differing node's previews, the variants side by side, one row per preview."""
    variants = result["variants"]
    blocks = []
    for node in result["differing_nodes"]:
        artifacts = list(
            dict.fromkeys(
                preview["artifact"]
                for v in variants.values()
                for preview in v["previews"].get(node, [])
            )
        )
        for artifact in artifacts:
            figures, caption = [], artifact
            for name, v in variants.items():
                found = [p for p in v["previews"].get(node, []) if p["artifact"] == artifact]
                if found:
                    caption = found[0]["caption"]
                    figures.append(_linked_figure(found[0]["path"], f"{name}: {caption}", name))
                else:
                    figures.append(
                        f'<figure><div class="missing">not in {escape(name)}</div>'
                        f"<figcaption>{escape(name)}</figcaption></figure>"
                    )
            blocks.append(
                f"<h4>{escape(caption)}</h4>"
                f'<div class="grid previews" style="grid-template-columns:'
                f' repeat({len(variants)}, minmax(0, 560px))">{"".join(figures)}</div>'
            )
    if not blocks:
        return ""
    return "<h3>Previews of the nodes that differ</h3>" + "\n".join(blocks)


def _sheet_links(variants: dict[str, Any]) -> str:
    links = [
        f'<a href="{_url(v["sheet"])}">{escape(name)}</a>'
        for name, v in variants.items()
        if v["sheet"]
    ]
    return ", ".join(links) or "none"


def _shown(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


def _url(relative_path: str) -> str:
    return escape(quote(relative_path), quote=True)


def _attr(text: str) -> str:
    return escape(text, quote=True)
