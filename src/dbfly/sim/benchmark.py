"""Procedural see-and-reach benchmark generation, written in the UAV-VLN-FOV layout.

Splits: train and test share scenes and categories; unobject holds categories never seen in
training; unscene holds a scene style never seen in training. Each episode: a target on the
ground with distractors, a start pose 20-90 m away whose geometry gives the direction cue,
the target visible in the start view, and an expert approach logged at ~1 m spacing."""
from __future__ import annotations

import math
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..data.episode import Episode
from ..data.instructions import make_instruction, parse_instruction
from ..data.spawnarea import SpawnRecord
from ..data.uav_vln_fov_writer import write_episode, write_meta
from ..deliberation.decision_chain import target_direction
from ..deliberation.presets import PAPER
from ..vocab import DIRECTIONS, SPLITS
from ..geometry import world_to_body, yaw_to_quat
from .layout import make_world
from .world import COLOURS, OBJECT_CATEGORIES, STYLES, World, add_object, sample_object_position

SEEN_STYLES_DEFAULT = tuple(s for s in STYLES if s != "waterfront")
PRIOR_AZIMUTH = {"front": (-25.0, 25.0), "front_left": (-42.0, -32.0), "front_right": (32.0, 42.0)}  # degrees
WORLD_EXTENT = 160.0


class GenerationError(RuntimeError):
    pass


@dataclass(frozen=True)
class SceneSpec:
    name: str
    style: str
    seed: int


def scene_specs(cfg: dict) -> dict[str, list[SceneSpec]]:
    """Scenes per split: seen styles for train/test/unobject, the unseen style for unscene."""
    unseen = cfg["unseen_style"]
    seen = [s for s in STYLES if s != unseen]
    n = int(cfg["scenes_per_style"])
    base = int(cfg["seed"]) * 1000
    seen_scenes = [SceneSpec(f"{st.capitalize()}_{i:02d}", st, base + 10 * j + i) for j, st in enumerate(seen) for i in range(n)]
    unseen_scenes = [SceneSpec(f"{unseen.capitalize()}_{i:02d}", unseen, base + 500 + i) for i in range(n)]
    return {"train": seen_scenes, "test": seen_scenes, "unobject": seen_scenes, "unscene": unseen_scenes}


def split_categories(cfg: dict) -> dict[str, list[str]]:
    unseen = list(cfg["unseen_categories"])
    bad = [c for c in unseen if c not in OBJECT_CATEGORIES]
    if bad:
        raise ValueError(f"unseen_categories {bad} not in the object vocabulary {sorted(OBJECT_CATEGORIES)}")
    seen = [c for c in OBJECT_CATEGORIES if c not in unseen]
    return {"train": seen, "test": seen, "unobject": unseen, "unscene": seen}


_SCENE_CACHE: dict[SceneSpec, dict] = {}


def base_world(spec: SceneSpec) -> World:
    """The scene's static layout (cached per process as a dict, copied per episode)."""
    if spec not in _SCENE_CACHE:
        _SCENE_CACHE[spec] = make_world(spec.style, np.random.default_rng(spec.seed), extent=WORLD_EXTENT).to_dict()
    return World.from_dict(_SCENE_CACHE[spec])


def split_priors(shares: dict, n: int, seed: int, split: str) -> list[str]:
    """Priors of a split's n episodes in the given shares (largest remainder), shuffled.

    Quotas rather than independent draws so that even a 50-episode split matches the real
    test set's distribution."""
    names = list(shares)
    p = np.array([float(shares[k]) for k in names])
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"prior_shares must be non-negative with a positive sum, got {dict(shares)}")
    quota = p / p.sum() * n
    counts = np.floor(quota).astype(int)
    counts[np.argsort(-(quota - counts), kind="stable")[: n - counts.sum()]] += 1
    priors = [k for k, c in zip(names, counts) for _ in range(c)]
    np.random.default_rng([seed, SPLITS.index(split), 7]).shuffle(priors)
    return priors


