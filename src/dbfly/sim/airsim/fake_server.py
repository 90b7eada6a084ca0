"""A fake AirSim server and a fake scene server, for tests and for trying sim=airsim without Unreal.

    python -m dbfly.sim.airsim.fake_server airsim [--port 41451] [--image-size 64]
    python -m dbfly.sim.airsim.fake_server scenes [--port 30000] [--image-size 64]

`airsim` serves, over msgpack-rpc on 127.0.0.1, the calls the cosysairsim client makes for the
AirSim backend (same method names and argument shapes) over the kinematic FakeWorld. `scenes`
serves the released evaluation's scene-server calls (ping, reopen_scenes, close_scenes): every
reopen_scenes closes the scenes it opened before and starts one fake AirSim process per
(scene, gpu) item, as the released server does. Both print `LISTENING <port>` once ready.

Faults are injected on demand with the control call `fake_inject({"fault": ..., "method": ...,
"count": n, "after": k, ...})`: delay (past the client's timeout), drop (close the connection),
malformed (a reply of the wrong shape), crash (the process exits), error (an RPC error reply),
and for moveOnPath stall (the vehicle does not move) and slow (wall-clock progress at `rate`
simulated seconds per second). `fake_set_world({"boxes", "clock_speed", "overshoot_m"})` sets the
obstacles, the wall-clock pace of every flight (AirSim's ClockSpeed; default: at once, also
`--clock-speed`) and how far a flight overshoots its path's end (`--overshoot`), which the release
protocol's end-of-path rule needs. `fake_calls()` returns every call received, in order.
Only the dispatchers' public methods are served (fake_rpc.py); any other name is an RPC error."""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import time
from typing import Any, Sequence

import numpy as np

from dbfly.geometry import quat_to_yaw, yaw_to_quat

from .fake_faults import Faults
from .fake_rpc import serve
from .fake_world import FakeWorld


def _vec(v: dict) -> np.ndarray:
    return np.array([float(v["x_val"]), float(v["y_val"]), float(v["z_val"])])


def _v3(p) -> dict:
    return {"x_val": float(p[0]), "y_val": float(p[1]), "z_val": float(p[2])}


def _q(q) -> dict:  # q is x,y,z,w
    return {"w_val": float(q[3]), "x_val": float(q[0]), "y_val": float(q[1]), "z_val": float(q[2])}


