"""The README is a user's guide and the docs are reference: current, of the project alone."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# What a lab notebook says and a user's guide does not: run histories, session talk, issue
# talk, paths outside the repository.
NOTEBOOK = re.compile(
    r"\brun \d+\b|\bthis session\b|\bprevious (run|session)s?\b|\blast session\b"
    r"|\bissue'?s?\b|\bproduct decision\b|\bnot taken here\b|\.\./shared|/work/"
    r"|\bunder the heaviest\b|\bas of (today|now)\b",
    re.IGNORECASE,
)


def test_the_readme_is_a_guide_of_about_12_kb():
    assert (ROOT / "README.md").stat().st_size <= 12 * 1024


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda path: path.name)
def test_no_dated_history_or_internal_wording(document: Path):
    found = [
        f"{document.name}:{number}: {match.group(0)!r}"
        for number, line in enumerate(document.read_text().splitlines(), 1)
        for match in NOTEBOOK.finditer(line)
    ]
    assert not found, found


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda path: path.name)
def test_every_doc_it_points_to_exists(document: Path):
    named = set(re.findall(r"`?(docs/[\w.-]+\.md)`?", document.read_text()))
    assert all((ROOT / name).is_file() for name in named), named
