"""Episode types (DESIGN.md core types)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..vocab import DIRECTIONS, EVAL_SPLITS, SPLIT_NAMES, SPLITS  # noqa: F401 (the data package's names)


@dataclass(frozen=True)
class Pose:
    position: np.ndarray  # (3,) NED metres
    orientation_xyzw: np.ndarray  # (4,)


@dataclass
class Observation:
    front: np.ndarray  # (H,W,3) uint8 RGB
    down: np.ndarray  # (H,W,3) uint8 RGB
    pose: Pose
    extras: dict[str, Any] = field(default_factory=dict)  # e.g. object ids, depth (procedural sim)


@dataclass
class Episode:
    """One see-and-reach trajectory with its expert path."""

    id: str
    split: str
    scene: str
    raw_instruction: str
    instruction: str
    prior: str  # D0, one of DIRECTIONS
    target_position: np.ndarray  # (3,) metric target (spawn-area record [9:12])
    positions: np.ndarray  # (T,3) expert trajectory, start included
    orientations: np.ndarray  # (T,4) [x,y,z,w]
    object_name: str = ""
    root: str | None = None  # episode directory on disk, if any
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def start_pose(self) -> Pose:
        return Pose(self.positions[0].copy(), self.orientations[0].copy())

    @property
    def num_frames(self) -> int:
        return int(len(self.positions))
