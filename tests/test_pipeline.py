"""Pipelines: shipped defaults, extends, overrides, and every kind of validation error."""

from pathlib import Path

import pytest
from conftest import PAPER_NODES

from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.graph.registry import implementation
from starfx.errors import ConfigError


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def test_default_pipeline_has_the_papers_eight_nodes_in_data_flow_order():
    pipeline = load_pipeline("default")
    assert sorted(pipeline.nodes) == sorted(PAPER_NODES)
    order = list(pipeline.nodes)
    for node in pipeline.nodes.values():
        for source in node.inputs.values():
            if source in pipeline.nodes:
                assert order.index(source) < order.index(node.name)
    calibration = pipeline.nodes["calibration"].params
    assert (calibration["ratio"], calibration["cross_x_fraction"]) == (0.8, 0.15)
    assert calibration["cross_y_fraction"] == 0.01
    highlights = load_pipeline("paper").nodes["highlights"].params
    assert (highlights["max_aspect"], highlights["max_radius_fraction"]) == (1.5, 0.03)
    weights = pipeline.nodes["luminance"].params["color_weights"]
    assert weights == {"red": 0.3, "yellow": 1.0, "green": 0.4, "others": 0.2}


def test_extends_overrides_only_what_it_names(tmp_path: Path):
    variant = _write(
        tmp_path, "variant.yaml", "extends: default\nnodes:\n  render:\n    params: {strength: 3}\n"
    )
    pipeline = load_pipeline(variant)
    base = load_pipeline("default")
    assert pipeline.nodes["render"].params["strength"] == 3.0
    assert isinstance(pipeline.nodes["render"].params["strength"], float)
    assert pipeline.nodes["render"].params["texture"] == base.nodes["render"].params["texture"]
    assert pipeline.nodes["features"] == base.nodes["features"]


def test_extends_a_relative_path(tmp_path: Path):
    _write(tmp_path, "a.yaml", "extends: default\nnodes:\n  render:\n    params: {strength: 2}\n")
    (tmp_path / "sub").mkdir()
    child = _write(tmp_path / "sub", "b.yaml", "extends: ../a.yaml\nnodes: {}\n")
    assert load_pipeline(child).nodes["render"].params["strength"] == 2.0


def test_set_overrides_params_and_impl():
    pipeline = load_pipeline("default", ["render.strength=2.5", "features.impl=orb"])
    assert pipeline.nodes["render"].params["strength"] == 2.5


