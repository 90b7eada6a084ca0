"""Helpers of the AirSim backend tests: a UAV-VLN-FOV dataset written with the repo's writer,
fake AirSim / scene-server processes, and a control client for them."""
import json
from contextlib import contextmanager

import numpy as np

from dbfly.data import uav_vln_fov_writer as dw
from dbfly.data.episode import Episode
from dbfly.geometry import yaw_to_quat
from dbfly.sim.airsim.connection import close_rpc_client
from dbfly.sim.airsim.fake_server import launch_fake_airsim

ALT = -10.0
# the spawn record of every scene, as on disk: quaternion w,x,y,z = 0.7, 0.1, 0.3, 0.64; scale 2
SPAWN_WXYZ = [0.7, 0.1, 0.3, 0.64]
TARGET = [32.0, 0.0, ALT]


def straight_episode(i: int, scene: str, split: str = "test", length: int = 30) -> Episode:
    """Due north at 10 m altitude, one frame per metre, yaw 0: (0,0,-10) ... (length,0,-10)."""
    pos = np.array([[float(k), 0.0, ALT] for k in range(length + 1)])
    ori = np.tile(yaw_to_quat(0.0), (len(pos), 1))
    mark = np.array(TARGET)  # = the record's anchor point area_min + [1, 1, 0.5] (below)
    return Episode(f"ep-{scene}-{i:02d}", split, scene, "Fly to the red truck. It's straight ahead.",
                   "Fly to the red truck.", "front", np.array(TARGET), pos, ori, object_name="truck",
                   extras={"mark_target_position": mark})


def write_dataset(root, scenes=("CityA",), per_scene=2, split="test", length=30):
    eps = [straight_episode(i, sc, split, length) for sc in scenes for i in range(per_scene)]
    for ep in eps:
        dw.write_episode(root, ep)
    dw.write_meta(root, {ep.id: ep.raw_instruction for ep in eps})
    # the spawn-area file by hand (not through the writer): [0:3] min, [3:6] max, [6:9] euler,
    # [9:12] object position, [12:16] w,x,y,z, [16] asset, [17] scale
    row = [TARGET[0] - 1, TARGET[1] - 1, TARGET[2] - 0.5, TARGET[0] + 1, TARGET[1] + 1, TARGET[2] + 0.5,
           0.0, 0.0, 0.0, *TARGET, *SPAWN_WXYZ, "Truck_01", 2]
    (root / "meta" / "map_spawnarea_info.json").write_text(json.dumps({sc: [row] for sc in scenes}))
    return eps


class Control:
    """msgpack-rpc client for the fake servers' control calls (fake_inject, fake_calls, ...)."""

    def __init__(self, port: int):
        import msgpackrpc

        self.client = msgpackrpc.Client(msgpackrpc.Address("127.0.0.1", port), timeout=5)

    def __call__(self, method, *args):
        return self.client.call(method, *args)

    def calls(self, method=None):
        return [c for c in self.client.call("fake_calls") if method is None or c[0] == method]

    def close(self):
        close_rpc_client(self.client)


@contextmanager
def fake_process(role="airsim", image_size=(32, 32), **kw):
    proc, port = launch_fake_airsim(image_size, role=role, **kw)
    ctl = Control(port)
    try:
        yield proc, port, ctl
    finally:
        ctl.close()
        proc.kill()
        proc.wait()
