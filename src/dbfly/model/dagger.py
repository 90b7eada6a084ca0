"""DAgger (Ross et al. 2011): the learner's own visited states, relabelled by the expert.

A round flies the current policy on train episodes (done upstream, in the cli); this module
turns the logged poses of those flights into samples of the variant:
- the visited states are the logged poses of a flight (start included), minus those after a
  collision; at most ``states_per_episode`` of them, spaced evenly, are relabelled;
- the expert plans from the state (``plan_expert``, as the benchmark does); the relabelled
  trajectory is the flown prefix p_0..p_t followed by that plan, and THE SAME label builder as
  the expert set labels it, row t kept. The corridor state thus stays relative to the
  episode's start (as in closed loop), while direction, maneuver, diagnosis, stop and the
  waypoints come from the expert's plan from p_t;
- the views are those of the visited pose: each state becomes a synthetic Episode whose
  trajectory is the relabelled one, so frame t renders (from scene.json) at p_t.
Every state not turned into a sample is counted by reason (SKIP_REASONS)."""
from __future__ import annotations

import dataclasses
import zlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from ..data.episode import Episode
from ..data.samples import Sample, label_counts, samples_at
from .. import vocab
from ..deliberation.labelling import Labels, label_episodes
from ..geometry import quat_to_yaw
from ..sim.expert import ExpertPlanningError, plan_expert
from ..variants import Variant

# why a visited state gave no sample: after a collision, in an obstacle, no expert flight
# from it, a plan with no pose after p_t, or the label builder's own exclusions
SKIP_REASONS = ("post_collision", "inside_obstacle", "expert_failed", "plan_too_short") + vocab.EXCLUSIONS
Planner = Callable[..., tuple[np.ndarray, np.ndarray]]  # plan_expert's signature


@dataclass(frozen=True)
class DaggerSettings:
    rounds: int = 0  # 0: off (the paper's recipe)
    episodes: int = 64  # train episodes flown per round
    states_per_episode: int | None = 8  # relabelled states per flown episode (None: all)
    epochs: int = 1  # passes over the aggregate per round
    max_samples: int | None = None  # cap on the new samples of all rounds together
    teacher_stop: bool = False  # a wrong stop in a DAgger flight becomes the expert's next step (dagger_teacher.py)


def _int_setting(cfg: Mapping, key: str, default, minimum: int, nullable: bool = False):
    v = cfg.get(key, default)
    if v is None and nullable:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"train.{key} must be an integer >= {minimum}{' or null' if nullable else ''}, got {v!r}")
    return int(v)


def dagger_settings(train_cfg: Mapping) -> DaggerSettings:
    """The train.dagger_* settings, validated (errors name the key)."""
    d = DaggerSettings()
    return DaggerSettings(rounds=_int_setting(train_cfg, "dagger_rounds", d.rounds, 0),
                          episodes=_int_setting(train_cfg, "dagger_episodes", d.episodes, 1),
                          states_per_episode=_int_setting(train_cfg, "dagger_states_per_episode", d.states_per_episode,
                                                          1, nullable=True),
                          epochs=_int_setting(train_cfg, "dagger_epochs", d.epochs, 1),
                          max_samples=_int_setting(train_cfg, "dagger_max_samples", d.max_samples, 0, nullable=True),
                          teacher_stop=_bool_setting(train_cfg, "dagger_teacher_stop", d.teacher_stop))


def _bool_setting(cfg: Mapping, key: str, default: bool) -> bool:
    v = cfg.get(key, default)
    if not isinstance(v, bool):
        raise ValueError(f"train.{key} must be true or false, got {v!r}")
    return v


def round_episode_ids(ids: Sequence[str], held_out: Sequence[str], n: int, seed: int, round_: int) -> list[str]:
    """The train episodes flown in a round: n drawn without replacement, seeded by (seed, round),
    never a held-out validation episode (its loss must stay a held-out measure)."""
    pool = sorted(set(ids) - set(held_out))
    rng = np.random.default_rng([int(seed), int(round_), 0xDA66])
    return sorted(rng.choice(pool, size=min(int(n), len(pool)), replace=False).tolist()) if pool else []


def visited_states(record: Mapping) -> tuple[np.ndarray, int]:
    """Indices of the logged poses the learner visited before any collision, and how many
    logged poses came after one (pose i+1 follows decision i's flight)."""
    n = len(record["positions"])
    hit = [d["t"] for d in record.get("decisions", []) if d.get("collided")]
    end = min(hit) + 1 if hit else n  # the pose after the colliding flight is the first post-collision one
    return np.arange(min(end, n)), max(0, n - end)