class FakeAirSim:
    """The dispatcher: one multirotor in a FakeWorld. Its public methods are the RPCs served
    (AirSim's names, and the fake_* control calls); helpers stay private."""

    def __init__(self, world: FakeWorld, faults: Sequence[dict] = ()):
        self.world, self.faults = world, Faults(faults)
        self.calls: list = []
        self.api_control = self.armed = False
        self.flight: dict | None = None
        self.version = 4
        self.clock_speed = np.inf  # simulated seconds per wall second of a flight (AirSim's ClockSpeed); inf: at once

    # ---------------------------------------------------------------- basics
    def ping(self):
        return True

    def getServerVersion(self):
        return self.version

    def getMinRequiredClientVersion(self):
        return 1

    def enableApiControl(self, is_enabled, vehicle_name=""):
        self.api_control = bool(is_enabled)

    def isApiControlEnabled(self, vehicle_name=""):
        return self.api_control

    def armDisarm(self, arm, vehicle_name=""):
        self.armed = bool(arm)
        return True

    def reset(self):
        self._end_flight(False)
        self.world.position, self.world.orientation = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
        self.api_control = self.armed = False

    # ------------------------------------------------------------ kinematics
    def _advance(self) -> None:
        """Bring an ongoing flight to the present (wall-clock progress for slow/stall flights)."""
        fl = self.flight
        if fl is None:
            return
        traj = fl["traj"]
        t = (time.monotonic() - fl["t0"]) * fl["rate"] if np.isfinite(fl["rate"]) else np.inf
        p, yaw, i = traj.at(t)
        self.world.position = p.copy()
        self.world.orientation = np.asarray(yaw_to_quat(yaw), float)
        self.world.sim_time_ns = fl["base_ns"] + int(round(min(t, traj.times[-1]) * 1e9))
        if t >= traj.times[-1]:
            if traj.collided_with:
                self.world.collide(traj.collided_with)
            self._end_flight(traj.completed)

    def _end_flight(self, result: bool) -> None:
        fl, self.flight = self.flight, None
        if fl is not None and fl.get("future") is not None and not fl["future"].done():
            fl["future"].set_result(bool(result))

    def moveOnPath(self, path, velocity, timeout_sec, drivetrain, yaw_mode, lookahead, adaptive_lookahead,
                   vehicle_name=""):
        pts = np.array([_vec(p) for p in path]) if len(path) else np.zeros((0, 3))
        return self._fly("moveOnPath", pts, velocity, timeout_sec, drivetrain, yaw_mode)

    def moveToPosition(self, x, y, z, velocity, timeout_sec, drivetrain, yaw_mode, lookahead, adaptive_lookahead,
                       vehicle_name=""):
        return self._fly("moveToPosition", np.array([[float(x), float(y), float(z)]]), velocity, timeout_sec,
                         drivetrain, yaw_mode)

    def _fly(self, method, pts, velocity, timeout_sec, drivetrain, yaw_mode):
        if not self.api_control:
            raise RuntimeError("Vehicle cannot be controlled because EnableApiControl is not set")
        if int(drivetrain) == 1 and yaw_mode.get("is_rate", True):
            raise ValueError("Yaw cannot be specified as rate if drivetrain is ForwardOnly")
        self._advance()
        self._end_flight(False)  # a new command cancels the previous one
        yaw_deg = None  # ForwardOnly: the yaw follows the path; MaxDegreeOfFreedom: an angle (degrees) or held
        if int(drivetrain) == 0:
            yaw_deg = float(np.degrees(quat_to_yaw(self.world.orientation))) if yaw_mode.get("is_rate", True) \
                else float(yaw_mode.get("yaw_or_rate", 0.0))
        traj = self.world.plan(pts, float(velocity), float(timeout_sec), yaw_deg)
        fault = self.faults.take(method, ("stall", "slow"))
        rate = self.clock_speed if fault is None else (0.0 if fault["fault"] == "stall" else float(fault.get("rate", 1.0)))
        self.flight = {"traj": traj, "t0": time.monotonic(), "rate": rate, "base_ns": self.world.sim_time_ns}
        self._advance()
        if self.flight is None:
            return bool(traj.completed)
        fut = asyncio.get_event_loop().create_future()
        self.flight["future"] = fut
        if rate > 0:  # wake up when the slow flight ends
            asyncio.get_event_loop().call_later(traj.times[-1] / rate + 1e-3, self._advance)
        return fut

    def cancelLastTask(self, vehicle_name=""):
        self._advance()
        self._end_flight(False)

    def hover(self, vehicle_name=""):
        self.cancelLastTask(vehicle_name)
        return True

    def simSetVehiclePose(self, pose, ignore_collision, vehicle_name=""):
        self._advance()
        self._end_flight(False)
        o = pose["orientation"]
        self.world.position = _vec(pose["position"])
        self.world.orientation = np.array([o["x_val"], o["y_val"], o["z_val"], o["w_val"]], float)
        hit = self.world.blocked(self.world.position)
        if hit and not ignore_collision:
            self.world.collide(hit)

    def _collision(self) -> dict:
        c = self.world.collision or {"has_collided": False, "object_name": "", "time_stamp": 0,
                                     "position": np.zeros(3)}
        return {"has_collided": bool(c["has_collided"]), "normal": _v3((0, 0, 0)), "impact_point": _v3(c["position"]),
                "position": _v3(c["position"]), "penetration_depth": 0.0, "time_stamp": int(c["time_stamp"]),
                "object_name": str(c["object_name"]), "object_id": -1}

    def simGetCollisionInfo(self, vehicle_name=""):
        self._advance()
        return self._collision()

    def simGetVehiclePose(self, vehicle_name=""):
        self._advance()
        return {"position": _v3(self.world.position), "orientation": _q(self.world.orientation)}

    def getMultirotorState(self, vehicle_name=""):
        self._advance()
        zero = _v3((0, 0, 0))
        kin = {"position": _v3(self.world.position), "orientation": _q(self.world.orientation),
               "linear_velocity": zero, "angular_velocity": zero, "linear_acceleration": zero,
               "angular_acceleration": zero}
        return {"collision": self._collision(), "kinematics_estimated": kin,
                "gps_location": {"latitude": 0.0, "longitude": 0.0, "altitude": 0.0},
                "timestamp": int(self.world.sim_time_ns), "landed_state": 1, "rc_data": {}, "ready": True,
                "ready_message": "", "can_arm": True}

    # --------------------------------------------------------------- objects
    def simSpawnObject(self, object_name, asset_name, pose, scale, physics_enabled=False, is_blueprint=False):
        name, k = str(object_name), 0
        while name in self.world.objects:  # Unreal renames a clash, as AirSim reports
            k += 1
            name = f"{object_name}_{k}"
        o = pose["orientation"]
        self.world.objects[name] = {"asset": str(asset_name), "position": _vec(pose["position"]).tolist(),
                                    "orientation": [o["x_val"], o["y_val"], o["z_val"], o["w_val"]],
                                    "scale": _vec(scale).tolist()}
        return name

    def simDestroyObject(self, object_name):
        return self.world.objects.pop(str(object_name), None) is not None

    def simGetImages(self, requests, vehicle_name=""):
        self._advance()
        out = []
        for r in requests:
            if int(r["image_type"]) != 0 or r.get("compress", True) or r.get("pixels_as_float", False):
                raise ValueError("fake AirSim serves only uncompressed uint8 Scene images")
            h, w = self.world.image_size
            out.append({"image_data_uint8": self.world.render_bgr(str(r["camera_name"])), "image_data_float": [],
                        "camera_position": _v3(self.world.position), "camera_orientation": _q(self.world.orientation),
                        "time_stamp": int(self.world.sim_time_ns), "message": "", "pixels_as_float": False,
                        "compress": False, "width": w, "height": h, "image_type": 0, "annotation_name": ""})
        return out

    # ---------------------------------------------------------- fault helper
    def _corrupt(self, method: str, result: Any) -> Any:
        if method == "simGetImages" and isinstance(result, list) and result:
            result[0]["image_data_uint8"] = result[0]["image_data_uint8"][: len(result[0]["image_data_uint8"]) // 2]
            return result
        if method == "getMultirotorState":
            return {"kinematics_estimated": "garbage"}
        return "garbage"

    # -------------------------------------------------------- control calls
    def fake_inject(self, spec):
        self.faults.add(spec)
        return True

    def fake_clear(self):
        self.faults.specs.clear()
        self.calls.clear()
        return True

    def fake_calls(self):
        return self.calls

    def fake_info(self):
        self._advance()
        return {"position": self.world.position.tolist(), "objects": self.world.objects,
                "sim_time_ns": self.world.sim_time_ns, "collision": self._collision(), "pid": os.getpid()}

    def fake_set_world(self, world):
        self.world.boxes = list(world.get("boxes", self.world.boxes))
        self.world.overshoot_m = float(world.get("overshoot_m", self.world.overshoot_m))
        speed = world.get("clock_speed", None)
        self.clock_speed = self.clock_speed if speed is None else float(speed)
        return True


class FakeSceneServer:
    """The released scene server's calls (its public methods); each (scene, gpu) item becomes a
    fake AirSim process."""

    def __init__(self, image_size: Sequence[int], worlds: dict | None = None):
        self.image_size, self.worlds = list(image_size), dict(worlds or {})
        self.procs: list[subprocess.Popen] = []
        self.history: list = []
        self.launch_faults: list = []  # faults the next `launches_left` launched instances start with
        self.launches_left = 0
        self.calls: list = []

    def ping(self):
        return True

    def _kill_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        self.procs = []

    def reopen_scenes(self, ip, scen_id_gpu_list):
        self._kill_all()  # the released server closes every scene it opened before
        items = [[str(s), int(g)] for s, g in scen_id_gpu_list]
        self.history.append(items)
        ports = []
        for scene, _gpu in items:
            faults = self.launch_faults if self.launches_left > 0 else []
            self.launches_left -= 1
            proc, port = launch_fake_airsim(self.image_size, boxes=self.worlds.get(scene, []), faults=faults,
                                            scene=scene)
            self.procs.append(proc)
            ports.append(port)
        return [True, [ip, ports]]

    def close_scenes(self, ip):
        self._kill_all()
        return True

    def _corrupt(self, method, result):
        return "garbage"

    def fake_history(self):
        return self.history

    def fake_set_launch_faults(self, faults, launches=1):
        self.launch_faults = [Faults.check(dict(f)) for f in faults]
        self.launches_left = int(launches)
        return True

    def fake_pids(self):
        return [p.pid for p in self.procs]

    def fake_calls(self):
        return self.calls


# ------------------------------------------------------------------ launching
def launch_fake_airsim(image_size: Sequence[int] = (64, 64), *, boxes: Sequence[dict] = (),
                       faults: Sequence[dict] = (), scene: str = "", port: int = 0,
                       role: str = "airsim") -> tuple[subprocess.Popen, int]:
    """Start a fake server process; returns it and its port once it listens."""
    cmd = [sys.executable, "-m", "dbfly.sim.airsim.fake_server", role, "--port", str(port),
           "--image-size", str(int(image_size[0])), str(int(image_size[1])),
           "--boxes", json.dumps(list(boxes)), "--faults", json.dumps(list(faults)), "--scene", scene]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    if not line.startswith("LISTENING "):
        proc.kill()
        raise RuntimeError(f"fake {role} server did not start (exit {proc.wait()}): {line!r}")
    proc.stdout.close()  # nothing else is printed; a closed pipe cannot fill up
    return proc, int(line.split()[1])


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m dbfly.sim.airsim.fake_server", description=__doc__.split("\n\n")[0])
    ap.add_argument("role", choices=("airsim", "scenes"))
    ap.add_argument("--port", type=int, default=0, help="0: a free port (printed)")
    ap.add_argument("--image-size", type=int, nargs=2, default=(64, 64), metavar=("H", "W"))
    ap.add_argument("--boxes", default="[]", help='JSON [{"name", "min": [x,y,z], "max": [x,y,z]}] (NED m)')
    ap.add_argument("--faults", default="[]", help="JSON list of fault specs armed from the start")
    ap.add_argument("--worlds", default="{}", help="scenes role: JSON {scene: boxes}")
    ap.add_argument("--scene", default="")
    ap.add_argument("--clock-speed", type=float, default=float("inf"),
                    help="simulated seconds per wall second of a flight (settings.json's ClockSpeed); inf: at once")
    ap.add_argument("--overshoot", type=float, default=0.0, help="m a flight overshoots its path's end and comes back")
    a = ap.parse_args(argv)
    if a.role == "airsim":
        world = FakeWorld(image_size=tuple(a.image_size), boxes=json.loads(a.boxes), overshoot_m=a.overshoot)
        sim = FakeAirSim(world, json.loads(a.faults))
        sim.clock_speed = a.clock_speed
        serve(sim, a.port)
    else:
        serve(FakeSceneServer(a.image_size, json.loads(a.worlds)), a.port)


if __name__ == "__main__":
    main()
