"""What a policy did with its views, from its episode records (``dbfly-eval behaviour``).

The success rate says whether it arrived; these say why not, for a VLM policy that answers a
``target_direction``:

- **prior copied**: the share of decisions whose target direction is the prompt's prior. A model
  that ignores its views copies it (the prior is right in most training states);
- **right where the prior is wrong**: among the decisions at states where the true direction
  (PROTOCOL section 2's rule on r = R^T (p_target - p), as the labels) differs from the prior, the
  share that answer the true one: reading the direction from the views, not the prompt;
- **stops near**: stops that end within `near_m` of the target, against all stops;
- **approach**: each failed episode by how near it came, from its logged poses: `near_missed` (a
  pose within `near_m` in 3D, so OSR counts it, but no stop there), `passed_above` (a pose within
  `near_m` horizontally, never in 3D: it came over the target too high), `never_near` (no pose
  within `near_m` horizontally: the direction or the reach failed), with the median height above
  the target at the horizontally closest pose of the `passed_above` episodes;
- **collisions by what was hit** (the simulator's `collision_<kind>` flight event in the record's
  `sim_events`: target, object, obstacle, ground); a collision whose simulator names no kind (AirSim,
  records older than the event) is counted as `unrecorded`;
- **wrong stops**: the median horizontal distance and height above the target at the stops that failed, and
  where the target lay from the vehicle's heading there (STOP_SIDES): `ahead` (within 45 deg of it: it stopped
  short), `beside` (45-135 deg: it went by to one side) or `behind` (beyond 135 deg: it flew past).

Decisions without a target direction (variants without the field) are counted and left out.
"""
from __future__ import annotations

from collections import Counter
from typing import Iterable

import numpy as np

from ..deliberation.decision_chain import target_direction
from ..deliberation.presets import PAPER
from ..geometry import world_to_body
from ..sim.flight import COLLISION_KINDS
from ..vocab import DIRECTIONS

__all__ = ["true_directions", "approach", "collision_of", "final_offset", "stop_side", "behaviour"]
APPROACH = ("success", "near_missed", "passed_above", "never_near")
STOP_SIDES = ("ahead", "beside", "behind")


def _target_in_body(record: dict, t: int) -> np.ndarray:
    """r = R_t^T (p_target - p_t): the target in the body frame of logged pose t (PROTOCOL section 2)."""
    return np.asarray(world_to_body(np.asarray(record["target"], float), np.asarray(record["positions"][t], float),
                                    np.asarray(record["orientations"][t], float)))


def true_directions(record: dict, steps: Iterable[int], thresholds=PAPER) -> list[str]:
    """The target direction the label rule gives at each step t of an episode record."""
    steps = list(steps)
    if not steps:
        return []
    rel = np.stack([_target_in_body(record, t) for t in steps])
    return [DIRECTIONS[int(d)] for d in target_direction(rel, thresholds)]


def approach(record: dict, near_m: float = 10.0) -> tuple[str, float]:
    """How near an episode came (APPROACH), and its height above the target (m, -z in NED) at
    the logged pose horizontally closest to it."""
    d = np.asarray(record["positions"], float) - np.asarray(record["target"], float)
    horizontal, height = np.linalg.norm(d[:, :2], axis=1), -d[:, 2]
    closest = int(np.argmin(horizontal))
    if record["success"]:
        kind = "success"
    elif np.linalg.norm(d, axis=1).min() <= near_m:
        kind = "near_missed"
    elif horizontal[closest] <= near_m:
        kind = "passed_above"
    else:
        kind = "never_near"
    return kind, float(height[closest])


def collision_of(record: dict) -> "str | None":
    """What a collided episode hit (COLLISION_KINDS, or "unrecorded"); None without a collision."""
    if not (record.get("collision") or record.get("end_reason") == "collision"):
        return None
    kinds = [k for k in COLLISION_KINDS if (record.get("sim_events") or {}).get(f"collision_{k}")]
    if len(kinds) > 1:
        raise ValueError(f"episode {record.get('id')!r} records {len(kinds)} collisions ({kinds}); a collision ends it")
    return kinds[0] if kinds else "unrecorded"


def final_offset(record: dict) -> tuple[float, float]:
    """Horizontal distance to the target and height above it (m, -z in NED) at the last logged pose."""
    d = np.asarray(record["positions"][-1], float) - np.asarray(record["target"], float)
    return float(np.linalg.norm(d[:2])), float(-d[2])


def stop_side(record: dict) -> str:
    """Where the target lay from the heading at the last logged pose (STOP_SIDES), by its body-frame azimuth."""
    r = _target_in_body(record, -1)
    azimuth = abs(np.degrees(np.arctan2(r[1], r[0])))
    return "ahead" if azimuth <= 45.0 else ("beside" if azimuth <= 135.0 else "behind")


def behaviour(records: Iterable[dict], near_m: float = 10.0, thresholds=PAPER) -> dict:
    """Counts and shares over the records' decisions (see the module docstring)."""
    n = copied = prior_wrong = right = no_field = 0
    ends, stops, near = Counter(), 0, 0
    kinds, above = Counter({k: 0 for k in APPROACH}), []
    hits, wrong = Counter({k: 0 for k in COLLISION_KINDS + ("unrecorded",)}), []
    sides = Counter({k: 0 for k in STOP_SIDES})
    for r in records:
        ends[r["end_reason"]] += 1
        if (hit := collision_of(r)) is not None:
            hits[hit] += 1
        if r["end_reason"] == "stop" and not r["success"]:
            wrong.append(final_offset(r))
            sides[stop_side(r)] += 1
        kind, height = approach(r, near_m)
        kinds[kind] += 1
        if kind == "passed_above":
            above.append(height)
        if r["end_reason"] == "stop":
            stops += 1
            near += bool(r["final_distance"] <= near_m)
        decs = [d for d in r.get("decisions", []) if d.get("target_direction")]
        no_field += len(r.get("decisions", [])) - len(decs)
        for d, true in zip(decs, true_directions(r, [int(d["t"]) for d in decs], thresholds)):
            n += 1
            copied += d["target_direction"] == r["prior"]
            if true != r["prior"]:
                prior_wrong += 1
                right += d["target_direction"] == true
    share = lambda a, b: a / b if b else float("nan")  # noqa: E731
    return {"decisions": n, "prior_copied": share(copied, n), "prior_wrong_decisions": prior_wrong,
            "right_where_prior_wrong": share(right, prior_wrong), "without_direction": no_field,
            "stops": stops, "stops_near": near, "near_m": float(near_m), "end_reasons": dict(ends),
            "approach": dict(kinds), "passed_above_median_height": float(np.median(above)) if above else float("nan"),
            "collisions": dict(hits), "wrong_stops": len(wrong), "wrong_stop_sides": dict(sides),
            "wrong_stop_median_horizontal": float(np.median([w[0] for w in wrong])) if wrong else float("nan"),
            "wrong_stop_median_height": float(np.median([w[1] for w in wrong])) if wrong else float("nan")}
