"""Is a larger fine-tuning batch a throughput lever for the tiny model on a small CPU (issue 12, item 3)?

The tiny model's step is mostly per-module overhead (a profile put ~75 % of a job in the model's own compute,
at ~4 ms a decoding step for 16 rows): if a step of 16 samples costs much less than two steps of 8, the same
wall-clock buys more samples. The suite takes fine-tuning steps (eq. 13 with the decision weight, AdamW) of
the default recipe's architecture at each (batch size, torch threads) setting, on the same weights and the
bench benchmark's samples, alternating the settings step by step so that the machine's load hits them alike,
and reports each setting's time per sample against the first setting's (a throughput ratio, not an absolute).
"""
from __future__ import annotations

import copy
import tempfile
import time
from pathlib import Path

import torch

from .model_bench import IMAGE_SIZE, _bench_root, _setup


def per_sample_speedup(base_ms_per_sample: float, ms_per_sample: float) -> float:
    """How many times more samples a second this setting trains than the base setting."""
    return base_ms_per_sample / ms_per_sample


def bench_batch_size(size: dict, batch_sizes=(8, 16, 32), threads=(2,), steps: int = 12, warmup_steps: int = 3,
                     decision_weight: float = 5.0) -> dict:
    """`size`: the tiny model's settings (dbfly-bench passes the default recipe's). The first setting
    (batch_sizes[0], threads[0]) is the base of the ratios."""
    from ..data.uav_vln_fov import set_scene_renderer
    from ..model.module import answer_loss
    from ..model.tiny import ensure_tiny_model
    from ..sim.scene_io import scene_renderer

    batch_sizes, threads = [int(b) for b in batch_sizes], [int(t) for t in threads]
    if not batch_sizes or not threads or min(batch_sizes) < 1 or min(threads) < 1:
        raise ValueError(f"bench.batch: batch_sizes {batch_sizes} and threads {threads} must be non-empty and >= 1")
    n = warmup_steps + steps
    settings = [(b, t) for b in batch_sizes for t in threads]
    before = torch.get_num_threads()
    with tempfile.TemporaryDirectory() as tmp:
        set_scene_renderer(scene_renderer(IMAGE_SIZE))
        root = _bench_root(tmp)
        path = ensure_tiny_model(Path(tmp) / "cache", seed=0, image_size=IMAGE_SIZE, **size)
        models, batches = {}, {}
        for b in batch_sizes:
            model, _, bl = _setup(path, root, b, n * b)
            if len(bl) < n:
                raise ValueError(f"bench.batch: {len(bl)} batches of {b}, fewer than the {n} steps asked")
            batches[b] = bl
            for t in threads:
                models[(b, t)] = copy.deepcopy(model)
        opts = {k: torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3)
                for k, m in models.items()}
        secs = {k: [] for k in settings}
        first_loss = {}
        try:
            for i in range(n):
                for b, t in settings:
                    torch.set_num_threads(t)
                    model = models[(b, t)]
                    model.train()
                    t0 = time.perf_counter()
                    loss = answer_loss(model, batches[b][i], decision_weight)
                    opts[(b, t)].zero_grad()
                    loss.backward()
                    opts[(b, t)].step()
                    secs[(b, t)].append(time.perf_counter() - t0)
                    first_loss.setdefault((b, t), float(loss.detach()))
        finally:
            torch.set_num_threads(before)
    rows = []
    for b, t in settings:
        step_ms = 1e3 * sum(secs[(b, t)][warmup_steps:]) / steps
        rows.append({"batch_size": b, "threads": t, "step_ms": step_ms, "ms_per_sample": step_ms / b,
                     # independent copies of one model: at one batch size every thread count starts from one loss
                     "first_loss": first_loss[(b, t)]})
    base = rows[0]["ms_per_sample"]
    for r in rows:
        r["samples_per_s_vs_first"] = per_sample_speedup(base, r["ms_per_sample"])
    return {"size": dict(size), "steps": steps, "warmup_steps": warmup_steps, "settings": rows}