def test_yaml_object_tags_are_refused(tmp_path: Path):
    path = _write(tmp_path, "evil.yaml", "nodes: !!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(ConfigError, match="evil.yaml:1"):
        load_pipeline(path)


@pytest.mark.parametrize(
    "text, words",
    [
        ("nodes:\n  x: [unclosed\n", r"bad.yaml:\d+: invalid YAML"),
        (
            "nodes:\n  features:\n    stage: nosuch\n    impl: orb\n",
            r"bad.yaml:2: .*unknown stage 'nosuch'",
        ),
        ("nodes:\n  features:\n    impl: sift9\n", r"bad.yaml:2: .*unknown implementation 'sift9'"),
        (
            "extends: default\nnodes:\n  render:\n    params:\n      strenght: 2\n",
            r"bad.yaml:5: .*unknown param 'strenght'",
        ),
        (
            "extends: default\nnodes:\n  render:\n    params:\n      strength: loud\n",
            r"bad.yaml:5: param render.strength must be a number, got 'loud'",
        ),
        (
            "extends: default\nnodes:\n  luminance:\n    params:\n      hue_classes: [[red, 0]]\n",
            r"bad.yaml:5: param luminance.hue_classes\[0\] must be a list of 3",
        ),
        (
            "extends: default\nnodes:\n  color:\n    inputs: [base]\n",
            r"bad.yaml:3: node 'color': missing input 'highlights'",
        ),
        (
            "extends: default\nnodes:\n  color:\n    inputs: {base: base, highlights: nowhere}\n",
            r"bad.yaml:3: node 'color': input 'highlights' names no node 'nowhere'",
        ),
        (
            "extends: default\nnodes:\n  color:\n    inputs: {base: base, highlights: features}\n",
            r"needs a highlights node, but 'features' is a features node",
        ),
        (
            "extends: default\nnodes:\n  render:\n    params: {texture: no-such-star}\n",
            r"bad.yaml:4: texture 'no-such-star': no such file",
        ),
        ("extends: nowhere-pipeline\n", r"pipeline 'nowhere-pipeline': no such file"),
        ("nodes:\n  features:\n    impl: orb\n    colour: red\n", r"bad.yaml:4: .*unknown field"),
        ("nodes:\n  a: 1\n  a: 2\n", r"bad.yaml:3: duplicate key 'a'"),
    ],
)
def test_invalid_pipelines_fail_before_work_with_a_located_one_line_error(
    tmp_path: Path, text, words
):
    path = _write(tmp_path, "bad.yaml", text)
    with pytest.raises(ConfigError, match=words) as raised:
        load_pipeline(path)
    assert "\n" not in str(raised.value)


@implementation("echo", "same", outputs={"records": "table"})
def _echo(echo, *, note: str = ""):
    """A test stage fed by its own kind, so two nodes can feed each other."""
    return {"records": echo["records"]}


def test_a_cycle_is_named_with_its_line(tmp_path: Path):
    text = (
        "nodes:\n"
        "  first: {stage: echo, impl: same, inputs: {echo: second}}\n"
        "  second: {stage: echo, impl: same, inputs: {echo: first}}\n"
    )
    with pytest.raises(
        ConfigError, match=r"loop.yaml:2: the graph has a cycle through nodes first, second"
    ):
        load_pipeline(_write(tmp_path, "loop.yaml", text))


def test_extends_loop_is_refused(tmp_path: Path):
    with pytest.raises(ConfigError, match="'extends' loops back"):
        load_pipeline(_write(tmp_path, "self.yaml", "extends: self.yaml\n"))


@pytest.mark.parametrize(
    "override, words",
    [
        ("render.strength", "expected NODE.PARAM=VALUE"),
        ("nosuchnode.x=1", "no node 'nosuchnode'"),
        ("render.strength=[1,", "value is not YAML"),
        ("render.size_fraction=big", "must be a number"),
        ("features.impl=sift9", "unknown implementation 'sift9'"),
    ],
)
def test_bad_overrides_name_the_flag(override, words):
    with pytest.raises(ConfigError, match=words) as raised:
        load_pipeline("default", [override])
    assert override.split("=")[0] in str(raised.value)


def test_an_impl_swapped_by_set_or_by_a_file_takes_the_inputs_the_new_impl_takes(tmp_path):
    white = load_pipeline("default", ["color.impl=white"])
    assert white.nodes["color"].inputs == {"highlights": "highlights"}
    assert white.for_lone_shot().nodes["color"].inputs == {"highlights": "highlights"}
    back = load_pipeline("default", ["color.impl=white", "color.impl=paper"])
    assert back.nodes["color"].inputs == {"base": "base", "highlights": "highlights"}
    (tmp_path / "white.yaml").write_text("extends: default\nnodes:\n  color: {impl: white}\n")
    assert load_pipeline(tmp_path / "white.yaml").nodes["color"].inputs == {
        "highlights": "highlights"
    }


def test_a_set_with_lone_applies_to_the_lone_shot_variant_only():
    pipeline = load_pipeline("default", ["lone.highlights.min_probability=0.5"])
    assert pipeline.for_lone_shot().nodes["highlights"].params["min_probability"] == 0.5
    assert "min_probability" not in pipeline.nodes["highlights"].params
    with pytest.raises(ConfigError, match=r"^--set lone.highlights.bogus=1: .*unknown param"):
        load_pipeline("default", ["lone.highlights.bogus=1"])


def test_a_set_of_a_param_only_the_lone_shots_impl_takes_names_the_lone_set():
    hint = r"lone shots' highlights/light-sources, not of highlights/lights: --set lone\.highlights"
    with pytest.raises(ConfigError, match=r"^--set highlights.min_probability=0.1: .*" + hint):
        load_pipeline("default", ["highlights.min_probability=0.1"])
    # Where the pair's impl takes it too, it is the pair's; a param no impl takes is unknown.
    chosen = load_pipeline(
        "default", ["highlights.impl=light-sources", "highlights.min_probability=0.1"]
    )
    assert chosen.nodes["highlights"].params["min_probability"] == 0.1
    with pytest.raises(ConfigError, match=r"unknown param 'bogus' for highlights/lights"):
        load_pipeline("default", ["highlights.bogus=1"])
