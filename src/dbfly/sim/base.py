"""The Simulator protocol (DESIGN.md core types): procedural and AirSim backends implement it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..data.episode import Episode, Observation


@dataclass
class Flight:
    observation: Observation  # what the UAV sees after the flight
    positions: np.ndarray  # (M,3) every executed position, start included
    collided: bool
    duration_s: float = 0.0
    events: dict = field(default_factory=dict)  # counted happenings of the flight (e.g. release-loop stuck)


class SimulatorError(RuntimeError):
    """A fault inside the simulator (the episode is recorded as sim_error, the run goes on)."""


class SimulatorFault(SimulatorError):
    """A fault the simulator can recover from (RPC timeout, dropped connection, crashed scene,
    malformed reply): the engine re-runs the episode from its start, up to ``eval.sim_retries``
    times, then records sim_error. ``kind`` names the fault in the record's ``sim_faults``.
    ``preempted``: the episode was interrupted by another episode's scene reopen, not by a fault
    of its own; its restart does not use up a retry."""

    def __init__(self, message: str, kind: str = "fault", recoverable: bool = True, preempted: bool = False):
        super().__init__(message)
        self.kind, self.recoverable, self.preempted = str(kind), bool(recoverable), bool(preempted)


@runtime_checkable
class Simulator(Protocol):
    def reset(self, episode: Episode) -> Observation: ...

    def fly(self, waypoints_world: np.ndarray) -> Flight: ...

    def close(self) -> None: ...
