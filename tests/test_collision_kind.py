"""What a collision hit (the procedural simulator's collision_<kind> flight event), and dbfly-eval behaviour's
count of it: hand-built worlds whose boxes the flights are aimed at, so the expected kind is read off the
geometry."""
import numpy as np
import pytest

from dbfly.sim.flight import collision_kind, fly_waypoints
from dbfly.sim.procedural import ProceduralSimulator
from dbfly.sim.world import KIND_OBSTACLE, add_boxes, add_object, empty_world

LEVEL = np.array([0.0, 0.0, 0.0, 1.0])


def _world():
    w = empty_world("city", extent=80.0)
    # a building spanning x 16..24, y -4..4, from the ground (z = 0) to 10 m up (z = -10)
    add_boxes(w, [[20.0, 0.0, -5.0]], [[4.0, 4.0, 5.0]], 0.0, (150, 150, 150), KIND_OBSTACLE, "building")
    target = add_object(w, "car", "red", np.array([0.0, 20.0]), 0.0)
    other = add_object(w, "car", "blue", np.array([0.0, -20.0]), 0.0)
    return w, target, other


def _sim(world, target):
    sim = ProceduralSimulator(image_size=16)  # small views: the flight is what is tested
    sim.world, sim.target_object_id, sim._pos, sim._ori = world, target, np.array([0.0, 0.0, -5.0]), LEVEL
    return sim


@pytest.mark.parametrize("end, kind", [
    ([30.0, 0.0, -5.0], "obstacle"),  # level, east into the building's west face at x = 16
    ([0.0, 0.0, 5.0], "ground"),      # straight down through z = 0
])
def test_flight_into_a_box_or_the_ground_names_it(end, kind):
    w, target, _ = _world()
    flight = _sim(w, target).fly(np.array([end]))
    assert flight.collided and flight.events == {f"collision_{kind}": 1}
    if kind == "obstacle":
        assert 16.0 <= flight.positions[-1][0] <= 16.1  # stopped at the first sample inside (0.1 m spacing)
    else:
        assert flight.positions[-1][2] == pytest.approx(0.0, abs=1e-9)


def test_the_target_and_another_object_are_told_apart():
    w, target, other = _world()
    for oid, kind in ((target, "target"), (other, "object")):
        sim = _sim(w, target)
        sim._pos = np.array([0.0, 0.0, -0.5])  # 0.5 m up: the cars' bodies reach higher
        centre = w.object_center(oid)
        flight = sim.fly(np.array([[centre[0], centre[1], -0.5]]))
        assert flight.collided and flight.events == {f"collision_{kind}": 1}
        assert abs(flight.positions[-1][1]) < 20.0  # hit before reaching the car's centre line
    # without a target id every named object is "object"
    sim = _sim(w, None)
    sim._pos = np.array([0.0, 0.0, -0.5])
    assert sim.fly(np.array([[0.0, 20.0, -0.5]])).events == {"collision_object": 1}


def test_a_free_flight_has_no_collision_event():
    w, target, _ = _world()
    flight = _sim(w, target).fly(np.array([[5.0, 5.0, -5.0]]))
    assert not flight.collided and flight.events == {}


def test_a_box_wins_over_the_ground_and_a_free_point_is_refused():
    w, target, _ = _world()
    assert collision_kind(w, np.array([20.0, 0.0, 0.0]), target) == "obstacle"  # the building's foot, at z = 0
    assert collision_kind(w, np.array([50.0, 50.0, 0.0]), target) == "ground"
    assert collision_kind(w, np.array([50.0, 50.0, -0.4]), target, ground_clearance=0.5) == "ground"
    with pytest.raises(ValueError, match="no box and above the ground"):
        collision_kind(w, np.array([50.0, 50.0, -3.0]), target)
    # the executor stops at the same sample the kind is read at
    res = fly_waypoints(w, np.array([0.0, 0.0, -5.0]), 0.0, np.array([[30.0, 0.0, -5.0]]))
    assert collision_kind(w, res.final_position, target) == "obstacle"
