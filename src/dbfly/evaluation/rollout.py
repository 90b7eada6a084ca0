"""The batched closed-loop engine (PROTOCOL.md section 4).

Every decision step gathers the active episodes' observations and odometry corridor states,
calls the policy once on the batch, turns the body waypoints into world points, flies them,
and applies the protocol after the flight: collision, no progress (released rule: before the
stop), stop, step limit.
Episodes finish independently and the batch refills until the split is done."""
from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..data.episode import Episode
from ..deliberation.corridor import corridor_state_online
from ..deliberation.presets import Thresholds, get_thresholds
from ..vocab import CORRIDOR_STATES
from ..geometry import body_to_world, path_length
from ..policy.base import StepInput
from ..decision import Decision
from ..sim.base import SimulatorFault
from .records import EpisodeResult, RecordWriter


log = logging.getLogger("dbfly.eval")
MAX_PREEMPTIONS = 50  # restarts forced by other episodes' scene reopens before sim_error (a guard, not a budget)
NO_PROGRESS_RULES = ("release", "best_distance")


def distance_not_decreasing(distances: Sequence[float], n: int) -> bool:
    """The released no-progress rule (target_distance_increasing_for_10frames): at least n
    distances recorded (the start's included) and none of the last n strictly below the one
    before it. A hovering episode ends after its (n-1)-th flight."""
    if len(distances) < n:
        return False
    last = distances[-n:]
    return all(b >= a for a, b in zip(last, last[1:]))


def no_new_best(stalled: int, n: int) -> bool:
    """This project's earlier rule: n flights in a row without a new best distance."""
    return stalled >= n


@dataclass
class EvalSettings:
    batch_size: int = 16
    max_steps: int = 100
    success_radius: float = 10.0
    no_progress_steps: int = 10  # n of the no-progress rule
    # release: n distances never decreasing, read before the stop | best_distance: n steps without a new best, after it
    no_progress: str = "release"
    max_abs: float = 100.0  # |coordinate| of a body waypoint beyond this is a fault
    num_shards: int = 1
    shard_index: int = 0
    rerun: str = "none"  # all | failures | none | first:N
    sim_retries: int = 2  # restarts of an episode after a recoverable simulator fault, then sim_error

    def __post_init__(self):
        check_settings(self)


def _need(ok: bool, key: str, value, rule: str) -> None:
    if not ok:
        raise ValueError(f"eval.{key}={value!r}: must be {rule}")


def check_settings(s: "EvalSettings") -> None:
    """Every setting that would spin (batch 0), never end or never succeed is refused by its key,
    before an episode is flown."""
    for key in ("batch_size", "max_steps", "no_progress_steps", "num_shards"):
        v = getattr(s, key)
        _need(isinstance(v, int) and not isinstance(v, bool) and v >= 1, key, v, "an integer >= 1")
    _need(isinstance(s.shard_index, int) and 0 <= s.shard_index < s.num_shards, "shard_index", s.shard_index,
          f"in [0, eval.num_shards={s.num_shards})")
    for key in ("success_radius", "max_abs"):
        v = getattr(s, key)
        _need(np.isfinite(v) and v > 0, key, v, "a finite number > 0")
    _need(isinstance(s.sim_retries, int) and s.sim_retries >= 0, "sim_retries", s.sim_retries, "an integer >= 0")
    _need(s.no_progress in NO_PROGRESS_RULES, "no_progress", s.no_progress, f"one of {NO_PROGRESS_RULES}")


@dataclass
class _Slot:
    index: int  # position of the episode in its split
    episode: Episode
    sim: object
    obs: object
    positions: list = field(default_factory=list)
    orientations: list = field(default_factory=list)
    decisions: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    flown_min: float = np.inf
    distances: list = field(default_factory=list)  # distance to the target of every logged pose, the start's first
    best: float = np.inf
    stalled: int = 0
    faults: Counter = field(default_factory=Counter)
    fallbacks: Counter = field(default_factory=Counter)
    parse_failures: int = 0
    end_reason: str | None = None
    collided: bool = False
    error: str | None = None
    restarts: int = 0  # re-runs from the start after recoverable simulator faults (retries used)
    preemptions: int = 0  # re-runs because another episode reopened this one's scene (no retry used)
    sim_faults: Counter = field(default_factory=Counter)  # fault kind -> count, every attempt
    sim_events: Counter = field(default_factory=Counter)  # counted flight events (e.g. release-loop stuck)
    restarted: bool = False  # progress was discarded this step: the policy must forget the episode


