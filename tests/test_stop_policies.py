"""Stop policies: thresholds on predicted motion and the oracle detector, by hand."""
import numpy as np
import pytest

from dbfly.data.episode import Observation, Pose
from dbfly.policy.base import StepInput
from dbfly.decision import Decision
from dbfly.policy.stopping import DetectorStop, ThresholdStop, WithStop


def item(extras=None):
    obs = Observation(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4, 3), np.uint8), Pose(np.zeros(3), np.r_[0, 0, 0, 1.0]),
                      extras or {})
    return StepInput(None, obs, "corridor_centered", 0)


def dec(xs):
    return Decision(waypoints_body=np.array([[x, 0, 0] for x in xs], float))


def test_threshold_stop():
    s = ThresholdStop()
    assert s(dec([0.5, 0.9, 1.2, 1.4, 1.5]), item())  # m = .5,.4,.3,.2,.1; |w_K| = 1.5
    assert not s(dec([1.0, 1.8, 2.4, 2.8, 3.0]), item())  # converging but |w_K| = 3 > 2
    assert not s(dec([0.3, 0.6, 0.9, 1.2, 1.5]), item())  # constant steps: kappa = 0
    assert not s(dec([0.1, 0.2, 0.3, 0.9, 1.5]), item())  # growing: m_K = .6


def masks(depth_at_target):
    oid = np.zeros((8, 8), np.int32)
    oid[2:5, 3:6] = 7  # target, centroid pixel (3, 4)
    depth = np.full((8, 8), 50.0, np.float32)
    depth[3, 4] = depth_at_target
    return {"target_object_id": 7, "front_object_id": oid, "front_depth": depth,
            "down_object_id": np.zeros((8, 8), np.int32), "down_depth": np.full((8, 8), 30.0, np.float32)}


def test_detector_stop_depth_at_mask_centre():
    s = DetectorStop(max_depth=18.0)
    assert s.target_depth(item(masks(12.0))) == pytest.approx(12.0)
    assert s(dec([1, 2, 3, 4, 5]), item(masks(12.0)))
    assert not s(dec([1, 2, 3, 4, 5]), item(masks(19.0)))
    assert not DetectorStop(max_depth=8.0)(dec([1, 2, 3, 4, 5]), item(masks(12.0)))
    none = masks(1.0)
    none["front_object_id"][:] = 0
    assert s.target_depth(item(none)) is None and not s(dec([1, 2, 3, 4, 5]), item(none))


def test_detector_needs_masks():
    with pytest.raises(ValueError, match="object masks"):
        DetectorStop()(dec([1, 2, 3, 4, 5]), item({}))


def test_with_stop_replaces_flag():
    class P:
        name = "p"

        def reset(self, eps):
            pass

        def act(self, batch):
            return [Decision(waypoints_body=np.zeros((5, 3)), stop=False) for _ in batch]

    w = WithStop(P(), DetectorStop())
    assert w.act([item(masks(5.0))])[0].stop is True
