"""Instruction cue parser: the real 489 test instructions, tolerance, errors, round trip."""
from __future__ import annotations

import json
import re
from collections import Counter

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dbfly.data.episode import DIRECTIONS
from dbfly.data.errors import DatasetError, UnknownCueError
from dbfly.data.instructions import cue_for_prior, make_instruction, parse_instruction
from helpers import shared_data

INSTRUCTION_JSON = shared_data("instruction.json")


def test_real_instructions_parse_to_paper_counts():
    raw = json.loads(INSTRUCTION_JSON.read_text())
    # Expected priors by plain suffix matching, independent of the parser's regex.
    suffix = {"It's straight ahead.": "front", "It's down below you.": "down",
              "It's off to the front-right.": "front_right", "It's off to the front-left.": "front_left"}
    expected = {k: next(p for s, p in suffix.items() if v.endswith(s)) for k, v in raw.items()}
    assert len(raw) == 489
    assert Counter(expected.values()) == {"front": 333, "down": 65, "front_right": 53, "front_left": 38}
    for k, v in raw.items():
        p = parse_instruction(v)
        assert p.cue_found and p.prior == expected[k], v
        # The released code's rule: text before "It's", stripped; the period is kept.
        assert p.instruction == v.split("It's")[0].strip()
        assert p.instruction.startswith("Fly to") and p.instruction.endswith(".")


def test_paper_example():
    p = parse_instruction("Fly to the white truck on the city street. It's down below you.")
    assert p.instruction == "Fly to the white truck on the city street."
    assert (p.prior, p.cue, p.cue_found) == ("down", "It's down below you.", True)


@pytest.mark.parametrize("raw, prior", [
    ("Fly to the car. it's STRAIGHT ahead", "front"),
    ("Fly to the car.  It\u2019s   off to the front-left .  ", "front_left"),
    ("Fly to the car.\nIT'S OFF TO THE FRONT-RIGHT.", "front_right"),
    ("Fly to the car. It\u2018s down\tbelow you", "down"),
])
def test_cue_tolerance(raw, prior):
    p = parse_instruction(raw)
    assert p.prior == prior and p.cue_found and p.instruction == "Fly to the car."


def test_no_cue_is_front_without_cue_found():
    p = parse_instruction("  Fly to Biscuit's kennel.  ")
    assert (p.instruction, p.prior, p.cue, p.cue_found) == ("Fly to Biscuit's kennel.", "front", "", False)


def test_unknown_cue_raises_with_path():
    with pytest.raises(UnknownCueError, match="behind you") as ei:
        parse_instruction("Fly to the car. It's behind you.", path="/x/meta/instruction.json")
    assert isinstance(ei.value, DatasetError) and isinstance(ei.value, ValueError)
    assert ei.value.path == "/x/meta/instruction.json" and "/x/meta/instruction.json" in str(ei.value)
    assert ei.value.reason == "unknown_cue"


def test_cue_for_prior_inverse():
    for d in DIRECTIONS:
        assert parse_instruction(cue_for_prior(d)).prior == d
    assert cue_for_prior("front") == "It's straight ahead."
    with pytest.raises(ValueError):
        cue_for_prior("back")
    with pytest.raises(ValueError):
        make_instruction("Fly there. It's red.", "front")
    with pytest.raises(ValueError):
        make_instruction("   ", "down")


_TEXT = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=1, max_size=80)


@settings(max_examples=300, deadline=None)
@given(text=_TEXT, prior=st.sampled_from(DIRECTIONS))
def test_make_parse_round_trip(text, prior):
    assume(text.strip())
    assume(not re.search(r"it.s", text, re.IGNORECASE))  # no "It's" in any apostrophe style
    p = parse_instruction(make_instruction(text, prior))
    assert (p.instruction, p.prior, p.cue_found) == (text.strip(), prior, True)
