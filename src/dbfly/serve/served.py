"""A policy as the server runs it: decoded wire steps -> StepInputs -> one batched ``act``."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..data.episode import Episode, Observation, Pose
from ..policy.base import StepInput
from ..policy.wire import WireError, WireStep, variant_summary

_NO_POSE = Pose(np.full(3, np.nan), np.full(4, np.nan))  # NaN: a policy that wrongly reads it fails loudly


class ServedPolicy:
    """``policy`` plus what the handshake says about it. ``image_size``: the policy's model input
    size (views are resized to it on arrival); None for the baselines (views kept as sent)."""

    def __init__(self, policy, variant=None, model: "dict | None" = None):
        if variant is not None and variant.stop_policy == "detector":
            raise ValueError(f"variant {variant.name} stops by the oracle detector, which needs the simulator's object "
                             f"masks: serve a variant with the model or threshold stop (the client may add stop=detector)")
        self.policy, self.variant = policy, variant
        self.image_size = getattr(policy, "image_size", None)
        self.needs_corridor = variant is not None and variant.corridor and hasattr(policy, "variant")
        self.metadata = {"policy": policy.name, "variant": variant_summary(variant), "image_size": self.image_size,
                         "decoding": getattr(policy, "decoding", None), "max_new_tokens": getattr(policy, "max_new_tokens", None),
                         "model": model}

    def check(self, items: Sequence[dict]) -> None:
        """Per-item rules of this policy (before decoding): one bad item never fails a whole batch."""
        if self.needs_corridor:
            for i, it in enumerate(items):
                if it.get("corridor_state") is None:
                    raise WireError("bad_request", f"items[{i}].corridor_state: variant {self.variant.name} puts the "
                                                   f"corridor state in the prompt: give one")

    @staticmethod
    def _inputs(steps: Sequence[WireStep]) -> list[StepInput]:
        out = []
        for s in steps:
            ep = Episode(s.episode_id, "remote", "", s.instruction, s.instruction, s.prior, np.full(3, np.nan),
                         np.zeros((0, 3)), np.zeros((0, 4)))
            pose = _NO_POSE if s.position is None else Pose(np.asarray(s.position, float), np.asarray(s.orientation_xyzw, float))
            out.append(StepInput(ep, Observation(s.front, s.down, pose), s.corridor_state, s.step))
        return out

    def act(self, steps: Sequence[WireStep]) -> list:
        batch = self._inputs(steps)
        fresh = [b.episode for b in batch if b.step == 0]
        if fresh:  # an episode's first step: as the evaluator's reset (re-seeds per-episode streams)
            self.policy.reset(fresh)
        return self.policy.act(batch)
