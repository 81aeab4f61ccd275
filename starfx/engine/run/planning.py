"""What a run of a pair would compute: every node's cache key, from the pair's images, the
pipeline and the code and libraries of each node, and which keys the cache already holds."""

from __future__ import annotations

import unicodedata
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import OpenImageIO as oiio

from starfx.engine.graph.nodes import Node
from starfx.engine.graph.overrides import (
    PairOverrides,
    check_override_files,
    overrides_path,
    read_overrides,
    unread_overrides,
    with_light_edits,
)
from starfx.engine.graph.pipeline import Pipeline, params_that_apply, with_params
from starfx.engine.imaging import raw
from starfx.engine.imaging.imageio import openimageio_suffixes
from starfx.engine.shoot.names import (
    DEFAULT_RESULT_NAME,
    name_problem,
    result_name,
    result_name_problem,
)
from starfx.engine.shoot.pairs import RESERVED_NAMES, Pair
from starfx.engine.store.artifacts import to_json
from starfx.engine.store.cache import Cache
from starfx.engine.store.filekeys import file_stamp, remembered_file_key
from starfx.engine.store.keys import file_key, node_key
from starfx.errors import ConfigError

ENGINE_LIBRARIES = {"OpenImageIO": oiio.__version__}  # reads every pair image and file param
# A lone shot's match: no image. Its nodes' keys are not those of a pair of two copies of the
# photo, whose calibration warns that the two are one picture (and whose previews are kept).
NO_MATCH_KEY = "none: a lone shot"


@dataclass(frozen=True)
class PairFiles:
    """How a run reads its pairs and writes their results: the largest image it accepts
    (megapixels; None: any), whether each base photo's decoded pixels are kept in the cache
    (``keep_decoded``), the results' format (``result_format``, ``RESULT_FORMATS``), a JPEG
    result's quality (``quality``, 1-100; None: the base photo's, ``results.output_quality``)
    and the result image's name (``result_name``, a ``names.result_name`` pattern)."""

    max_megapixels: float | None = None
    keep_decoded: bool = False
    result_format: str = "same"
    quality: int | None = None
    result_name: str = DEFAULT_RESULT_NAME

    def result_names(self, pairs: list[Pair]) -> dict[str, str]:
        """Each pair's result file name in OUT (pair name -> file name); a ConfigError, before
        any work, when ``result_name`` gives one that is no file name, that the run's own files
        or contact sheets would overwrite, or that two pairs share (in case or accents alone
        too: on a disk that ignores those they collide)."""
        problem = result_name_problem(self.result_name)
        if problem:
            raise ConfigError(f"--name {self.result_name!r} {problem}")
        names, seen = {}, {}
        for pair in pairs:
            path = final_image_path(Path(), pair, self)
            stem, suffix = path.name[: -len(path.suffix)], path.suffix
            problem = name_problem(stem, suffix)
            if stem.lower() in RESERVED_NAMES or stem.lower().endswith(".sheet"):
                problem = "would overwrite the run's own files (run.json, compare.*, *.sheet.png)"
            if problem:
                raise ConfigError(
                    f"--name {self.result_name!r}: the result {path.name!r} of {pair.name!r}"
                    f" {problem}"
                )
            other = seen.setdefault(unicodedata.normalize("NFC", path.name).casefold(), pair)
            if other is not pair:
                raise ConfigError(
                    f"--name {self.result_name!r}: the pairs {other.name!r} and {pair.name!r}"
                    f" would both write the result {path.name!r}"
                )
            names[pair.name] = path.name
        return names


# --format: the result's suffix; "same" keeps the base photo's where OpenImageIO writes it.
RESULT_FORMATS = {"same": None, "jpg": ".jpg", "png": ".png", "tiff": ".tif", "exr": ".exr"}
UNWRITABLE_RESULT = ".tif"  # for photos of a format OpenImageIO cannot write (HEIC, RAW)
WRITABLE_SUFFIXES = openimageio_suffixes("output_format_list")


@dataclass(frozen=True)
class PairPlan:
    pair: Pair
    pipeline: Pipeline  # the run's, with the pair's override params
    keys: dict[str, str]  # pair image, node, generator node or edited view name -> cache key
    cached: dict[str, bool]  # node name -> an entry exists
    stamps: dict[str, tuple[int, ...]] = field(default_factory=dict)  # side -> file_stamp
    file_stamps: dict[str, tuple[int, ...]] = field(default_factory=dict)  # file param's path
    error: str | None = None  # why the pair cannot run (an image that cannot be read)
    overrides: PairOverrides | None = None  # the pair's hand edits, from its overrides file
    left_out: tuple[str, ...] = ()  # an override param this pipeline does not take, a file unread

    @property
    def complete(self) -> bool:
        """Nothing to compute: every node is cached, or the pair fails before any."""
        return all(self.cached.values())


