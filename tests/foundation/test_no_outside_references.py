"""Code cites the dissertation, not files outside the repo or the project's issue tracker.

A comment that points to the seed's notes or to a numbered issue means nothing to a reader of
the repository: the notes are not in it and the tracker is not theirs. Every ``.py`` and
``.c`` file of the product packages and the tests is read as text (comments, docstrings,
help strings and all). The patterns are built from pieces so this file does not match them
itself."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("vehicle", "logger", "replay", "matcher", "fleet", "trasse", "dbc", "tools", "tests", "benchmarks")

_WORD = "iss" + "ue"
#: the seed's English notes, which live beside the repo, not in it
NOTES_FILE = "ALGORITHMS" + ".md"
#: the word, optionally plural, then a number after a space or "#", or after "-" when no file
#: name goes on (a data file named after another project's issue is fine); identifiers such
#: as GraphHopper's test names do not match either (no word boundary before the word)
ISSUE_NUMBER = re.compile(rf"\b{_WORD}s?(?:\s*#\s*|\s+)\d+|\b{_WORD}-\d+(?![\w.])",
                          re.IGNORECASE)


def _sources():
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*")):
            if path.suffix in (".py", ".c") and path.is_file():
                yield path


def _offences(text: str) -> list[tuple[int, str]]:
    """(offset, matched text) of every reference; a match may span a line break."""
    found = [(m.start(), m.group(0)) for m in re.finditer(re.escape(NOTES_FILE), text)]
    return found + [(m.start(), m.group(0)) for m in ISSUE_NUMBER.finditer(text)]


def test_the_patterns_catch_what_they_are_for():
    assert _offences(f"(see {NOTES_FILE} §4)") == [(5, NOTES_FILE)]
    for text in (f"(the file path, {_WORD} 8)", f"{_WORD.title()} 8's target",
                 f"{_WORD} #12", f"{_WORD}s 3 and 5", f"the {_WORD}-17 scenario",
                 f"# a comment ending in {_WORD}\n# 9 item 2"):
        assert len(_offences(text)) == 1, text
    for text in (f"osm/{_WORD}-70.gpx", f"map-{_WORD}13.osm.gz", f"test{_WORD.title()}70",
                 f"def test_{_WORD}13_times", f"an {_WORD} with 3 fixes", "tissue 5"):
        assert _offences(text) == [], text


def test_no_source_file_points_outside_the_repo():
    sources = list(_sources())
    assert len(sources) > 100  # the walk found the tree
    bad = []
    for path in sources:
        text = path.read_text(encoding="utf-8")
        for offset, hit in _offences(text):
            line = text.count("\n", 0, offset) + 1
            bad.append(f"{path.relative_to(REPO)}:{line}: {hit!r}")
    assert not bad, ("cite the dissertation (section, equation) or say what the thing is, "
                     "instead of:\n" + "\n".join(bad))
