"""The AirSim backend driven against the in-repo fake AirSim server (a real msgpack-rpc process):
an episode flown end to end, images and channel order, the target spawn, the released settings."""
import numpy as np
import pytest
from airsim_helpers import fake_process, straight_episode, write_dataset

from dbfly.data.uav_vln_fov import load_episodes
from dbfly.evaluation.records import RecordWriter
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine, shard
from dbfly.policy.baselines import ExpertPolicy
from dbfly.sim.airsim import AirSimFactory, AirSimSettings
from dbfly.sim.airsim.scenes import EndpointPool
from dbfly.sim.airsim.simulator import AirSimSimulator

SKY, GROUND, RED = (135, 206, 235), (90, 140, 60), (220, 30, 30)


def settings(port, **kw):
    s = AirSimSettings(endpoints=[f"127.0.0.1:{port}"], rpc_timeout_s=1, reconnect_wait_s=0.05, **kw)
    s.validate()
    return s


@pytest.fixture
def dataset(tmp_path):
    write_dataset(tmp_path / "data")
    return load_episodes(tmp_path / "data", "test")


def fly_all(episodes, factory, tmp_path, **kw):
    engine = RolloutEngine(ExpertPolicy(), factory, EvalSettings(batch_size=1, rerun="none", **kw))
    with RecordWriter(tmp_path / "records.jsonl") as w:
        recs = engine.run(shard(episodes, 1, 0), w)
    return {r["id"]: r for r in recs}


def test_episode_flown_end_to_end(dataset, tmp_path):
    with fake_process() as (_, port, ctl):
        recs = fly_all(dataset, AirSimFactory(settings(port), 1), tmp_path)
        calls = ctl.calls()
    r = recs[dataset[0].id]
    # the expert flies 5 m per decision along x: 6 decisions to the path's end at x=30, 2 m from the target
    assert r["end_reason"] == "stop" and r["success"] and r["steps"] == 6
    np.testing.assert_allclose(r["positions"], [[5.0 * k, 0, -10] for k in range(7)], atol=1e-6)
    assert r["final_distance"] == pytest.approx(2.0, abs=1e-6)
    assert r["sim_restarts"] == 0 and r["sim_faults"] == {}
    # one state read per observation: reset + 6 flights, per episode
    assert sum(c[0] == "getMultirotorState" for c in calls) == 2 * 7
    # the released flight settings, as the server received them
    move = next(c for c in calls if c[0] == "moveOnPath")
    path, velocity, timeout_sec, drivetrain, yaw_mode, lookahead, adaptive = move[1][:7]
    assert [[p["x_val"], p["y_val"], p["z_val"]] for p in path] == [[k, 0, -10] for k in (1, 2, 3, 4, 5)]
    assert velocity == 1.0 and drivetrain == 1 and lookahead == 1.0 and adaptive == 0.0
    assert yaw_mode == {"is_rate": False, "yaw_or_rate": 0.0}
    assert timeout_sec == pytest.approx(3.0 * 5 / 1.0 + 10.0)  # simulated-time limit from the path length
    # teleport to the start pose (x,y,z,w -> AirSim's fields), collisions ignored while teleporting
    pose = next(c for c in calls if c[0] == "simSetVehiclePose")[1]
    assert pose[0]["position"] == {"x_val": 0.0, "y_val": 0.0, "z_val": -10.0}
    assert pose[0]["orientation"] == {"x_val": 0.0, "y_val": 0.0, "z_val": 0.0, "w_val": 1.0} and pose[1] is True


def test_target_spawned_from_the_spawn_record(dataset, tmp_path):
    with fake_process() as (_, port, ctl):
        sim = AirSimSimulator(EndpointPool(settings(port), 1), settings(port))
        sim.reset(dataset[0])
        spawn = ctl.calls("simSpawnObject")
        info = ctl("fake_info")
        sim.close()
        after = ctl("fake_info")
    assert len(spawn) == 1
    name, asset, pose, scale, physics, blueprint = spawn[0][1]
    assert (name, asset, physics, blueprint) == ("dbfly_target", "Truck_01", False, False)
    assert pose["position"] == {"x_val": 32.0, "y_val": 0.0, "z_val": -10.0}
    # on disk w,x,y,z = 0.7, 0.1, 0.3, 0.64 -> AirSim's Quaternionr fields
    assert pose["orientation"] == pytest.approx({"w_val": 0.7, "x_val": 0.1, "y_val": 0.3, "z_val": 0.64})
    assert scale == {"x_val": 2.0, "y_val": 2.0, "z_val": 2.0}  # the record's scalar scale on each axis
    assert list(info["objects"]) == ["dbfly_target"] and after["objects"] == {}  # removed when the episode ends


@pytest.mark.parametrize("order", ["rgb", "bgr"])
def test_images_shape_and_channel_order(dataset, order):
    with fake_process(image_size=(24, 32)) as (_, port, _ctl):
        s = settings(port, color_order=order, image_size=[24, 32])
        sim = AirSimSimulator(EndpointPool(s, 1), s)
        obs = sim.reset(dataset[0])
        sim.close()
    for img in (obs.front, obs.down):
        assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    flip = (lambda c: c) if order == "rgb" else (lambda c: c[::-1])  # AirSim's bytes are B,G,R
    assert tuple(obs.front[0, 0]) == flip(SKY) and tuple(obs.front[-1, 0]) == flip(GROUND)
    assert tuple(obs.down[0, 0]) == flip(GROUND)
    # the target 32 m straight ahead sits at the image centre (pinhole, 90 deg FOV)
    assert tuple(obs.front[12, 16]) == flip(RED)


