"""dbfly-eval behaviour: what a policy did with its views, from its records (hand-built episodes)."""
import json
import math
import subprocess
import sys

import pytest

from dbfly.evaluation.behaviour import approach, behaviour, collision_of, final_offset, stop_side, true_directions

LEVEL = [0.0, 0.0, 0.0, 1.0]  # xyzw, yaw 0: body = NED


def _records():
    # A: prior front. t0: the target 30 m ahead, 5 m below -> front; t1: the vehicle moved 30 m left
    #    (west), so the target is 45 deg to the right -> front_right (PAPER: |phi| > 15 deg).
    a = {"id": "a", "split": "test", "prior": "front", "end_reason": "stop", "final_distance": 5.0, "success": True,
         "target": [30.0, 0.0, 5.0], "positions": [[0, 0, 0], [0, -30, 0]], "orientations": [LEVEL, LEVEL],
         "decisions": [{"t": 0, "target_direction": "front"}, {"t": 1, "target_direction": "front"}]}
    # B: prior front; t0: the target 20 m below, 1 m ahead -> down (elevation 87 deg >= 45); answered down.
    #    t1: a decision without a target direction (a variant without the field).
    b = {"id": "b", "split": "test", "prior": "front", "end_reason": "collision", "final_distance": 30.0, "success": False,
         "target": [1.0, 0.0, 20.0], "positions": [[0, 0, 0], [0, 0, 0]], "orientations": [LEVEL, LEVEL],
         "decisions": [{"t": 0, "target_direction": "down"}, {"t": 1, "target_direction": None}]}
    return [a, b]


def test_true_directions_by_hand():
    a, b = _records()
    assert true_directions(a, [0, 1]) == ["front", "front_right"]
    assert true_directions(b, [0]) == ["down"]
    c = {**a, "target": [30.0, -30.0, 5.0]}  # 45 deg to the left from the origin
    assert true_directions(c, [0]) == ["front_left"]


def test_behaviour_counts_by_hand():
    got = behaviour(_records())
    # decisions with a direction: a0 (copied, prior right), a1 (copied, prior wrong, wrong), b0 (prior wrong, right)
    assert got["decisions"] == 3 and got["without_direction"] == 1
    assert math.isclose(got["prior_copied"], 2 / 3) and got["prior_wrong_decisions"] == 2
    assert got["right_where_prior_wrong"] == 0.5
    assert (got["stops"], got["stops_near"]) == (1, 1) and got["end_reasons"] == {"stop": 1, "collision": 1}
    assert behaviour(_records(), near_m=4.0)["stops_near"] == 0  # the stop ended 5 m away
    empty = behaviour([])
    assert empty["decisions"] == 0 and math.isnan(empty["prior_copied"])


def test_approach_by_hand():
    a, b = _records()
    assert approach(a) == ("success", 5.0)  # closest horizontally at t0 (30 m; t1 42 m), 5 m above the target
    assert approach(b) == ("passed_above", 20.0)  # 1 m off horizontally, 20 m above: never within 10 m in 3D
    # flew 30 m to 6 m short of a target 6 m below (8.5 m in 3D), then on past it: near, no stop
    c = {**b, "target": [36.0, 0.0, 6.0], "positions": [[0, 0, 0], [30, 0, 0], [60, 0, 0]]}
    assert approach(c) == ("near_missed", 6.0)
    assert approach(c, near_m=8.0) == ("passed_above", 6.0)  # 6 m off horizontally, 8.5 m in 3D
    d = {**b, "target": [0.0, 40.0, 2.0], "positions": [[0, 0, 0], [25, 0, 0]]}  # flew away: 40 m at best
    assert approach(d) == ("never_near", 2.0)
    got = behaviour([a, b, c, d])
    assert got["approach"] == {"success": 1, "near_missed": 1, "passed_above": 1, "never_near": 1}
    assert got["passed_above_median_height"] == 20.0
    assert math.isnan(behaviour([a])["passed_above_median_height"])


