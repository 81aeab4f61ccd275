"""What a node's cache key holds of the code that computes it: the code of its module and,
transitively, of every module of starfx or of its own package that it imports (their syntax
trees without docstrings: comments, docstrings and layout do not count), and the versions of
Python and of the third-party libraries those modules import.

A stage's closure stops at the stage API (``STAGE_API``: the engine, which registers and runs
it, and the error types it raises): that code computes nothing of a node's result, so an edit
of the engine keeps every cached node. The engine's storage has its own format version in the
key (``keys.node_key``).

Parsing the modules and listing the installed distributions take about 0.1 s each, on every
run; both are memoised on disk (``$STARFX_CODE_MEMO``, else ``$XDG_CACHE_HOME/starfx/code``
or ``~/.cache/starfx/code``; ``off`` turns it off): a module's facts under the SHA-256 of its
source, the distributions under the modification times of the folders on ``sys.path``. Every
edit, upgrade and install makes new entries, so the memo keeps at most ``MEMO_FILES``: the
write that passes them removes the oldest written, down to three quarters.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import platform
import sys
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from starfx.engine.store.atomic import write_json
from starfx.errors import ConfigError, OutputError

MEMO_VARIABLE = "STARFX_CODE_MEMO"
MEMO_FILES = 2000  # about 8 MB of entries: a few installs' worth of modules and folders
_MEMO_FORMAT = 1
STAGE_API = ("starfx.engine", "starfx.errors")  # packages and modules a closure stops at


@cache
def module_code_hash(module_name: str) -> str:
    """Hash of the code of a module and of every module of its own package or of starfx that it
    imports, transitively. The code is each module's syntax tree without docstrings: comments,
    docstrings and layout do not change the hash."""
    digest = hashlib.sha256()
    for name in sorted(module_closure(module_name)):
        digest.update(name.encode() + b"\0" + _module_code(name).code.encode() + b"\0")
    return digest.hexdigest()


@cache
def code_and_data_hash(module_name: str, data: tuple[Path, ...] = ()) -> str:
    """``module_code_hash``, and with ``data`` the bytes of those files too."""
    if not data:
        return module_code_hash(module_name)
    digest = hashlib.sha256(module_code_hash(module_name).encode())
    for path in data:
        try:
            digest.update(b"\0" + hashlib.sha256(Path(path).read_bytes()).digest())
        except OSError as error:
            raise ConfigError(
                f"{path}: cannot read a data file of {module_name} ({error})"
            ) from error
    return digest.hexdigest()


@cache
def library_versions(module_name: str) -> tuple[tuple[str, str], ...]:
    """(distribution, version) of every third-party library the module's closure imports, and of
    Python: what computes a node besides its own code."""
    found = {("python", platform.python_version())}
    distributions = _installed()["tops"]
    for name in module_closure(module_name):
        for top in _imported_tops(name):
            for distribution in distributions.get(top, ()):
                found.add((distribution, _distribution_version(distribution)))
    return tuple(sorted(found))


def module_closure(module_name: str) -> frozenset[str]:
    """The module and, transitively, every module of starfx or of its own top-level package
    that it imports (at the top or inside a function), but those of the stage API
    (``STAGE_API``)."""
    own = {"starfx", module_name.partition(".")[0]}
    seen: set[str] = set()
    todo = [module_name]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo.extend(
            n
            for n in _module_code(name).imports
            if n.partition(".")[0] in own and not in_stage_api(n)
        )
    return frozenset(seen)


def in_stage_api(module_name: str) -> bool:
    """Whether the module is, or lies in, one of ``STAGE_API``."""
    return any(module_name == api or module_name.startswith(api + ".") for api in STAGE_API)


@dataclass(frozen=True)
class _ModuleCode:
    imports: tuple[str, ...]  # every module named in an import, relative ones resolved
    code: str  # SHA-256 of the syntax tree without docstrings


@cache
def _module_code(module_name: str) -> _ModuleCode:
    """The module's imports and code (``_parsed``), memoised under its source's hash."""
    spec = importlib.util.find_spec(module_name)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        raise ConfigError(f"cannot read the code of module {module_name!r}")
    source = Path(spec.origin).read_bytes()
    package = module_name if spec.submodule_search_locations else module_name.rpartition(".")[0]
    facts = _memoised(
        ["module", module_name, package, hashlib.sha256(source).hexdigest()],
        lambda: _parsed(source, package),
    )
    return _ModuleCode(tuple(facts["imports"]), facts["code"])


def _parsed(source: bytes, package: str) -> dict[str, Any]:
    """One parse of a module's source: the modules it imports (``import a.b`` names ``a.b``;
    ``from a import b`` names ``a.b`` when that is a module and ``a`` otherwise) and the hash of
    its syntax tree without docstrings."""
    tree = ast.parse(source)
    imports = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            for alias in node.names:
                candidate = f"{base}.{alias.name}"
                imports.append(candidate if _is_module(candidate) else base)
        body = getattr(node, "body", None)
        if (
            isinstance(body, list)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    code = hashlib.sha256(ast.dump(tree, include_attributes=False).encode()).hexdigest()
    return {"imports": list(dict.fromkeys(imports)), "code": code}


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def _imported_tops(module_name: str) -> set[str]:
    """Top-level names of the third-party modules the module imports."""
    own = {"starfx", module_name.partition(".")[0]}
    tops = {name.partition(".")[0] for name in _module_code(module_name).imports}
    return tops - own - set(sys.stdlib_module_names)


def _path_folders() -> list[tuple[str, int]]:
    """The folders on ``sys.path`` that hold distributions' metadata, and their modification
    times: an install or removal of a distribution changes one. A folder that holds none (the
    working folder ``python -m`` puts first, where a run writes its outputs) does not count
    until it holds one."""
    return [
        (entry, os.stat(entry).st_mtime_ns)
        for entry in sys.path
        if os.path.isdir(entry) and _holds_distributions(entry)
    ]


def _holds_distributions(folder: str) -> bool:
    """Whether the folder holds what ``importlib.metadata`` finds distributions by."""
    with suppress(OSError), os.scandir(folder) as entries:
        return any(entry.name.endswith(_METADATA_SUFFIXES) for entry in entries)
    return False


_METADATA_SUFFIXES = (".dist-info", ".egg-info")


@cache
def installed_entry_points(group: str) -> list[tuple[str, str]]:
    """(name, value) of the installed distributions' entry points of ``group``, memoised under
    ``_path_folders``: importing importlib.metadata to scan them costs a process 60 ms."""

    def listed() -> list[list[str]]:
        from importlib.metadata import entry_points

        return sorted([point.name, point.value] for point in entry_points(group=group))

    points = _memoised(["entry points", group, _path_folders()], listed)
    return [(name, value) for name, value in points]


@cache
def _installed() -> dict[str, Any]:
    """Top-level module -> its distributions, and each distribution's version, memoised under
    ``_path_folders``."""
    folders = _path_folders()

    def listed() -> dict[str, Any]:
        from importlib.metadata import packages_distributions  # 30 ms: on a memo miss only

        tops = {top: sorted(set(names)) for top, names in packages_distributions().items()}
        names = {name for names in tops.values() for name in names}
        return {"tops": tops, "versions": {name: _version_of(name) for name in sorted(names)}}

    return _memoised(["installed", folders], listed)


def _version_of(distribution: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(distribution)
    except PackageNotFoundError:
        return "unknown"


def _distribution_version(distribution: str) -> str:
    return _installed()["versions"].get(distribution) or _version_of(distribution)


def _memo_dir() -> Path | None:
    chosen = os.environ.get(MEMO_VARIABLE)
    if chosen == "off":
        return None
    if chosen:
        return Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "starfx" / "code"


def _memoised(key: list, compute: Callable[[], Any]) -> Any:
    """``compute()``, from the memo when it holds ``key`` (with Python's version), stored in it
    when not; a memo that cannot be read or written is computed around."""
    folder = _memo_dir()
    if folder is None:
        return compute()
    document = json.dumps([_MEMO_FORMAT, platform.python_version(), key], sort_keys=True)
    path = folder / f"{hashlib.sha256(document.encode()).hexdigest()[:40]}.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        pass
    value = compute()
    with suppress(OSError, OutputError):  # a memo that cannot be kept is computed again
        write_json(path, value)
        _bound(folder)
    return value


def _bound(folder: Path) -> None:
    """At most ``MEMO_FILES`` entries in the memo: past them, the oldest written go, down to
    three quarters (another process may be removing them too)."""
    entries = list(os.scandir(folder))
    if len(entries) <= MEMO_FILES:
        return
    written = []
    for entry in entries:
        with suppress(OSError):
            written.append((entry.stat().st_mtime_ns, entry.path))
    for _, path in sorted(written)[: len(written) - MEMO_FILES * 3 // 4]:
        with suppress(OSError):
            os.unlink(path)