def plan_pair(
    pair: Pair, pipeline: Pipeline, cache: Cache, overrides_dir: Path | None = None
) -> PairPlan:
    """The pair's keys and what the cache holds of them, with its overrides file in
    ``overrides_dir`` applied (None: none read; a lone shot: of the pipeline's lone shot
    variant, ``Pipeline.for_lone_shot``); a pair whose images or overrides cannot be read gets
    a plan with its ``error``, and fails alone when it runs."""
    stray = unread_overrides(overrides_dir, pair)
    left_out: list[str] = [stray] if stray else []
    if pair.lone:
        pipeline = pipeline.for_lone_shot()
    try:
        overrides = None
        if overrides_dir is not None:
            overrides = read_overrides(overrides_path(overrides_dir, pair))
        if overrides is not None:
            where = str(overrides.path)
            params, unused = params_that_apply(pipeline, overrides.params, where)
            left_out += unused
            overridden = with_params(pipeline, params, where)
            check_override_files(
                pipeline, overridden, params, (pair.base.parent, overrides_dir), where
            )
            pipeline = with_light_edits(overridden, overrides.lights)
    except ConfigError as error:
        return PairPlan(pair, pipeline, {}, {}, error=str(error))
    try:
        # Stamped before hashing: a file changed from then on no longer matches its key, and
        # the run that decodes it says so instead of caching the other picture under the key.
        stamps = {side: file_stamp(getattr(pair, side)) for side in ("base", "match")}
        if pair.lone:  # one file, hashed once; no match
            base_key = remembered_file_key(cache.root, pair.base)
        else:
            with ThreadPoolExecutor(2) as threads:  # hashing releases the GIL
                base_key, match_key = threads.map(
                    lambda path: remembered_file_key(cache.root, path), (pair.base, pair.match)
                )
    except OSError as error:
        reason = f"{error.filename}: cannot read ({error.strerror})"
        return PairPlan(pair, pipeline, {}, {}, error=reason)
    sources = {
        "base": source_key(pair.base, base_key, pipeline.decode),
        "match": NO_MATCH_KEY if pair.lone else source_key(pair.match, match_key, pipeline.decode),
    }
    try:  # the file params (textures) stamped before node_keys hashes them, as the images are
        file_stamps = {
            str(target): file_stamp(target)
            for node in pipeline.nodes.values()
            for target in node.files.values()
            if isinstance(target, Path)
        }
        keys = node_keys(pipeline, sources)
    except OSError as error:
        reason = f"{error.filename}: cannot read ({error.strerror})"
        return PairPlan(pair, pipeline, {}, {}, error=reason)
    cached = {name: cache.get(keys[name]) is not None for name in pipeline.nodes}
    return PairPlan(
        pair,
        pipeline,
        keys,
        cached,
        stamps,
        file_stamps=file_stamps,
        overrides=overrides,
        left_out=tuple(left_out),
    )


def node_keys(pipeline: Pipeline, sources: dict[str, str]) -> dict[str, str]:
    """Every node's key from the pair images' keys (``sources``)."""
    keys = dict(sources)
    for node in pipeline.nodes.values():
        _key_node(node, keys)
    return keys


def source_key(path: Path, content_key: str, decode: dict[str, str]) -> str:
    """A pair image's key: its bytes' hash; for a RAW, that and its decode (the decoder's
    version and the pipeline's ``decode`` params), which the pixels depend on."""
    if not raw.is_raw(path):
        return content_key
    return node_key("engine/raw-decode", raw.decoder(), decode, {"file": content_key})


def _key_node(node: Node, keys: dict[str, str]) -> str:
    """The node's key, stored in ``keys`` with those of its generator nodes (file params)."""
    implementation = node.implementation
    input_keys = {slot: keys[source] for slot, source in node.inputs.items()}
    for param, target in node.files.items():
        target_key = file_key(target) if isinstance(target, Path) else _key_node(target, keys)
        input_keys[f"file:{param}"] = target_key
    keys[node.name] = node_key(
        implementation.ident,
        implementation.code_version,
        node.params,
        input_keys,
        node_libraries(node),
    )
    return keys[node.name]


def node_libraries(node: Node) -> dict[str, str]:
    """The library versions in a node's key: its code's, and the decoder every input passed."""
    return {**node.implementation.libraries, **ENGINE_LIBRARIES}


def node_identity(node: Node, keys: dict[str, str]) -> dict[str, Any]:
    """What a manifest records of a node to say what it was computed from: its key and what
    went into the key."""
    return {
        "stage": node.stage,
        "impl": node.impl,
        "key": keys[node.name],
        "params": to_json(node.params),
        "inputs": {slot: keys[source] for slot, source in node.inputs.items()},
        "code": node.implementation.code_version,
        "libraries": node_libraries(node),
    }


def final_image_node(pipeline: Pipeline) -> str:
    """The last node, in graph order, that makes an ``image``: its image is the pair's result."""
    makers = [n for n, node in pipeline.nodes.items() if "image" in node.implementation.outputs]
    if not makers:
        raise ConfigError(f"{pipeline.path}: no node produces an 'image' to write as the result")
    return makers[-1]


def result_node(pipeline: Pipeline) -> str | None:
    """The final image node when no node reads its outputs: its image is then kept only as the
    pair's result file, not in the cache too (a run whose result file is missing or another
    computes the node again). None when a node reads it."""
    final = final_image_node(pipeline)
    readers = [n for n in pipeline.nodes.values() if final in n.inputs.values()]
    return None if readers else final


def final_image_path(out_dir: Path, pair: Pair, files: PairFiles | str = "same") -> Path:
    """``OUT/NAME.ext``, the name ``files.result_name`` makes (``--name``), the base photo's
    suffix or the one ``files.result_format`` names (a bare string: that format, the name the
    pair's); a photo OpenImageIO cannot write (HEIC, RAW) gives a TIFF."""
    if isinstance(files, str):
        files = PairFiles(result_format=files)
    suffix = RESULT_FORMATS[files.result_format] or pair.base.suffix.lower()
    name = result_name(files.result_name, pair.name, pair.base.stem)
    return out_dir / f"{name}{suffix if suffix in WRITABLE_SUFFIXES else UNWRITABLE_RESULT}"


def read_nodes(pipeline: Pipeline) -> set[str]:
    """The nodes whose entries every run of a pair reads, cached or not: the highlight records
    and warnings of the manifest (the final image is read when its file is written)."""
    return {
        name
        for name, node in pipeline.nodes.items()
        if "warnings" in node.implementation.outputs or node.implementation.highlight_records
    }