def even_subsample(states: np.ndarray, cap: int | None) -> np.ndarray:
    """At most cap states spread evenly over the flight, first and last included."""
    states = np.asarray(states)
    if cap is None or len(states) <= cap:
        return states
    # spacing >= 1 and floor(x + 0.5) (not banker's rounding) keep the picks distinct
    return states[np.floor(np.linspace(0, len(states) - 1, int(cap)) + 0.5).astype(np.int64)]


def state_rng(seed: int, round_: int, episode_id: str, t: int) -> np.random.Generator:
    """The expert's random draws for one state: reproducible whatever else the round holds."""
    return np.random.default_rng([int(seed), int(round_), zlib.crc32(episode_id.encode()), int(t)])


def expert_continuation(world, position, orientation, target, rng, planner: Planner = plan_expert):
    """The expert's plan from a visited pose, without its first pose when that is the pose itself."""
    pos, ori = planner(world, np.asarray(position, float), float(quat_to_yaw(np.asarray(orientation, float))),
                       np.asarray(target, float), rng)
    if len(pos) and np.allclose(pos[0], position, atol=1e-9):
        pos, ori = pos[1:], ori[1:]
    return np.asarray(pos, float), np.asarray(ori, float)


def relabelled_episode(episode: Episode, positions, orientations, t: int, plan_positions, plan_orientations,
                       round_: int = 0) -> Episode:
    """The flown prefix p_0..p_t followed by the expert's plan, as an Episode of its own: the label
    builder reads its trajectory and frame t renders the visited pose. Same id as the flown
    episode (its samples name the episode and the pose index of the record); only scene.json is
    kept of the extras, since recorded images of the expert's path would show other poses."""
    pos = np.concatenate([np.asarray(positions, float)[: t + 1], np.asarray(plan_positions, float).reshape(-1, 3)])
    ori = np.concatenate([np.asarray(orientations, float)[: t + 1], np.asarray(plan_orientations, float).reshape(-1, 4)])
    extras = {"dagger_round": int(round_), "dagger_state": int(t)}
    if "scene_path" in episode.extras:
        extras["scene_path"] = episode.extras["scene_path"]
    return dataclasses.replace(episode, positions=pos, orientations=ori, root=None, extras=extras)


@dataclass
class RoundSamples:
    """A round's relabelled states: the samples (episode_index into ``episodes``, one synthetic
    episode each, ``sample_rows`` their label rows), the labels of every relabelled trajectory,
    and the outcome of each state. visited = kept + sum(skipped) + capped."""

    samples: list[Sample] = field(default_factory=list)
    episodes: list[Episode] = field(default_factory=list)
    sample_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    labels: Labels | None = None
    # {id, t, outcome: "kept", a skip reason or dropped_max_samples} per chosen state, + its labels
    states: list[dict] = field(default_factory=list)
    visited: int = 0
    capped: int = 0  # eligible states beyond states_per_episode
    kept: int = 0
    dropped: int = 0  # kept samples beyond train.dagger_max_samples
    skipped: Counter = field(default_factory=Counter)

    def report(self) -> dict:
        mask = np.zeros(len(self.labels) if self.labels is not None else 0, bool)
        mask[self.sample_rows] = True
        counts = label_counts(self.labels, mask) if self.labels is not None else {"action": {}, "stop": {}}
        return {"states_visited": self.visited, "states_capped": self.capped,
                "relabelled": self.kept + sum(v for k, v in self.skipped.items() if k != "post_collision"),
                "kept": self.kept, "skipped": {k: int(self.skipped.get(k, 0)) for k in SKIP_REASONS},
                "dropped_max_samples": self.dropped, "added": len(self.samples),
                "labels": {"action": counts["action"], "stop": counts["stop"]}}