def shard(episodes: Sequence[Episode], num_shards: int, shard_index: int) -> list[tuple[int, Episode]]:
    """Deterministic round-robin share of a split (by sorted order), with split indices."""
    if not 0 <= shard_index < num_shards:
        raise ValueError(f"shard_index {shard_index} not in [0, {num_shards})")
    return [(i, e) for i, e in enumerate(episodes) if i % num_shards == shard_index]


def sanitize(decision, max_abs: float) -> tuple[Decision, str | None]:
    """The engine's guard on a policy output: wrong type, shape, NaN or absurd values fall
    back (stop no, zero waypoints, as PROTOCOL.md's parse fallback) and name the fault."""
    if not isinstance(decision, Decision):
        return Decision.fallback("", "policy_bad_output"), "bad_output"
    w = np.asarray(decision.waypoints_body, float)
    if w.shape != (5, 3):
        return Decision.fallback(decision.raw_text, "policy_wrong_waypoints"), "wrong_waypoints"
    if not np.all(np.isfinite(w)):
        return Decision.fallback(decision.raw_text, "policy_non_finite"), "non_finite"
    if np.any(np.abs(w) > max_abs):
        return Decision.fallback(decision.raw_text, "policy_absurd"), "absurd"
    return decision, None


class RolloutEngine:
    def __init__(self, policy, make_sim: Callable[[], object], settings: EvalSettings,
                 thresholds: Thresholds | str = "paper", recorder: Callable | None = None):
        self.policy, self.make_sim, self.s = policy, make_sim, settings
        self.th = get_thresholds(thresholds) if isinstance(thresholds, str) else thresholds
        self.recorder = recorder  # fn(slot_record, slot) for Rerun
        self.timing = Counter()  # seconds: policy, flight+observe, step_loop (flight+observe+bookkeeping)
        self.steps_done = 0
        self.recording_failures: list[tuple[str, str, str]] = []  # (split, id, error) of recordings not written

    # -------------------------------------------------------------- episode life
    def _start(self, index: int, ep: Episode) -> _Slot:
        slot = _Slot(index, ep, None, None)
        self._clear_progress(slot)
        try:
            slot.sim = self.make_sim()
        except Exception as e:  # noqa: BLE001 - one episode's simulator fault must not end the run
            slot.end_reason, slot.error = "sim_error", f"make_sim: {type(e).__name__}: {e}"
            return slot
        self._reset_sim(slot)
        return slot

    def _clear_progress(self, slot: _Slot) -> None:
        """The episode as at its start: what a restart after a simulator fault discards."""
        ep = slot.episode
        slot.positions = [np.asarray(ep.positions[0], float)]
        slot.orientations = [np.asarray(ep.orientations[0], float)]
        slot.decisions, slot.frames = [], []
        slot.stalled, slot.parse_failures = 0, 0
        slot.faults, slot.fallbacks = Counter(), Counter()
        slot.end_reason, slot.collided, slot.error = None, False, None
        slot.best = slot.flown_min = float(np.linalg.norm(slot.positions[0] - ep.target_position))
        slot.distances = [slot.best]

    def _may_restart(self, slot: _Slot, e: Exception, where: str) -> bool:
        """Count a simulator exception; True if the episode is to be re-run from its start."""
        if isinstance(e, SimulatorFault):
            slot.sim_faults[e.kind] += 1
            if e.recoverable and e.preempted and slot.preemptions < MAX_PREEMPTIONS:
                slot.preemptions += 1
                return True
            if e.recoverable and slot.restarts < self.s.sim_retries:
                slot.restarts += 1
                return True
        else:
            slot.sim_faults[f"{where}:{type(e).__name__}"] += 1
        slot.end_reason, slot.error = "sim_error", f"{where}: {type(e).__name__}: {e}"
        return False

    def _reset_sim(self, slot: _Slot) -> bool:
        """sim.reset, re-tried on recoverable faults (the simulator reconnects / reopens inside)."""
        while True:
            t0 = time.perf_counter()
            try:
                slot.obs = slot.sim.reset(slot.episode)
                slot.sim_events.update(slot.obs.extras.get("sim_events") or {})  # e.g. reconnects, scene reopens
                return True
            except Exception as e:  # noqa: BLE001 - one episode's simulator fault must not end the run
                if not self._may_restart(slot, e, "reset"):
                    return False
            finally:
                self.timing["observe"] += time.perf_counter() - t0

    def _corridor(self, slot: _Slot) -> str:
        ep = slot.episode
        c = corridor_state_online(slot.positions[-1], ep.positions[0], ep.orientations[0], ep.prior, self.th)
        return CORRIDOR_STATES[int(c)]

    def _keep_frames(self, slot: _Slot) -> bool:
        r = self.s.rerun
        return r in ("all", "failures") or (r.startswith("first:") and slot.index < int(r.split(":")[1]))

    def _step(self, slot: _Slot, d: Decision, corridor: str) -> None:
        ep, pose = slot.episode, slot.obs.pose
        if self._keep_frames(slot):
            slot.frames.append({"front": slot.obs.front, "down": slot.obs.down})
        if not d.parse_ok:
            slot.parse_failures += 1
        slot.fallbacks.update(d.fallbacks)
        wps = body_to_world(d.waypoints_body, pose.position, pose.orientation_xyzw)
        t0 = time.perf_counter()
        try:
            flight = slot.sim.fly(wps)
        except Exception as e:  # noqa: BLE001
            self.timing["flight+observe"] += time.perf_counter() - t0
            if self._may_restart(slot, e, "fly"):
                self._clear_progress(slot)
                slot.restarted = self._reset_sim(slot)
            return
        self.timing["flight+observe"] += time.perf_counter() - t0
        slot.sim_events.update(getattr(flight, "events", None) or {})
        slot.obs = flight.observation
        p = np.asarray(flight.observation.pose.position, float)
        slot.positions.append(p)
        slot.orientations.append(np.asarray(flight.observation.pose.orientation_xyzw, float))
        dist = float(np.linalg.norm(p - ep.target_position))
        flown = np.linalg.norm(np.asarray(flight.positions) - ep.target_position, axis=1)
        slot.flown_min = min(slot.flown_min, float(flown.min()) if len(flown) else dist)
        rec = d.to_dict()
        rec.update(t=len(slot.decisions), corridor_state=corridor, distance=dist, collided=bool(flight.collided))
        slot.decisions.append(rec)
        self._end(slot, bool(flight.collided), bool(d.stop), dist)

    def _end(self, slot: _Slot, collided: bool, stop: bool, dist: float) -> None:
        """The protocol after a flight: collision, then (release) no progress before the stop, as
        the released loop marks the episode done before it reads the stop; best_distance reads
        the stop first."""
        slot.distances.append(dist)
        if dist < slot.best:
            slot.best, slot.stalled = dist, 0
        else:
            slot.stalled += 1
        n, release = self.s.no_progress_steps, self.s.no_progress == "release"
        stuck = distance_not_decreasing(slot.distances, n) if release else no_new_best(slot.stalled, n)
        if collided:
            slot.end_reason, slot.collided = "collision", True
        elif stop and not (release and stuck):
            slot.end_reason = "stop"
        elif stuck:
            slot.end_reason = "no_progress"
        elif len(slot.decisions) >= self.s.max_steps:
            slot.end_reason = "step_limit"

    def record_of(self, slot: _Slot) -> EpisodeResult:
        ep = slot.episode
        pos = np.array(slot.positions)
        dists = np.linalg.norm(pos - ep.target_position, axis=1)
        final = float(dists[-1])
        success = slot.end_reason == "stop" and not slot.collided and final <= self.s.success_radius
        return EpisodeResult(
            id=ep.id, split=ep.split, scene=ep.scene, index=slot.index, instruction=ep.instruction, prior=ep.prior,
            success=bool(success), oracle_success=bool(dists.min() <= self.s.success_radius),
            oracle_success_dense=bool(min(slot.flown_min, dists.min()) <= self.s.success_radius),
            final_distance=final, min_distance=float(dists.min()),
            expert_path_length=path_length(ep.positions), path_length=path_length(pos),
            steps=len(slot.decisions), end_reason=slot.end_reason, error=slot.error,
            parse_failures=slot.parse_failures, fallbacks=dict(slot.fallbacks), policy_faults=dict(slot.faults),
            collision=slot.collided, sim_restarts=slot.restarts, sim_preemptions=slot.preemptions,
            sim_faults=dict(slot.sim_faults), sim_events=dict(slot.sim_events),
            positions=pos, orientations=np.array(slot.orientations), target=np.asarray(ep.target_position, float),
            decisions=slot.decisions)

    # ------------------------------------------------------------------ the loop
    def run(self, indexed: Sequence[tuple[int, Episode]], writer: RecordWriter, progress=None) -> list[EpisodeResult]:
        pending = [(i, e) for i, e in indexed if e.id not in writer.done]
        pending.reverse()
        active: list[_Slot] = []
        finished: list[EpisodeResult] = []

        def finish(slot: _Slot):
            rec = self.record_of(slot)
            writer.write(rec)
            if self.recorder is not None:
                try:
                    self.recorder(rec, slot)
                except Exception as e:  # noqa: BLE001 - a recording that cannot be written never ends the run
                    self.recording_failures.append((rec.split, rec.id, f"{type(e).__name__}: {e}"))
                    log.error("episode %s/%s: its recording could not be written (%s: %s)",
                              rec.split, rec.id, type(e).__name__, e)
            if slot.sim is not None:
                slot.sim.close()
            finished.append(rec)
            if progress is not None:
                progress.update(1)

        while pending or active:
            fresh = []
            while pending and len(active) < self.s.batch_size:
                slot = self._start(*pending.pop())
                if slot.end_reason:
                    finish(slot)
                    continue
                active.append(slot)
                fresh.append(slot.episode)
            if fresh:
                self.policy.reset(fresh)
            if not active:
                continue
            corridors = [self._corridor(s) for s in active]
            batch = [StepInput(s.episode, s.obs, c, len(s.decisions)) for s, c in zip(active, corridors)]
            t0 = time.perf_counter()
            try:
                decisions = list(self.policy.act(batch))
                if len(decisions) != len(batch):
                    raise ValueError(f"policy returned {len(decisions)} decisions for a batch of {len(batch)}")
                fault = None
            except Exception as e:  # noqa: BLE001 - a raising policy falls back, counted per episode
                decisions, fault = [Decision.fallback("", "policy_exception") for _ in batch], f"exception:{type(e).__name__}"
            self.timing["policy"] += time.perf_counter() - t0
            t1 = time.perf_counter()
            for s, d, c in zip(active, decisions, corridors):
                if fault:
                    s.faults[fault] += 1
                d, bad = sanitize(d, self.s.max_abs)
                if bad:
                    s.faults[bad] += 1
                self._step(s, d, c)
            self.steps_done += len(active)
            restarted = [s for s in active if s.restarted and not s.end_reason]
            for s in restarted:
                s.restarted = False
            if restarted:  # re-run from the start: the policy forgets what it saw of these episodes
                self.policy.reset([s.episode for s in restarted])
            for s in [s for s in active if s.end_reason]:
                finish(s)
            active = [s for s in active if not s.end_reason]
            self.timing["step_loop"] += time.perf_counter() - t1
        return finished
