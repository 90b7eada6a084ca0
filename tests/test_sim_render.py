"""Numpy renderer: camera model, depth, masks, determinism; GL backend agreement (speed: dbfly-bench)."""
import json

import numpy as np
import pytest

from dbfly.data.episode import Pose
from dbfly.geometry import yaw_to_quat
from dbfly.sim.render import GROUND_ID, SKY_ID, observe, project_points, render, render_views
from dbfly.sim.layout import make_world
from dbfly.sim.world import KIND_OBSTACLE, World, add_boxes, add_object, sample_object_position

S = 128
C = S // 2  # pixels C-1 and C straddle the optical axis


def box_world(center, half, yaw=0.0):
    w = World.from_dict(json.loads(json.dumps(_empty().to_dict())))
    add_boxes(w, center, half, yaw, [200, 40, 40], KIND_OBSTACLE, "building")
    return w


def _empty():
    from dbfly.sim.world import empty_world

    return empty_world("city", background="pavement", background_colour=(150, 150, 150))


def test_box_straight_ahead_at_image_centre_with_depth():
    w = box_world([30.0, 0.0, -10.0], [1.0, 2.0, 2.0])
    out = render(w, [0.0, 0.0, -10.0], yaw_to_quat(0.0), "front", S)
    assert out.rgb.shape == (S, S, 3) and out.rgb.dtype == np.uint8
    assert out.object_id.dtype == np.int32 and out.depth.dtype == np.float32
    centre = out.object_id[C - 1:C + 1, C - 1:C + 1]
    assert np.all(centre == 1)
    # the near face is at x = 29: planar depth 29 m on every pixel of that face
    np.testing.assert_allclose(out.depth[C - 1:C + 1, C - 1:C + 1], 29.0, rtol=1e-5)
    # its projected half-width: f * 2 m / 29 m with f = 64 px -> about 4.4 px either side
    cols = np.flatnonzero(out.object_id[C] == 1)
    assert abs(len(cols) - 2 * 64 * 2 / 29) <= 2 and abs(cols.mean() + 0.5 - C) <= 1
    # the upper half above the horizon is sky (level camera): id -1, depth inf
    assert out.object_id[0, 0] == SKY_ID and np.isinf(out.depth[0, 0])
    assert out.object_id[-1, 0] == GROUND_ID and np.isfinite(out.depth[-1, 0])


def test_box_to_the_right_and_yaw_moves_it():
    w = box_world([20.0, 8.0, -10.0], [1.0, 1.0, 1.0])
    q0, q90 = yaw_to_quat(0.0), yaw_to_quat(np.pi / 2)
    p = [0.0, 0.0, -10.0]
    cols = np.flatnonzero((render(w, p, q0, "front", S).object_id == 1).any(0))
    # expected column of the box centre: C + f * 8 / 20 = 64 + 25.6
    assert cols.min() > C and abs(cols.mean() + 0.5 - (C + 64 * 8 / 20)) < 2
    # yawed 90 deg (facing east) the box is north, i.e. to the left: C - f * 20 / 8 is off-screen
    assert not (render(w, p, q90, "front", S).object_id == 1).any()
    w2 = box_world([8.0, 20.0, -10.0], [1.0, 1.0, 1.0])  # north-east, seen facing east: left
    cols = np.flatnonzero((render(w2, p, q90, "front", S).object_id == 1).any(0))
    assert cols.max() < C and abs(cols.mean() + 0.5 - (C - 64 * 8 / 20)) < 2


def test_down_view_ground_depth_equals_altitude_and_orientation():
    w = _empty()
    for h in (5.0, 23.0):
        out = render(w, [3.0, -2.0, -h], yaw_to_quat(0.7), "down", S)
        assert np.all(out.object_id == GROUND_ID)
        np.testing.assert_allclose(out.depth, h, rtol=1e-5)  # planar depth of a parallel plane
    # image up = body forward, image right = body right
    w = _empty()
    add_boxes(w, [6.0, 0.0, -0.5], [0.5, 0.5, 0.5], 0.0, [0, 0, 255], KIND_OBSTACLE, "building")
    add_boxes(w, [0.0, 6.0, -0.5], [0.5, 0.5, 0.5], 0.0, [0, 255, 0], KIND_OBSTACLE, "building")
    out = render(w, [0.0, 0.0, -20.0], yaw_to_quat(0.0), "down", S)
    r1, c1 = np.argwhere(out.object_id == 1).mean(0) + 0.5
    r2, c2 = np.argwhere(out.object_id == 2).mean(0) + 0.5
    # box 1 (ahead) projects to v = C - f * 6 / 19.. (top), box 2 (right) to u = C + f * 6 / 19
    assert abs(c1 - C) < 1 and abs(r1 - (C - 64 * 6 / 19.5)) < 1.5
    assert abs(r2 - C) < 1 and abs(c2 - (C + 64 * 6 / 19.5)) < 1.5
    # facing east, the north box (1) is on the left of the down image
    out = render(w, [0.0, 0.0, -20.0], yaw_to_quat(np.pi / 2), "down", S)
    r1, c1 = np.argwhere(out.object_id == 1).mean(0) + 0.5
    assert abs(r1 - C) < 1 and c1 < C - 15


