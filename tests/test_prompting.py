"""Prompts, answer serialisation and parsing (PROTOCOL.md section 3, paper appendix A.3).

Expected strings are typed by hand from PROTOCOL.md and the appendix prompt boxes.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbfly.decision import Decision
from dbfly.vocab import ACTIONS, CORRIDOR_STATES, DIAGNOSES, DIRECTIONS
from dbfly.prompting import (
    SYSTEM_PROMPT,
    answer_json_schema,
    build_messages,
    llamafactory_user_text,
    parse_answer,
    serialize_answer,
    serialize_decision,
    system_prompt,
    user_prompt,
)
from dbfly.variants import VARIANTS, get_variant

# ------------------------------------------------------------------ release text, by hand

RELEASE_SYSTEM = (
    "You are an intelligent UAV navigation agent with spatial geometric reasoning ability. "
    "You will be given two images in fixed order: (1) Current Front View, (2) Current Downward View. "
    "The UAV body frame is defined as: x forward, y right, z down. "
    "The current corridor state is computed from UAV odometry and should be respected as a soft "
    "geometric condition. "
    "You should generate a corridor-consistent navigation decision and five future waypoints in "
    "the current UAV body frame."
)

RELEASE_USER = """Instruction: Fly to the white truck on the city street.
Initial direction prior: down.
Current corridor state: corridor_down_approach.
Return a JSON object with keys: "target_direction", "diagnosis", "action", "stop", "waypoints_body".
Constraints:
1. target_direction describes the target's current coarse region relative to the UAV body frame. It must be one of: front_left, front, front_right, down.
2. current_corridor_state is an input condition and is one of: corridor_centered, corridor_left_deviation, corridor_right_deviation, corridor_down_approach.
3. diagnosis must be one of: forward_progress, lateral_realign_left, lateral_realign_right, vertical_realign, approach_and_contract, terminal_converging, fine_realign.
4. action must be one of: forward, forward_left, forward_right, forward_down, descend, align_left_down, align_right_down, hover.
5. action must be geometrically consistent with current_corridor_state, target_direction, and waypoints_body.
6. stop must be yes only when the UAV is close to the target and the motion is stably converging; otherwise no.
7. waypoints_body must contain exactly 5 future waypoints in the current UAV body frame.
8. Output valid JSON only."""

PAPER_ANSWER = """{
  "target_direction": "down",
  "diagnosis": "vertical_realign",
  "action": "descend",
  "stop": "no",
  "waypoints_body": [
    [0.0645, 0.0053, 0.9899],
    [0.1435, 0.0016, 2.0044],
    [0.2030, -0.0026, 2.9681],
    [0.2696, 0.0026, 3.9820],
    [0.3547, 0.0033, 4.9962]
  ]
}"""
PAPER_WP = [
    [0.0645, 0.0053, 0.9899],
    [0.1435, 0.0016, 2.0044],
    [0.2030, -0.0026, 2.9681],
    [0.2696, 0.0026, 3.9820],
    [0.3547, 0.0033, 4.9962],
]

INSTR = "Fly to the white truck on the city street."

# constraint sentences, by hand
C_DIR = ("target_direction describes the target's current coarse region relative to the UAV body "
         "frame. It must be one of: front_left, front, front_right, down.")
C_CORR = ("current_corridor_state is an input condition and is one of: corridor_centered, "
          "corridor_left_deviation, corridor_right_deviation, corridor_down_approach.")
C_DIAG = ("diagnosis must be one of: forward_progress, lateral_realign_left, lateral_realign_right, "
          "vertical_realign, approach_and_contract, terminal_converging, fine_realign.")
C_ACT = ("action must be one of: forward, forward_left, forward_right, forward_down, descend, "
         "align_left_down, align_right_down, hover.")
C_CONS_FULL = ("action must be geometrically consistent with current_corridor_state, target_direction, "
               "and waypoints_body.")
C_CONS_NOCORR = "action must be geometrically consistent with target_direction and waypoints_body."
C_STOP = ("stop must be yes only when the UAV is close to the target and the motion is stably "
          "converging; otherwise no.")
C_WP = "waypoints_body must contain exactly 5 future waypoints in the current UAV body frame."
C_JSON = "Output valid JSON only."

SYS_INTRO = ("You are an intelligent UAV navigation agent with spatial geometric reasoning ability. "
             "You will be given two images in fixed order: (1) Current Front View, (2) Current "
             "Downward View. The UAV body frame is defined as: x forward, y right, z down.")
SYS_CORR = (" The current corridor state is computed from UAV odometry and should be respected as a "
            "soft geometric condition.")
SYS_NAV = " You should generate a navigation decision and five future waypoints in the current UAV body frame."
SYS_WP = " You should generate five future waypoints in the current UAV body frame."

FULL_C = [C_DIR, C_CORR, C_DIAG, C_ACT, C_CONS_FULL, C_STOP, C_WP, C_JSON]
# variant -> (keys line, corridor line present, constraints, system prompt)
EXPECTED = {
    "full": ('"target_direction", "diagnosis", "action", "stop", "waypoints_body"', True, FULL_C,
             RELEASE_SYSTEM),
    "wo_vgsd": ('"waypoints_body"', True, [C_CORR, C_WP, C_JSON], SYS_INTRO + SYS_CORR + SYS_WP),
    "wo_smdc": ('"stop", "waypoints_body"', True, [C_CORR, C_STOP, C_WP, C_JSON], RELEASE_SYSTEM),
    "wo_corr": ('"target_direction", "diagnosis", "action", "stop", "waypoints_body"', False,
                [C_DIR, C_DIAG, C_ACT, C_CONS_NOCORR, C_STOP, C_WP, C_JSON], SYS_INTRO + SYS_NAV),
    "wo_stop": ('"target_direction", "diagnosis", "action", "stop", "waypoints_body"', True, FULL_C,
                RELEASE_SYSTEM),
    "wo_s": ('"target_direction", "diagnosis", "action", "stop", "waypoints_body"', True, FULL_C,
             RELEASE_SYSTEM),
    "wo_cv": ('"waypoints_body"', False, [C_WP, C_JSON], SYS_INTRO + SYS_WP),
    "wo_cvs": ('"waypoints_body"', False, [C_WP, C_JSON], SYS_INTRO + SYS_WP),
    "traveluav_style": ('"waypoints_body"', False, [C_WP, C_JSON], SYS_INTRO + SYS_WP),
    "dg3vln_style": ('"target_direction", "waypoints_body"', False, [C_DIR, C_WP, C_JSON],
                     SYS_INTRO + SYS_NAV),
}


def test_vocabularies_in_paper_order():
    assert DIRECTIONS == ("front_left", "front", "front_right", "down")
    assert CORRIDOR_STATES == ("corridor_centered", "corridor_left_deviation",
                               "corridor_right_deviation", "corridor_down_approach")
    assert DIAGNOSES == ("forward_progress", "lateral_realign_left", "lateral_realign_right",
                         "vertical_realign", "approach_and_contract", "terminal_converging",
                         "fine_realign")
    assert ACTIONS == ("forward", "forward_left", "forward_right", "forward_down", "descend",
                       "align_left_down", "align_right_down", "hover")


def test_full_system_prompt_is_release_text():
    assert SYSTEM_PROMPT == RELEASE_SYSTEM
    assert system_prompt("full") == RELEASE_SYSTEM
    assert system_prompt(VARIANTS["full"]) == RELEASE_SYSTEM


def test_full_user_prompt_is_release_text():
    assert user_prompt(INSTR, "down", "corridor_down_approach", "full") == RELEASE_USER


def test_every_variant_is_covered():
    assert set(EXPECTED) == set(VARIANTS)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_variant_prompts(name):
    keys, corr, cons, sysp = EXPECTED[name]
    assert system_prompt(name) == sysp
    text = user_prompt(INSTR, "front", "corridor_left_deviation", name)
    lines = text.split("\n")
    head = [f"Instruction: {INSTR}", "Initial direction prior: front."]
    if corr:
        head.append("Current corridor state: corridor_left_deviation.")
    head += [f"Return a JSON object with keys: {keys}.", "Constraints:"]
    assert lines[: len(head)] == head
    body = lines[len(head):]
    assert body == [f"{i}. {c}" for i, c in enumerate(cons, start=1)]
    assert ("corridor" in text) == corr


def test_user_prompt_validates_inputs():
    with pytest.raises(ValueError):
        user_prompt(INSTR, "behind", "corridor_centered", "full")
    with pytest.raises(ValueError):
        user_prompt(INSTR, "front", None, "full")
    # no corridor: the corridor state is ignored
    assert user_prompt(INSTR, "front", None, "wo_corr") == user_prompt(INSTR, "front", "x", "wo_corr")


def test_build_messages_and_llamafactory_text():
    msgs = build_messages(INSTR, "down", "corridor_down_approach", "full")
    assert [m["role"] for m in msgs] == ["system", "user"]
    assert msgs[0]["content"] == [{"type": "text", "text": RELEASE_SYSTEM}]
    assert msgs[1]["content"] == [{"type": "image"}, {"type": "image"},
                                  {"type": "text", "text": RELEASE_USER}]
    front, down = np.zeros((2, 2, 3), np.uint8), np.ones((2, 2, 3), np.uint8)
    msgs = build_messages(INSTR, "down", "corridor_down_approach", "full", images=[front, down],
                          answer=PAPER_ANSWER)
    assert msgs[1]["content"][0]["image"] is front and msgs[1]["content"][1]["image"] is down
    assert msgs[2] == {"role": "assistant", "content": [{"type": "text", "text": PAPER_ANSWER}]}
    with pytest.raises(ValueError):
        build_messages(INSTR, "down", "corridor_down_approach", "full", images=[front])
    assert llamafactory_user_text(INSTR, "down", "corridor_down_approach", "full") == \
        "<image><image>" + RELEASE_USER


# ------------------------------------------------------------------------- serialisation


def test_serialize_paper_example():
    assert serialize_answer("down", "vertical_realign", "descend", "no", PAPER_WP, "full") == PAPER_ANSWER
    # same text from bool stop and from noisy numbers that round to the paper's
    noisy = np.array(PAPER_WP) + 3e-6
    assert serialize_answer("down", "vertical_realign", "descend", False, noisy, "full") == PAPER_ANSWER


def test_serialize_negative_zero_and_variant_fields():
    wp = [[-0.0, -0.00004, 1.0]] * 5
    text = serialize_answer(None, None, None, True, wp, "wo_smdc")
    assert text == (
        '{\n  "stop": "yes",\n  "waypoints_body": [\n'
        + ",\n".join(["    [0.0000, 0.0000, 1.0000]"] * 5)
        + "\n  ]\n}"
    )
    text = serialize_answer("front", "fine_realign", "forward", "no", wp, "wo_cv", decimals=2)
    assert text == '{\n  "waypoints_body": [\n' + ",\n".join(["    [0.00, 0.00, 1.00]"] * 5) + "\n  ]\n}"
    with pytest.raises(ValueError):
        serialize_answer("up", "fine_realign", "forward", "no", wp, "full")
    with pytest.raises(ValueError):
        serialize_answer("front", "fine_realign", "forward", None, wp, "full")
    with pytest.raises(ValueError):
        serialize_answer(None, None, None, None, [[math.nan, 0, 0]] * 5, "wo_cv")


def _wp(rows):
    return np.array(rows, dtype=np.float64)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_round_trip_every_variant(name):
    v = get_variant(name)
    text = serialize_answer("front_right", "lateral_realign_right", "forward_right", "yes", PAPER_WP, v)
    d = parse_answer(text, v)
    assert d.parse_ok and d.reason is None and d.fallbacks == ()
    assert d.target_direction == ("front_right" if v.has("target_direction") else None)
    assert d.diagnosis == ("lateral_realign_right" if v.has("diagnosis") else None)
    assert d.action == ("forward_right" if v.has("action") else None)
    assert d.stop == (True if v.has("stop") else None)
    np.testing.assert_array_equal(d.waypoints_body, _wp(PAPER_WP))
    assert d.raw_text == text
    assert serialize_decision(d, v) == text


# ------------------------------------------------------------------------------- parsing


def test_parse_paper_answer():
    d = parse_answer(PAPER_ANSWER, "full")
    assert d == Decision(target_direction="down", diagnosis="vertical_realign", action="descend",
                         stop=False, waypoints_body=_wp(PAPER_WP), raw_text=PAPER_ANSWER,
                         parse_ok=True, reason=None, fallbacks=())


def test_parse_drops_text_before_last_assistant():
    text = ('system\nYou are ...\nuser\nReturn {"stop": "yes", "waypoints_body": []}\n'
            'assistant\n' + PAPER_ANSWER)
    d = parse_answer(text, "full")
    assert d.parse_ok and d.stop is False and d.action == "descend"
    np.testing.assert_array_equal(d.waypoints_body, _wp(PAPER_WP))
    assert d.raw_text == text


def test_parse_braces_extraction():
    text = "Sure.\n```json\n" + PAPER_ANSWER + "\n```"
    d = parse_answer(text, "full")
    assert (d.target_direction, d.diagnosis, d.action, d.stop) == ("down", "vertical_realign", "descend", False)
    np.testing.assert_array_equal(d.waypoints_body, _wp(PAPER_WP))
    assert d.parse_ok is False and d.reason == "json_extracted" and d.fallbacks == ("json_extracted",)


@pytest.mark.parametrize("text,reason", [
    ("I cannot see the target.", "no_json"),
    ('{"stop": "no", "waypoints_body": [[1, 2, 3]]', "no_json"),  # no closing brace
    ('} oops {', "no_json"),
    ('{"stop": "no",, "waypoints_body": []}', "bad_json"),
    ("", "no_json"),
])
def test_parse_invalid_json_fallback(text, reason):
    d = parse_answer(text, "full")
    assert d == Decision(target_direction=None, diagnosis=None, action=None, stop=False,
                         waypoints_body=np.zeros((5, 3)), raw_text=text, parse_ok=False,
                         reason=reason, fallbacks=(reason,))
    # a variant without the stop field: stop None
    assert parse_answer(text, "wo_cv").stop is None


def _answer(wp_json: str, stop: str = '"no"') -> str:
    return ('{"target_direction": "front", "diagnosis": "forward_progress", "action": "forward", '
            f'"stop": {stop}, "waypoints_body": {wp_json}}}')


def test_parse_pads_with_last():
    d = parse_answer(_answer("[[1, 0, 0], [2, 0.5, 0]]"), "full")
    np.testing.assert_array_equal(d.waypoints_body, _wp([[1, 0, 0], [2, 0.5, 0], [2, 0.5, 0],
                                                         [2, 0.5, 0], [2, 0.5, 0]]))
    assert (d.parse_ok, d.reason, d.fallbacks) == (False, "waypoints_padded", ("waypoints_padded",))
    assert (d.target_direction, d.diagnosis, d.action, d.stop) == ("front", "forward_progress", "forward", False)


def test_parse_cuts_to_five():
    d = parse_answer(_answer("[[1,0,0],[2,0,0],[3,0,0],[4,0,0],[5,0,0],[6,0,0],[7,0,0]]"), "full")
    np.testing.assert_array_equal(d.waypoints_body, _wp([[1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [5, 0, 0]]))
    assert d.fallbacks == ("waypoints_truncated",) and d.reason == "waypoints_truncated"


def test_parse_no_valid_triple():
    d = parse_answer(_answer('[[1, 2], ["1", "2", "3"], [true, 1, 2], [1, 2, 3, 4], 5]'), "full")
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))
    assert d.fallbacks == ("waypoints_invalid_triple", "waypoints_none_valid")
    assert d.reason == "waypoints_invalid_triple" and d.parse_ok is False
    d = parse_answer(_answer("[]"), "full")
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))
    assert d.fallbacks == ("waypoints_none_valid",)
    d = parse_answer(_answer('"none"'), "full")
    assert d.fallbacks == ("waypoints_not_list",)
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))


def test_parse_invalid_triple_dropped_then_padded():
    d = parse_answer(_answer('[[1, 0, 0], [2, 0], [3, 0, 0]]'), "full")
    np.testing.assert_array_equal(d.waypoints_body, _wp([[1, 0, 0], [3, 0, 0], [3, 0, 0], [3, 0, 0], [3, 0, 0]]))
    assert d.fallbacks == ("waypoints_invalid_triple", "waypoints_padded")


def test_parse_rejects_nan():
    d = parse_answer(_answer("[[1,0,0],[NaN,0,0],[2,0,0],[3,0,0],[4,0,0]]"), "full")
    np.testing.assert_array_equal(d.waypoints_body, _wp([[1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [4, 0, 0]]))
    assert d.fallbacks == ("non_finite", "waypoints_padded") and d.reason == "non_finite"
    assert d.action == "forward" and d.parse_ok is False


def test_parse_rejects_infinity():
    d = parse_answer(_answer("[[Infinity,0,0],[0,-Infinity,0],[0,0,1e999]]"), "full")
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))
    assert d.fallbacks == ("non_finite", "waypoints_none_valid")
    assert d.stop is False and d.target_direction == "front"


def test_parse_rejects_absurd_magnitude():
    text = _answer("[[1,0,0],[2,0,1e9],[3,0,0],[4,0,0],[5,0,0],[6,0,0]]")
    d = parse_answer(text, "full")
    np.testing.assert_array_equal(d.waypoints_body, _wp([[1, 0, 0], [3, 0, 0], [4, 0, 0], [5, 0, 0], [6, 0, 0]]))
    assert d.fallbacks == ("absurd_magnitude",) and d.reason == "absurd_magnitude"
    # configurable bound; the bound itself is allowed
    d = parse_answer(text, "full", max_abs=1e10)
    assert d.waypoints_body[1, 2] == 1e9 and d.fallbacks == ("waypoints_truncated",)
    d = parse_answer(_answer("[[100,-100,0]]"), "full")
    assert d.fallbacks == ("waypoints_padded",)
    d = parse_answer(_answer("[[1" + "0" * 400 + ", 0, 0]]"), "full")  # int beyond float
    assert d.fallbacks == ("absurd_magnitude", "waypoints_none_valid")


def test_parse_enum_repairs():
    text = ('{"target_direction": "behind", "diagnosis": " Fine_Realign ", "stop": true, '
            '"waypoints_body": [[1,0,0],[1,0,0],[1,0,0],[1,0,0],[1,0,0]], "note": "hi"}')
    d = parse_answer(text, "full")
    assert d.target_direction is None and d.diagnosis == "fine_realign" and d.action is None
    assert d.stop is True
    assert d.fallbacks == ("invalid_enum:target_direction", "coerced:diagnosis", "missing_key:action",
                           "coerced:stop", "extra_key:note")
    assert d.reason == "invalid_enum:target_direction" and d.parse_ok is False
    d = parse_answer(_answer("[[1,0,0]]", stop='"maybe"'), "full")
    assert d.stop is None and d.fallbacks == ("invalid_enum:stop", "waypoints_padded")
    d = parse_answer(_answer("[[1,0,0]]", stop="1"), "full")
    assert d.stop is None and d.fallbacks[0] == "invalid_enum:stop"


def test_parse_extra_keys_for_reduced_variant():
    d = parse_answer(PAPER_ANSWER, "wo_cv")
    assert (d.target_direction, d.diagnosis, d.action, d.stop) == (None, None, None, None)
    np.testing.assert_array_equal(d.waypoints_body, _wp(PAPER_WP))
    assert d.fallbacks == ("extra_key:target_direction", "extra_key:diagnosis", "extra_key:action",
                           "extra_key:stop")


def test_parse_missing_waypoints_and_n_waypoints():
    d = parse_answer('{"stop": "yes"}', "wo_smdc")
    assert d.stop is True and d.fallbacks == ("missing_key:waypoints_body",)
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))
    d = parse_answer(_answer("[[1,0,0]]"), "full", n_waypoints=3)
    assert d.waypoints_body.shape == (3, 3)


# ------------------------------------------------------------------------------ Decision


def test_decision_fallback_and_records():
    d = Decision.fallback("garbage", "no_json")
    assert d.stop is False and d.stop_str == "no" and d.parse_ok is False
    assert d.reason == "no_json" and d.fallbacks == ("no_json",)
    np.testing.assert_array_equal(d.waypoints_body, np.zeros((5, 3)))
    assert d.waypoints_body.dtype == np.float64
    assert Decision.fallback("x", "bad_json", variant=get_variant("wo_vgsd")).stop is None
    d = parse_answer(_answer("[[1.25,0,0]]"), "full")
    back = Decision.from_dict(json.loads(json.dumps(d.to_dict())))
    assert back == d
    assert Decision.from_dict({**d.to_dict(), "stop": "yes"}).stop is True
    with pytest.raises(ValueError):
        Decision(waypoints_body=np.zeros((5, 2)))
    with pytest.raises(ValueError):
        Decision(waypoints_body=np.zeros((5, 3)), action="spin")


# --------------------------------------------------------------------------------- schema


def test_answer_json_schema():
    s = answer_json_schema("full")
    assert list(s["properties"]) == ["target_direction", "diagnosis", "action", "stop", "waypoints_body"]
    assert s["required"] == ["target_direction", "diagnosis", "action", "stop", "waypoints_body"]
    assert s["additionalProperties"] is False and s["type"] == "object"
    assert s["properties"]["target_direction"] == {"type": "string", "enum": list(DIRECTIONS)}
    assert s["properties"]["diagnosis"]["enum"] == list(DIAGNOSES)
    assert s["properties"]["action"]["enum"] == list(ACTIONS)
    assert s["properties"]["stop"] == {"type": "string", "enum": ["yes", "no"]}
    wp = s["properties"]["waypoints_body"]
    assert (wp["type"], wp["minItems"], wp["maxItems"]) == ("array", 5, 5)
    assert (wp["items"]["minItems"], wp["items"]["maxItems"]) == (3, 3)
    assert wp["items"]["items"] == {"type": "number", "minimum": -100.0, "maximum": 100.0}
    s = answer_json_schema("wo_smdc", n_waypoints=4, max_abs=50)
    assert s["required"] == ["stop", "waypoints_body"] and list(s["properties"]) == s["required"]
    assert s["properties"]["waypoints_body"]["maxItems"] == 4
    assert s["properties"]["waypoints_body"]["items"]["items"]["maximum"] == 50.0
    assert answer_json_schema("wo_cv")["required"] == ["waypoints_body"]


def test_serialized_answer_validates_against_schema():
    import jsonschema

    for name in VARIANTS:
        text = serialize_answer("down", "vertical_realign", "descend", "no", PAPER_WP, name)
        jsonschema.validate(json.loads(text), answer_json_schema(name))


# ----------------------------------------------------------------------------- property

_coord = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(
    name=st.sampled_from(sorted(VARIANTS)),
    direction=st.sampled_from(DIRECTIONS),
    diagnosis=st.sampled_from(DIAGNOSES),
    action=st.sampled_from(ACTIONS),
    stop=st.booleans(),
    coords=st.lists(_coord, min_size=15, max_size=15),
    decimals=st.integers(min_value=0, max_value=6),
)
def test_property_parse_serialize_round_trip(name, direction, diagnosis, action, stop, coords, decimals):
    v = get_variant(name)
    wp = np.array(coords).reshape(5, 3)
    d = Decision(
        waypoints_body=wp,
        target_direction=direction if v.has("target_direction") else None,
        diagnosis=diagnosis if v.has("diagnosis") else None,
        action=action if v.has("action") else None,
        stop=stop if v.has("stop") else None,
    )
    text = serialize_decision(d, v, decimals=decimals)
    p = parse_answer(text, v)
    assert p.parse_ok and p.fallbacks == ()
    assert (p.target_direction, p.diagnosis, p.action, p.stop) == (d.target_direction, d.diagnosis, d.action, d.stop)
    tol = 0.5 * 10.0 ** -decimals * (1 + 1e-9) + 1e-12
    assert np.max(np.abs(p.waypoints_body - wp)) <= tol
    # serialisation is canonical: the parsed decision prints the same text
    assert serialize_decision(p, v, decimals=decimals) == text


def test_directions_match_episode_module():
    from dbfly.data.episode import DIRECTIONS as EPISODE_DIRECTIONS

    assert DIRECTIONS == EPISODE_DIRECTIONS
