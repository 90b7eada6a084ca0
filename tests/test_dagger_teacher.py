"""The teacher's step after a wrong stop in DAgger flights (train.dagger_teacher_stop)."""
import math

import numpy as np
import pytest

from dbfly.data import load_episodes
from dbfly.decision import Decision
from dbfly.evaluation.records import RecordWriter
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine
from dbfly.model.dagger import dagger_settings
from dbfly.policy.dagger_teacher import TeacherAfterWrongStop, teacher_waypoints, wrong_stop
from dbfly.sim.procedural import ProceduralSimulator

HOVER = np.zeros((5, 3))


class AlwaysStops:
    """A learner that stops at every step, wherever it is."""
    name = "always_stops"

    def reset(self, episodes):
        pass

    def act(self, batch):
        return [Decision(waypoints_body=HOVER.copy(), action="hover", stop=True) for _ in batch]


def test_a_wrong_stop_is_a_stop_outside_the_success_radius():
    stop, go = Decision(waypoints_body=HOVER, stop=True), Decision(waypoints_body=HOVER, stop=False)
    target = (0.0, 0.0, 0.0)
    assert wrong_stop(stop, (6.0, 8.0, 0.1), target, 10.0)  # 10.0005 m
    assert not wrong_stop(stop, (6.0, 8.0, 0.0), target, 10.0)  # exactly on the radius: a success
    assert not wrong_stop(go, (60.0, 0.0, 0.0), target, 10.0)


def test_teacher_waypoints_are_the_plans_next_poses_in_the_body_frame():
    pos = np.array([10.0, 20.0, -30.0])
    plan = pos + np.array([[0.0, 1.0, 0.0], [0.0, 2.0, 1.0]])  # east, then east and 1 m down
    east = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # yaw +90 deg: facing east (NED)
    w = teacher_waypoints(plan, pos, east)
    # facing east, east is straight ahead (+x body) and down stays +z; a two-pose plan repeats its last pose
    np.testing.assert_allclose(w, [[1, 0, 0], [2, 0, 1], [2, 0, 1], [2, 0, 1], [2, 0, 1]], atol=1e-9)
    north = (0.0, 0.0, 0.0, 1.0)
    np.testing.assert_allclose(teacher_waypoints(plan, pos, north)[0], [0, 1, 0], atol=1e-9)  # east is to the right


def test_the_setting_is_validated_and_off_by_default():
    assert dagger_settings({}).teacher_stop is False and dagger_settings({"dagger_teacher_stop": True}).teacher_stop
    with pytest.raises(ValueError, match="train.dagger_teacher_stop"):
        dagger_settings({"dagger_teacher_stop": 1})


def test_a_learner_that_always_stops_flies_on_to_the_target_with_the_teachers_steps(tiny_bench, tmp_path):
    """Stopping everywhere ends every flight where it starts (20-90 m away: SR 0); with the teacher's step after
    each wrong stop, the flight follows the expert's plan until the learner's stop is right."""
    eps = load_episodes(tiny_bench, "train")[:4]
    settings = EvalSettings(batch_size=4, max_steps=60)

    def fly(policy, name):
        eng = RolloutEngine(policy, lambda: ProceduralSimulator(image_size=32), settings)
        with RecordWriter(tmp_path / f"{name}.jsonl") as w:
            return eng.run(list(enumerate(eps)), w)

    alone = fly(AlwaysStops(), "alone")
    assert all(r["steps"] == 1 and r["end_reason"] == "stop" and not r["success"] for r in alone)
    teacher = TeacherAfterWrongStop(AlwaysStops(), success_radius=10.0, seed=0, round_=1)
    taught = fly(teacher, "taught")
    for r in taught:
        steps = r["decisions"]
        # decision t is taken at pose t (pose t+1 is after its flight)
        d = [float(np.linalg.norm(np.asarray(p) - np.asarray(r["target"]))) for p in r["positions"][:len(steps)]]
        assert r["end_reason"] == "stop" and r["success"] and d[-1] <= 10.0, (r["id"], r["end_reason"], d[-1])
        # every decision but the last was a wrong stop turned into the teacher's step, the last is the learner's
        assert [s["reason"] for s in steps[:-1]] == ["teacher_after_wrong_stop"] * (len(steps) - 1)
        assert not any(s["stop"] for s in steps[:-1]) and steps[-1]["stop"] and steps[-1]["reason"] is None
        assert all(x > 10.0 for x in d[:-1])  # each of those stops was decided outside the radius
    n = sum(len(r["decisions"]) - 1 for r in taught)
    assert teacher.stats == {"wrong_stops": n, "teacher_steps": n} and n > 4
    capped = TeacherAfterWrongStop(AlwaysStops(), success_radius=10.0, seed=0, round_=1, max_per_episode=2)
    assert all(r["steps"] <= 3 for r in fly(capped, "capped"))
    assert capped.stats["teacher_steps"] <= 2 * len(eps) < capped.stats["wrong_stops"]
