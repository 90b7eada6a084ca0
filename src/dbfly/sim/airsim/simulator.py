"""The AirSim backend of the Simulator protocol (the released evaluation's loop, on cosysairsim).

reset: make the instance answer (reconnect, reopen the scene if needed), take API control,
spawn the target asset from the episode's spawn-area record, teleport to the start pose, and
observe. fly: moveOnPath through the world waypoints at 1 m/s (ForwardOnly, lookahead 1,
adaptive lookahead 0), then the vehicle state, simGetCollisionInfo and the two cameras.
Every failure is a SimulatorFault (recoverable: the engine re-runs the episode, and the next
reset recovers the connection) or a SimulatorError (a wrong setting or argument: sim_error).
protocol=release flies each decision as the released loop does (release_flight.py)."""
from __future__ import annotations

import logging
import time
from collections import Counter
from typing import Callable

import numpy as np

from ...data.episode import Episode, Observation, Pose
from ...geometry import path_length
from ..base import Flight, SimulatorError, SimulatorFault
from .connection import Connection
from .release_flight import fly_release
from .scenes import EndpointPool
from .settings import AirSimSettings

log = logging.getLogger("dbfly.sim.airsim")


def _malformed(what: str) -> SimulatorFault:
    return SimulatorFault(f"malformed reply: {what}", "malformed")


def _finite(values, what: str) -> np.ndarray:
    try:
        a = np.array([float(v) for v in values])
    except (TypeError, ValueError):
        raise _malformed(f"{what} is not numeric: {values!r}") from None
    if not np.all(np.isfinite(a)):
        raise _malformed(f"{what} is not finite: {a}")
    return a


