"""The Policy protocol: batched by rule (DESIGN.md core types)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

from ..data.episode import Episode, Observation
from ..decision import Decision


@dataclass
class StepInput:
    episode: Episode
    observation: Observation
    corridor_state: str  # from odometry only, never from the target
    step: int  # decision step index (0-based)


@runtime_checkable
class Policy(Protocol):
    name: str

    def reset(self, episodes: Sequence[Episode]) -> None: ...

    def act(self, batch: Sequence[StepInput]) -> list[Decision]: ...
