"""Closed-loop evaluation from a config: the settings, the label thresholds, the simulator
factory and the fingerprint of a run, and `evaluate_from_config`, which every app's evaluation
goes through (dbfly-eval, dbfly-train's test splits and held-out episodes, DAgger rounds)."""
from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Callable

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ..deliberation.presets import get_thresholds
from ..vocab import resolve_splits
from .rollout import EvalSettings
from .runner import evaluate

# what changes how, not what, is flown (or only the metrics, recomputed from the records) stays out
_FP_EVAL_KEYS = ("max_steps", "success_radius", "no_progress_steps", "no_progress", "max_abs", "num_shards", "sim_retries",
                 "protocol")
_SIM_CONNECTION_KEYS = ("factory", "endpoints", "scene_servers", "scene_ip", "gpus", "instances", "instances_per_server",
                        "rpc_timeout_s", "reconnect_attempts", "reconnect_wait_s", "scene_open_timeout_s",
                        "scene_server_timeout_s")


def build_settings(cfg: DictConfig) -> EvalSettings:
    """The evaluation settings, validated by key (EvalSettings refuses e.g. eval.batch_size=0)."""
    e = cfg.eval
    return EvalSettings(batch_size=e.batch_size, max_steps=e.max_steps, success_radius=float(e.success_radius),
                        no_progress_steps=e.no_progress_steps, no_progress=str(e.no_progress), max_abs=float(e.max_abs),
                        num_shards=e.num_shards, shard_index=e.shard_index, rerun=str(e.rerun),
                        sim_retries=e.sim_retries)


def label_thresholds(cfg: DictConfig):
    """The label thresholds of the run: the preset with deliberation.overrides applied. The closed
    loop's online corridor state uses the same ones as the training labels."""
    return get_thresholds(cfg.deliberation.preset, OmegaConf.to_container(cfg.deliberation.overrides, resolve=True))


def sim_factory(cfg: DictConfig, timing: Counter | None = None):
    """make_sim for the engine: a sim config naming a `factory` (e.g. the AirSim pool shared by the
    episodes flown at once) builds it from (config, eval.batch_size); else one instance per episode."""
    sim_cfg = OmegaConf.to_container(cfg.sim, resolve=True)
    factory = sim_cfg.pop("factory", None)
    if factory:
        from hydra.utils import get_method

        return get_method(factory)(sim_cfg, int(cfg.eval.batch_size))
    sim_cfg.pop("name", None)
    extra = {"timing": timing} if timing is not None and cfg.sim.name == "procedural" else {}
    return lambda: instantiate(sim_cfg, **extra)


def model_identity(cfg: DictConfig, weights: str | None = None, policy=None) -> dict | None:
    """Content hashes of the evaluated weights: a trained job's export, or model.path (+ adapter);
    a policy that lives elsewhere (policy=remote) names what it serves through its ``identity()``."""
    from .run_guard import weights_identity

    if policy is not None and callable(getattr(policy, "identity", None)):
        return policy.identity()
    if cfg.policy.name != "vlm":
        return None
    if weights:
        return {"weights": weights_identity(weights)}
    from ..model.factory import model_path

    adapter = cfg.policy.get("adapter")
    return {"base": weights_identity(model_path(cfg)), "adapter": weights_identity(adapter) if adapter else None}


def run_fingerprint(cfg: DictConfig, splits, model: dict | None) -> dict:
    """What decides an evaluation's records, stored with them: a resume under another is refused.
    eval.batch_size is left out (a deterministic policy flies the same records at any batch)."""
    def plain(node):
        return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node

    sim = {k: v for k, v in plain(cfg.sim).items() if k not in _SIM_CONNECTION_KEYS}
    return {"policy": plain(cfg.policy), "stop": plain(cfg.get("stop")), "model": model,
            "variant": plain(cfg.variant) if cfg.policy.name == "vlm" else None,
            "deliberation": plain(cfg.deliberation), "sim": sim,
            "eval": {k: plain(cfg.eval[k]) for k in _FP_EVAL_KEYS},
            "data": {"root": str(Path(cfg.data.root).resolve()), "splits": list(splits),
                     "meta_dir": None if cfg.data.meta_dir is None else str(Path(cfg.data.meta_dir).resolve()),
                     "skip_invalid": bool(cfg.data.skip_invalid), "max_target_match_m": cfg.data.max_target_match_m},
            "seed": int(cfg.seed)}


def evaluate_from_config(cfg: DictConfig, policy, out: str | Path, splits: "list[str] | None" = None, *,
                         write_recording: Callable | None = None, settings: EvalSettings | None = None,
                         only_ids: dict | None = None, fingerprint: bool = True, weights: str | None = None,
                         progress: bool | None = None, n_boot: int | None = None) -> dict:
    """Fly `policy` on `splits` (default data.split) into `out` as the config says: the data's
    root, meta_dir, skip_invalid and target match; eval.* settings, protocol, intervals and resume;
    the label thresholds; the simulator. `write_recording` (tracking.rerun_log.record_episode) is
    handed down by the app; `fingerprint` stores the run's (weights: a trained job's export)."""
    splits = list(splits) if splits is not None else resolve_splits(cfg.data.split)
    settings = settings or build_settings(cfg)
    fp = run_fingerprint(cfg, splits, model_identity(cfg, weights, policy)) if fingerprint else None
    return evaluate(policy, sim_factory(cfg), cfg.data.root, splits, out, settings, thresholds=label_thresholds(cfg),
                    skip_invalid=bool(cfg.data.skip_invalid), meta_dir=cfg.data.meta_dir,
                    progress=bool(cfg.eval.progress) if progress is None else progress, protocol=cfg.eval.protocol,
                    n_boot=int(cfg.eval.n_boot) if n_boot is None else n_boot, seed=int(cfg.seed), only_ids=only_ids,
                    fingerprint=fp, resume=str(cfg.eval.resume), max_target_match_m=cfg.data.max_target_match_m,
                    write_recording=write_recording)
