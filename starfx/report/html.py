"""``OUT/compare.html``: one self-contained page from a comparison (``compare.json``).

Everything the page shows is a relative link inside OUT (results, and previews copied there), its
style and script are inline, and it loads nothing from the network, so it opens from the file
system and can be moved or zipped with its folder.
"""

from __future__ import annotations

import json
from html import escape
from typing import Any
from urllib.parse import quote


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
<style>{_STYLE}</style>
</head>
<body>
<header>
<h1>{escape(title)}</h1>
<p class="lede">{len(pairs)} pair{"s" if len(pairs) != 1 else ""}, {len(names)} variants of the
pipeline, one shared cache. <b>{escape(comparison["reference"])}</b> is the reference the others
are measured against. Pairs: {navigation}</p>
{_variants_table(comparison)}
{_nodes_summary(comparison)}
</header>
<main>
{sections}
</main>
<script>{_SCRIPT}</script>
</body>
</html>
"""


def _variants_table(comparison: dict[str, Any]) -> str:
    rows = "".join(
        f"<tr><td><b>{escape(v['name'])}</b></td><td><code>{escape(v['pipeline'])}</code></td>"
        f'<td><a href="{_url(v["folder"] + "/run.json")}">{escape(v["folder"])}/run.json</a>'
        "</td></tr>"
        for v in comparison["variants"]
    )
    return (
        '<table class="variants"><tr><th>variant</th><th>pipeline</th><th>run summary</th></tr>'
        f"{rows}</table>"
    )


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
    shown = [(name, v) for name, v in variants.items() if v["display"]]
    return f"""<section class="pair" id="pair-{_attr(pair)}">
<h2>{escape(pair)}</h2>
{_stats_table(variants, comparison["reference"])}
<h3>Side by side</h3>
<div class="grid" style="grid-template-columns: repeat({len(variants)}, minmax(0, 1fr))">
{"".join(_result_figure(name, v) for name, v in variants.items())}
</div>
{_comparer(shown) if len(shown) >= 2 else ""}
<h3>What differs for this pair</h3>
{
        _differences_table(comparison, result["differing_nodes"])
        if result["differing_nodes"]
        else "<p>Nothing: every node has the same key in every variant.</p>"
    }
{_previews(result)}
<p class="links">Contact sheets of every node preview: {_sheet_links(variants)}</p>
</section>"""


def _stats_table(variants: dict[str, Any], reference: str) -> str:
    rows = []
    for name, v in variants.items():
        if name == reference:
            psnr = "reference"
        elif v["identical"]:
            psnr = "identical"
        elif v["psnr_db"] is None:
            psnr = "-"
        else:
            psnr = f"{v['psnr_db']:.1f} dB"
        status = (
            "ok"
            if v["status"] == "ok"
            else f'<span class="failed">failed: {escape(v["error"] or "")}</span>'
        )
        computed = len(v["computed"])
        nodes = computed + len(v["cached"])
        rows.append(
            f'<tr><td><b>{escape(name)}</b></td><td class="status">{status}</td>'
            f"<td>{v['highlights']}</td><td>{_number(v['luminance_mean'])}</td>"
            f"<td>{_number(v['luminance_max'])}</td><td>{psnr}</td>"
            f'<td title="{_attr(", ".join(v["computed"]))}">{computed} of {nodes}'
            f"{': ' + escape(', '.join(v['computed'])) if 0 < computed < nodes else ''}</td>"
            f"<td>{v['seconds']:.2f} s</td>"
            f'<td><a href="{_url(v["manifest"])}">manifest</a></td></tr>'
        )
    return (
        '<table class="stats"><tr><th>variant</th><th>status</th><th>highlights</th>'
        "<th>star luminance V<sub>S</sub> mean</th><th>max</th><th>PSNR vs reference</th>"
        "<th>nodes computed (rest from the cache)</th><th>time</th><th></th></tr>"
        f"{''.join(rows)}</table>"
    )


def _result_figure(name: str, variant: dict[str, Any]) -> str:
    if not variant["display"]:
        return (
            f'<figure><div class="missing">no result: {escape(variant["error"] or "failed")}'
            f"</div><figcaption>{escape(name)}</figcaption></figure>"
        )
    return _linked_figure(variant["display"], f"{name}: result", name)


def _linked_figure(path: str, alt: str, caption: str) -> str:
    """An image that opens at full size when clicked."""
    return (
        f'<figure><a href="{_url(path)}"><img src="{_url(path)}" alt="{_attr(alt)}"></a>'
        f"<figcaption>{escape(caption)}</figcaption></figure>"
    )


def _comparer(shown: list[tuple[str, dict[str, Any]]]) -> str:
    """Two results stacked: a slider uncovers the right one over the left, or Flip swaps."""

    def options(selected: int) -> str:
        return "".join(
            f'<option value="{_attr(_url(v["display"]))}"{" selected" if i == selected else ""}>'
            f"{escape(name)}</option>"
            for i, (name, v) in enumerate(shown)
        )

    (left_name, left), (right_name, right) = shown[0], shown[1]
    return f"""<h3>Flip or slide</h3>
<div class="comparer">
<div class="controls">
<label>left <select class="pick-left">{options(0)}</select></label>
<label>right <select class="pick-right">{options(1)}</select></label>
<input class="split" type="range" min="0" max="100" value="50" aria-label="split">
<button class="flip" type="button" title="or press F">Flip</button>
<label><input class="actual" type="checkbox"> 1:1 pixels</label>
<span class="hint">drag on the picture, or press F to flip</span>
</div>
<div class="viewport"><div class="stage" style="--split: 50%">
<img class="left" src="{_url(left["display"])}" alt="left: {_attr(left_name)}">
<img class="right" src="{_url(right["display"])}" alt="right: {_attr(right_name)}">
<div class="divider"></div>
<span class="tag tag-left">{escape(left_name)}</span>
<span class="tag tag-right">{escape(right_name)}</span>
</div></div>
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


