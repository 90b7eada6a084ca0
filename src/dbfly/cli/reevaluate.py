"""`dbfly-eval reevaluate +run=RUN data.root=DIR`: a finished dbfly-train job's policy flown again, on another
benchmark or with other evaluation settings, without training it again.

The job keeps its identity (variant, job, seed, recipe, study, model and stop settings), so `dbfly-report` and
`dbfly-eval compare` read the new run directory as that job's row. A trained job flies the weights it exported
(`model/`, or `adapter/` for LoRA, inside RUN); a baseline or zero-shot job rebuilds its policy from its config.
Only what says where and how the closed loop runs may change: data.root / data.meta_dir / data.split / data.render_store, eval.*,
sim, tracking, paths and threads. Anything else (variant=..., train.*, model.*) is refused by name, since it
would no longer be the job that was trained. A study re-evaluates all its runs as a Hydra multirun:

    dbfly-eval reevaluate -m "+run=$(ls -d SWEEP/*_seed* | paste -sd,)" data.root=BIG hydra.sweep.dir=OUT
"""
from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from .run_names import run_name

# what an override may change: where and how the closed loop runs, not what was trained
EVAL_KEYS = ("data.root", "data.meta_dir", "data.split", "data.render_store", "eval", "sim", "tracking", "paths", "threads", "run", "command")
FROM_INVOCATION = ("tracking", "paths", "threads")  # this process's own, whatever the job used


def override_keys(overrides) -> list[str]:
    """The dotted keys of Hydra task overrides (`+a.b=1`, `~a`, `sim=airsim`)."""
    return [o.split("=", 1)[0].lstrip("+~") for o in overrides]


def refused_keys(keys) -> list[str]:
    """The keys an override may not change in a re-evaluation (EVAL_KEYS and their children allowed)."""
    return [k for k in keys if not any(k == a or k.startswith(a + ".") for a in EVAL_KEYS)]


def source_run(run) -> tuple[Path, dict, dict]:
    """(dir, config, train summary) of a finished dbfly-train job; a clear error names what is missing."""
    d = Path(str(run)).expanduser()
    for name in ("config.json", "train_summary.json"):
        if not (d / name).is_file():
            raise ValueError(f"{d} is not a finished dbfly-train job: no {name}")
    return d, json.loads((d / "config.json").read_text()), json.loads((d / "train_summary.json").read_text())


def job_weights(d: Path, cfg: dict, summary: dict) -> str | None:
    """The weights a trained job exported (its own directory's model/ or adapter/); None for an untrained one."""
    if not summary.get("trained"):
        return None
    kind, marker = ("adapter", "adapter_config.json") if cfg.get("model", {}).get("finetune") == "lora" else \
        ("model", "config.json")
    w = d / kind
    if not (w / marker).is_file():
        raise ValueError(f"{d} is a trained job but its exported weights are missing: no {w / marker}")
    return str(w.resolve())


def resolved(cfg: DictConfig, key: str):
    """The value at `key` of the invocation's config, its interpolations resolved (they name this run)."""
    v = OmegaConf.select(cfg, key)
    return OmegaConf.to_container(v, resolve=True) if isinstance(v, DictConfig) else v


def reevaluation_config(src: dict, cfg: DictConfig, keys, run_dir: Path, weights: str | None) -> DictConfig:
    """The job's own config with this invocation's data / eval / sim overrides, tracking, paths and threads,
    its policy pointed at the exported weights, and where it came from (`reevaluated_from`)."""
    new = OmegaConf.create(src)
    old_root = OmegaConf.select(new, "data.root")
    for k in sorted(set(keys) - {"run", "command"}):
        if not k.startswith(FROM_INVOCATION):
            OmegaConf.update(new, k, resolved(cfg, k), force_add=True, merge=False)
    if "sim" in keys:  # a simulator group sets its own batch (sim=airsim: its instances)
        new.eval.batch_size = cfg.eval.batch_size
    for k in FROM_INVOCATION:
        OmegaConf.update(new, k, resolved(cfg, k), force_add=True, merge=False)
    new.paths.run_dir = str(run_dir)
    if weights is not None:
        if src.get("model", {}).get("finetune") == "lora":
            new.policy.adapter = weights
        else:
            new.model.path = weights
    new.command = "reevaluate"
    new.reevaluated_from = {"run": str(Path(cfg.run).resolve()), "data_root": old_root, "weights": weights}
    return new


def eval_splits(src: dict, new: DictConfig, keys) -> str:
    """data.split when given on the command line, else the splits the job itself was evaluated on."""
    return str(new.data.split) if "data.split" in keys else str(src.get("train", {}).get("eval_splits") or "all")


def reevaluate(cfg: DictConfig, out: Path, overrides) -> dict:
    """Fly the job of +run=RUN again as its config says, with the allowed overrides; records, metrics,
    recordings, config.json (with reevaluated_from) in `out`."""
    import sys

    from ..evaluation.from_config import build_settings, evaluate_from_config
    from ..policy.factory import build_policy
    from ..tracking.jobs import JobTracker
    from ..tracking.rerun_log import record_episode
    from ..vocab import resolve_splits
    from .common import install_renderer, write_json

    if not cfg.get("run"):
        sys.exit("dbfly-eval reevaluate: give +run=<a finished dbfly-train job directory>")
    keys = override_keys(overrides)
    bad = refused_keys(keys)
    if bad:
        sys.exit(f"dbfly-eval reevaluate: {', '.join(bad)} would change the job that was trained; only "
                 f"{', '.join(k for k in EVAL_KEYS if k not in ('run', 'command'))} may be overridden")
    try:
        d, src, summary = source_run(cfg.run)
        weights = job_weights(d, src, summary)
    except ValueError as e:
        sys.exit(f"dbfly-eval reevaluate: {e}")
    new = reevaluation_config(src, cfg, keys, out, weights)
    splits = resolve_splits(eval_splits(src, new, keys))
    build_settings(new)  # an invalid eval.* override is refused by key before a model loads
    if new.get("threads"):
        import torch

        torch.set_num_threads(int(new.threads))
    install_renderer(new)
    write_json(out / "config.json", OmegaConf.to_container(new, resolve=True))
    tracker = JobTracker.from_config(new, out, name=f"reeval-{run_name(cfg.run, 'job')}", app="dbfly-eval")
    try:
        policy = build_policy(new)
        metrics = evaluate_from_config(new, policy, out, splits, weights=weights, write_recording=record_episode)
        tracker.finish(ok=True)
    except BaseException:
        tracker.finish(ok=False)
        raise
    print(f"re-evaluated {d} (job {src.get('job_name') or src['variant']['name']}, seed {src['seed']}, "
          f"recipe {src.get('recipe_name') or 'default'}) on {new.data.root}")
    return metrics
