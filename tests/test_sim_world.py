"""Procedural world: vocabulary, layouts, objects, collision, landmarks, serialisation."""
import json

import numpy as np
import pytest

from dbfly.sim.layout import make_world
from dbfly.sim.world import (COLOURS, KIND_OBJECT, KIND_OBSTACLE, MATERIALS, OBJECT_CATEGORIES, STYLES, add_boxes,
                             add_object, add_region, empty_world, sample_object_position)


def test_vocabulary_sizes():
    assert len(OBJECT_CATEGORIES) >= 14 and len(COLOURS) >= 8
    assert OBJECT_CATEGORIES["car"].size == (4.5, 1.8, 1.5)
    assert OBJECT_CATEGORIES["person"].size == (0.5, 0.5, 1.75)
    assert OBJECT_CATEGORIES["truck"].size == (8.0, 2.5, 3.2)
    for name in ("white", "red", "blue", "green", "yellow", "black", "orange", "grey"):
        assert name in COLOURS
    for cat in OBJECT_CATEGORIES.values():
        parts = np.array([p[:6] for p in cat.parts])
        # parts stay inside the nominal size and reach its full height
        assert parts[:, [0, 2]].min() >= -0.51 and parts[:, [1, 3]].max() <= 0.51 and parts[:, 5].max() == 1.0
        assert all(g in MATERIALS for g in cat.grounds)


@pytest.mark.parametrize("style", STYLES)
def test_make_world_deterministic_and_plausible(style):
    a, b = make_world(style, np.random.default_rng(3)), make_world(style, np.random.default_rng(3))
    assert a.to_dict() == b.to_dict()
    assert a.to_dict() != make_world(style, np.random.default_rng(4)).to_dict()
    assert a.num_boxes > 10 and np.all(a.box_kind == KIND_OBSTACLE)
    # every box stands on the ground or on another box: bottoms at altitude >= 0
    bottoms = -(a.box_center[:, 2] + a.box_half[:, 2])
    assert bottoms.min() >= -1e-9
    mats = {MATERIALS[m] for m in a.region_material} | {MATERIALS[a.background_material]}
    expected = {"city": {"road", "pavement", "marking"}, "park": {"grass", "water"},
                "waterfront": {"water", "concrete", "road"}, "industrial": {"concrete", "road"}}[style]
    assert expected <= mats
    cats = set(a.box_category)
    assert {"city": "building", "park": "tree", "waterfront": "building", "industrial": "warehouse"}[style] in cats


def test_styles_differ_in_palette():
    means = {}
    for s in STYLES:
        w = make_world(s, np.random.default_rng(0))
        xy = np.random.default_rng(1).uniform(-140, 140, (4000, 2))
        reg = w.ground_region(xy)
        pal = np.concatenate([w.background_colour[None], w.region_colour]).astype(float)
        means[s] = pal[reg].mean(0)
    assert means["park"][1] > means["park"][0] + 20  # green dominated
    assert np.linalg.norm(means["city"] - means["park"]) > 20
    assert np.linalg.norm(means["industrial"] - means["park"]) > 20


def test_add_object_position_id_and_parts():
    w = empty_world()
    oid = add_object(w, "car", "red", (10.0, -5.0), 0.0, scale=1.0)
    assert oid == 1 and w.object_ids() == [1]
    np.testing.assert_allclose(w.object_center(oid), [10.0, -5.0, -0.75], atol=1e-9)
    lo, hi = w.object_bounds(oid)
    np.testing.assert_allclose(hi - lo, [4.5, 1.8, 1.5], atol=1e-9)
    info = w.object_info(oid)
    assert info["category"] == "car" and info["colour_name"] == "red" and info["kind"] == KIND_OBJECT
    # yawed by 90 deg the footprint swaps axes
    oid2 = add_object(w, "truck", "blue", (0.0, 0.0), np.pi / 2, scale=1.0)
    lo, hi = w.object_bounds(oid2)
    np.testing.assert_allclose(hi - lo, [2.5, 8.0, 3.2], atol=1e-9)
    assert oid2 == 2 and w.object_ids() == [1, 2]
    body = np.flatnonzero((w.box_id == oid) & np.all(w.box_colour == COLOURS["red"], -1))
    assert len(body) >= 2  # lower body and cabin carry the named colour
    with pytest.raises(KeyError):
        add_object(w, "car", "mauve", (0, 0), 0.0)