def test_small_far_car_still_covers_a_pixel():
    w = _empty()
    oid = add_object(w, "car", "red", (80.0, 0.0), np.pi / 2, scale=1.0)  # seen end-on: 1.8 x 1.5 m
    p, q = [0.0, 0.0, -4.0], yaw_to_quat(0.0)
    out = render(w, p, q, "front", S)
    assert (out.object_id == oid).sum() >= 1
    uv, inside = project_points(w.object_center(oid)[None], Pose(np.array(p), q), "front", S)
    assert inside[0]
    r, c = np.argwhere(out.object_id == oid)[0]
    assert abs(c + 0.5 - uv[0, 0]) <= 2 and abs(r + 0.5 - uv[0, 1]) <= 2
    # far away it is still there, at 200 m (sub-pixel): the splat keeps one pixel
    w2 = _empty()
    oid = add_object(w2, "person", "red", (200.0, 0.0), 0.0, scale=1.0)
    assert (render(w2, [0.0, 0.0, -2.0], q, "front", S).object_id == oid).sum() >= 1


def test_project_points_matches_mask_and_in_view():
    w = box_world([25.0, -6.0, -3.0], [0.5, 0.5, 0.5])
    pose = Pose(np.array([0.0, 0.0, -3.0]), yaw_to_quat(0.0))
    uv, inside = project_points(np.array([[25.0, -6.0, -3.0], [-25.0, 0.0, -3.0], [10.0, 30.0, -3.0]]), pose, "front", S)
    np.testing.assert_array_equal(inside, [True, False, False])
    np.testing.assert_allclose(uv[0], [C - 64 * 6 / 25, C], atol=1e-9)
    rc = np.argwhere(render(w, pose.position, pose.orientation_xyzw, "front", S).object_id == 1).mean(0) + 0.5
    np.testing.assert_allclose(rc[::-1], uv[0], atol=0.6)
    uvd, ind = project_points(np.array([[0.0, 0.0, 0.0]]), pose, "down", S)
    assert ind[0] and np.allclose(uvd[0], [C, C])


def test_shading_makes_faces_differ_and_occlusion():
    w = box_world([20.0, 0.0, -5.0], [3.0, 3.0, 5.0], yaw=np.pi / 4)  # altitude 0..10
    add_boxes(w, [40.0, 0.0, -20.0], [1.0, 1.0, 20.0], 0.0, [0, 0, 200], KIND_OBSTACLE, "building")  # 0..40
    out = render(w, [0.0, 0.0, -5.0], yaw_to_quat(0.0), "front", S)
    rgb = out.rgb[out.object_id == 1]
    assert len(np.unique(rgb, axis=0)) >= 2  # two side faces (and the top) shaded differently
    # the tall far box is hidden behind the near one at the centre column, visible above it
    col = out.object_id[:, C]
    assert col[C] == 1 and (col == 2).any()
    assert np.all(np.flatnonzero(col == 2) < np.flatnonzero(col == 1).min())


@pytest.mark.parametrize("style", ["city", "waterfront"])
def test_round_trip_world_renders_identical_images(style):
    rng = np.random.default_rng(2)
    w = make_world(style, rng)
    for cat in ("person", "car"):
        xy = sample_object_position(w, cat, rng, center=[0, 0], radius=50)
        add_object(w, cat, "orange", xy, 1.0, rng)
    w2 = World.from_dict(json.loads(json.dumps(w.to_dict())))
    pose = (np.array([-30.0, 10.0, -25.0]), yaw_to_quat(0.4))
    for a, b in zip(render_views(w, pose), render_views(w2, pose)):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.object_id, b.object_id)
        assert np.array_equal(a.depth, b.depth)
    # deterministic across calls, and the views are not blank
    f1, d1 = render_views(w, pose)
    assert np.array_equal(f1.rgb, render_views(w, pose)[0].rgb)
    assert f1.rgb.std() > 10 and d1.rgb.std() > 3


def test_ground_texture_shows_motion_in_down_view():
    w = make_world("park", np.random.default_rng(0))
    q = yaw_to_quat(0.0)
    a = render(w, [0.0, 0.0, -12.8], q, "down", S).rgb.astype(int)
    b = render(w, [1.0, 0.0, -12.8], q, "down", S).rgb.astype(int)
    assert np.abs(a - b).mean() > 1.0
    shift = 5  # 1 m forward: ground content moves down the image by f * 1 m / h = 64 / 12.8 px
    moved = np.abs(a[20:-20 - shift] - b[20 + shift:-20]).mean()
    assert moved < 0.5 * np.abs(a[20:-20 - shift] - b[20:-20 - shift]).mean()


