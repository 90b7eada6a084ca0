"""Direction prior dropout: a training-time augmentation of the prompt (issue 12; not the paper's recipe).

The user prompt carries the instruction's initial direction prior `D0` (PROTOCOL section 3), while the answer's
`target_direction` is `D_t`, the target's direction from the current pose. A learner that cannot read `D_t` from
its views fits it best by copying `D0`. Dropout shows a seeded share of the training samples a *different*
prior in their prompt, drawn uniformly from the other three directions, and leaves everything else as labelled:
the answer (direction, diagnosis, maneuver, stop, waypoints) and the corridor state, which stay the expert's from
the true `D0`. On those samples the prior token tells nothing, so only the views can lower the direction's loss.
Evaluation prompts are never changed."""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..vocab import DIRECTIONS
from .samples import Sample


def check_prior_dropout(fraction) -> float:
    """train.prior_dropout, validated: a share in [0, 1) (1 would remove the prior from every sample)."""
    try:
        f = float(fraction)
    except (TypeError, ValueError):
        raise ValueError(f"train.prior_dropout must be a number in [0, 1), got {fraction!r}") from None
    if not 0.0 <= f < 1.0:
        raise ValueError(f"train.prior_dropout must be in [0, 1) (the share of training samples shown another "
                         f"direction prior), got {fraction!r}")
    return f


def other_prior(prior: str, rng: np.random.Generator) -> str:
    """One of the three directions that are not `prior`, uniformly."""
    if prior not in DIRECTIONS:
        raise ValueError(f"direction prior {prior!r} is not one of {DIRECTIONS}")
    others = [d for d in DIRECTIONS if d != prior]
    return others[int(rng.integers(len(others)))]


def drop_priors(samples: Sequence[Sample], fraction: float, seed: int, salt: int = 0) -> tuple[list[Sample], dict]:
    """`samples` with round(fraction * n) of them, drawn without replacement by (seed, salt), showing another
    prior; returns them in the same order and the counts for the run's report."""
    f = check_prior_dropout(fraction)
    out = list(samples)
    n = int(round(f * len(out)))
    report = {"fraction": f, "samples": len(out), "replaced": n}
    if n == 0:
        return out, report
    rng = np.random.default_rng([int(seed), int(salt), 0xD0])
    changed: dict[str, int] = {}
    for i in sorted(rng.choice(len(out), size=n, replace=False).tolist()):
        shown = other_prior(out[i].prior, rng)
        changed[f"{out[i].prior}->{shown}"] = changed.get(f"{out[i].prior}->{shown}", 0) + 1
        out[i] = dataclasses.replace(out[i], prior=shown)
    report["changed"] = dict(sorted(changed.items()))
    return out, report
