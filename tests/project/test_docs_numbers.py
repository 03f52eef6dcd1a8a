"""The numbers README.md and docs/*.md quote are those `make figures` regenerated (docs/figures/numbers.json),
and every figure they show exists. No simulation: the pages against the committed JSON.

The link between a quoted number and its key is docs/figures.py's QUOTES table of (page, quoted text with {}
for the number, key)."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("docs_figures", ROOT / "docs" / "figures.py")
figures = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(figures)
NUMBERS = json.loads((ROOT / "docs" / "figures" / "numbers.json").read_text(encoding="utf-8"))
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+\.png)\)")


@pytest.mark.parametrize("page, quoted, key", figures.QUOTES,
                         ids=[f"{p}:{figures.keys_of(k)[0]}" for p, _, k in figures.QUOTES])
def test_a_quoted_number_is_the_regenerated_one(page: str, quoted: str, key) -> None:
    keys = figures.keys_of(key)
    assert quoted.count("{}") == len(keys), quoted
    for k in keys:
        assert k in NUMBERS, f"{k} is not in docs/figures/numbers.json: run `make figures`"
        entry = NUMBERS[k]
        assert entry["text"] == format(entry["value"], entry["format"]), k  # the JSON's text is its value printed
        assert entry["command"], k
    found = figures.quoted_numbers((ROOT / page).read_text(encoding="utf-8"), quoted)
    assert found is not None, f"{page} no longer has {quoted!r}"
    for text, k in zip(found, keys):
        assert figures.agrees(text, NUMBERS[k]), f"{page}: {quoted.format(*found)!r}: {k} is {NUMBERS[k]['text']}"


def test_the_comparison_finds_a_changed_digit(tmp_path: Path) -> None:
    """The check can fail: one quoted digit changed on a copy of the pages is a mismatch naming its key."""
    page, quoted, key = next(q for q in figures.QUOTES
                             if not any("tolerance" in NUMBERS[k] for k in figures.keys_of(q[2])))
    keys = figures.keys_of(key)
    for source in {p for p, _, _ in figures.QUOTES}:
        (tmp_path / source).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / source).write_text((ROOT / source).read_text(encoding="utf-8"), encoding="utf-8")
    assert figures.mismatches(NUMBERS, tmp_path) == []
    text = (tmp_path / page).read_text(encoding="utf-8")
    numbers = [NUMBERS[k]["text"] for k in keys]
    good = figures.quoted_numbers(text, quoted)
    found = figures.quoted_pattern(quoted).search(text)
    start, end = found.span(1)
    (tmp_path / page).write_text(text[:start] + good[0] + "1" + text[end:], encoding="utf-8")
    problems = figures.mismatches(NUMBERS, tmp_path)
    assert len(problems) == 1 and keys[0] in problems[0] and numbers[0] in problems[0], problems


def test_every_quote_is_found_once_on_its_page() -> None:
    """A quoted text is found once on its page (else the check might read another number)."""
    for page, quoted, key in figures.QUOTES:
        text = (ROOT / page).read_text(encoding="utf-8")
        assert len(figures.quoted_pattern(quoted).findall(text)) == 1, (page, quoted)


def test_every_figure_a_page_shows_exists_and_every_regenerated_figure_is_shown() -> None:
    shown = set()
    for page in PAGES:
        for link in IMAGE.findall(page.read_text(encoding="utf-8")):
            path = (page.parent / link).resolve()
            assert path.is_file(), f"{page.name} shows {link}, which does not exist"
            shown.add(path)
    for png in (ROOT / "docs" / "figures").glob("*.png"):
        assert png.resolve() in shown, f"{png.name} is regenerated but no page shows it"
