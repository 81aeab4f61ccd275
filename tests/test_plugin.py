"""Third-party stages through the ``starfx.stages`` entry-point group, and code-change keys.

The example plugin is a real distribution on sys.path (a module plus its .dist-info with an
entry_points.txt), found by importlib.metadata exactly as an installed package would be.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
from conftest import copy_demo_pair, run_starfx

from starfx.engine.graph import codeversion
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.planning import plan_pair
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache

PLUGIN_SOURCE = textwrap.dedent(
    '''
    """An example starfx plugin: a render that marks each highlight with a white square."""

    import numpy as np

    from starfx.engine.graph.registry import implementation


    @implementation("render", "squares", outputs={"image": "image"})
    def squares(base, highlights, *, half_size_px: int = 4):
        image, half = base.copy(), half_size_px
        for record in highlights["records"]:
            x, y = round(record["x"]), round(record["y"])
            image[y - half : y + half + 1, x - half : x + half + 1] = np.iinfo(image.dtype).max
        return {"image": image}
    '''
)


def _install_plugin(site: Path, source: str) -> None:
    (site / "starfx_example_plugin.py").write_text(source)
    info = site / "starfx_example_plugin-0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: starfx-example-plugin\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text("[starfx.stages]\nexample = starfx_example_plugin\n")


def test_a_plugin_stage_runs_and_its_code_is_part_of_the_key(demo_run, tmp_path: Path):
    site = tmp_path / "site"
    site.mkdir()
    _install_plugin(site, PLUGIN_SOURCE)
    pipeline = tmp_path / "squares.yaml"
    pipeline.write_text(
        "extends: default\n"
        "nodes:\n"
        "  render:\n"
        "    impl: squares\n"
        "    inputs: [base, highlights]\n"
        "    params: {half_size_px: 3}\n"
    )
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "demo")
    env = {"PYTHONPATH": str(site)}
    cache = demo_run.out.parent / "cache"
    first = run_starfx(
        "--quiet", "-p", str(pipeline), str(pairs), out=tmp_path / "a", cache=cache, env=env
    )
    assert first.returncode == 0, first.stderr
    assert not first.cached()["render"] and first.cached()["highlights"]
    rendered = read_image(tmp_path / "a" / "demo.png").pixels
    for record in first.manifest()["highlights"]:
        x, y = round(record["x"]), round(record["y"])
        assert np.all(rendered[y - 3 : y + 4, x - 3 : x + 4] == 255)

    _install_plugin(site, PLUGIN_SOURCE.replace("white square", "white box"))  # docstring only
    same = run_starfx(
        "--quiet", "-p", str(pipeline), str(pairs), out=tmp_path / "b", cache=cache, env=env
    )
    # Same keys: every entry is found; the render runs again only for the new folder's result
    # file (the cache does not keep the result's image), and says so.
    assert same.manifest()["nodes"]["render"]["key"] == first.manifest()["nodes"]["render"]["key"]
    assert [node for node, cached in same.cached().items() if not cached] == ["render"]
    assert "rebuilt" in same.manifest()["nodes"]["render"]

    _install_plugin(
        site,
        PLUGIN_SOURCE.replace(
            "half = base.copy(), half_size_px", "half = base.copy(), int(half_size_px)"
        ),
    )
    second = run_starfx(
        "--quiet", "-p", str(pipeline), str(pairs), out=tmp_path / "c", cache=cache, env=env
    )
    assert [node for node, cached in second.cached().items() if not cached] == ["render"]
    keys = [
        json.loads((tmp_path / d / "demo.json").read_text())["nodes"]["render"]["key"] for d in "ac"
    ]
    assert keys[0] != keys[1]


DEEP_PLUGIN = {
    "__init__.py": """
        \"\"\"A plugin package: its stage uses a module that uses another.\"\"\"
        from starfx.engine.graph.registry import implementation

        from . import marks


        @implementation("render", "marks", outputs={"image": "image"})
        def render_marks(base, highlights, *, half_size_px: int = 2):
            return {"image": marks.marked(base, highlights["records"], half_size_px)}
        """,
    "marks.py": """
        from .levels import brightest


        def marked(base, records, half):
            image = base.copy()
            for record in records:
                x, y = round(record["x"]), round(record["y"])
                image[y - half : y + half + 1, x - half : x + half + 1] = brightest(image)
            return image
        """,
    "levels.py": """
        import numpy as np


        def brightest(image):
            \"\"\"Full scale of the image's type.\"\"\"
            return np.iinfo(image.dtype).max  # white
        """,
}


def _install_package(site: Path, files: dict[str, str]) -> None:
    package = site / "starfx_deep_plugin"
    package.mkdir(exist_ok=True)
    for name, source in files.items():
        (package / name).write_text(textwrap.dedent(source))
    info = site / "starfx_deep_plugin-0.1.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: starfx-deep-plugin\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text("[starfx.stages]\ndeep = starfx_deep_plugin\n")


def test_an_edit_two_imports_away_invalidates_the_node_and_a_docstring_edit_does_not(
    demo_run, tmp_path: Path
):
    site = tmp_path / "site"
    site.mkdir()
    _install_package(site, DEEP_PLUGIN)
    pipeline = tmp_path / "marks.yaml"
    pipeline.write_text(
        "extends: default\nnodes:\n  render:\n    impl: marks\n    inputs: [base, highlights]\n"
    )
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "demo")
    env = {"PYTHONPATH": str(site)}
    cache = demo_run.out.parent / "cache"

    def run(out: str):
        done = run_starfx(
            "--quiet", "-p", str(pipeline), str(pairs), out=tmp_path / out, cache=cache, env=env
        )
        assert done.returncode == 0, done.stderr
        return [node for node, cached in done.cached().items() if not cached]

    assert run("a") == ["render"]
    levels = DEEP_PLUGIN["levels.py"]
    _install_package(
        site,
        {
            "levels.py": levels.replace("of the image's type", "of its type").replace(
                "# white", "# full"
            )
        },
    )
    assert run("a") == [], "docstring and comment edits keep the cache"
    _install_package(site, {"levels.py": levels.replace(".max", ".max - 1")})
    dry = run_starfx(
        "-n", "--json", "-p", str(pipeline), str(pairs), out=tmp_path / "a", cache=cache, env=env
    )
    assert dry.returncode == 0, dry.stderr
    verdicts = json.loads(dry.stdout)["pairs"][0]["nodes"]
    assert [n for n, v in verdicts.items() if v["verdict"] == "would compute"] == ["render"]
    assert verdicts["render"]["reasons"][0].startswith("code of the render/marks module")
    assert run("c") == ["render"], "a code edit two imports away recomputes the node"
    marked = read_image(tmp_path / "c" / "demo.png").pixels
    record = json.loads((tmp_path / "c" / "demo.json").read_text())["highlights"][0]
    assert np.all(marked[round(record["y"]), round(record["x"])] == 254)


def test_without_the_plugin_the_pipeline_is_refused(tmp_path: Path):
    pipeline = tmp_path / "squares.yaml"
    pipeline.write_text("extends: default\nnodes:\n  render:\n    impl: squares\n")
    run = run_starfx("-p", str(pipeline), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 2 and "unknown implementation 'squares'" in run.stderr


def test_a_changed_library_version_changes_the_keys_of_the_nodes_it_computes(
    demo_run, tmp_path: Path, monkeypatch
):
    pairs = copy_demo_pair(demo_run, tmp_path / "pairs", "demo")
    pair = discover_pairs([pairs]).pairs[0]
    pipeline = load_pipeline("default")
    cache = Cache(tmp_path / "cache")
    before = plan_pair(pair, pipeline, cache).keys
    assert "opencv-contrib-python-headless" in pipeline.nodes["disparity"].implementation.libraries

    real_version = codeversion._distribution_version
    monkeypatch.setattr(
        codeversion,
        "_distribution_version",
        lambda name: "99.0" if name.startswith("opencv") else real_version(name),
    )
    codeversion.library_versions.cache_clear()
    try:
        after = plan_pair(pair, pipeline, cache).keys
    finally:
        codeversion.library_versions.cache_clear()
    uses_opencv = {
        name
        for name, node in pipeline.nodes.items()
        if node.implementation.libraries.get("opencv-contrib-python-headless") == "99.0"
    }
    assert {"features", "disparity", "render"} <= uses_opencv
    for name in pipeline.nodes:
        assert (before[name] != after[name]) == (name in uses_opencv), name