def relabel_round(episodes_by_id: Mapping[str, Episode], records: Sequence[Mapping], variant: Variant, preset="paper",
                  overrides: dict | None = None, *, seed: int = 42, round_: int = 1,
                  states_per_episode: int | None = 8, decimals: int = 4, planner: Planner = plan_expert,
                  world_of: Callable[[Episode], object] | None = None) -> RoundSamples:
    """Relabel the visited states of a round's flight records (see the module docstring)."""
    world_of = world_of or scene_world
    out = RoundSamples()
    traj, where = [], []  # relabelled trajectories, and the state entry of each
    for rec in records:
        ep = episodes_by_id[rec["id"]]
        pos, ori = np.asarray(rec["positions"], float), np.asarray(rec["orientations"], float)
        states, n_post = visited_states(rec)
        chosen = even_subsample(states, states_per_episode)
        out.visited += len(pos)
        out.skipped["post_collision"] += n_post
        out.capped += len(states) - len(chosen)
        world = world_of(ep) if len(chosen) else None
        for t in chosen.tolist():
            entry = {"id": ep.id, "t": int(t), "outcome": "kept"}
            out.states.append(entry)
            reason = _infeasible(world, pos[t])
            if reason is None:
                try:
                    plan = expert_continuation(world, pos[t], ori[t], ep.target_position, state_rng(seed, round_, ep.id, t),
                                               planner)
                    reason = None if len(plan[0]) else "plan_too_short"
                except ExpertPlanningError:
                    reason = "expert_failed"
            if reason is not None:
                entry["outcome"] = reason
                out.skipped[reason] += 1
                continue
            traj.append(relabelled_episode(ep, pos, ori, t, *plan, round_=round_))
            where.append(entry)
    if not traj:
        return out
    labels = label_episodes(traj, preset, variant, overrides)  # one batched pass, the expert set's builder
    first_row = np.concatenate([[0], np.cumsum([len(e.positions) - 1 for e in traj])[:-1]]).astype(np.int64)
    rows = first_row + np.array([e["t"] for e in where], dtype=np.int64)  # row t of each trajectory
    excluded = labels.names("excluded")
    names = {c: labels.names(c) for c in ("corridor_state", "action")}
    kept = []
    for j, (entry, row) in enumerate(zip(where, rows.tolist())):
        entry.update(corridor_state=names["corridor_state"][row], action=names["action"][row],
                     stop=bool(labels.stop[row]))
        if excluded[row]:
            entry["outcome"] = excluded[row]
            out.skipped[excluded[row]] += 1
        else:
            kept.append(j)
    out.labels, out.sample_rows, out.kept = labels, rows[kept], len(kept)
    samples = samples_at(labels, out.sample_rows, traj, variant, decimals)
    # each kept state keeps its own synthetic episode: re-index the samples onto that list
    out.episodes = [traj[j] for j in kept]
    out.samples = [dataclasses.replace(s, episode_index=k) for k, s in enumerate(samples)]
    return out


def scene_world(episode: Episode):
    """The procedural world an episode was generated in (its scene.json), where the expert plans."""
    from ..sim.scene_io import load_scene

    path = episode.extras.get("scene_path")
    if not path:
        raise ValueError(f"episode {episode.id} has no scene.json: DAgger's expert plans in the procedural world")
    return load_scene(str(path))[0]


def _infeasible(world, position) -> str | None:
    # plan_expert refuses such a start too; told apart here so the report names it
    hit = world.obstacle_hit(np.asarray(position, float)[None], clearance=0.0, ground_clearance=0.0)[0]
    return "inside_obstacle" if hit else None


def limit_new_samples(rs: RoundSamples, budget: int | None, seed: int, round_: int) -> RoundSamples:
    """Keep at most ``budget`` of a round's samples (a seeded draw, order kept); the dropped
    ones are counted in the round's report."""
    if budget is None or len(rs.samples) <= budget:
        return rs
    keep = np.sort(np.random.default_rng([int(seed), int(round_), 0xCA9]).choice(len(rs.samples), budget, replace=False))
    chosen = {(rs.samples[k].episode_id, rs.samples[k].t) for k in keep.tolist()}
    states = [dict(s, outcome="dropped_max_samples") if s["outcome"] == "kept" and (s["id"], s["t"]) not in chosen else s
              for s in rs.states]
    samples = [dataclasses.replace(rs.samples[k], episode_index=i) for i, k in enumerate(keep.tolist())]
    return dataclasses.replace(rs, episodes=[rs.episodes[k] for k in keep.tolist()], sample_rows=rs.sample_rows[keep],
                               samples=samples, states=states, dropped=rs.dropped + len(rs.samples) - int(budget))


def aggregate(base_samples: Sequence[Sample], base_episodes: Sequence[Episode], new_samples: Sequence[Sample],
              new_episodes: Sequence[Episode]) -> tuple[list[Sample], list[Episode]]:
    """DAgger's aggregate D <- D u D_r: the base samples unchanged (their indices stay valid),
    the new ones re-indexed after the base episodes."""
    off = len(base_episodes)
    shifted = [dataclasses.replace(s, episode_index=s.episode_index + off) for s in new_samples]
    return list(base_samples) + shifted, list(base_episodes) + list(new_episodes)
