"""Waypoint executor and expert planner of the procedural simulator."""
import numpy as np
import pytest

from dbfly.geometry import quat_to_yaw, world_to_body
from dbfly.sim.expert import ExpertPlanningError, plan_expert
from dbfly.sim.flight import fly_waypoints, segment_yaws
from dbfly.sim.layout import make_world
from dbfly.sim.world import COLOURS, KIND_OBSTACLE, STYLES, add_boxes, add_object, empty_world, sample_object_position


def test_straight_five_metres_at_one_metre_per_second():
    w = empty_world()
    start = np.array([0.0, 0.0, -10.0])
    wps = start + np.array([[k, 0.0, 0.0] for k in range(1, 6)])
    r = fly_waypoints(w, start, 0.3, wps, speed=1.0, sample_spacing=0.1)
    assert not r.collided and r.collision_index is None
    assert r.duration_s == pytest.approx(5.0)
    np.testing.assert_allclose(r.final_position, wps[-1], atol=1e-12)
    assert len(r.positions) == 51 and len(r.orientations) == 51 and len(r.times) == 51
    np.testing.assert_allclose(np.diff(r.positions[:, 0]), 0.1, atol=1e-12)
    np.testing.assert_allclose(r.times, np.arange(51) * 0.1, atol=1e-12)
    # the start keeps its yaw, every later sample faces north (the path direction)
    yaws = quat_to_yaw(r.orientations)
    assert yaws[0] == pytest.approx(0.3) and np.allclose(yaws[1:], 0.0)
    np.testing.assert_allclose(r.final_orientation, r.orientations[-1])
    # twice the speed halves the time
    assert fly_waypoints(w, start, 0.0, wps, speed=2.0).duration_s == pytest.approx(2.5)


def test_yaw_follows_path_and_holds_when_vertical():
    w = empty_world()
    start = np.array([0.0, 0.0, -20.0])
    wps = np.array([[0, 3, -20], [0, 3, -17], [0, 3.2, -15.0], [-4, 3.2, -15]])  # east, down, down+drift, south
    r = fly_waypoints(w, start, 1.0, wps)
    yaws = quat_to_yaw(r.orientations)
    seg_of = np.searchsorted(np.cumsum([3, 3, np.hypot(0.2, 2), 4]), r.times - 1e-9)
    assert np.allclose(yaws[1:][seg_of[1:] == 0], np.pi / 2)
    assert np.allclose(yaws[1:][seg_of[1:] == 1], np.pi / 2)  # vertical: keeps east
    assert np.allclose(yaws[1:][seg_of[1:] == 2], np.pi / 2)  # near-vertical drift: keeps east
    assert np.allclose(np.abs(yaws[1:][seg_of[1:] == 3]), np.pi)  # south
    assert r.duration_s == pytest.approx(3 + 3 + np.hypot(0.2, 2) + 4)
    np.testing.assert_allclose(segment_yaws(np.zeros((2, 3)), 0.5), [0.5, 0.5])


def test_waypoint_into_building_collides_at_first_inside_sample():
    w = empty_world()
    add_boxes(w, [10.05, 0.0, -10.0], [1.0, 5.0, 10.0], 0.0, [90, 90, 90], KIND_OBSTACLE, "building")
    start = np.array([0.0, 0.0, -5.0])
    r = fly_waypoints(w, start, 0.0, np.array([[5.0, 0, -5], [20.0, 0, -5]]), sample_spacing=0.1)
    assert r.collided
    # samples at x = 0.1 k; the wall is at x = 9.05, so the first inside sample is x = 9.1 (k = 91)
    assert r.collision_index == 91 and len(r.positions) == 92
    assert r.final_position[0] == pytest.approx(9.1)
    assert r.duration_s == pytest.approx(9.1)
    assert w.obstacle_hit(r.positions[-1:])[0] and not w.obstacle_hit(r.positions[:-1]).any()
    # clearance makes the collision earlier: inflated wall at 8.55 -> first sample 8.6
    assert fly_waypoints(w, start, 0.0, np.array([[20.0, 0, -5]]), clearance=0.5).collision_index == 86


def test_flying_into_the_ground_is_a_collision():
    w = empty_world()
    r = fly_waypoints(w, np.array([0.0, 0, -2.0]), 0.0, np.array([[0.0, 0, 1.0]]), sample_spacing=0.1)
    assert r.collided and r.positions[r.collision_index][2] >= 0.0 and r.positions[r.collision_index - 1][2] < 0
    assert r.collision_index == 20  # z = -2 + 0.1 k >= 0 first at k = 20
    r = fly_waypoints(w, np.array([0.0, 0, -2.0]), 0.0, np.array([[5.0, 0, -2.0]]))
    assert not r.collided
    r = fly_waypoints(w, np.array([0.0, 0, -2.0]), 0.0, np.array([[5.0, 0, -2.0]]), ground_clearance=2.5)
    assert r.collided and r.collision_index == 1
    r = fly_waypoints(w, np.array([1.0, 2, -3.0]), 0.2, np.zeros((0, 3)))  # nothing to fly
    assert r.duration_s == 0.0 and len(r.positions) == 1 and not r.collided


CATS = {"city": ["car", "truck", "person"], "park": ["bench", "dog", "tent"], "waterfront": ["boat", "person"],
        "industrial": ["container", "forklift", "van"]}


