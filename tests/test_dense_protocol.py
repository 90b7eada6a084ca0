"""eval.protocol=dense: oracle success over every executed position, not only the logged poses.

A scripted flight passes the target 8 m abeam between two logged poses 100 m apart (each ~50.6 m
from it): dense OSR true, logged OSR false. Its twin passes 12 m abeam: false under both."""
import json
import subprocess
import sys

import numpy as np
import pytest

from dbfly.data.episode import Episode, Observation, Pose
from dbfly.evaluation.records import RecordWriter, records_path
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine
from dbfly.evaluation.runner import metrics_from_run
from dbfly.geometry import yaw_to_quat
from dbfly.decision import Decision
from dbfly.sim.base import Flight

START = np.array([0.0, 0.0, -20.0])  # yaw 0: body axes = world axes (x north, y east, z down)
Q = yaw_to_quat(0.0)


class StraightLineSim:
    """Flies the waypoints as straight segments sampled every 0.5 m; blank views, no obstacles."""

    def reset(self, ep):
        self.p = np.asarray(ep.positions[0], float)
        return self._obs()

    def _obs(self):
        blank = np.zeros((8, 8, 3), np.uint8)
        return Observation(blank, blank, Pose(self.p.copy(), Q.copy()))

    def fly(self, waypoints_world):
        pts = np.vstack([self.p, waypoints_world])
        flown = [self.p]
        for a, b in zip(pts[:-1], pts[1:]):
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / 0.5)) + 1)
            flown += [a + (b - a) * s for s in np.linspace(0.0, 1.0, n)[1:]]
        self.p = pts[-1].copy()
        return Flight(self._obs(), np.array(flown), False)

    def close(self):
        pass


class FlyPast:
    """One step 100 m straight ahead (waypoints every 20 m), then stop."""
    name = "fly_past"

    def reset(self, eps):
        pass

    def act(self, batch):
        w = np.array([[20.0 * k, 0.0, 0.0] for k in range(1, 6)])
        return [Decision(waypoints_body=w, stop=True) for _ in batch]


def episode(eid, abeam):
    target = START + [50.0, abeam, 0.0]
    return Episode(eid, "test", "scene", "", "", "front", target, np.array([START, target]), np.array([Q, Q]))


def test_dense_protocol_sees_the_pass_between_logged_poses(tmp_path):
    eps = [episode("near", 8.0), episode("far", 12.0)]
    engine = RolloutEngine(FlyPast(), StraightLineSim, EvalSettings(batch_size=2))
    with RecordWriter(records_path(tmp_path, "test")) as w:
        recs = {r["id"]: r for r in engine.run(list(enumerate(eps)), w)}
    logged = np.hypot(50.0, 8.0), np.hypot(50.0, 12.0)  # both logged poses, start and end, are this far
    for (eid, d), dense in zip(zip(("near", "far"), logged), (True, False)):
        r = recs[eid]
        assert r["steps"] == 1 and r["end_reason"] == "stop" and not r["success"]
        np.testing.assert_allclose(r["positions"], [START, START + [100.0, 0.0, 0.0]], atol=1e-9)
        assert r["min_distance"] == pytest.approx(d) and r["final_distance"] == pytest.approx(d)
        assert r["oracle_success"] is False and r["oracle_success_dense"] is dense, eid
    # the protocol is chosen when metrics are computed: in-process and through dbfly-eval metrics
    assert metrics_from_run(tmp_path, "dbfly", n_boot=50)["test"]["OSR"] == 0.0
    assert metrics_from_run(tmp_path, "dense", n_boot=50)["test"]["OSR"] == pytest.approx(50.0)
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "metrics", "tracking=none", "eval.protocol=dense",
                        f"hydra.run.dir={tmp_path}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())["test"]
    assert m["OSR"] == pytest.approx(50.0) and m["SR"] == 0.0 and m["protocol"] == "dense"