def test_image_size_mismatch_is_a_named_error(dataset):
    from dbfly.sim.base import SimulatorError, SimulatorFault

    with fake_process() as (_, port, _ctl):
        s = settings(port, image_size=[1024, 1024])
        sim = AirSimSimulator(EndpointPool(s, 1), s)
        with pytest.raises(SimulatorError, match="32x32 images but sim.image_size is 1024x1024") as e:
            sim.reset(dataset[0])
        assert not isinstance(e.value, SimulatorFault)  # a setting, not a fault to retry
        sim.close()


def test_collision_from_collision_info_and_stale_collision_ignored(dataset, tmp_path):
    with fake_process(boxes=[{"name": "Wall", "min": [8.0, -5, -20], "max": [9.0, 5, 0]}]) as (_, port, ctl):
        recs = fly_all(dataset, AirSimFactory(settings(port), 1), tmp_path)
    for ep in dataset:  # the second episode starts with the first one's collision still reported
        r = recs[ep.id]
        assert r["end_reason"] == "collision" and r["collision"] and not r["success"]
        assert r["steps"] == 2  # flights 0->5 (free), then 5->10 into the wall at x=8
        assert 7.9 <= r["positions"][-1][0] < 8.0  # where the vehicle state says it stopped, not x=10


def test_release_protocol_stuck_rule(dataset):
    with fake_process() as (_, port, ctl):
        s = settings(port, protocol="release", poll_period_s=0.005)
        sim = AirSimSimulator(EndpointPool(s, 1), s)
        sim.reset(dataset[0])
        ctl("fake_inject", {"fault": "stall"})
        flight = sim.fly(np.array([[k, 0, -10.0] for k in (1, 2, 3, 4, 5)]))
        cancels = ctl.calls("cancelLastTask")
        sim.close()
    # the 20th sample is under 0.1 m from the 1st (19 earlier): stuck, a collision as released (issue 14)
    assert flight.events == {"release_stuck": 1} and flight.collided
    assert len(flight.positions) == 1 + 20  # start, 20 samples
    np.testing.assert_allclose(flight.observation.pose.position, [0, 0, -10])
    assert len(cancels) == 2  # one at reset, one ending the stuck flight


class FakeClock:
    def __init__(self, step):
        self.t, self.step = 0.0, step

    def __call__(self):
        self.t += self.step
        return self.t


def test_release_protocol_wall_timeout_and_dbfly_ignores_wall_time(dataset):
    wps = np.array([[k, 0, -10.0] for k in (1, 2, 3, 4, 5)])
    with fake_process() as (_, port, ctl):
        s = settings(port, protocol="release", poll_period_s=0.001, stuck_distance=0.0)
        sim = AirSimSimulator(EndpointPool(s, 1), s, clock=FakeClock(1.0))  # 1 s per clock reading
        sim.reset(dataset[0])
        ctl("fake_inject", {"fault": "slow", "rate": 0.5})  # 0.5 m per wall second: 10 s for the path
        flight = sim.fly(wps)
        sim.close()
        assert flight.events == {"release_timeout": 1} and flight.collided  # a collision, as released (issue 14)
        assert flight.observation.pose.position[0] < 1.0  # cut short after 5 (fake) seconds
        # protocol dbfly: the same slow flight runs to its end; only simulated time limits it
        d = settings(port)
        sim = AirSimSimulator(EndpointPool(d, 1), d, clock=FakeClock(1.0))
        sim.reset(dataset[0])
        ctl("fake_inject", {"fault": "slow", "rate": 50.0})
        flight = sim.fly(wps)
        sim.close()
    assert flight.events == {} and not flight.collided
    np.testing.assert_allclose(flight.observation.pose.position, [5, 0, -10], atol=1e-9)
    assert flight.duration_s == pytest.approx(5.0)  # simulated seconds at 1 m/s


def test_more_episodes_at_once_than_instances_is_a_clear_error(dataset):
    s = settings(41451)
    with pytest.raises(ValueError, match="2 AirSim instances, but sim.endpoints lists 1"):
        AirSimFactory(s, 2)


def test_missing_spawn_record_is_named(tmp_path):
    from dbfly.sim.base import SimulatorError

    ep = straight_episode(0, "CityA")  # built in memory: no spawn-area record attached
    with fake_process() as (_, port, _ctl):
        sim = AirSimSimulator(EndpointPool(settings(port), 1), settings(port))
        with pytest.raises(SimulatorError, match="no spawn-area record"):
            sim.reset(ep)
        sim.close()


def test_dbfly_data_stats_labels_a_uav_vln_fov_training_split(tmp_path):
    """`dbfly-data stats data=uav_vln_fov` on a train split in the released layout: every frame
    but the last is a sample; flying straight at the target's altitude, it is always in front."""
    import json
    import subprocess
    import sys

    root = tmp_path / "dataset"
    write_dataset(root, scenes=("CityA", "CityB"), per_scene=2, split="train", length=30)
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.data", "stats", "data=uav_vln_fov", f"data.root={root}",
                        "data.split=train", f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    train = json.loads((tmp_path / "run" / "label_stats.json").read_text())["train"]
    assert train["episodes"] == 4 and train["samples"] == 4 * 30  # 31 poses each -> 30 labelled steps
    kept = train["kept"]
    assert kept == train["samples"] - sum(train["excluded"].values())
    assert train["labels_kept"]["target_direction"]["front"] == kept
    assert sum(train["labels_kept"]["action"].values()) == kept
