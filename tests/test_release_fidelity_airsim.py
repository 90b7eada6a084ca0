"""Issue 14, items 2-3: sim.protocol=release flies each decision as the released client tool
(move_path_by_waypoints_qwenvl) does, against the fake AirSim server; the released settings.json's
ClockSpeed 10 and its interplay with the 5 s wall-clock rule. Expected values follow the released
rules by hand."""
import dataclasses

import numpy as np
import pytest
from airsim_helpers import fake_process, write_dataset

from dbfly.data.uav_vln_fov import load_episodes
from dbfly.geometry import quat_to_yaw, yaw_to_quat
from dbfly.sim.airsim import AirSimFactory, AirSimSettings
from dbfly.sim.airsim.release_flight import PathEnd, Stuck, drop_consecutive_duplicates, flies_nothing
from dbfly.sim.airsim.scenes import EndpointPool
from dbfly.sim.airsim.settings import settings_json
from dbfly.sim.airsim.simulator import AirSimSimulator

ALT = -10.0


def settings(port, **kw):
    s = AirSimSettings(endpoints=[f"127.0.0.1:{port}"], rpc_timeout_s=2, reconnect_wait_s=0.05, protocol="release", **kw)
    s.validate()
    return s


@pytest.fixture
def episode(tmp_path):
    write_dataset(tmp_path / "data", per_scene=1)
    return load_episodes(tmp_path / "data", "test")[0]  # starts at (0, 0, -10), yaw 0


@pytest.fixture
def fake():
    with fake_process() as (_, port, ctl):
        yield port, ctl


def started(port, episode, **kw):
    s = settings(port, **kw)
    sim = AirSimSimulator(EndpointPool(s, 1), s)
    sim.reset(episode)
    return sim


def line(*xs):
    return np.array([[x, 0.0, ALT] for x in xs])


# --- the rules as pure functions -------------------------------------------------------------
def test_rules_on_hand_sequences():
    np.testing.assert_array_equal(drop_consecutive_duplicates(line(1, 1, 2, 2, 1)), line(1, 2, 1))
    assert len(drop_consecutive_duplicates(line(1, 1 + 5e-5, 1))) == 1  # within atol 1e-4
    start = np.array([0.0, 0.0, ALT])
    assert flies_nothing(drop_consecutive_duplicates(np.tile(start, (5, 1))), start)
    assert not flies_nothing(drop_consecutive_duplicates(line(0.1, 0.1)), start)
    end = PathEnd(line(1, 2))
    # aiming at x=1: 0.5 -> 0.2 -> 0.1 away, then 0.3 (grew): on to x=2 (distance reset), 0.7, 0.2, 0.4 (grew): passed
    assert [end.passed(p) for p in line(0.5, 0.8, 0.9, 1.3, 1.3, 1.8, 2.4)] == [False] * 6 + [True]
    stuck = Stuck(20, 0.1)
    # 1 cm per sample: the 20th sample is 0.19 m from the 1st (19 earlier) -> moving
    assert not any(stuck.stuck(p) for p in line(*[0.01 * k for k in range(20)]))
    stuck = Stuck(20, 0.1)
    # 0.5 cm per sample: 0.095 m < 0.1 m at the 20th sample -> stuck there, not before
    assert [stuck.stuck(p) for p in line(*[0.005 * k for k in range(20)])] == [False] * 19 + [True]


# --- path handling ---------------------------------------------------------------------------
def test_all_zero_waypoints_fly_nothing(fake, episode):
    port, ctl = fake
    sim = started(port, episode)
    before = len(ctl.calls())
    flight = sim.fly(np.tile([0.0, 0.0, ALT], (5, 1)))  # body zeros: every world point at the pose
    calls = [c[0] for c in ctl.calls()[before:]]
    sim.close()
    assert not {"moveOnPath", "moveToPosition"} & set(calls) and flight.events == {"release_nothing_flown": 1}
    np.testing.assert_array_equal(flight.observation.pose.position, [0, 0, ALT])
    assert not flight.collided and len(flight.positions) == 1


def test_duplicates_dropped_before_moveOnPath(fake, episode):
    port, ctl = fake
    ctl("fake_set_world", {"clock_speed": 5.0, "overshoot_m": 1.0})
    sim = started(port, episode)
    flight = sim.fly(line(1, 1, 2, 2, 2))
    move = ctl.calls("moveOnPath")[-1][1]
    sim.close()
    assert [[p["x_val"], p["y_val"], p["z_val"]] for p in move[0]] == [[1, 0, ALT], [2, 0, ALT]]
    velocity, timeout_sec, drivetrain, yaw_mode, lookahead, adaptive = move[1:7]
    assert (velocity, drivetrain, lookahead, adaptive) == (1.0, 1, 1.0, 0.0) and timeout_sec == 3e38  # no time limit
    assert yaw_mode == {"is_rate": False, "yaw_or_rate": 0.0}
    assert flight.events == {"release_path_end": 1} and not flight.collided


