"""Issue 14, items 1 and 9: the closed loop's no-progress rule as released (and ours as a named
option), and label overrides reaching the online corridor state. The simulator here teleports
to the last waypoint, so every distance below is exact and derived by hand."""
import numpy as np
import pytest

from dbfly.data.episode import Episode, Observation, Pose
from dbfly.deliberation import get_thresholds
from dbfly.evaluation.records import RecordWriter
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine, distance_not_decreasing, no_new_best
from dbfly.geometry import yaw_to_quat
from dbfly.decision import Decision
from dbfly.sim.base import Flight

START = np.array([0.0, 0.0, -30.0])


class TeleportSim:
    """Lands exactly on the last waypoint (no collision): the logged pose is known exactly."""

    def reset(self, episode):
        self.pose = Pose(np.asarray(episode.positions[0], float), np.asarray(yaw_to_quat(0.0), float))
        return self._obs()

    def _obs(self):
        img = np.zeros((8, 8, 3), np.uint8)
        return Observation(img, img, Pose(self.pose.position.copy(), self.pose.orientation_xyzw.copy()))

    def fly(self, waypoints_world):
        w = np.asarray(waypoints_world, float)
        start = self.pose.position.copy()
        self.pose = Pose(w[-1].copy(), self.pose.orientation_xyzw)
        return Flight(self._obs(), np.vstack([start, w]), False)

    def close(self):
        pass


class Along:
    """Flies to x = xs[t] (north, yaw 0: body = world offsets) at decision t, then hovers;
    says stop at the decisions in ``stops``."""

    name = "along"

    def __init__(self, xs, stops=()):
        self.xs, self.stops = list(xs), set(stops)

    def reset(self, eps):
        pass

    def act(self, batch):
        out = []
        for it in batch:
            x0 = it.observation.pose.position[0]
            x1 = self.xs[it.step] if it.step < len(self.xs) else x0
            w = np.array([[(x1 - x0) * k / 5, 0.0, 0.0] for k in range(1, 6)])
            out.append(Decision(waypoints_body=w, stop=it.step in self.stops))
        return out


def episode(target_x, prior="front"):
    pos = np.array([START, START + [1.0, 0, 0]])
    return Episode("ep-0", "test", "s", "", "", prior, START + [target_x, 0, 0], pos, np.tile(yaw_to_quat(0.0), (2, 1)))


def fly(policy, ep, tmp_path, thresholds="paper", **kw):
    eng = RolloutEngine(policy, TeleportSim, EvalSettings(batch_size=1, rerun="none", **kw), thresholds)
    with RecordWriter(tmp_path / f"r{len(list(tmp_path.glob('r*.jsonl')))}.jsonl") as w:  # a fresh file per run
        return eng.run([(0, ep)], w)[0]


# --- the rules as pure functions -------------------------------------------------------------
def test_released_rule_on_hand_sequences():
    assert not distance_not_decreasing([5.0] * 9, 10)  # fewer than 10 distances
    assert distance_not_decreasing([5.0] * 10, 10)  # 10 equal ones: none strictly below its predecessor
    assert distance_not_decreasing([9.0, 1.0] + [1.0 + k for k in range(10)], 10)  # only the last 10 count
    assert not distance_not_decreasing([1.0 + k for k in range(9)] + [8.9], 10)  # the last one decreases
    assert no_new_best(10, 10) and not no_new_best(9, 10)


# --- a hovering approach: 75 -> 45 -> 15 -> 5 m, then hovering at 5 m ---------------------------
HOVER = [30.0, 60.0, 70.0]  # x after flights 1-3; target at x = 75


def test_hovering_approach_release_rule(tmp_path):
    # distances 75, 45, 15, 5, 5, ...: the last 10 never decrease once they are all 5, i.e. d_3..d_12:
    # the episode ends after flight 12
    r = fly(Along(HOVER), episode(75.0), tmp_path)
    assert (r["end_reason"], r["steps"], r["success"]) == ("no_progress", 12, False)


def test_hovering_approach_release_rule_ends_before_a_stop_on_that_step(tmp_path):
    # a stop at the 12th decision (t = 11) comes on the step that ends the episode: a failure, 5 m from the target
    r = fly(Along(HOVER, stops={11}), episode(75.0), tmp_path)
    assert (r["end_reason"], r["steps"], r["success"]) == ("no_progress", 12, False)
    assert r["final_distance"] == pytest.approx(5.0)
    r = fly(Along(HOVER, stops={10}), episode(75.0), tmp_path)  # one step earlier the stop counts
    assert (r["end_reason"], r["steps"], r["success"]) == ("stop", 11, True)


