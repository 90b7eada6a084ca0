"""Test helpers: episodes built from hand-chosen waypoints."""
import os
from pathlib import Path

import numpy as np

from dbfly.data.episode import Episode
from dbfly.geometry import yaw_to_quat


def episode_from_waypoints(waypoints, target, prior="front", start=(0.0, 0.0, -20.0), yaw=0.0, prefix=()):
    """An episode whose sample at t=len(prefix) has exactly these body-frame waypoints.

    With constant yaw the body frame is the world frame rotated by ``yaw``; ``prefix`` are
    body-frame positions (relative to the start) flown before the labelled frame."""
    q = yaw_to_quat(yaw)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    start = np.asarray(start, float)
    rel = [np.zeros(3)] + [np.asarray(p, float) for p in prefix]
    anchor = rel[-1]
    rel += [anchor + np.asarray(w, float) for w in waypoints]
    pos = start + np.array(rel) @ R.T
    ori = np.tile(q, (len(pos), 1))
    tgt = start + R @ np.asarray(target, float)
    return Episode("ep", "train", "scene", "", "", prior, tgt, pos, ori)


def line(step, k=5):
    """K waypoints of constant increment ``step``."""
    return [np.asarray(step, float) * (i + 1) for i in range(k)]


def increments(steps):
    return list(np.cumsum(np.asarray(steps, float), axis=0))


def shared_data(name):
    """A real benchmark file from the project's shared/data (beside the repository; DBFLY_SHARED
    overrides). Missing files are an error, not a skip: these tests must run in CI."""
    roots = [Path(os.environ["DBFLY_SHARED"])] if os.environ.get("DBFLY_SHARED") else []
    roots += [Path(__file__).resolve().parents[2] / "shared", Path("/work/shared")]
    for r in roots:
        if (r / "data" / name).is_file():
            return r / "data" / name
    raise FileNotFoundError(f"shared/data/{name} not found in {[str(r) for r in roots]} (set DBFLY_SHARED)")