def test_obstacle_hit_yawed_box_clearance_and_ground():
    w = empty_world()
    add_boxes(w, [0.0, 0.0, -5.0], [4.0, 1.0, 5.0], np.pi / 4, [100, 100, 100], KIND_OBSTACLE, "building")
    d = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])  # the box's long axis
    perp = np.array([-d[1], d[0], 0.0])
    z = np.array([0, 0, -5.0])
    pts = np.array([z + 3.9 * d, z + 4.1 * d, z + 0.9 * perp, z + 1.1 * perp, [0, 0, -10.1], [0, 0, -9.9],
                    [50, 50, 0.0], [50, 50, -0.1], [50, 50, -1.0]])
    np.testing.assert_array_equal(w.obstacle_hit(pts), [1, 0, 1, 0, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(w.obstacle_hit(pts, clearance=0.2, ground_clearance=0.5), [1, 1, 1, 1, 1, 1, 1, 1, 0])
    # objects can be excluded
    add_object(w, "car", "red", (20.0, 0.0), 0.0, scale=1.0)
    p = np.array([[20.0, 0.0, -0.5]])
    assert w.obstacle_hit(p)[0] and not w.obstacle_hit(p, include_objects=False)[0]
    assert w.obstacle_hit(np.zeros((0, 3))).shape == (0,)


def test_landmarks_from_hand_made_ground():
    w = empty_world("city", background="pavement", background_colour=(160, 156, 148))
    add_region(w, (-5, -100, 5, 100), "road", (68, 68, 72))
    add_region(w, (50, -100, 100, 100), "water", (45, 90, 125))
    add_boxes(w, [0, 40, -5.0], [5, 5, 5], 0.0, [120, 120, 120], KIND_OBSTACLE, "warehouse")
    assert w.landmark_near([0.0, 20.0]) == "on the city street"
    assert w.landmark_near([45.0, -30.0]) == "by the water"
    assert w.landmark_near([70.0, 0.0]) == "on the water"
    assert w.landmark_near([8.0, 40.0]) == "near the warehouse"
    assert w.landmark_near([-30.0, -60.0]) == "on the pavement"
    p = empty_world("park")
    assert p.landmark_near([0.0, 0.0]) == "on the grass"


@pytest.mark.parametrize("style", STYLES)
def test_landmarks_and_sampling_on_generated_worlds(style):
    rng = np.random.default_rng(11)
    w = make_world(style, rng)
    cats = {"city": ["car", "person"], "park": ["bench", "dog"], "waterfront": ["boat", "person"],
            "industrial": ["container", "forklift"]}[style]
    for cat in cats:
        xy = sample_object_position(w, cat, rng, center=[0, 0], radius=100)
        assert xy is not None
        mats = {MATERIALS[int(m)] for m in w.ground_material(xy[None])}
        assert mats <= set(OBJECT_CATEGORIES[cat].grounds)
        oid = add_object(w, cat, "red", xy, 0.3, rng)
        c = w.object_center(oid)
        assert not w.obstacle_hit(c[None], include_objects=False)[0]  # not inside an obstacle
        phrase = w.landmark_near(xy)
        assert isinstance(phrase, str) and phrase.split()[0] in ("on", "near", "by", "in", "beside")
    if style == "waterfront":
        assert w.landmark_near(w.object_center(w.object_ids()[0])[:2]) == "on the water"


def test_serialisation_round_trip_is_exact():
    rng = np.random.default_rng(5)
    w = make_world("industrial", rng)
    add_object(w, "forklift", "yellow", (1.234567891, -2.5), 0.7, rng)
    d = json.loads(json.dumps(w.to_dict()))
    w2 = type(w).from_dict(d)
    assert w2.to_dict() == w.to_dict()
    for name in ("box_center", "box_half", "box_yaw", "box_colour", "box_id", "box_kind", "region_rect"):
        a, b = getattr(w, name), getattr(w2, name)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert np.array_equal(w.ground_map()[0], w2.ground_map()[0])
