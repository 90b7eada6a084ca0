"""`dbfly-bench`: performance benchmarks (ratios side by side in one run, never timed tests).

    dbfly-bench                       # every suite
    dbfly-bench bench.suites=[labelling,render]
    dbfly-bench bench.suites=[gpu]        # on a GPU node: Qwen3-VL-8B architecture, random weights, bf16
    dbfly-bench bench.suites=[vision]     # how fast the tiny model learns to see a red square, per patch init and seed
    dbfly-bench bench.suites=[serve]      # dbfly-serve: 8 clients batched vs one at a time; loopback overhead per request
    dbfly-bench bench.suites=[compile]    # fine-tuning steps eager vs torch.compile: speedup, compile cost, break-even
    dbfly-bench bench.suites=[freeze]     # fine-tuning steps, every weight vs all but the vision tower (model.freeze_vision)
    dbfly-bench bench.suites=[batch]      # fine-tuning steps at several batch sizes / torch threads: samples a second
"""
from __future__ import annotations

import json
import sys

from omegaconf import DictConfig

from .common import run_dir, run_hydra, write_json

SUITES = ("labelling", "render", "generate", "rollout", "model", "gpu", "vision", "serve", "compile", "freeze", "batch")


def _vision_settings(cfg) -> dict:
    """bench.vision over model=tiny's size and view size; bench.vision.size / image_size override them
    (e.g. +bench.vision.size={patch_size:8})."""
    from omegaconf import OmegaConf

    tiny, vis = _tiny_model_size(), OmegaConf.to_container(cfg.bench.vision, resolve=True)
    return {**tiny, **vis, "size": {**tiny["size"], **(vis.get("size") or {})}}


def _tiny_model_size() -> dict:
    """model=tiny's size and view size (conf/model/tiny.yaml), so the vision probe trains that model."""
    from pathlib import Path

    from omegaconf import OmegaConf

    from .common import CONFIG_DIR

    tiny = OmegaConf.load(Path(CONFIG_DIR) / "model" / "tiny.yaml")
    tiny = tiny.model if "model" in tiny else tiny  # the group file (package model) or an old _global_ one
    return {"size": OmegaConf.to_container(tiny.size), "image_size": int(tiny.image_size)}


def _default_recipe_size() -> dict:
    """model=tiny's size under its default recipe (conf/recipe/tiny.yaml composed, e.g. the conv patch stem)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from .common import CONFIG_DIR

    if GlobalHydra.instance().is_initialized():  # inside dbfly-bench's own Hydra app: the same config directory
        cfg = compose("train_app")
    else:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose("train_app")
    return OmegaConf.to_container(cfg.model.size, resolve=True)


def _serve_suite(cfg: DictConfig) -> dict:
    from omegaconf import OmegaConf

    from ..bench.serve_bench import bench_serve

    return bench_serve(cache_dir=cfg.paths.cache_dir, **OmegaConf.to_container(cfg.bench.serve, resolve=True))


def task(cfg: DictConfig):
    from omegaconf import OmegaConf

    from ..bench import (batch_bench, compile_bench, data_bench, freeze_bench, gpu_bench, model_bench, rollout_bench,
                         vision_probe)

    suites = list(cfg.bench.suites)
    bad = [s for s in suites if s not in SUITES]
    if bad:
        sys.exit(f"dbfly-bench: unknown suites {bad}; known: {SUITES}")
    results = {}
    for s in suites:
        print(f"running {s} ...", flush=True)
        results[s] = {"labelling": data_bench.bench_labelling, "render": data_bench.bench_render,
                      "generate": data_bench.bench_generate, "rollout": rollout_bench.bench_rollout,
                      "model": lambda: model_bench.bench_model(model_dir=cfg.bench.model_dir),
                      "gpu": lambda: gpu_bench.bench_gpu(**OmegaConf.to_container(cfg.bench.gpu, resolve=True)),
                      "vision": lambda: vision_probe.bench_vision(**_vision_settings(cfg)),
                      "serve": lambda: _serve_suite(cfg),
                      "compile": lambda: compile_bench.bench_compile(_default_recipe_size(),
                                                                     **OmegaConf.to_container(cfg.bench.compile,
                                                                                              resolve=True)),
                      "freeze": lambda: freeze_bench.bench_freeze_vision(_default_recipe_size(),
                                                                         **OmegaConf.to_container(cfg.bench.freeze,
                                                                                                  resolve=True)),
                      "batch": lambda: batch_bench.bench_batch_size(_default_recipe_size(),
                                                                    **OmegaConf.to_container(cfg.bench.batch,
                                                                                             resolve=True)),
                      }[s]()
        print(json.dumps(results[s], indent=2), flush=True)
    path = write_json(run_dir() / "bench.json", results)
    print(f"results written to {path}")
    return results


def main() -> None:
    run_hydra(task, sys.argv[1:], "dbfly-bench", ["command=bench"], config_name="bench_app")


if __name__ == "__main__":
    main()
