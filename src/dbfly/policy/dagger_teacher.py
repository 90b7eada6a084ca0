"""The teacher's step after a wrong stop in a DAgger flight (train.dagger_teacher_stop, off by default).

The embedded learner's commonest failure is a stop far from the target (reports/benchmarks/issue12_learner.md:
most failed Test episodes never come within 10 m, and most of those end by a stop 16-55 m away). A DAgger
flight that ends there yields one relabelled state, the stop itself, and never the states between it and the
target, which the learner would reach next. With this option, a stop decided farther than the success radius
from the target is replaced, in DAgger flights only, by one step of the expert's plan from that pose (as the
release's DAgger collection lets the teacher act on a collision, notes/learner.md); the learner then flies on.
Every visited state, the wrong stop's included, is relabelled as before (model/dagger.py). Evaluation flights
never use it."""
from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Sequence

import numpy as np

from ..decision import Decision
from ..geometry import world_to_body
from ..model.dagger import scene_world, expert_continuation, state_rng
from ..sim.expert import ExpertPlanningError
from ..vocab import N_WAYPOINTS
from .base import StepInput


def wrong_stop(decision: Decision, position, target, success_radius: float) -> bool:
    """A stop that would fail: decided farther than the success radius from the target (eq. of SR)."""
    return bool(decision.stop) and float(np.linalg.norm(np.asarray(position, float) - np.asarray(target, float))) > \
        float(success_radius)


def teacher_waypoints(plan_positions: np.ndarray, position, orientation_xyzw) -> np.ndarray:
    """The expert plan's next N_WAYPOINTS poses in the body frame (its last pose repeated when the plan is shorter)."""
    plan = np.asarray(plan_positions, float).reshape(-1, 3)
    idx = np.minimum(np.arange(N_WAYPOINTS), len(plan) - 1)
    return world_to_body(plan[idx], np.asarray(position, float), np.asarray(orientation_xyzw, float))


class TeacherAfterWrongStop:
    """Wraps the learner's policy for DAgger flights: its decisions as they are, except a wrong stop, which
    becomes the expert's next step from there (stop=False, reason "teacher_after_wrong_stop"). Counted in
    ``stats``: wrong_stops, teacher_steps, teacher_failed (no expert plan: the learner's stop is kept)."""

    def __init__(self, policy, success_radius: float, seed: int, round_: int, max_per_episode: int | None = None):
        self.policy, self.success_radius = policy, float(success_radius)
        self.seed, self.round_, self.max_per_episode = int(seed), int(round_), max_per_episode
        self.name = getattr(policy, "name", "vlm")
        self.stats: Counter = Counter()
        self._worlds: dict = {}
        self._used: Counter = Counter()

    def reset(self, episodes) -> None:
        self.policy.reset(episodes)
        for e in episodes:
            self._used[e.id] = 0

    def __getattr__(self, name):  # the wrapped policy's own attributes (e.g. its model, for the engine's hooks)
        if name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        out = list(self.policy.act(batch))
        for i, (item, d) in enumerate(zip(batch, out)):
            ep, pose = item.episode, item.observation.pose
            if not wrong_stop(d, pose.position, ep.target_position, self.success_radius):
                continue
            self.stats["wrong_stops"] += 1
            if self.max_per_episode is not None and self._used[ep.id] >= self.max_per_episode:
                continue
            world = self._worlds.get(ep.id) or self._worlds.setdefault(ep.id, scene_world(ep))
            try:
                plan, _ = expert_continuation(world, pose.position, pose.orientation_xyzw, ep.target_position,
                                              state_rng(self.seed, self.round_, ep.id, int(item.step)))
            except ExpertPlanningError:
                self.stats["teacher_failed"] += 1
                continue
            if not len(plan):
                self.stats["teacher_failed"] += 1
                continue
            self._used[ep.id] += 1
            self.stats["teacher_steps"] += 1
            out[i] = dataclasses.replace(d, stop=False, reason="teacher_after_wrong_stop",
                                         waypoints_body=teacher_waypoints(plan, pose.position, pose.orientation_xyzw))
        return out
