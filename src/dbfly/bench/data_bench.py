"""Performance of the data foundation, measured as ratios side by side in one run:
labelling throughput vs a per-sample Python reference, renderer throughput, benchmark
generation time and size."""
from __future__ import annotations

import math
import os
import tempfile
import time

import numpy as np

from ..data.episode import Episode
from ..geometry import yaw_to_quat


def synthetic_split(n_episodes: int = 2228, seed: int = 0, mean_frames: int = 60) -> list[Episode]:
    """Expert-like flights (yaw along a smooth path, descending, converging at the end) with
    the paper's train-split size; lengths spread like the procedural benchmark's."""
    rng = np.random.default_rng(seed)
    eps = []
    for i in range(n_episodes):
        n = int(np.clip(rng.normal(mean_frames, 18), 12, 120))
        yaw = np.cumsum(np.r_[rng.uniform(-math.pi, math.pi), rng.normal(0, 0.05, n - 1)])
        step = np.r_[0.0, np.minimum(1.0, np.linspace(n, 1, n - 1) / 5)]
        xy = np.cumsum(step[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], -1), axis=0)
        z = -rng.uniform(5, 40) + np.cumsum(np.r_[0.0, np.abs(rng.normal(0.2, 0.2, n - 1))])
        pos = np.column_stack([xy, np.minimum(z, -2.0)])
        tgt = pos[-1] + np.r_[rng.normal(0, 3, 2), 4.0]
        prior = ("front", "down", "front_right", "front_left")[int(rng.choice(4, p=[0.68, 0.13, 0.11, 0.08]))]
        eps.append(Episode(f"s{i}", "train", "synthetic", "", "", prior, tgt, pos, yaw_to_quat(yaw)))
    return eps


def _best_of(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_labelling(n_episodes: int = 2228, ref_episodes: int = 150, repeats: int = 5) -> dict:
    from ..deliberation import PAPER, label_episodes
    from .label_reference import label_episode_ref

    eps = synthetic_split(n_episodes)
    n = sum(len(e.positions) - 1 for e in eps)
    t_batched = _best_of(lambda: label_episodes(eps), repeats)
    sub = eps[:ref_episodes]
    n_sub = sum(len(e.positions) - 1 for e in sub)
    t_ref = _best_of(lambda: [label_episode_ref(e, PAPER) for e in sub], 2)
    batched, ref = n / t_batched, n_sub / t_ref
    return {"episodes": n_episodes, "samples": n, "batched_samples_per_s": batched,
            "reference_samples_per_s": ref, "speedup": batched / ref,
            "targets": {"samples_per_s": 1_000_000, "speedup": 20}}


def bench_render(n: int = 100, size: int = 128) -> dict:
    """front+down observations per second on one core (numpy; moderngl where it runs)."""
    from ..sim.benchmark import base_world, scene_specs
    from ..sim.render import render_views

    cfg = {"unseen_style": "waterfront", "scenes_per_style": 1, "seed": 0}
    world = base_world(scene_specs(cfg)["train"][0])
    rng = np.random.default_rng(0)
    poses = [(np.r_[rng.uniform(-60, 60, 2), -rng.uniform(5, 40)], yaw_to_quat(rng.uniform(-math.pi, math.pi)))
             for _ in range(n)]
    render_views(world, poses[0], size=size)  # warm caches
    t = _best_of(lambda: [render_views(world, pq, size=size) for pq in poses], 2)
    out = {"size": size, "numpy_obs_per_s": n / t, "target_numpy": 100, "numpy_meets_target": n / t >= 100}
    try:
        from ..sim.render_gl import GLRenderer, renderer_available

        if renderer_available("moderngl"):
            gl = GLRenderer(world, size=size)
            gl.render_views(poses[0])
            t_gl = _best_of(lambda: [gl.render_views(pq) for pq in poses], 2)
            out.update(moderngl_obs_per_s=n / t_gl, target_moderngl=1000)
        else:
            out["moderngl"] = "unavailable (no GL context on this machine)"
    except ImportError as e:
        out["moderngl"] = f"unavailable ({e})"
    return out


def bench_generate(preset: str = "small") -> dict:
    from pathlib import Path

    import yaml

    from ..sim.benchmark import generate_benchmark

    conf = Path(__file__).resolve().parents[1] / "conf" / "benchmark" / f"{preset}.yaml"
    cfg = yaml.safe_load(conf.read_text())
    with tempfile.TemporaryDirectory() as d:
        s = generate_benchmark(cfg, os.path.join(d, "bench"))
    return {"preset": preset, "episodes": s["episodes"], "seconds": s["seconds"], "disk_mb": s["disk_mb"],
            "workers": s["workers"], "retries": s["retries"], "targets": {"seconds": 60, "disk_mb": 300}}
