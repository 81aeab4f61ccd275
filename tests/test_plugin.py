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

from starfx.engine.imageio import read_image

PLUGIN_SOURCE = textwrap.dedent(
    '''
    """An example starfx plugin: a render that marks each highlight with a white square."""

    import numpy as np

    from starfx.engine.registry import implementation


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

    _install_plugin(site, PLUGIN_SOURCE.replace("white square", "white box"))  # a code edit
    second = run_starfx(
        "--quiet", "-p", str(pipeline), str(pairs), out=tmp_path / "b", cache=cache, env=env
    )
    assert [node for node, cached in second.cached().items() if not cached] == ["render"]
    keys = [
        json.loads((tmp_path / d / "demo.json").read_text())["nodes"]["render"]["key"] for d in "ab"
    ]
    assert keys[0] != keys[1]


def test_without_the_plugin_the_pipeline_is_refused(tmp_path: Path):
    pipeline = tmp_path / "squares.yaml"
    pipeline.write_text("extends: default\nnodes:\n  render:\n    impl: squares\n")
    run = run_starfx("-p", str(pipeline), out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 2 and "unknown implementation 'squares'" in run.stderr