def test_single_point_flies_moveToPosition_with_yaw_0(fake, episode):
    port, ctl = fake
    turned = dataclasses.replace(episode, orientations=np.tile(yaw_to_quat(1.2), (len(episode.positions), 1)))
    sim = started(port, turned)
    flight = sim.fly(np.tile([3.0, 4.0, ALT], (5, 1)))  # one point 5 m away
    move = ctl.calls("moveToPosition")
    sim.close()
    assert len(move) == 1 and not ctl.calls("moveOnPath")
    # moveToPositionAsync(x, y, z, velocity=1, yaw_mode=YawMode(is_rate=False)): the client's defaults
    # for the rest (timeout 3e38, MaxDegreeOfFreedom = 0, lookahead -1, adaptive 1)
    assert move[0][1] == [3.0, 4.0, ALT, 1.0, 3e38, 0, {"is_rate": False, "yaw_or_rate": 0.0}, -1, 1, ""]
    np.testing.assert_allclose(flight.observation.pose.position, [3, 4, ALT], atol=1e-9)
    assert quat_to_yaw(flight.observation.pose.orientation_xyzw) == pytest.approx(0.0, abs=1e-9)  # absolute yaw 0
    assert flight.events == {"release_move_to_position": 1} and not flight.collided


def test_single_point_within_0_2_m_is_not_flown(fake, episode):
    port, ctl = fake
    sim = started(port, episode)
    flight = sim.fly(np.tile([0.15, 0.0, ALT], (5, 1)))  # 0.15 m <= 0.2 m
    sim.close()
    assert not ctl.calls("moveToPosition") and not ctl.calls("moveOnPath") and flight.events == {}
    np.testing.assert_allclose(flight.observation.pose.position, [0, 0, ALT])


def test_flight_ends_past_the_last_point_and_logs_the_pose_before_the_hover(fake, episode):
    port, ctl = fake
    ctl("fake_set_world", {"clock_speed": 5.0, "overshoot_m": 1.0})  # a braking multirotor overshoots 1 m
    sim = started(port, episode)
    flight = sim.fly(line(1, 2, 3, 4, 5))
    calls = [c[0] for c in ctl.calls()]
    sim.close()
    assert flight.events == {"release_path_end": 1} and not flight.collided
    # the first sample farther from x=5 than the one before lies past it, within the overshoot
    x = flight.observation.pose.position[0]
    assert 5.0 < x <= 6.0 and flight.positions[-1][0] == x
    assert x > max(p[0] for p in flight.positions[:-1] if p[0] <= 5.0)
    # the logged sample was read before the hover; the views come after it
    last_state = max(i for i, c in enumerate(calls) if c == "getMultirotorState")
    assert calls[last_state + 1] == "hover" and "simGetImages" in calls[last_state + 1:]


def test_a_vehicle_stopping_dead_on_its_last_point_is_stuck(fake, episode):
    # no overshoot: the distance to x=5 falls to 0 and stays, never grows; 19 samples on, the
    # vehicle has moved under 0.1 m: the released stuck rule ends the flight as a collision
    port, ctl = fake
    ctl("fake_set_world", {"clock_speed": 5.0, "overshoot_m": 0.0})
    sim = started(port, episode)
    flight = sim.fly(line(1, 2, 3, 4, 5))
    sim.close()
    assert flight.events == {"release_stuck": 1} and flight.collided
    np.testing.assert_allclose(flight.observation.pose.position, [5, 0, ALT], atol=1e-9)


def test_stuck_flight_ends_the_episode_as_a_failure(fake, episode, tmp_path):
    from dbfly.evaluation.records import RecordWriter
    from dbfly.evaluation.rollout import EvalSettings, RolloutEngine
    from dbfly.policy.baselines import ExpertPolicy

    port, ctl = fake
    ctl("fake_inject", {"fault": "stall"})  # the first moveOnPath never moves
    engine = RolloutEngine(ExpertPolicy(), AirSimFactory(settings(port), 1), EvalSettings(batch_size=1, rerun="none"))
    with RecordWriter(tmp_path / "r.jsonl") as w:
        (r,) = engine.run([(0, episode)], w)
    assert (r["end_reason"], r["steps"], r["success"], r["collision"]) == ("collision", 1, False, True)
    assert r["sim_events"] == {"release_stuck": 1}


# --- item 3: ClockSpeed 10 and the wall-clock rule --------------------------------------------
def test_released_settings_json_clock_speed():
    js = settings_json(30001)
    assert js["ClockSpeed"] == 10 and js["ApiServerPort"] == 30001
    cams = js["Vehicles"]["Drone_1"]["Cameras"]
    for name, pitch in (("FrontCameraRecord", 0), ("DownCameraRecord", -90)):
        cap = cams[name]["CaptureSettings"][0]
        assert (cap["Width"], cap["Height"], cap["FOV_Degrees"], cams[name]["Pitch"]) == (1024, 1024, 90, pitch)


@pytest.mark.parametrize("clock_speed, ends", [(10.0, "release_path_end"), (1.0, "release_timeout")])
def test_wall_clock_rule_scales_with_the_clock_speed(fake, episode, clock_speed, ends):
    # the wall-clock budget is wall_timeout_s x ClockSpeed simulated seconds: at 1 m/s and a 0.5 s
    # budget, ClockSpeed 10 flies 5 m (the 2 m path ends normally), ClockSpeed 1 only 0.5 m (cut, a collision)
    # (stuck rule off: at ClockSpeed 1 the 19 polls of ~5 ms span ~0.1 m of flight at 1 m/s, right at
    # its 0.1 m threshold, so whether it fires first depends on the RPC latency)
    port, ctl = fake
    ctl("fake_set_world", {"clock_speed": clock_speed, "overshoot_m": 1.0})
    sim = started(port, episode, wall_timeout_s=0.5, stuck_distance=0.0)
    flight = sim.fly(line(0.5, 1.0, 1.5, 2.0, 2.0))
    sim.close()
    assert flight.events == {ends: 1} and flight.collided == (ends == "release_timeout")
    x = flight.observation.pose.position[0]
    assert (2.0 < x <= 3.0) if clock_speed == 10.0 else (0.3 < x < 0.6)
