"""The one in-place editor of a model file's text (arcgen.hydraulics.model_text): design and tune
replace a line's comment with theirs, identify keeps the user's and adds its note after it; every
other character of the file stays."""

from __future__ import annotations

import pytest

from arcgen.hydraulics.model_text import EditError, insert_entry, replace

TEXT = """\
# my arm
plant:
  m: identify        # the arm and bucket
  b: 2000
controller:
  kp: "19 1/s"   # from the paper
  valve_step: {k4: "60 1/s", w4: 1.0}
"""


def test_replace_writes_the_value_and_its_note_in_place_of_the_comment() -> None:
    out = replace(TEXT, {("controller", "kp"): ('"31.4 1/s"', "arcgen design: 40°")}, "designed", "arm.yaml")
    assert out == "# designed\n" + TEXT.replace('kp: "19 1/s"   # from the paper', 'kp: "31.4 1/s"  # arcgen design: 40°')


def test_append_keeps_the_users_comment_in_its_column_and_adds_the_note() -> None:
    out = replace(TEXT, {("plant", "m"): ("2100", "from 3 logs")}, comments="append")
    assert out == TEXT.replace("  m: identify        # the arm and bucket",
                               "  m: 2100            # the arm and bucket | from 3 logs")


def test_two_values_of_one_flow_mapping_line_and_no_note_change_only_the_values() -> None:
    out = replace(TEXT, {("controller", "valve_step", "k4"): ('"70 1/s"', ""),
                         ("controller", "valve_step", "w4"): ("2.0", "")})
    assert out == TEXT.replace('{k4: "60 1/s", w4: 1.0}', '{k4: "70 1/s", w4: 2.0}')


def test_two_notes_on_one_line_are_joined_and_the_mapping_is_kept() -> None:
    out = replace(TEXT, {("controller", "valve_step", "k4"): ('"70 1/s"', "a"),
                         ("controller", "valve_step", "w4"): ("2.0", "b")})
    assert '  valve_step: {k4: "70 1/s", w4: 2.0}  # a; b\n' in out


@pytest.mark.parametrize(("path", "problem"), [(("plant", "zz"), "no key plant.zz to edit"),
                                               (("plant",), "plant is not a single value"),
                                               (("plant", "m", "x"), "plant.m is not a mapping")])
def test_a_key_that_cannot_be_edited_is_one_line(path: tuple[str, ...], problem: str) -> None:
    with pytest.raises(EditError, match=problem):
        replace(TEXT, {path: ("1", "")}, source="arm.yaml")


def test_a_new_entry_goes_after_the_last_key_of_its_section() -> None:
    out = insert_entry(TEXT, "plant", "valve: {order: 1, bandwidth: 12}", "bandwidth in Hz")
    assert out == TEXT.replace("  b: 2000\n", "  b: 2000\n  valve: {order: 1, bandwidth: 12}  # bandwidth in Hz\n")
    assert insert_entry(TEXT, "nowhere", "x: 1", "n") == TEXT


def test_the_same_note_of_two_values_on_one_line_is_written_once() -> None:
    """Design writes k4 and k5 of one flow mapping with the same note: the line says it once."""
    out = replace(TEXT, {("controller", "valve_step", "k4"): ('"70 1/s"', "arcgen design: 40°"),
                         ("controller", "valve_step", "w4"): ("2.0", "arcgen design: 40°")})
    assert '  valve_step: {k4: "70 1/s", w4: 2.0}  # arcgen design: 40°\n' in out
