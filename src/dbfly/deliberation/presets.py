"""Label thresholds: the paper preset (appendix A.1) and the release preset (PROTOCOL.md 2)."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping


@dataclass(frozen=True)
class Thresholds:
    eps_kappa: float = 0.0  # motion contraction (eq. 11)
    eps_l: float = 0.25  # lateral displacement for align_*_down
    eps_muz: float = 0.25  # mean downward increment (eq. 9)
    eps_r: float = 0.25  # tolerated lateral motion opposite to corridor recovery
    eps_d: float = 0.5  # minimum downward displacement (eq. 7)
    eps_f: float = 0.5  # minimum forward displacement (eq. 8)
    eps_m: float = 0.5  # terminal motion (eq. 11)
    eps_c: float = 0.5  # corridor radius around the start
    eps_mux: float = 0.5  # mean forward increment (eq. 9)
    eps_s: float = 2.0  # maximum forward displacement of downward motion (eq. 7)
    K: int = 5  # waypoint horizon
    stride: int = 1  # frames between consecutive waypoints
    delta: float = 10.0  # success radius (eq. 3, 11)
    alpha: float = math.pi / 2  # outer corridor bound (eq. 4)
    gamma: float = math.pi / 6  # corridor centre/lateral split (eq. 4)
    gamma_direction: float = math.pi / 6  # azimuth split of the target direction
    gamma_maneuver: float = math.pi / 6  # azimuth split of forward_left/right (theta)
    down_half_fov: float = math.pi / 4  # downward camera half field of view
    corridor_closed: bool = False  # release: all three intervals closed
    beta_x_floor: float | None = None  # release: beta = atan2(y, max(x, 1e-6))

    def with_overrides(self, overrides: Mapping[str, Any] | None) -> "Thresholds":
        if not overrides:
            return self
        known = {f.name for f in fields(self)}
        bad = sorted(set(overrides) - known)
        if bad:
            raise ValueError(f"unknown label thresholds {bad}; known: {sorted(known)}")
        return replace(self, **dict(overrides))

    def __post_init__(self):
        if int(self.K) < 1 or int(self.stride) < 1:
            raise ValueError(f"K and stride must be >= 1 (got K={self.K}, stride={self.stride})")


PAPER = Thresholds()
# The released evaluation code states the corridor and direction split in degrees (15/45)
# with closed intervals; the maneuver's theta split is not stated there, so it stays pi/6.
RELEASE = replace(
    PAPER,
    alpha=math.radians(45.0),
    gamma=math.radians(15.0),
    gamma_direction=math.radians(15.0),
    corridor_closed=True,
    beta_x_floor=1e-6,
)
PRESETS = {"paper": PAPER, "release": RELEASE}


def get_thresholds(preset: "str | Thresholds" = "paper", overrides: Mapping[str, Any] | None = None) -> Thresholds:
    if isinstance(preset, Thresholds):
        return preset.with_overrides(overrides)
    try:
        return PRESETS[preset].with_overrides(overrides)
    except KeyError:
        raise ValueError(f"unknown deliberation preset {preset!r}; known: {sorted(PRESETS)}") from None