def make_case(style, seed, prior):
    rng = np.random.default_rng([seed, STYLES.index(style)])
    w = make_world(style, rng)
    cat = CATS[style][seed % len(CATS[style])]
    xy = sample_object_position(w, cat, rng, center=[0, 0], radius=60)
    oid = add_object(w, cat, list(COLOURS)[seed % len(COLOURS)], xy, float(rng.uniform(-3, 3)), rng)
    for _ in range(4):
        c2 = CATS[style][int(rng.integers(len(CATS[style])))]
        xy2 = sample_object_position(w, c2, rng, center=xy, radius=35)
        if xy2 is not None:
            add_object(w, c2, "white", xy2, 0.0, rng)
    tgt = w.object_center(oid)
    for _ in range(200):
        alt = rng.uniform(10, 40)
        b = rng.uniform(-np.pi, np.pi)
        if prior == "down":
            d, yaw = rng.uniform(0, 0.8 * alt), rng.uniform(-np.pi, np.pi)
        else:
            d = rng.uniform(25, 110)
            yaw = b - {"front": rng.uniform(-0.25, 0.25), "side": rng.choice([-1, 1]) * rng.uniform(0.6, 1.5)}[prior]
        start = np.array([tgt[0] - d * np.cos(b), tgt[1] - d * np.sin(b), -alt])
        if not w.obstacle_hit(start[None], clearance=3.0)[0]:
            return w, start, yaw, tgt, rng
    raise AssertionError("no free start")


def dense(positions, step=0.05):
    seg = np.diff(positions, axis=0)
    n = np.maximum(np.ceil(np.linalg.norm(seg, axis=-1) / step).astype(int), 1)
    return np.vstack([positions[0]] + [positions[i] + np.linspace(0, 1, n[i] + 1)[1:, None] * seg[i]
                                       for i in range(len(seg))])


@pytest.mark.parametrize("style", STYLES)
def test_expert_paths_are_safe_and_reach_the_target(style):
    for seed, prior in enumerate(["front", "down", "side", "front"]):
        w, start, yaw, tgt, rng = make_case(style, seed, prior)
        pos, ori = plan_expert(w, start, yaw, tgt, rng, success_radius=10.0, spacing=1.0)
        assert pos.shape[1] == 3 and ori.shape == (len(pos), 4) and len(pos) >= 5
        np.testing.assert_allclose(pos[0], start)
        assert quat_to_yaw(ori[0]) == pytest.approx(yaw, abs=1e-9) or abs(
            (quat_to_yaw(ori[0]) - yaw + np.pi) % (2 * np.pi) - np.pi) < 1e-9
        # collision-free with the objects included, on an independent dense resampling
        assert not w.obstacle_hit(dense(pos), clearance=0.3, ground_clearance=0.3).any()
        # ends inside the success radius, a few metres above the target
        d_end = np.linalg.norm(pos[-1] - tgt)
        assert d_end <= 10.0 and -pos[-1, 2] > -tgt[2] + 1.0
        # ~1 m logging except the decelerating end: steps never exceed the spacing
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
        assert steps.max() <= 1.0 + 1e-9 and (len(steps) < 10 or np.median(steps[:-5]) >= 0.85)
        # the last steps shrink: the final five are non-increasing and end well below 0.5 m
        tail = steps[-5:]
        assert np.all(np.diff(tail) <= 1e-9) and tail[-1] < 0.5 and tail[0] > tail[-1]
        # yaw follows the horizontal path direction on mostly horizontal steps
        d = np.diff(pos, axis=0)
        hz = np.hypot(d[:, 0], d[:, 1])
        flat = hz > 0.9 * steps
        heading = np.arctan2(d[flat, 1], d[flat, 0])
        err = (quat_to_yaw(ori[1:][flat]) - heading + np.pi) % (2 * np.pi) - np.pi
        assert np.all(np.abs(err) < 1e-6)


def test_expert_shows_the_paper_manoeuvres():
    """Across episodes: turns (forward_left/right), glides (forward_down), vertical descents
    with lateral offsets (align_*_down), and convergence at the end (stop)."""
    seen = set()
    for seed, (style, prior) in enumerate([(s, p) for p in ("down", "side", "front") for s in STYLES]):
        w, start, yaw, tgt, rng = make_case(style, seed, prior)
        pos, ori = plan_expert(w, start, yaw, tgt, rng)
        T = len(pos)
        for t in range(T - 1):
            idx = np.minimum(t + np.arange(1, 6), T - 1)
            wk = world_to_body(pos[idx], pos[t], ori[t])
            m = np.linalg.norm(np.diff(np.vstack([np.zeros(3), wk]), axis=0), axis=-1)
            dx, dy, dz = wk[-1]
            if m[-1] < 0.5 and m[0] - m[-1] > 0 and np.linalg.norm(pos[idx[-1]] - tgt) < 10:
                seen.add("stop")
            elif dz > 0.5 and abs(dx) < 2:
                seen.add("align_down" if abs(dy) > 0.25 else "descend")
            elif dx > 0.5:
                th = np.arctan2(dy, dx)
                seen.add("turn" if abs(th) > np.pi / 6 else "forward_down" if wk[-1, 2] / 5 > 0.25 and dx / 5 > 0.5
                         else "forward")
    assert seen >= {"stop", "align_down", "descend", "turn", "forward_down", "forward"}


def test_expert_planning_failures_raise():
    w = empty_world()
    add_boxes(w, [0.0, 0.0, -30.0], [40.0, 40.0, 30.0], 0.0, [90, 90, 90], KIND_OBSTACLE, "building")
    with pytest.raises(ExpertPlanningError):  # start inside an obstacle
        plan_expert(w, np.array([0.0, 0.0, -10.0]), 0.0, np.array([60.0, 0.0, -0.5]), np.random.default_rng(0))
    with pytest.raises(ExpertPlanningError):  # target buried deep inside a huge block
        plan_expert(w, np.array([-80.0, 0.0, -20.0]), 0.0, np.array([0.0, 0.0, -0.5]), np.random.default_rng(0))