def test_hovering_approach_best_distance_rule(tmp_path):
    # new bests at flights 1-3; flights 4-13 are 10 without one: ends after flight 13; a stop on the
    # 12th decision is read first and succeeds (5 m <= 10 m)
    r = fly(Along(HOVER), episode(75.0), tmp_path, no_progress="best_distance")
    assert (r["end_reason"], r["steps"]) == ("no_progress", 13)
    r = fly(Along(HOVER, stops={11}), episode(75.0), tmp_path, no_progress="best_distance")
    assert (r["end_reason"], r["steps"], r["success"]) == ("stop", 12, True)


# --- an oscillating approach: 100 -> 90 -> 95 -> 90 -> 95 ... -----------------------------------
OSC = [10.0, 5.0] * 30  # x after each flight; target at x = 100


def test_oscillating_approach_release_rule(tmp_path):
    # every second distance is strictly below its predecessor (95 -> 90): never 10 without a decrease;
    # the episode runs to the step limit
    r = fly(Along(OSC), episode(100.0), tmp_path, max_steps=30)
    assert (r["end_reason"], r["steps"]) == ("step_limit", 30)


def test_oscillating_approach_best_distance_rule(tmp_path):
    # best 90 after flight 1, never beaten (90 is not < 90): flights 2-11 are 10 without a new best
    r = fly(Along(OSC), episode(100.0), tmp_path, max_steps=30, no_progress="best_distance")
    assert (r["end_reason"], r["steps"]) == ("no_progress", 11)


def test_unknown_rule_is_refused_by_key():
    with pytest.raises(ValueError, match="eval.no_progress='newest'"):
        EvalSettings(no_progress="newest")


# --- item 9: deliberation.overrides reach the online corridor state ---------------------------
class Sideways(Along):
    def act(self, batch):  # 3 m to the right in the first flight, then hover
        return [Decision(waypoints_body=np.array([[0.0, 0.6 * k if it.step == 0 else 0.0, 0.0] for k in range(1, 6)]),
                         stop=it.step == 1) for it in batch]


def corridor_states(cfg_overrides, tmp_path):
    from hydra import compose, initialize_config_dir

    from dbfly.cli.common import CONFIG_DIR
    from dbfly.evaluation.from_config import label_thresholds

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval_app", overrides=list(cfg_overrides))
    r = fly(Sideways([]), episode(50.0), tmp_path, thresholds=label_thresholds(cfg))
    return [d["corridor_state"] for d in r["decisions"]]


def test_label_overrides_reach_the_online_corridor_state(tmp_path):
    # after the first flight p~ = R_0^T (p_1 - p_0) = (0, 3, 0): rho = 3, beta = 90 deg
    # paper preset: rho >= eps_c = 0.5 and beta > gamma -> right deviation
    assert corridor_states([], tmp_path) == ["corridor_centered", "corridor_right_deviation"]
    # deliberation.overrides.eps_c=5: rho = 3 < 5 -> centred, as the training labels would say
    assert corridor_states(["+deliberation.overrides.eps_c=5.0"], tmp_path) == ["corridor_centered"] * 2
    # deliberation.overrides.gamma=1.6 (> 90 deg): beta inside B(front) -> centred
    assert corridor_states(["+deliberation.overrides.gamma=1.6"], tmp_path) == ["corridor_centered"] * 2


def test_label_thresholds_of_a_config():
    from hydra import compose, initialize_config_dir

    from dbfly.cli.common import CONFIG_DIR
    from dbfly.evaluation.from_config import label_thresholds

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval_app", overrides=["deliberation=release", "+deliberation.overrides.eps_m=0.4"])
    assert label_thresholds(cfg) == get_thresholds("release", {"eps_m": 0.4})


def test_dbfly_eval_flies_with_the_overridden_thresholds(tiny_bench, tmp_path):
    """The console script end to end: with eps_c = 1 km every odometry corridor state of a random
    flight is centred (or the down approach of a down prior); without it some deviate."""
    import json
    import subprocess
    import sys

    def states(run, *extra):
        cmd = [sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "policy=random", f"data.root={tiny_bench}",
               "data.split=test", "eval.rerun=none", "eval.progress=false", "eval.max_steps=12", f"hydra.run.dir={run}",
               *extra]
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
        recs = [json.loads(x) for x in (run / "records" / "test.jsonl").read_text().splitlines()]
        return {d["corridor_state"] for rec in recs for d in rec["decisions"]}

    assert states(tmp_path / "paper") - {"corridor_centered", "corridor_down_approach"}
    assert states(tmp_path / "wide", "+deliberation.overrides.eps_c=1000.0") <= {"corridor_centered",
                                                                                 "corridor_down_approach"}