_STYLE = """
:root { color-scheme: dark; --fg: #e6e6e6; --dim: #9a9aa2; --bg: #141417; --panel: #1e1e23;
  --line: #33333b; --accent: #ffb347; --shared: #5c8a5c; }
* { box-sizing: border-box; }
body { margin: 0; background: var(--bg); color: var(--fg);
  font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }
header, section { padding: 12px 24px; }
h1 { font-size: 22px; margin: 8px 0; }
h2 { font-size: 19px; margin: 20px 0 8px; }
h3 { font-size: 15px; margin: 18px 0 6px; color: var(--dim); text-transform: uppercase;
  letter-spacing: 0.05em; }
h4 { font-size: 14px; margin: 12px 0 4px; font-weight: 600; }
section.pair { border-top: 1px solid var(--line); }
.lede { color: var(--dim); max-width: 70em; }
a { color: var(--accent); }
code { font: 13px ui-monospace, Menlo, Consolas, monospace; }
table { border-collapse: collapse; margin: 6px 0; background: var(--panel); }
th, td { padding: 4px 10px; border-bottom: 1px solid var(--line); text-align: left;
  vertical-align: top; }
th { color: var(--dim); font-weight: 500; }
.badge { display: inline-block; padding: 0 8px; border-radius: 9px; font-size: 12px;
  color: #111; }
.badge.shared { background: var(--shared); }
.badge.differs { background: var(--accent); }
.grid { display: grid; gap: 8px; }
figure { margin: 0; background: var(--panel); }
figure img { display: block; width: 100%; height: auto; }
figcaption { padding: 3px 8px; color: var(--dim); font-size: 13px; }
.missing { padding: 40px 12px; color: var(--dim); text-align: center; }
.controls { display: flex; flex-wrap: wrap; gap: 14px; align-items: center; margin: 4px 0 8px; }
.controls .split { width: 260px; }
.controls button { background: var(--accent); color: #111; border: 0; border-radius: 4px;
  padding: 4px 14px; font-weight: 600; cursor: pointer; }
.hint { color: var(--dim); font-size: 13px; }
.viewport { overflow: auto; max-height: 90vh; background: #000; }
.stage { position: relative; user-select: none; cursor: ew-resize; touch-action: none; }
.stage img { display: block; width: 100%; height: auto; }
.stage img.right { position: absolute; inset: 0; clip-path: inset(0 0 0 var(--split)); }
.divider { position: absolute; top: 0; bottom: 0; left: var(--split); width: 2px;
  margin-left: -1px; background: var(--accent); pointer-events: none; }
.tag { position: absolute; top: 8px; padding: 2px 8px; background: rgba(0, 0, 0, 0.65);
  border-radius: 4px; font-size: 13px; pointer-events: none; }
.tag-left { left: 8px; }
.tag-right { right: 8px; }
.comparer.actual .stage { display: inline-block; width: auto; }
.comparer.actual .stage img.left { width: auto; max-width: none; }
.comparer.actual .stage img.right { width: 100%; height: 100%; }
.links { color: var(--dim); }
.stats td { white-space: nowrap; }
.stats td.status { white-space: normal; }
.failed { color: #ff8080; }
td.changed code { color: var(--accent); font-weight: 600; }
"""

_SCRIPT = """
document.querySelectorAll(".comparer").forEach((comparer) => {
  const stage = comparer.querySelector(".stage");
  const split = comparer.querySelector(".split");
  const images = { left: stage.querySelector("img.left"), right: stage.querySelector("img.right") };
  const tags = { left: stage.querySelector(".tag-left"), right: stage.querySelector(".tag-right") };
  const setSplit = (percent) => {
    split.value = percent;
    stage.style.setProperty("--split", percent + "%");
  };
  split.addEventListener("input", () => setSplit(split.value));
  for (const side of ["left", "right"]) {
    const pick = comparer.querySelector(".pick-" + side);
    pick.addEventListener("change", () => {
      images[side].src = pick.value;
      tags[side].textContent = pick.options[pick.selectedIndex].text;
    });
  }
  // Flip shows one result whole, then the other: the eye catches what changes.
  const flip = () => setSplit(Number(split.value) > 0 ? 0 : 100);
  comparer.querySelector(".flip").addEventListener("click", flip);
  comparer.querySelector(".actual").addEventListener("change", (event) => {
    comparer.classList.toggle("actual", event.target.checked);
  });
  const follow = (event) => {
    const box = stage.getBoundingClientRect();
    setSplit(Math.round(Math.min(1, Math.max(0, (event.clientX - box.left) / box.width)) * 100));
  };
  stage.addEventListener("pointerdown", (event) => {
    stage.setPointerCapture(event.pointerId);
    follow(event);
  });
  stage.addEventListener("pointermove", (event) => { if (event.buttons & 1) follow(event); });
  comparer.addEventListener("pointerenter", () => { document.activeComparer = flip; });
  if (!document.activeComparer) document.activeComparer = flip;
});
document.addEventListener("keydown", (event) => {
  const typing = ["INPUT", "SELECT", "TEXTAREA"].includes(event.target.tagName);
  if (!typing && event.key.toLowerCase() === "f" && document.activeComparer) {
    document.activeComparer();
  }
});
"""
