"""The command line as a new user meets it: help, suggestions, JSON, pipes and --set."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_starfx

from starfx.cli import main
from starfx.engine.graph import registry
from starfx.engine.graph.pipeline import load_pipeline


def _error_of(capsys, *argv: str) -> str:
    assert main(list(argv)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "argv, suggestion",
    [
        (["rnu"], "did you mean 'run'?"),
        (["cache", "verfy"], "did you mean 'verify'?"),
        (["list", "rendr"], "did you mean 'render'?"),
        (["list", "render/lineer"], "did you mean 'linear'?"),
        (["graph", "--set", "render.strenght=2"], "did you mean 'strength'?"),
        (["graph", "--set", "rendr.strength=2"], "did you mean 'render'?"),
    ],
)
def test_a_typo_gets_a_suggestion(capsys, argv, suggestion):
    assert suggestion in _error_of(capsys, *argv)


def test_a_bare_starfx_prints_the_help_and_v_the_version(capsys):
    assert main([]) == 0
    shown = capsys.readouterr().out
    assert shown.startswith("usage: starfx") and "examples:" in shown
    with pytest.raises(SystemExit) as exited:
        main(["-V"])
    assert exited.value.code == 0 and capsys.readouterr().out.startswith("starfx ")


@pytest.mark.parametrize(
    "command", ["run", "compare", "list", "inspect", "graph", "cache", "cache ls", "texture make"]
)
def test_every_help_has_examples_and_shows_defaults(capsys, command):
    with pytest.raises(SystemExit):
        main([*command.split(), "--help"])
    shown = capsys.readouterr().out
    assert "examples:" in shown and "  starfx " in shown.split("examples:")[1]
    if command in ("run", "compare"):
        assert "(default: starfx-" in shown  # -o
    # A flag's default is not shown: "--no-overrides ... (default: True)" would read as on.
    assert "(default: True)" not in shown and "(default: False)" not in shown
    if command == "texture make":
        # the flags come from the generators' specs: their defaults and limits
        words = " ".join(shown.split())
        assert "(default: 0.6)" in words and "(default: 512)" in words
        assert "between 32 and 8192" in words and "between 3 and 64" in words


def test_texture_make_tones_textures_as_the_render_undoes_them():
    aperture = registry.lookup("texture", "aperture").defaults["gamma"]
    linear = registry.lookup("render", "linear").defaults["texture_gamma"]
    assert aperture == linear


def test_yaml_1_2_numbers_and_nested_overrides(tmp_path: Path):
    pipeline = load_pipeline(
        "default",
        [
            "render.impl=linear",
            "render.exposure=3e4",
            "luminance.color_weights.red=0.5",
            "luminance.hue_classes.0.2=20",
        ],
    )
    assert pipeline.nodes["render"].params["exposure"] == 30000.0
    luminance = pipeline.nodes["luminance"].params
    defaults = registry.lookup("luminance", "photometric").defaults
    assert luminance["color_weights"] == {**defaults["color_weights"], "red": 0.5}
    assert luminance["hue_classes"][0] == ["red", 0.0, 20.0]
    assert luminance["hue_classes"][1:] == defaults["hue_classes"][1:]
    written = tmp_path / "exposure.yaml"
    written.write_text(
        "extends: default\nnodes:\n  render: {impl: linear, params: {exposure: 1E+4}}\n"
    )
    assert load_pipeline(written).nodes["render"].params["exposure"] == 10000.0


def test_an_override_into_no_entry_says_which(capsys):
    error = _error_of(capsys, "graph", "--set", "luminance.color_weights.red.x=1")
    assert "param color_weights has no entry 'red.x'" in error


def test_output_piped_into_head_ends_quietly(demo_run):
    cache = demo_run.out.parent / "cache"
    done = subprocess.run(
        f"{sys.executable} -m starfx cache ls --cache {cache} | head -1; exit ${{PIPESTATUS[0]}}",
        shell=True,
        executable="/bin/bash",
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert len(done.stdout.splitlines()) == 1


def test_inspect_and_cache_ls_speak_json_and_entries_name_their_pair(demo_run, capsys):
    manifest = demo_run.out / "demo.json"
    assert main(["inspect", str(manifest), "--json", "--explain"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["pair"] == "demo" and set(document["nodes"]) == set(document["reasons"])
    assert main(["inspect", str(manifest), "filtering", "--json"]) == 0
    node = json.loads(capsys.readouterr().out)["node"]
    assert node["name"] == "filtering" and Path(node["files"]["disparity"]).is_file()
    cache = demo_run.out.parent / "cache"
    assert main(["cache", "ls", "--cache", str(cache), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    by_key = {entry["key"]: entry for entry in listing["entries"]}
    record = json.loads(manifest.read_text())["nodes"]["features"]
    assert by_key[record["key"]]["pair"] == "demo"
    assert listing["bytes"] == sum(entry["bytes"] for entry in listing["entries"])
    assert main(["cache", "ls", "--cache", str(cache)]) == 0
    assert "features (features/orb)  pair demo" in capsys.readouterr().out


def test_run_json_carries_each_pairs_warnings(tmp_path: Path):
    faint = ["--set", "luminance.normalise=none", "--set", "luminance.c_intensity=0.01"]
    run = run_starfx("--quiet", *faint, out=tmp_path / "out", cache=tmp_path / "cache")
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "out" / "run.json").read_text())["pairs"]["demo"]
    assert any("faint" in warning for warning in summary["warnings"]), summary
    assert summary["warnings"] == run.manifest()["warnings"]


def test_docs_parameters_md_is_what_the_registrations_generate(capsys):
    assert main(["list", "--markdown"]) == 0
    generated = capsys.readouterr().out
    shipped = (Path(__file__).resolve().parents[1] / "docs" / "parameters.md").read_text()
    assert generated == shipped, "run: starfx list --markdown > docs/parameters.md"


def test_every_built_in_param_says_what_it_does():
    registry.load_all()
    built_in = [
        registry.lookup(stage, name)
        for stage, names in registry.stages().items()
        for name in names
        if registry.lookup(stage, name).function.__module__.startswith("starfx.")
    ]
    assert len(built_in) >= 20
    undescribed = [
        f"{implementation.ident}.{param}"
        for implementation in built_in
        for param in implementation.defaults
        if not implementation.descriptions.get(param)
    ]
    assert undescribed == []


def test_list_speaks_json_too(capsys):
    assert main(["list", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    strength = document["stages"]["render"]["eq12"]["params"]["strength"]
    assert strength == {
        "default": 1.0,
        "takes": ["at least 0"],
        "description": registry.lookup("render", "eq12").descriptions["strength"],
    }
    assert "default" in document["pipelines"] and "aperture-6" in document["textures"]
