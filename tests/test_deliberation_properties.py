"""Properties of the labeller: frame invariance, agreement with an independent scalar
implementation, body<->world round trips."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dbfly.bench.label_reference import label_episode_ref
from dbfly.data.episode import Episode
from dbfly.deliberation import PAPER, RELEASE, label_episode, label_episodes
from dbfly.geometry import body_to_world, normalize_quaternion, quat_to_matrix, world_to_body, yaw_to_quat


def random_episode(seed, prior=None, n=None):
    """A wandering expert-like flight: yaw along the path, forward/descending/turning steps."""
    rng = np.random.default_rng(seed)
    n = n or int(rng.integers(3, 40))
    yaw = rng.uniform(-math.pi, math.pi)
    p = np.array([0.0, 0.0, -rng.uniform(5, 40)])
    pos, yaws = [p.copy()], [yaw]
    for _ in range(n - 1):
        yaw += rng.normal(0, 0.3)
        step = rng.uniform(0.0, 1.5)
        p = p + np.array([step * math.cos(yaw), step * math.sin(yaw), rng.normal(0.2, 0.5)])
        pos.append(p.copy())
        yaws.append(yaw)
    pos = np.array(pos)
    tgt = pos[-1] + rng.normal(0, 4, 3) if rng.random() < 0.7 else pos[0] + rng.normal(0, 30, 3)
    prior = prior or ["front_left", "front", "front_right", "down"][int(rng.integers(4))]
    return Episode(f"e{seed}", "train", "s", "", "", prior, tgt, pos, yaw_to_quat(np.array(yaws)))


def transformed(ep, yaw, shift):
    R = quat_to_matrix(yaw_to_quat(yaw))
    q_rot = yaw_to_quat(yaw)
    # world rotation composes on the left of each body->world rotation
    from dbfly.geometry import matrix_to_quat
    ori = matrix_to_quat(R[None] @ quat_to_matrix(ep.orientations))
    return Episode(ep.id, ep.split, ep.scene, "", "", ep.prior, R @ ep.target_position + shift,
                   ep.positions @ R.T + shift, ori), q_rot


COLS = ("corridor_state", "target_direction", "action", "diagnosis", "stop", "excluded")


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.floats(-math.pi, math.pi), st.tuples(*[st.floats(-500, 500)] * 2))
def test_labels_invariant_to_global_yaw_and_translation(seed, yaw, shift_xy):
    ep = random_episode(seed)
    ep2, _ = transformed(ep, yaw, np.array([shift_xy[0], shift_xy[1], 0.0]))
    a, b = label_episode(ep), label_episode(ep2)
    for col in COLS:
        assert a.names(col) == b.names(col) if col not in ("stop",) else np.array_equal(a.stop, b.stop)
    np.testing.assert_allclose(a.waypoints_body, b.waypoints_body, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from(["paper", "release"]), st.sampled_from(["full", "wo_corr", "wo_stop"]))
def test_batched_labeller_matches_scalar_reference(seed, preset, variant):
    ep = random_episode(seed)
    th = PAPER if preset == "paper" else RELEASE
    ref = label_episode_ref(ep, th, stop_mode="proximity" if variant == "wo_stop" else "convergence",
                            use_corridor=variant != "wo_corr")
    got = label_episode(ep, preset=preset, variant=variant)
    assert len(got) == len(ref) == len(ep.positions) - 1
    for r_got, r_ref in zip(got, ref):
        for col in ("corridor_state", "target_direction", "action", "diagnosis", "stop", "excluded"):
            assert r_got[col] == r_ref[col], (col, r_got["t"])
        np.testing.assert_allclose(r_got["waypoints_body"], r_ref["waypoints_body"], atol=1e-9)


def test_batch_of_episodes_equals_each_alone():
    eps = [random_episode(s) for s in range(25)]
    batch = label_episodes(eps)
    offset = 0
    for i, ep in enumerate(eps):
        one = label_episode(ep)
        sl = slice(offset, offset + len(one))
        assert np.all(batch.episode_index[sl] == i)
        for col in ("action", "diagnosis", "corridor_state", "target_direction", "excluded", "stop", "t"):
            assert np.array_equal(getattr(batch, col)[sl], getattr(one, col))
        offset += len(one)
    assert offset == len(batch)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 1e-3),
       st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
       st.lists(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3), min_size=1, max_size=6))
def test_waypoints_round_trip_body_world(q, p, w):
    q, p, w = normalize_quaternion(np.array(q)), np.array(p), np.array(w)
    back = world_to_body(body_to_world(w, p, q), p, q)
    np.testing.assert_allclose(back, w, atol=1e-8)
    # and the rotation is orthonormal with det +1
    R = quat_to_matrix(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
