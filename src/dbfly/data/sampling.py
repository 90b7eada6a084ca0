"""The paper's rebalancing over maneuver decisions (section 5.1, PROTOCOL.md section 2)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbfly.vocab import ACTIONS, A_FWD


@dataclass
class SamplingResult:
    indices: np.ndarray  # kept sample indices into the label table; duplicates are oversampled draws
    counts_before: dict[str, int]
    counts_after: dict[str, int]
    target_count: int  # 10% of the retained forward count
    unfillable: list[str] = field(default_factory=list)  # classes below target with no sample to draw

    def as_dict(self) -> dict:
        return {
            "before": self.counts_before, "after": self.counts_after, "target_count": self.target_count,
            "samples_before": int(sum(self.counts_before.values())), "samples_after": int(len(self.indices)),
            "unfillable": list(self.unfillable),
        }


def _round_half_up(x: float) -> int:
    return int(np.floor(x + 0.5))


def _counts(actions: np.ndarray) -> dict[str, int]:
    return {name: int(np.sum(actions == i)) for i, name in enumerate(ACTIONS)}


def rebalance(actions: np.ndarray, kept: np.ndarray | None = None, *, seed: int = 42,
              forward_keep: float = 0.5, min_share: float = 0.1) -> SamplingResult:
    """Keep a random ``forward_keep`` of forward samples; top up, with replacement, every other
    action below ``min_share`` of the retained forward count to that count (rounded)."""
    actions = np.asarray(actions)
    kept = np.ones(len(actions), bool) if kept is None else np.asarray(kept, bool)
    pool = np.flatnonzero(kept & (actions >= 0))
    rng = np.random.default_rng(seed)
    acts = actions[pool]
    fwd = pool[acts == A_FWD]
    n_fwd = _round_half_up(forward_keep * len(fwd))
    fwd_kept = np.sort(rng.choice(fwd, size=n_fwd, replace=False)) if n_fwd else fwd[:0]
    target = _round_half_up(min_share * n_fwd)
    parts, unfillable = [fwd_kept], []
    for code, name in enumerate(ACTIONS):
        if code == A_FWD:
            continue
        members = pool[acts == code]
        parts.append(members)
        if len(members) < target:
            if len(members) == 0:
                unfillable.append(name)
                continue
            parts.append(np.sort(rng.choice(members, size=target - len(members), replace=True)))
    indices = np.sort(np.concatenate(parts))
    return SamplingResult(indices, _counts(acts), _counts(actions[indices]), target, unfillable)


def no_sampling(actions: np.ndarray, kept: np.ndarray | None = None) -> SamplingResult:
    """Identity selection (variants with sampling off), with the same accounting."""
    actions = np.asarray(actions)
    kept = np.ones(len(actions), bool) if kept is None else np.asarray(kept, bool)
    idx = np.flatnonzero(kept)
    c = _counts(actions[idx])
    return SamplingResult(idx, c, dict(c), 0, [])


def select_samples(labels, variant, seed: int = 42) -> SamplingResult:
    """The variant's training selection over a label table."""
    if variant.sampling:
        return rebalance(labels.action, labels.kept, seed=seed)
    return no_sampling(labels.action, labels.kept)
