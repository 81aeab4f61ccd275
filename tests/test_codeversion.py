"""Code versions in cache keys: what they cover, and their memo on disk."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from starfx.engine.graph import codeversion


@pytest.fixture
def package(tmp_path: Path, monkeypatch):
    """A package ``deep_pkg`` on sys.path: ``stage`` imports ``helper``, which imports ``leaf``."""
    root = tmp_path / "src" / "deep_pkg"
    root.mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "stage.py").write_text("from deep_pkg import helper\n\nVALUE = helper.twice(2)\n")
    (root / "helper.py").write_text(
        "from .leaf import one\n\n\ndef twice(x):\n    return 2 * x * one()\n"
    )
    (root / "leaf.py").write_text(
        'import numpy\n\n\ndef one():\n    """One."""\n    return 1  # unity\n'
    )
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    monkeypatch.setenv(codeversion.MEMO_VARIABLE, str(tmp_path / "memo"))
    yield root
    for name in [m for m in sys.modules if m.startswith("deep_pkg")]:
        del sys.modules[name]


def _fresh_hash(module: str) -> str:
    for cached in (codeversion.module_code_hash, codeversion._module_code, codeversion._installed):
        cached.cache_clear()
    return codeversion.module_code_hash(module)


def test_the_closure_follows_imports_two_modules_away(package):
    assert codeversion.module_closure("deep_pkg.stage") >= {
        "deep_pkg.stage",
        "deep_pkg.helper",
        "deep_pkg.leaf",
    }
    codeversion.library_versions.cache_clear()
    libraries = dict(codeversion.library_versions("deep_pkg.stage"))
    assert "numpy" in libraries and "python" in libraries


def test_a_code_edit_changes_the_hash_and_docstrings_comments_and_layout_do_not(package):
    before = _fresh_hash("deep_pkg.stage")
    leaf = package / "leaf.py"
    leaf.write_text(
        'import numpy\n\n\ndef one():\n    """The number one."""\n    return (1)  # one\n'
    )
    assert _fresh_hash("deep_pkg.stage") == before
    leaf.write_text("import numpy\n\n\ndef one():\n    return 1.0\n")
    assert _fresh_hash("deep_pkg.stage") != before


def test_the_memo_is_used_and_a_damaged_memo_is_recomputed(package, tmp_path: Path):
    first = _fresh_hash("deep_pkg.stage")
    memo = tmp_path / "memo"
    files = sorted(memo.glob("*.json"))
    assert files, "the parsed modules are memoised"
    for path in files:
        path.write_text("{not json")
    assert _fresh_hash("deep_pkg.stage") == first
    assert all(json.loads(path.read_text()) for path in files), "rewritten whole"


def test_the_memo_keeps_at_most_its_bound_the_newest(package, tmp_path: Path, monkeypatch):
    monkeypatch.setattr(codeversion, "MEMO_FILES", 8)
    memo = tmp_path / "memo"
    for number in range(12):
        before = set(memo.glob("*.json"))
        codeversion._memoised(["entry", number], lambda number=number: number)
        for path in set(memo.glob("*.json")) - before:  # written in this order, a second apart
            os.utime(path, ns=(10**18 + number * 10**9,) * 2)
    kept = sorted(json.loads(path.read_text()) for path in memo.glob("*.json"))
    assert len(kept) <= 8 and kept[-1] == 11, kept
    assert kept == list(range(12 - len(kept), 12)), "the oldest written went first"


def test_only_folders_that_hold_distributions_key_the_installed_memo(tmp_path, monkeypatch):
    """The working folder ``python -m`` puts on sys.path changes with every output written
    there; it keys the memo only once it holds a distribution."""
    plain = tmp_path / "plain"
    plain.mkdir()
    monkeypatch.syspath_prepend(str(plain))
    before = codeversion._path_folders()
    (plain / "street.jpg").write_bytes(b"a result")
    os.utime(plain, ns=(10**18, 10**18))
    assert codeversion._path_folders() == before
    (plain / "plugin-1.0.dist-info").mkdir()
    assert (str(plain), os.stat(plain).st_mtime_ns) in codeversion._path_folders()
