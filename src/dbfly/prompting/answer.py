"""The answer: its serialisation (training targets), its parsing (every repair counted) and its
JSON schema (constrained decoding), for the keys of a variant (prompts.answer_keys)."""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..decision import Decision, stop_to_str
from ..variants import Variant
from ..vocab import FIELD_VALUES, N_WAYPOINTS, STOP_VALUES
from .prompts import WAYPOINTS_KEY, as_variant, answer_keys

DEFAULT_MAX_ABS = 100.0  # metres; a body-frame coordinate beyond this is rejected

def _fmt(x: float, decimals: int) -> str:
    s = f"{x:.{decimals}f}"
    if float(s) == 0.0:  # no "-0.0000"
        s = f"{0.0:.{decimals}f}"
    return s


def serialize_answer(target_direction: "str | None", diagnosis: "str | None", action: "str | None",
                     stop: "bool | str | None", waypoints_body: Any, variant: "str | Variant",
                     decimals: int = 4) -> str:
    """The target answer text, canonical format (the paper's example, appendix A.3)::

        {
          "target_direction": "down",
          ...
          "stop": "no",
          "waypoints_body": [
            [0.0645, 0.0053, 0.9899],
            ...
          ]
        }

    Two-space indent, one waypoint per line, ", " between numbers, every number with
    exactly `decimals` decimals (negative zero printed as zero). Only the variant's fields
    appear (values of the others are ignored); a kept field must have a valid value.
    """
    v = as_variant(variant)
    if not isinstance(decimals, int) or decimals < 0:
        raise ValueError(f"decimals must be a non-negative int, got {decimals!r}")
    wp = np.asarray(waypoints_body, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 1:
        raise ValueError(f"waypoints_body must have shape (K,3), K>=1, got {wp.shape}")
    if not np.all(np.isfinite(wp)):
        raise ValueError("waypoints_body must be finite")
    given = {"target_direction": target_direction, "diagnosis": diagnosis, "action": action}
    entries = []
    for f in v.fields:
        if f == "stop":
            s = stop_to_str(stop)
            if s is None:
                raise ValueError(f"variant {v.name!r} needs a stop value")
            entries.append(f'  "stop": {json.dumps(s)}')
        else:
            val = given[f]
            if val not in FIELD_VALUES[f]:
                raise ValueError(f"{f}={val!r} not in {FIELD_VALUES[f]}")
            entries.append(f'  "{f}": {json.dumps(val)}')
    rows = ",\n".join("    [" + ", ".join(_fmt(x, decimals) for x in row) + "]" for row in wp.tolist())
    entries.append(f'  "{WAYPOINTS_KEY}": [\n{rows}\n  ]')
    return "{\n" + ",\n".join(entries) + "\n}"


def serialize_decision(decision: Decision, variant: "str | Variant", decimals: int = 4) -> str:
    return serialize_answer(decision.target_direction, decision.diagnosis, decision.action,
                            decision.stop, decision.waypoints_body, variant, decimals=decimals)


def _load_object(s: str) -> "tuple[dict | None, str | None]":
    """(object, repair) or (None, failure reason). Released rule: json.loads, else the
    text from the first "{" to the last "}"."""
    try:
        obj = json.loads(s)
        if isinstance(obj, dict):
            return obj, None
    except (ValueError, RecursionError):
        pass
    a, b = s.find("{"), s.rfind("}")
    if a < 0 or b <= a:
        return None, "no_json"
    try:
        obj = json.loads(s[a:b + 1])
    except (ValueError, RecursionError):
        return None, "bad_json"
    if not isinstance(obj, dict):  # cannot happen for text starting with "{", kept for safety
        return None, "bad_json"
    return obj, "json_extracted"


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def parse_answer(text: str, variant: "str | Variant", *, max_abs: "float | None" = DEFAULT_MAX_ABS,
                 n_waypoints: int = N_WAYPOINTS) -> Decision:
    """Read a model answer into a Decision (released rules plus the rejections below).

    Released rules (PROTOCOL.md section 3):
    1. everything up to and including the last "assistant" is dropped;
    2. ``json.loads``; else the text from the first "{" to the last "}" (repair
       ``json_extracted``); failure -> :meth:`Decision.fallback` with reason ``no_json``
       (no "{...}" span) or ``bad_json`` (the span does not parse): stop "no", zero waypoints;
    3. waypoints: the valid numeric triples are kept in order, padded with the last one
       (``waypoints_padded``) or cut (``waypoints_truncated``) to `n_waypoints`; none valid ->
       all zeros (``waypoints_none_valid``; ``missing_key:waypoints_body`` /
       ``waypoints_not_list`` when the key is absent / not a list).

    Beyond the release (decisions of this project):
    - a triple is valid only if it is a list of exactly 3 JSON numbers (ints or floats, not
      booleans, not strings) -> else ``waypoints_invalid_triple``; that are finite (Python's
      json accepts NaN/Infinity) -> else ``non_finite``; and with every |coordinate| <=
      `max_abs` (None disables) -> else ``absurd_magnitude``. Such a triple is dropped like
      any invalid triple (the rest of the answer stays usable), then the pad rule applies;
    - enum fields: exact value; a value matching after strip/lower-case is accepted with
      ``coerced:<field>``; otherwise the field is None with ``invalid_enum:<field>``
      (``missing_key:<field>`` when absent). stop: "yes"/"no"; JSON true/false and case
      variants are accepted with ``coerced:stop``;
    - keys outside the variant's answer are ignored and recorded as ``extra_key:<key>``.

    Each kind of repair is recorded once, in detection order (JSON, fields in key order,
    waypoints, extra keys) in ``fallbacks``; ``reason`` is the first; ``parse_ok`` is True
    only when nothing was repaired. Fields the variant lacks are None.
    """
    v = as_variant(variant)
    raw = text if isinstance(text, str) else str(text)
    s = raw
    i = s.rfind("assistant")
    if i >= 0:
        s = s[i + len("assistant"):]
    data, note = _load_object(s)
    if data is None:
        return Decision.fallback(raw, note, v, n_waypoints=n_waypoints)
    fb: list[str] = [note] if note else []

    values: dict[str, Any] = {}
    for f in v.fields:
        if f not in data:
            fb.append(f"missing_key:{f}")
            continue
        val = data[f]
        allowed = STOP_VALUES if f == "stop" else FIELD_VALUES[f]
        if isinstance(val, str) and val in allowed:
            values[f] = val
        elif isinstance(val, str) and val.strip().lower() in allowed:
            values[f] = val.strip().lower()
            fb.append(f"coerced:{f}")
        elif f == "stop" and isinstance(val, bool):
            values[f] = "yes" if val else "no"
            fb.append("coerced:stop")
        else:
            fb.append(f"invalid_enum:{f}")

    valid: list[list[float]] = []
    if WAYPOINTS_KEY not in data:
        fb.append(f"missing_key:{WAYPOINTS_KEY}")
    elif not isinstance(data[WAYPOINTS_KEY], list):
        fb.append("waypoints_not_list")
    else:
        bad = {"waypoints_invalid_triple": 0, "non_finite": 0, "absurd_magnitude": 0}
        for item in data[WAYPOINTS_KEY]:
            if not (isinstance(item, list) and len(item) == 3 and all(_is_number(x) for x in item)):
                bad["waypoints_invalid_triple"] += 1
                continue
            try:
                t = [float(x) for x in item]
            except OverflowError:  # an int too large for a float
                bad["absurd_magnitude"] += 1
                continue
            if not all(math.isfinite(x) for x in t):
                bad["non_finite"] += 1
            elif max_abs is not None and any(abs(x) > max_abs for x in t):
                bad["absurd_magnitude"] += 1
            else:
                valid.append(t)
        fb += [k for k, n in bad.items() if n]
        if not valid:
            fb.append("waypoints_none_valid")
    if not valid:
        wp = np.zeros((n_waypoints, 3))
    else:
        if len(valid) < n_waypoints:
            fb.append("waypoints_padded")
            valid = valid + [valid[-1]] * (n_waypoints - len(valid))
        elif len(valid) > n_waypoints:
            fb.append("waypoints_truncated")
            valid = valid[:n_waypoints]
        wp = np.asarray(valid, dtype=np.float64)

    keys = set(answer_keys(v))
    fb += [f"extra_key:{k}" for k in data if k not in keys]

    stop = values.get("stop")
    return Decision(
        waypoints_body=wp,
        target_direction=values.get("target_direction"),
        diagnosis=values.get("diagnosis"),
        action=values.get("action"),
        stop=None if stop is None else stop == "yes",
        raw_text=raw,
        parse_ok=not fb,
        reason=fb[0] if fb else None,
        fallbacks=tuple(fb),
    )


def answer_json_schema(variant: "str | Variant", n_waypoints: int = N_WAYPOINTS,
                       max_abs: float = DEFAULT_MAX_ABS) -> dict:
    """JSON schema of the variant's answer (for constrained decoding).

    Properties and "required" follow the answer's key order; enums for the kept fields;
    waypoints_body is an array of exactly `n_waypoints` arrays of exactly 3 numbers in
    [-max_abs, max_abs]; no additional properties.
    """
    v = as_variant(variant)
    props: dict[str, Any] = {}
    for f in v.fields:
        allowed = STOP_VALUES if f == "stop" else FIELD_VALUES[f]
        props[f] = {"type": "string", "enum": list(allowed)}
    props[WAYPOINTS_KEY] = {
        "type": "array",
        "minItems": n_waypoints,
        "maxItems": n_waypoints,
        "items": {
            "type": "array",
            "minItems": 3,
            "maxItems": 3,
            "items": {"type": "number", "minimum": -float(max_abs), "maximum": float(max_abs)},
        },
    }
    return {
        "type": "object",
        "properties": props,
        "required": list(answer_keys(v)),
        "additionalProperties": False,
    }

