"""The procedural simulator: one episode's world, the waypoint executor and the renderer."""
from __future__ import annotations

import time

import numpy as np

from ..data.episode import Episode, Observation
from ..geometry import quat_to_yaw
from .base import Flight, SimulatorError
from .flight import collision_kind, fly_waypoints
from .render import observe
from .scene_io import load_scene


class ProceduralSimulator:
    """Implements Simulator over an episode's scene.json (the world the expert flew in)."""

    def __init__(self, image_size: int = 128, speed: float = 1.0, sample_spacing: float = 0.1,
                 ground_clearance: float = 0.0, timing=None, color_order: str = "rgb"):
        if color_order not in ("rgb", "bgr"):
            raise ValueError(f"sim.color_order must be rgb or bgr, got {color_order!r}")
        self.image_size = int(image_size)
        self.color_order = color_order  # bgr: the views' channels reversed, as AirSim's bytes arrive
        self.speed = float(speed)
        self.sample_spacing = float(sample_spacing)
        self.ground_clearance = float(ground_clearance)
        self.world = None
        self.target_object_id: int | None = None
        self._pos = self._ori = None
        self.timing = timing  # optional Counter shared by a run: seconds of flight and rendering

    def reset(self, episode: Episode) -> Observation:
        path = episode.extras.get("scene_path")
        if not path:
            raise SimulatorError(f"episode {episode.id} has no scene.json: the procedural simulator needs one")
        self.world, meta = load_scene(str(path))
        self.target_object_id = meta.get("target_object_id")
        self._pos = np.asarray(episode.positions[0], float).copy()
        self._ori = np.asarray(episode.orientations[0], float).copy()
        return self._observe()

    def _observe(self) -> Observation:
        t0 = time.perf_counter()
        obs = observe(self.world, (self._pos, self._ori), self.image_size)
        if self.timing is not None:
            self.timing["render"] += time.perf_counter() - t0
        obs.extras["target_object_id"] = self.target_object_id
        if self.color_order == "bgr":
            obs.front, obs.down = (np.ascontiguousarray(v[..., ::-1]) for v in (obs.front, obs.down))
        return obs

    def fly(self, waypoints_world: np.ndarray) -> Flight:
        if self.world is None:
            raise SimulatorError("fly() before reset()")
        wps = np.asarray(waypoints_world, float).reshape(-1, 3)
        t0 = time.perf_counter()
        res = fly_waypoints(self.world, self._pos, float(quat_to_yaw(self._ori)), wps, speed=self.speed,
                            sample_spacing=self.sample_spacing, ground_clearance=self.ground_clearance)
        if self.timing is not None:
            self.timing["flight"] += time.perf_counter() - t0
        self._pos, self._ori = res.final_position.copy(), res.final_orientation.copy()
        # what was hit, a counted flight event (the records' sim_events: collision_ground, collision_target, ...)
        kind = collision_kind(self.world, res.final_position, self.target_object_id,
                              ground_clearance=self.ground_clearance) if res.collided else None
        events = {f"collision_{kind}": 1} if kind else {}
        return Flight(self._observe(), res.positions, bool(res.collided), float(res.duration_s), events=events)

    def close(self) -> None:
        self.world = None
