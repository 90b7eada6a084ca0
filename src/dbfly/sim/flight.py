"""Waypoint executor of the procedural simulator (PROTOCOL.md section 4): straight segments
between consecutive world waypoints at constant speed (1 m/s), yaw following the path,
densely sampled and stopped at the first sample inside an obstacle or the ground.

Yaw rule, shared with the expert (expert.py) so that expert and closed-loop flights use the
same body frames: a segment takes the heading of its horizontal part, unless that part is
~0 or the segment is near-vertical (horizontal share below `yaw_hold_ratio` of its length;
a multirotor descends without yawing towards a small sideways drift); then the previous
yaw is kept.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbfly.geometry import yaw_to_quat
from dbfly.sim.world import KIND_OBJECT, World

YAW_HOLD_RATIO = 0.5
COLLISION_KINDS = ("target", "object", "obstacle", "ground")  # what a collision sample is in, first that holds
MIN_HORIZONTAL = 1e-3  # metres


@dataclass
class FlightResult:
    positions: np.ndarray  # (M,3) dense samples, [0] = start, last = end (or the collision sample)
    orientations: np.ndarray  # (M,4) [x,y,z,w], yaw along the horizontal path direction
    times: np.ndarray  # (M,) seconds since the start of the flight
    collided: bool
    collision_index: int | None  # index into positions of the first sample in collision
    final_position: np.ndarray  # (3,)
    final_orientation: np.ndarray  # (4,)
    duration_s: float  # flown distance / speed, up to the end or the collision


def segment_yaws(deltas: np.ndarray, yaw0: float, yaw_hold_ratio: float = YAW_HOLD_RATIO) -> np.ndarray:
    """Yaw (K,) of each segment delta (K,3) after starting with yaw0 (rule in the docstring)."""
    d = np.asarray(deltas, float).reshape(-1, 3)
    h = np.hypot(d[:, 0], d[:, 1])
    follow = (h > MIN_HORIZONTAL) & (h >= yaw_hold_ratio * np.linalg.norm(d, axis=-1))
    heading = np.arctan2(d[:, 1], d[:, 0])
    # forward fill: the last followed heading, else yaw0
    idx = np.maximum.accumulate(np.where(follow, np.arange(len(d)), -1)) if len(d) else np.zeros(0, int)
    return np.where(idx >= 0, heading[np.maximum(idx, 0)], float(yaw0))


def fly_waypoints(world: World, position: np.ndarray, yaw: float, waypoints_world: np.ndarray, speed: float = 1.0,
                  sample_spacing: float = 0.1, clearance: float = 0.0, ground_clearance: float = 0.0,
                  yaw_hold_ratio: float = YAW_HOLD_RATIO) -> FlightResult:
    """Fly from `position` with heading `yaw` through waypoints_world (K,3).

    Every segment is cut into ceil(length / sample_spacing) equal steps (its end included);
    the start sample is not collision-tested (the drone is already there). On a collision
    the samples stop at, and include, the first one inside an obstacle (inflated by
    `clearance`) or at/below the ground (z >= -ground_clearance); the drone stays there.
    """
    if speed <= 0 or sample_spacing <= 0:
        raise ValueError("speed and sample_spacing must be positive")
    p0 = np.asarray(position, float).reshape(3)
    wps = np.asarray(waypoints_world, float).reshape(-1, 3)
    pts = np.vstack([p0, wps])
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=-1)
    n = np.where(length > 1e-9, np.ceil(length / sample_spacing - 1e-9), 0).astype(np.int64)
    yaws = segment_yaws(seg, yaw, yaw_hold_ratio)
    si = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1) / np.maximum(n[si], 1)
    samples = pts[si] + frac[:, None] * seg[si]
    dist = (np.cumsum(length) - length)[si] + frac * length[si]
    positions = np.vstack([p0, samples])
    yaw_s = np.concatenate([[float(yaw)], yaws[si]])
    times = np.concatenate([[0.0], dist / speed])
    hit = world.obstacle_hit(samples, clearance=clearance, ground_clearance=ground_clearance)
    cidx = None
    if hit.any():
        cidx = int(np.argmax(hit)) + 1
        positions, yaw_s, times = positions[: cidx + 1], yaw_s[: cidx + 1], times[: cidx + 1]
    q = yaw_to_quat(yaw_s)
    return FlightResult(positions=positions, orientations=q, times=times, collided=cidx is not None,
                        collision_index=cidx, final_position=positions[-1].copy(), final_orientation=q[-1].copy(),
                        duration_s=float(times[-1]))


def collision_kind(world: World, point: np.ndarray, target_object_id: "int | None", clearance: float = 0.0,
                   ground_clearance: float = 0.0) -> str:
    """What the collision sample `point` is in (COLLISION_KINDS): the instruction's target, another named
    object, an obstacle (building, tree), else the ground. A box wins over the ground: objects stand on it."""
    hit = world.boxes_at(point, clearance)
    if target_object_id is not None and np.any(world.box_id[hit] == int(target_object_id)):
        return "target"
    if np.any(world.box_kind[hit] == KIND_OBJECT):
        return "object"
    if len(hit):
        return "obstacle"
    if float(np.asarray(point, float).reshape(3)[2]) >= -ground_clearance:
        return "ground"
    raise ValueError(f"point {np.asarray(point).tolist()} is in no box and above the ground: not a collision sample")