def sample_start(target: np.ndarray, prior: str, cfg: dict, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A start position and yaw from which the target lies in the prior's region."""
    d_lo, d_hi = cfg["start_distance"]
    a_lo, a_hi = cfg["start_altitude"]
    yaw = float(rng.uniform(-math.pi, math.pi))
    if prior == "down":  # inside the downward camera's cone: horizontal offset < altitude
        h = float(rng.uniform(max(a_lo, d_lo / math.sqrt(2) + 1.0), a_hi))
        lo = math.sqrt(max(d_lo**2 - h**2, 0.0))
        horiz = float(rng.uniform(lo, 0.8 * h)) if lo < 0.8 * h else 0.8 * h
        az = float(rng.uniform(-math.pi, math.pi))
    else:  # in front view: depression under the front camera's half FOV, outside the down cone
        dist = float(rng.uniform(d_lo, d_hi))
        h = float(rng.uniform(a_lo, min(a_hi, 0.62 * dist)))  # h/horiz <= ~0.8
        horiz = math.sqrt(dist**2 - h**2)
        az = math.radians(float(rng.uniform(*PRIOR_AZIMUTH[prior])))
    bearing = yaw + az  # world direction from the start towards the target
    start = np.array([target[0] - horiz * math.cos(bearing), target[1] - horiz * math.sin(bearing), -h])
    return start, yaw


def geometric_prior(start: np.ndarray, yaw: float, target: np.ndarray) -> str:
    """D0 as the target direction of the start pose (the cue comes from geometry)."""
    r = world_to_body(target, start, yaw_to_quat(yaw))
    return DIRECTIONS[int(target_direction(np.asarray(r)[None], PAPER)[0])]


def target_visible(world: World, pose_pos: np.ndarray, pose_yaw: float, oid: int, size: int) -> tuple[int, int]:
    """Target pixels in the (front, down) views."""
    from .render import render_views

    front, down = render_views(world, (pose_pos, yaw_to_quat(pose_yaw)), size=size)
    return int(np.sum(front.object_id == oid)), int(np.sum(down.object_id == oid))


def _category_phrase(category: str, colour: str) -> str:
    return f"{colour} {category}"


def make_episode(split: str, index: int, prior_wanted: str, cfg: dict, specs: list[SceneSpec], categories: list[str],
                 retries: Counter, max_tries: int = 60) -> tuple[Episode, dict, SpawnRecord]:
    """One episode, deterministic in (seed, split, index); failed draws are retried and counted."""
    from .expert import ExpertPlanningError, plan_expert

    rng = np.random.default_rng([int(cfg["seed"]), SPLITS.index(split), index])
    for _ in range(max_tries):
        spec = specs[int(rng.integers(len(specs)))]
        world = base_world(spec)
        cat = categories[int(rng.integers(len(categories)))]
        colour = list(COLOURS)[int(rng.integers(len(COLOURS)))]
        xy = sample_object_position(world, cat, rng, center=np.zeros(2), radius=WORLD_EXTENT - 50.0)
        if xy is None:
            retries["no_target_place"] += 1
            continue
        obj_yaw = float(rng.uniform(-math.pi, math.pi))
        oid = add_object(world, cat, colour, xy, obj_yaw, rng)
        target = world.object_center(oid)
        missed = _add_distractors(world, cat, colour, target, categories, cfg, rng)
        if missed:  # no free spot near the target: fewer distractors in this episode, counted
            retries["distractor_not_placed"] += missed
        start, yaw = sample_start(target, prior_wanted, cfg, rng)
        if np.any(np.abs(start[:2]) > WORLD_EXTENT - 5) or world.obstacle_hit(start[None], clearance=3.0)[0]:
            retries["start_blocked"] += 1
            continue
        prior = geometric_prior(start, yaw, target)
        if prior != prior_wanted:
            retries["prior_mismatch"] += 1
            continue
        n_front, n_down = target_visible(world, start, yaw, oid, int(cfg["image_size"]))
        if (n_down if prior == "down" else n_front) == 0:
            retries["target_not_visible"] += 1
            continue
        try:
            positions, orientations = plan_expert(world, start, yaw, target, rng)
        except ExpertPlanningError:
            retries["expert_failed"] += 1
            continue
        ep_id = f"{split}-{index:05d}-{spec.name.lower()}"
        landmark = world.landmark_near(target[:2])
        raw = make_instruction(f"Fly to the {_category_phrase(cat, colour)} {landmark}.", prior)
        scene = world.to_dict()
        scene["target_object_id"] = int(oid)
        scene["scene_name"] = spec.name
        ep = Episode(ep_id, split, spec.name, raw, parse_instruction(raw).instruction, prior, target, positions,
                     orientations, object_name=f"{cat.replace(' ', '_')}_{colour}",
                     extras={"target_pixels_start": {"front": n_front, "down": n_down}})
        record = SpawnRecord(area_min=target - np.array([1.0, 1.0, 0.5]), area_max=target + np.array([1.0, 1.0, 0.5]),
                             euler=np.array([0.0, 0.0, obj_yaw]), object_position=target.copy(),
                             orientation_xyzw=yaw_to_quat(obj_yaw), asset=ep.object_name, scale=1)
        return ep, scene, record
    raise GenerationError(f"{split}[{index}]: no valid episode after {max_tries} draws ({dict(retries)})")


def _add_distractors(world, cat, colour, target, categories, cfg, rng) -> int:
    """Other categories, or the same category in another colour, near the target; returns how
    many of the drawn distractors found no place."""
    lo, hi = cfg["distractors"]
    missed = 0
    for _ in range(int(rng.integers(lo, hi + 1))):
        if rng.random() < 0.35:
            d_cat, d_col = cat, [c for c in COLOURS if c != colour][int(rng.integers(len(COLOURS) - 1))]
        else:
            others = [c for c in categories if c != cat] or [cat]
            d_cat, d_col = others[int(rng.integers(len(others)))], list(COLOURS)[int(rng.integers(len(COLOURS)))]
        xy = sample_object_position(world, d_cat, rng, center=target[:2], radius=35.0)
        if xy is not None and np.linalg.norm(xy - target[:2]) > 6.0:
            add_object(world, d_cat, d_col, xy, float(rng.uniform(-math.pi, math.pi)), rng)
        else:
            missed += 1
    return missed


def _job(args):
    split, index, prior, cfg, root = args
    specs = scene_specs(cfg)[split]
    cats = split_categories(cfg)[split]
    retries: Counter = Counter()
    ep, scene, record = make_episode(split, index, prior, cfg, specs, cats, retries)
    write_episode(root, ep, scene_json=scene, write_log=bool(cfg.get("write_log", True)))
    return ep.id, ep.scene, ep.raw_instruction, record, retries, ep.prior, len(ep.positions)


def disk_usage_mb(root: Path) -> float:
    """Allocated size (blocks), as `du` reports it."""
    total = 0
    for dirpath, _, files in os.walk(root):
        for f in files:
            st = os.stat(os.path.join(dirpath, f))
            total += getattr(st, "st_blocks", 0) * 512 or st.st_size
    return total / 2**20


def generate_benchmark(cfg: Any, root: str | Path, overwrite: bool = True) -> dict:
    """Write every split of the benchmark under root; returns a summary with counts and timings."""
    from omegaconf import DictConfig, OmegaConf

    cfg = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    root = Path(root)
    if root.exists() and overwrite:
        for split in ("train", "test", "unobject", "unscene", "meta"):
            shutil.rmtree(root / split, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    unknown = sorted(set(cfg["splits"]) - set(SPLITS))
    if unknown:
        raise ValueError(f"unknown splits {unknown} in benchmark config; expected {SPLITS}")
    jobs = [(split, i, prior, cfg, str(root)) for split, n in cfg["splits"].items()
            for i, prior in enumerate(split_priors(cfg["prior_shares"], int(n), int(cfg["seed"]), split))]
    workers = max(1, int(cfg.get("workers", 1)))
    if workers > 1:
        from ..workers import fork_pool

        with fork_pool(workers) as pool:
            results = pool.map(_job, jobs, chunksize=8)
    else:
        results = [_job(j) for j in jobs]
    instructions, spawn, retries = {}, {}, Counter()
    priors: dict[str, Counter] = {}
    frames = []
    for (split, *_), (ep_id, scene, raw, record, r, prior, n) in zip(jobs, results):
        instructions[ep_id] = raw
        spawn.setdefault(scene, []).append(record)
        retries.update(r)
        priors.setdefault(split, Counter())[prior] += 1
        frames.append(n)
    write_meta(root, instructions, spawn)
    return {
        "root": str(root), "episodes": len(results), "splits": {k: int(v) for k, v in cfg["splits"].items()},
        "priors": {k: dict(v) for k, v in priors.items()}, "retries": dict(retries),
        "frames": {"mean": float(np.mean(frames)), "min": int(np.min(frames)), "max": int(np.max(frames))},
        "seconds": time.perf_counter() - t0, "disk_mb": disk_usage_mb(root), "workers": workers,
    }
