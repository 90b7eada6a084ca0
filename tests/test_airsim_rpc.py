"""msgpack-rpc hygiene of the AirSim backend against the fake servers: closed clients stay
closed (no descriptor per episode or reconnect), and the fake server serves only its API."""
import os

import msgpackrpc
import pytest
from airsim_helpers import fake_process, write_dataset

from dbfly.data.uav_vln_fov import load_episodes
from dbfly.sim.airsim import AirSimFactory, AirSimSettings
from dbfly.sim.airsim.scenes import SceneServerClient


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def fly_episodes(n, tmp_path):
    """``n`` one-flight episodes, each on a fresh simulator (a client per episode), every 4th one
    broken by a malformed reply and reset again (a reconnect); open descriptors after each."""
    write_dataset(tmp_path / "data", per_scene=1)
    ep = load_episodes(tmp_path / "data", "test")[0]
    counts = []
    with fake_process() as (_, port, ctl):
        s = AirSimSettings(endpoints=[f"127.0.0.1:{port}"], rpc_timeout_s=1, reconnect_wait_s=0.05)
        s.validate()
        factory = AirSimFactory(s, 1)
        for i in range(n):
            sim = factory()
            try:
                sim.reset(ep)
                if i % 4 == 0:
                    ctl("fake_inject", {"fault": "malformed", "method": "getMultirotorState"})
                    with pytest.raises(Exception, match="malformed"):
                        sim.fly(ep.positions[1:3])
                    sim.reset(ep)
                sim.fly(ep.positions[1:3])
            finally:
                sim.close()
            counts.append(open_fds())
        reconnects = len(ctl.calls("ping"))
    return counts, reconnects


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="counts /proc/self/fd")
@pytest.mark.parametrize("n", [20, 200])
def test_open_descriptors_stay_flat_over_episodes(n, tmp_path):
    counts, pings = fly_episodes(n, tmp_path)
    assert pings == n + n // 4  # a connection per episode, one more per broken episode
    warm = counts[4]  # after the first few (imports, the loop's own descriptors)
    assert max(counts) - warm <= 2, counts[:: max(1, n // 20)]


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="counts /proc/self/fd")
def test_scene_server_calls_leave_no_descriptors():
    with fake_process("scenes") as (_, port, _ctl):
        client = SceneServerClient(f"127.0.0.1:{port}", 5)
        counts = [open_fds() for _ in range(40) if client.ping()]
    assert max(counts) - counts[4] <= 2, counts


# names that are no RPC of the API: Python internals, private helpers, attributes, fault helpers
NOT_SERVED = {"airsim": ["__class__", "__init__", "__getattribute__", "_advance", "_end_flight", "world",
                         "calls", "corrupt", "noSuchMethod"],
              "scenes": ["__class__", "__dict__", "_kill_all", "procs", "corrupt", "noSuchMethod"]}


@pytest.mark.parametrize("role", ["airsim", "scenes"])
def test_fake_server_serves_only_its_api(role):
    with fake_process(role) as (proc, port, ctl):
        for name in NOT_SERVED[role]:
            with pytest.raises(msgpackrpc.error.RPCError) as e:
                ctl(name)
            assert f"'{name}'" in str(e.value) and "not" in str(e.value), (name, str(e.value))
        assert ctl("ping") is True and proc.poll() is None  # the server goes on serving
        assert ctl("fake_calls") == [[n, []] for n in NOT_SERVED[role]] + [["ping", []]]
        if role == "airsim":
            assert ctl("getServerVersion") == 4
            assert ctl("enableApiControl", True, "") is None and ctl("isApiControlEnabled", "") is True