class AirSimSimulator:
    def __init__(self, pool: EndpointPool, settings: AirSimSettings, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self.pool, self.s = pool, settings
        self.clock, self.sleep = clock, sleep  # wall clock of the release loop's 5 s rule (injectable for tests)
        self.endpoint = pool.lease()
        self.conn: Connection | None = None
        self.broken = True  # connect (and check) at the first reset
        self._generation: int | None = None
        self._target: str | None = None
        self._collision_stamp = 0
        self._state: tuple[np.ndarray, np.ndarray, int] | None = None
        self.airsim = None

    # ------------------------------------------------------------ connection
    def _call(self, what: str, fn):
        if self._generation is not None and self.endpoint.generation != self._generation:
            raise SimulatorFault(f"the scene on instance {self.endpoint.index} was reopened for another episode",
                                 "scene_reopened", preempted=True)
        try:
            return self.conn.call(what, fn)
        except SimulatorFault:
            self.broken = True
            raise

    def _connect(self) -> Connection:
        e = self.endpoint
        if self.conn is None or (self.conn.host, self.conn.port) != (e.host, e.port):
            if self.conn is not None:
                self.conn.close()
            self.conn = Connection(e.host, e.port, self.s.rpc_timeout_s, self.s.vehicle_name)
            self.airsim = self.conn.airsim
        return self.conn

    def _answers(self, attempts: int) -> bool:
        for i in range(max(1, attempts)):
            conn = self._connect()
            conn.open()
            try:
                if conn.ping():
                    return True
            except SimulatorFault as f:
                log.info("AirSim %s not answering (%s), attempt %d/%d", conn.address, f, i + 1, attempts)
            self.sleep(self.s.reconnect_wait_s)
        return False

    def _recover(self, scene: str, events: Counter) -> None:
        """The instance answers afterwards, with the episode's scene open (or a fault is raised)."""
        self._generation = None
        if self.pool.ensure_scene(self.endpoint, scene):
            events["scene_open"] += 1
            self._wait_for_scene(events)
        elif self.broken:
            if self.conn is not None:
                events["reconnect"] += 1
            if not self._answers(self.s.reconnect_attempts):
                self.pool.reopen(self.endpoint, scene)  # raises scene_down without a scene server
                events["scene_reopen"] += 1
                self._wait_for_scene(events)
        self._generation = self.endpoint.generation
        self.broken = False

    def _wait_for_scene(self, events: Counter) -> None:
        attempts = max(1, int(self.s.scene_open_timeout_s / max(self.s.reconnect_wait_s, 1e-3)))
        if not self._answers(attempts):
            raise SimulatorFault(f"AirSim at {self.endpoint.address} did not answer within "
                                 f"{self.s.scene_open_timeout_s:g} s of opening scene {self.endpoint.scene!r}",
                                 "scene_open_failed")

    # ----------------------------------------------------------- the episode
    def reset(self, episode: Episode) -> Observation:
        events: Counter = Counter()
        try:
            self._recover(episode.scene, events)
            a, v = self.airsim, self.s.vehicle_name
            self._call("enableApiControl", lambda c: c.enableApiControl(True, v))
            self._call("armDisarm", lambda c: c.armDisarm(True, v))
            self._call("cancelLastTask", lambda c: c.cancelLastTask(v))
            if self.s.spawn_target:
                self._spawn_target(episode)
            start = a.Pose(a.Vector3r(*map(float, episode.positions[0])),
                           a.Quaternionr(*map(float, episode.orientations[0])))  # x,y,z,w: AirSim's order
            self._call("simSetVehiclePose", lambda c: c.simSetVehiclePose(start, True, v))
            # AirSim keeps the last collision after a teleport: only later ones count for this episode
            self._collision_stamp = self._collision()[1]
            obs = self._observe(self._read_state())
        except SimulatorFault:
            self.broken = True
            raise
        obs.extras["sim_events"] = dict(events)
        return obs

    def _spawn_target(self, episode: Episode) -> None:
        rec = episode.extras.get("target_record")
        if rec is None:
            raise SimulatorError(f"episode {episode.id}: no spawn-area record for its target (the dataset's "
                                 "meta/map_spawnarea_info.json has no record for scene "
                                 f"{episode.scene!r}); sim.spawn_target=false flies without spawning")
        a, name = self.airsim, self.s.target_object_name
        for old in {self._target, name} - {None}:  # the previous episode's target leaves the scene first
            self._call("simDestroyObject", lambda c, o=old: c.simDestroyObject(o))
        pose = a.Pose(a.Vector3r(*map(float, rec.object_position)),
                      a.Quaternionr(*map(float, rec.orientation_xyzw)))  # the file's w,x,y,z converted at the reader
        s = float(rec.scale)
        got = self._call("simSpawnObject", lambda c: c.simSpawnObject(name, rec.asset, pose, a.Vector3r(s, s, s),
                                                                       self.s.spawn_physics, self.s.spawn_blueprint))
        if not isinstance(got, str) or not got:
            raise _malformed(f"simSpawnObject returned {got!r} for asset {rec.asset!r}")
        self._target = got

    def _read_state(self) -> tuple[np.ndarray, np.ndarray, int]:
        st = self._call("getMultirotorState", lambda c: c.getMultirotorState(self.s.vehicle_name))
        k = getattr(st, "kinematics_estimated", None)
        p, q = getattr(k, "position", None), getattr(k, "orientation", None)
        if not isinstance(p, self.airsim.Vector3r) or not isinstance(q, self.airsim.Quaternionr):
            raise _malformed(f"getMultirotorState has no kinematics: {st!r}")
        pos = _finite((p.x_val, p.y_val, p.z_val), "vehicle position")
        ori = _finite((q.x_val, q.y_val, q.z_val, q.w_val), "vehicle orientation")
        n = np.linalg.norm(ori)
        if not 0.5 < n < 1.5:
            raise _malformed(f"vehicle orientation is not a unit quaternion: {ori}")
        stamp = getattr(st, "timestamp", None)
        if not isinstance(stamp, (int, np.integer)):  # the simulated clock of the flight's duration
            raise _malformed(f"getMultirotorState timestamp is {stamp!r}")
        self._state = (pos, ori / n, int(stamp))
        return self._state

    def _collision(self) -> tuple[bool, int]:
        ci = self._call("simGetCollisionInfo", lambda c: c.simGetCollisionInfo(self.s.vehicle_name))
        has, stamp = getattr(ci, "has_collided", None), getattr(ci, "time_stamp", None)
        if not isinstance(has, bool) or not isinstance(stamp, (int, np.integer)):
            raise _malformed(f"simGetCollisionInfo: {ci!r}")
        return has, int(stamp)

    def _observe(self, state) -> Observation:
        a, cams = self.airsim, (self.s.front_camera, self.s.down_camera)
        reqs = [a.ImageRequest(c, a.ImageType.Scene, False, False) for c in cams]  # uncompressed uint8 Scene
        resp = self._call("simGetImages", lambda c: c.simGetImages(reqs, self.s.vehicle_name))
        if not isinstance(resp, list) or len(resp) != 2:
            raise _malformed(f"simGetImages returned {type(resp).__name__} of length "
                             f"{len(resp) if hasattr(resp, '__len__') else '?'} for 2 cameras")
        front, down = (self._image(r, c) for r, c in zip(resp, cams))
        pos, ori, stamp = state
        return Observation(front, down, Pose(pos.copy(), ori.copy()), extras={"sim_time_ns": stamp})

    def _image(self, r, camera: str) -> np.ndarray:
        data, h, w = getattr(r, "image_data_uint8", None), getattr(r, "height", None), getattr(r, "width", None)
        if not isinstance(data, (bytes, bytearray)) or not isinstance(h, int) or not isinstance(w, int):
            raise _malformed(f"camera {camera}: image response {type(r).__name__} without uint8 data and size")
        if h <= 0 or w <= 0 or len(data) != h * w * 3:
            raise _malformed(f"camera {camera}: {len(data)} bytes for a {h}x{w}x3 image")
        if self.s.image_size is not None and [h, w] != list(self.s.image_size):
            raise SimulatorError(f"camera {camera} delivers {h}x{w} images but sim.image_size is "
                                 f"{self.s.image_size[0]}x{self.s.image_size[1]}: settings.json's CaptureSettings "
                                 "and sim.image_size disagree")
        img = np.frombuffer(bytes(data), np.uint8).reshape(h, w, 3)  # AirSim's bytes are B,G,R
        return np.ascontiguousarray(img[..., ::-1] if self.s.color_order == "rgb" else img)

    # ---------------------------------------------------------------- flying
    def fly(self, waypoints_world: np.ndarray) -> Flight:
        if self._state is None:
            raise SimulatorError("fly() before reset()")
        wps = np.asarray(waypoints_world, float).reshape(-1, 3)
        start, _, t_start = self._state
        try:
            if self.s.release_rules:  # the released flight: its path handling, stuck and 5 s rules
                state, samples, flagged, events = fly_release(self, wps)
            else:
                state, samples, flagged, events = self._fly_path(wps)
            has, stamp = self._collision()
            collided = flagged or bool(has and stamp > self._collision_stamp)
            obs = self._observe(state)  # the views after the flight (release: after the hover)
        except SimulatorFault:
            self.broken = True
            raise
        self._state = state  # the logged pose: the next decision's body frame
        duration = max(0.0, (state[2] - t_start) / 1e9)
        return Flight(obs, np.array([start, *samples]), collided, duration, dict(events))

    def _fly_path(self, wps: np.ndarray):
        """protocol=dbfly: moveOnPath joined, bounded in simulated time only (timeout_sec)."""
        a, v, s = self.airsim, self.s.vehicle_name, self.s
        start = self._state[0]
        limit = s.flight_time_factor * path_length(np.vstack([start, wps])) / s.velocity + s.flight_time_margin_s
        path = [a.Vector3r(*map(float, w)) for w in wps]
        yaw = a.YawMode(False, 0.0)  # ForwardOnly: the yaw follows the path (AirSim refuses a yaw rate here)
        events: Counter = Counter()
        fut = self._call("moveOnPath", lambda c: c.moveOnPathAsync(path, s.velocity, limit, s.drivetrain_value,
                                                                  yaw, s.lookahead, s.adaptive_lookahead, v))
        if self._call("moveOnPath", lambda c: fut.get()) is False:
            events["path_incomplete"] += 1  # moveOnPath's timeout_sec ran out (or the flight was cut short)
        state = self._read_state()
        return state, [state[0]], False, events

    def close(self) -> None:
        try:
            if self._target is not None and not self.broken:
                self._call("simDestroyObject", lambda c: c.simDestroyObject(self._target))
        except SimulatorError as e:  # the next reset removes it by name; the episode's record is written
            log.warning("could not remove the target after the episode: %s", e)
        finally:
            if self.conn is not None:
                self.conn.close()
            self.pool.release(self.endpoint)
