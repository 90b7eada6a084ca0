"""The Simulator protocol (DESIGN.md core types): procedural and AirSim backends implement it."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..data.episode import Episode, Observation


@dataclass
class Flight:
    observation: Observation  # what the UAV sees after the flight
    positions: np.ndarray  # (M,3) every executed position, start included
    collided: bool
    duration_s: float = 0.0


class SimulatorError(RuntimeError):
    """A fault inside the simulator (the episode is recorded as sim_error, the run goes on)."""


@runtime_checkable
class Simulator(Protocol):
    def reset(self, episode: Episode) -> Observation: ...

    def fly(self, waypoints_world: np.ndarray) -> Flight: ...

    def close(self) -> None: ...
