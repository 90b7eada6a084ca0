"""Stop policies usable with any policy that outputs waypoints (DESIGN.md stop_policy)."""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from .base import StepInput
from ..decision import Decision


class ThresholdStop:
    """Stop when the predicted motion has converged: the paper's convergence evidence (eq. 11)
    on the predicted waypoints (last increment < eps_m, contracting: m_1 - m_K > eps_kappa),
    and the whole predicted displacement |w_K| under ``max_displacement`` metres."""

    def __init__(self, eps_m: float = 0.5, eps_kappa: float = 0.0, max_displacement: float = 2.0):
        self.eps_m, self.eps_kappa, self.max_displacement = float(eps_m), float(eps_kappa), float(max_displacement)

    def __call__(self, decision: Decision, item: StepInput) -> bool:
        w = decision.waypoints_body
        dw = np.diff(np.vstack([np.zeros(3), w]), axis=0)
        m = np.linalg.norm(dw, axis=1)
        return bool(m[-1] < self.eps_m and m[0] - m[-1] > self.eps_kappa and np.linalg.norm(w[-1]) < self.max_displacement)


class DetectorStop:
    """Oracle detector (in the style of TravelUAV's GroundingDINO stop): the target's object
    mask is visible in a view and the depth at the mask centre is under ``max_depth``
    (18 m as in TravelUAV; 8 m for the 3DG-VLN style). Needs the simulator's masks."""

    def __init__(self, max_depth: float = 18.0, views: Sequence[str] = ("front", "down"), min_pixels: int = 1):
        self.max_depth, self.views, self.min_pixels = float(max_depth), tuple(views), int(min_pixels)

    def target_depth(self, item: StepInput) -> float | None:
        """Depth at the centre of the target's mask in the nearest view; None if not seen."""
        ex = item.observation.extras
        oid = ex.get("target_object_id")
        if oid is None:
            raise ValueError("the detector stop needs object masks and the target id from the simulator")
        best = None
        for v in self.views:
            mask = ex[f"{v}_object_id"] == oid
            if mask.sum() < self.min_pixels:
                continue
            rows, cols = np.nonzero(mask)
            # mask pixel nearest the centroid (the centroid itself may fall off a concave mask)
            k = int(np.argmin((rows - rows.mean()) ** 2 + (cols - cols.mean()) ** 2))
            d = float(ex[f"{v}_depth"][rows[k], cols[k]])
            best = d if best is None else min(best, d)
        return best

    def __call__(self, decision: Decision, item: StepInput) -> bool:
        d = self.target_depth(item)
        return d is not None and d < self.max_depth


class WithStop:
    """Wrap a waypoint policy: its stop flag is replaced by the stop policy's verdict."""

    def __init__(self, policy, stop):
        self.policy, self.stop = policy, stop
        self.name = f"{policy.name}+{type(stop).__name__}"

    def reset(self, episodes):
        self.policy.reset(episodes)

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        decisions = self.policy.act(batch)
        return [replace(d, stop=self.stop(d, item)) for d, item in zip(decisions, batch)]