def test_cli_behaviour_reads_the_run_records(tmp_path):
    run = tmp_path / "run"
    (run / "records").mkdir(parents=True)
    (run / "records" / "test.jsonl").write_text("".join(json.dumps(r) + "\n" for r in _records()))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "behaviour", f"+runs=[{run}]", f"hydra.run.dir={out}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    saved = json.loads((out / "behaviour.json").read_text())[str(run)]["test"]
    assert saved["decisions"] == 3 and saved["right_where_prior_wrong"] == 0.5
    assert "prior copied 67%" in r.stdout and "without a direction 1" in r.stdout
    assert saved["approach"] == {"success": 1, "near_missed": 0, "passed_above": 1, "never_near": 0}
    assert "passed above 1 (median 20.0 m high)" in r.stdout
    assert saved["collisions"]["unrecorded"] == 1 and "collisions: target 0  object 0  obstacle 0  ground 0  unrecorded 1" in r.stdout
    assert saved["wrong_stop_sides"] == {"ahead": 0, "beside": 0, "behind": 0} and "the target ahead 0, beside 0, behind 0" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "behaviour", f"+runs=[{tmp_path / 'none'}]",
                          f"hydra.run.dir={out}"], capture_output=True, text=True)
    assert bad.returncode != 0 and "no records" in (bad.stderr + bad.stdout)


def test_collisions_by_what_was_hit_and_the_wrong_stops_by_hand():
    a, b = _records()  # a: a successful stop; b: a collision recorded before the kind event existed
    g = {**b, "id": "g", "collision": True, "sim_events": {"collision_ground": 1, "stuck": 2}}
    t = {**b, "id": "t", "collision": True, "sim_events": {"collision_target": 1}}
    # wrong stops: 12 m east and 4 m above the target (z 0 against 4), then 5 m east and 10 m above
    w1 = {**a, "id": "w1", "success": False, "final_distance": 12.6, "target": [0.0, 0.0, 4.0],
          "positions": [[30, 0, 0], [12, 0, 0]]}
    w2 = {**w1, "id": "w2", "target": [0.0, 0.0, 0.0], "positions": [[30, 0, 0], [3, 4, -10]]}
    got = behaviour([a, b, g, t, w1, w2])
    assert got["collisions"] == {"target": 1, "object": 0, "obstacle": 0, "ground": 1, "unrecorded": 1}
    assert got["wrong_stops"] == 2
    assert got["wrong_stop_median_horizontal"] == pytest.approx((12.0 + 5.0) / 2)
    assert got["wrong_stop_median_height"] == pytest.approx((4.0 + 10.0) / 2)
    assert collision_of(a) is None and final_offset(w2) == pytest.approx((5.0, 10.0))
    with pytest.raises(ValueError, match="2 collisions"):
        collision_of({**g, "sim_events": {"collision_ground": 1, "collision_object": 1}})
    assert math.isnan(behaviour([a])["wrong_stop_median_height"])
    # heading north (yaw 0) at both wrong stops: w1's target due south (180 deg: flew past), w2's 3 m south and
    # 4 m west (atan2(-4, -3) = -126.9 deg: to one side)
    assert got["wrong_stop_sides"] == {"ahead": 0, "beside": 1, "behind": 1}


def test_wrong_stop_sides_by_hand():
    import math as m

    def at(yaw_deg, target):  # a stop at the origin, heading yaw_deg (NED: 0 north, 90 east)
        h = m.radians(yaw_deg) / 2
        return {"positions": [[0.0, 0.0, -5.0]], "orientations": [[0.0, 0.0, m.sin(h), m.cos(h)]], "target": target}

    assert stop_side(at(0, [20.0, 5.0, 0.0])) == "ahead"  # 14 deg right of the heading: stopped short
    assert stop_side(at(0, [-20.0, 1.0, 0.0])) == "behind"  # 177 deg: flew past
    assert stop_side(at(0, [1.0, -20.0, 0.0])) == "beside"  # 87 deg to the left
    assert stop_side(at(90, [1.0, 20.0, 0.0])) == "ahead"  # heading east, the target east: 3 deg
    assert stop_side(at(90, [20.0, 1.0, 0.0])) == "beside"  # heading east, the target north: 87 deg to the left
    assert stop_side(at(180, [20.0, 0.0, 0.0])) == "behind"  # heading south, the target north
    assert stop_side(at(0, [20.0, 20.0, 0.0])) == "ahead" and stop_side(at(0, [20.0, 20.5, 0.0])) == "beside"  # 45 deg
