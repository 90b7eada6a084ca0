"""Is freezing the vision tower a step-speed lever for the tiny model's fine-tuning (issue 12, item 3)?

Two copies of the default recipe's architecture take the same fine-tuning steps on the same batches, side by
side (:func:`dbfly.bench.compile_bench.side_by_side_steps`): one trains every weight (``model.finetune=full``,
the tiny default), the other all but the vision tower (``model.freeze_vision=true``, as the paper's LoRA leaves
Qwen3-VL's tower). The frozen copy skips the tower's backward; its forward still runs each step, and the suite
times that forward alone (no gradient), which is what caching the tower's outputs could still save.
"""
from __future__ import annotations

import copy
import tempfile
import time

import torch

from .compile_bench import bench_batches, side_by_side_steps


def bench_freeze_vision(size: dict, steps: int = 30, warmup_steps: int = 5, batch_size: int = 8,
                        decision_weight: float = 5.0) -> dict:
    """`size`: the tiny model's settings (dbfly-bench passes the default recipe's)."""
    from ..model.module import apply_finetuning

    with tempfile.TemporaryDirectory() as tmp:
        trained, batches = bench_batches(size, batch_size, warmup_steps + steps, tmp)
        frozen = apply_finetuning(copy.deepcopy(trained), "full", freeze_vision=True)
        tower = {k: v.detach().clone() for k, v in frozen.model.visual.state_dict().items()}
        secs, losses = side_by_side_steps({"trained": trained, "frozen": frozen}, batches, warmup_steps + steps,
                                          decision_weight)
        tower_kept = all(torch.equal(tower[k], v) for k, v in frozen.model.visual.state_dict().items())
        forward = []
        with torch.no_grad():
            for b in batches[warmup_steps:]:
                t0 = time.perf_counter()
                frozen.model.get_image_features(b["pixel_values"], b["image_grid_thw"])
                forward.append(time.perf_counter() - t0)
    per_step = {k: sum(v[warmup_steps:]) / steps for k, v in secs.items()}
    n_tower = sum(p.numel() for p in frozen.model.visual.parameters())
    return {"size": dict(size), "batch_size": batch_size, "threads": torch.get_num_threads(),
            "warmup_steps": warmup_steps, "steps": steps,
            "trained_step_ms": 1e3 * per_step["trained"], "frozen_step_ms": 1e3 * per_step["frozen"],
            "speedup": per_step["trained"] / per_step["frozen"],
            "tower_forward_ms": 1e3 * sum(forward) / len(forward),  # still in each frozen step: a cache's saving
            "tower_params": n_tower, "params": sum(p.numel() for p in frozen.parameters()),
            "tower_unchanged": tower_kept,  # the frozen copy's tower after its steps, bit for bit
            # same weights, same batch: the first step's losses agree exactly; later ones part as the towers do
            "first_loss_abs_diff": abs(losses["trained"][0] - losses["frozen"][0])}