def test_observe_views_and_extras():
    rng = np.random.default_rng(0)
    w = make_world("city", rng)
    pose = Pose(np.array([0.0, 0.0, -30.0]), yaw_to_quat(0.3))
    obs = observe(w, pose)
    assert obs.front.shape == obs.down.shape == (S, S, 3) and obs.extras["down_depth"].shape == (S, S)
    f, d = render_views(w, pose)
    assert np.array_equal(obs.front, f.rgb) and np.array_equal(obs.down, d.rgb)


def test_render_rate_is_the_benchmarks_business():
    """Speed is measured by `dbfly-bench bench.suites=[render]` against its target (never a timed
    test); here only that the suite runs and judges its own number."""
    from dbfly.bench.data_bench import bench_render

    r = bench_render(n=3, size=32)
    assert r["numpy_obs_per_s"] > 0 and r["numpy_meets_target"] == (r["numpy_obs_per_s"] >= r["target_numpy"])


def test_gl_backend_masks_match_numpy():
    from dbfly.sim.render_gl import GLRenderer, renderer_available, unavailable_reason

    if not renderer_available("moderngl"):
        reason = unavailable_reason()
        print("GL backend skipped:", reason)
        pytest.skip(f"no GL context: {reason}")
    rng = np.random.default_rng(1)
    w = make_world("industrial", rng)
    oids = [add_object(w, "truck", "red", sample_object_position(w, "truck", rng, center=[0, 0], radius=30), 0.5, rng)
            for _ in range(4)]
    gl = GLRenderer(w, S)
    checked = 0
    for _ in range(6):
        p = np.array([*rng.uniform(-25, 25, 2), -rng.uniform(15, 35)])
        if w.obstacle_hit(p[None], clearance=2.0)[0]:
            continue
        q = yaw_to_quat(rng.uniform(-np.pi, np.pi))
        for cam in ("front", "down"):
            a, b = render(w, p, q, cam, S), gl.render(p, q, cam)
            ma, mb = a.object_id > 0, b.object_id > 0
            assert (ma & mb).sum() / max((ma | mb).sum(), 1) >= 0.95
            for oid in oids:
                ta, tb = a.object_id == oid, b.object_id == oid
                if ta.sum() >= 20:
                    assert (ta & tb).sum() / (ta | tb).sum() >= 0.9
            both = np.isfinite(a.depth) & np.isfinite(b.depth)
            assert np.median(np.abs(a.depth[both] - b.depth[both]) / a.depth[both]) < 1e-3
            checked += 1
    assert checked >= 4


def _brute_force_ids(w, p, q, cam, size):
    """Every pixel against every box (float64 slab test), ground to the same far limit."""
    from dbfly.sim.render import FAR, NEAR, camera_rotation

    f = size / 2
    c = (np.arange(size) + 0.5 - size / 2) / f
    v, u = np.meshgrid(c, c, indexing="ij")
    d = np.stack([u.ravel(), v.ravel(), np.ones(size * size)], -1) @ camera_rotation(q, cam).T
    best, ids = np.full(len(d), np.inf), np.zeros(len(d), int)
    for b in range(w.num_boxes):
        cs, sn = np.cos(w.box_yaw[b]), np.sin(w.box_yaw[b])
        rel = p - w.box_center[b]
        o = np.array([cs * rel[0] + sn * rel[1], -sn * rel[0] + cs * rel[1], rel[2]])
        dl = np.stack([cs * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + cs * d[:, 1], d[:, 2]], -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-w.box_half[b] - o) / dl, (w.box_half[b] - o) / dl
        tn, tf = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
        t = np.maximum(tn, NEAR)
        upd = (tn <= tf) & (tf > NEAR) & (t < best)
        best[upd], ids[upd] = t[upd], w.box_id[b]
    with np.errstate(divide="ignore"):
        tg = np.where(d[:, 2] > 1e-7, -p[2] / d[:, 2], np.inf)
    tg[tg >= FAR] = np.inf
    return np.where(best < tg, ids, np.where(np.isfinite(tg), GROUND_ID, SKY_ID)).reshape(size, size)


def test_masks_equal_brute_force_ray_casting_with_pitch_roll_and_near_boxes():
    from dbfly.sim.world import empty_world

    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(12):
        w = empty_world()
        for _ in range(8):
            h = rng.uniform(0.3, 6, 3)
            add_boxes(w, [*rng.uniform(-20, 20, 2), -h[2]], h, rng.uniform(-3, 3), [100, 100, 100], KIND_OBSTACLE, "b")
        p = np.array([*rng.uniform(-25, 25, 2), -rng.uniform(1, 20)])
        if w.obstacle_hit(p[None])[0]:
            continue
        q = yaw_to_quat(rng.uniform(-3, 3), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
        for cam in ("front", "down"):
            got = render(w, p, q, cam, 48).object_id
            small = {int(i) for i in np.unique(got)} - {int(i) for i in np.unique(_brute_force_ids(w, p, q, cam, 48))}
            # identical except for the documented splat of sub-pixel boxes (none this large here)
            assert not small
            np.testing.assert_array_equal(got, _brute_force_ids(w, p, q, cam, 48))
            checked += 1
    assert checked >= 16
