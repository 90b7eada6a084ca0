"""Is `torch.compile` a step-speed lever for the tiny model's fine-tuning (issue 12, item 3)?

Two copies of the default recipe's architecture (conv patch stem; random weights: a step's time does not
depend on them) take the same fine-tuning steps (eq. 13 with the decision weight, AdamW) on the same
batches, one eager and one with the chosen parts compiled, alternating step by step so that the machine's
load hits both alike. Compiling costs the first steps' excess over eager (a later recompile would show in
the timed steps instead) and saves a little on each later step; the break-even is the number of steps after
which it has paid off, to set against a job's ~3,200 steps (2,000 expert steps and the DAgger pass).
"""
from __future__ import annotations

import copy
import math
import tempfile
import time
from pathlib import Path

import torch

from .model_bench import IMAGE_SIZE, _bench_root, _setup

PARTS = ("language_model", "visual")  # submodules of a Qwen3-VL model's .model


def break_even_steps(compile_overhead_s: float, eager_step_s: float, compiled_step_s: float) -> float:
    """Steps after which compiling has paid for itself; inf when a compiled step is not faster."""
    saving = eager_step_s - compiled_step_s
    return compile_overhead_s / saving if saving > 0 else math.inf


def compile_parts(model, parts, dynamic: bool = True):
    """Compile `parts` of a Qwen3-VL model in place (model.model.language_model / .visual)."""
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"bench.compile.parts: unknown {sorted(unknown)} (known: {sorted(PARTS)})")
    for p in parts:
        setattr(model.model, p, torch.compile(getattr(model.model, p), dynamic=dynamic))
    return model


def side_by_side_steps(models: dict, batches, n: int, decision_weight: float) -> tuple[dict, dict]:
    """`n` fine-tuning steps (eq. 13 with the decision weight, AdamW on each model's trainable weights) of every
    model on the same batches, alternating model by model within each step so that the machine's load hits them
    alike; returns ({name: seconds per step}, {name: loss per step})."""
    from ..model.module import answer_loss

    opts = {k: torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-3) for k, m in models.items()}
    secs = {k: [] for k in models}
    losses = {k: [] for k in models}
    for i in range(n):
        for name, model in models.items():
            model.train()
            t0 = time.perf_counter()
            loss = answer_loss(model, batches[i], decision_weight)
            opts[name].zero_grad()
            loss.backward()
            opts[name].step()
            secs[name].append(time.perf_counter() - t0)
            losses[name].append(float(loss.detach()))
    return secs, losses


def bench_batches(size: dict, batch_size: int, n: int, tmp: str):
    """(a freshly built tiny model of `size`, `n` batches of the bench benchmark's training samples)."""
    from ..data.uav_vln_fov import set_scene_renderer
    from ..model.tiny import ensure_tiny_model
    from ..sim.scene_io import scene_renderer

    set_scene_renderer(scene_renderer(IMAGE_SIZE))
    root = _bench_root(tmp)
    path = ensure_tiny_model(Path(tmp) / "cache", seed=0, image_size=IMAGE_SIZE, **size)
    model, _, batches = _setup(path, root, batch_size, n * batch_size)
    if len(batches) < n:
        raise ValueError(f"{len(batches)} batches of {batch_size}, fewer than the {n} steps asked")
    return model, batches


def bench_compile(size: dict, steps: int = 30, warmup_steps: int = 10, batch_size: int = 8,
                  parts=("language_model", "visual"), dynamic: bool = True, decision_weight: float = 5.0) -> dict:
    """`size`: the tiny model's settings (model.size of the recipe measured; dbfly-bench passes the default's)."""
    with tempfile.TemporaryDirectory() as tmp:
        eager, batches = bench_batches(size, batch_size, warmup_steps + steps, tmp)
        compiled = compile_parts(copy.deepcopy(eager), parts, dynamic)
        secs, losses = side_by_side_steps({"eager": eager, "compiled": compiled}, batches, warmup_steps + steps,
                                          decision_weight)
    warm = {k: sum(v[:warmup_steps]) for k, v in secs.items()}
    per_step = {k: sum(v[warmup_steps:]) / steps for k, v in secs.items()}
    overhead = warm["compiled"] - warm["eager"]
    return {"size": dict(size), "parts": list(parts), "dynamic": bool(dynamic), "batch_size": batch_size, "threads": torch.get_num_threads(),
            "warmup_steps": warmup_steps, "steps": steps,
            "eager_step_ms": 1e3 * per_step["eager"], "compiled_step_ms": 1e3 * per_step["compiled"],
            "speedup": per_step["eager"] / per_step["compiled"],
            "compile_overhead_s": overhead,
            "break_even_steps": break_even_steps(overhead, per_step["eager"], per_step["compiled"]),
            # the same computation: the first step's loss (same weights, same batch) and the last one's
            "first_loss_abs_diff": abs(losses["eager"][0] - losses["compiled"][0]),
            "last_loss_abs_diff": abs(losses["eager"][-1] - losses["compiled"][-1])}
