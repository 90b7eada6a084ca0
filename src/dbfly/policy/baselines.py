"""Baseline policies (PROTOCOL.md section 6): random, fixed, expert."""
from __future__ import annotations

import zlib
from typing import Sequence

import numpy as np

from ..geometry import world_to_body
from .base import StepInput
from ..decision import Decision

K = 5


def episode_rng(seed: int, episode_id: str) -> np.random.Generator:
    """Per-episode stream: results do not depend on batch composition or order."""
    return np.random.default_rng([int(seed), zlib.crc32(episode_id.encode())])


class RandomPolicy:
    """Random body-frame waypoints: K increments of random heading and climb, with step
    lengths in the expert's range; stops at random with ``stop_prob`` per step."""

    name = "random"

    def __init__(self, seed: int = 0, step_range: tuple[float, float] = (0.3, 1.2), max_climb_ratio: float = 0.5,
                 stop_prob: float = 0.05):
        self.seed, self.step_range = int(seed), tuple(step_range)
        self.max_climb_ratio, self.stop_prob = float(max_climb_ratio), float(stop_prob)
        self._rng: dict[str, np.random.Generator] = {}

    def reset(self, episodes):
        for e in episodes:
            self._rng[e.id] = episode_rng(self.seed, e.id)

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        out = []
        for item in batch:
            rng = self._rng.setdefault(item.episode.id, episode_rng(self.seed, item.episode.id))
            length = rng.uniform(*self.step_range, size=K)
            heading = rng.uniform(-np.pi, np.pi, size=K)
            dz = rng.uniform(-self.max_climb_ratio, self.max_climb_ratio, size=K) * length
            h = np.sqrt(np.maximum(length**2 - dz**2, 0))
            inc = np.stack([h * np.cos(heading), h * np.sin(heading), dz], -1)
            out.append(Decision(waypoints_body=np.cumsum(inc, axis=0), stop=bool(rng.random() < self.stop_prob)))
        return out


class FixedPolicy:
    """A fixed forward path: K waypoints straight ahead at ``spacing`` metres; never stops."""

    name = "fixed"

    def __init__(self, spacing: float = 1.0, descent: float = 0.0):
        self.waypoints = np.array([[spacing * k, 0.0, descent * k] for k in range(1, K + 1)])

    def reset(self, episodes):
        pass

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        return [Decision(waypoints_body=self.waypoints.copy(), stop=False) for _ in batch]


class ExpertPolicy:
    """Replays the expert trajectory from where the UAV is: the next K expert poses (stride
    frames apart) after the nearest one ahead, in the current body frame; stops once the
    remaining path is flown. The upper bound of the benchmark and a protocol check."""

    name = "expert"

    def __init__(self, stride: int = 1, search_window: int = 30):
        self.stride, self.search_window = int(stride), int(search_window)
        self._index: dict[str, int] = {}

    def reset(self, episodes):
        for e in episodes:
            self._index[e.id] = 0

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        out = []
        for item in batch:
            ep, pose = item.episode, item.observation.pose
            T = len(ep.positions)
            i0 = self._index.get(ep.id, 0)
            window = ep.positions[i0:min(T, i0 + self.search_window)]
            i = i0 + int(np.argmin(np.linalg.norm(window - pose.position, axis=1)))
            idx = np.minimum(i + self.stride * np.arange(1, K + 1), T - 1)
            self._index[ep.id] = int(idx[-1])
            w = world_to_body(ep.positions[idx], pose.position, pose.orientation_xyzw)
            out.append(Decision(waypoints_body=w, stop=bool(idx[-1] >= T - 1)))
        return out
