"""`dbfly-eval`: evaluate a policy closed-loop on benchmark splits.

    dbfly-eval policy=expert data.root=DIR                 # test, unobject, unscene
    dbfly-eval policy=random data.root=DIR data.split=test eval.batch_size=1
    dbfly-eval policy=fixed stop=detector data.root=DIR eval.rerun=failures
    dbfly-eval policy=expert data.root=DIR eval.num_shards=4 eval.shard_index=2 hydra.run.dir=RUN
    dbfly-eval metrics hydra.run.dir=RUN                    # merge shards / recompute metrics
    dbfly-eval compare +a=RUN_A +b=RUN_B                    # paired SR/SPL difference on the same episodes
"""
from __future__ import annotations

import sys
from collections import Counter

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from .common import run_dir, run_hydra, write_json


def build_policy(cfg: DictConfig):
    if cfg.policy.name == "vlm":  # a model directory (+ adapter), prompts and stop of the variant
        from ..model.factory import vlm_policy

        return vlm_policy(cfg)
    pol_cfg = OmegaConf.to_container(cfg.policy, resolve=True)
    pol_cfg.pop("name", None)
    policy = instantiate(pol_cfg)
    if cfg.get("stop") is not None:
        from ..policy.stopping import WithStop

        policy = WithStop(policy, instantiate(cfg.stop))
    return policy


def write_policy_stats(policy, out) -> None:
    """The policy's own counters (a remote policy's retries, reconnects and timeouts; an OpenAI policy's
    failed requests; a VLM's tokens) into policy_stats.json, and one line on the console."""
    stats = getattr(policy, "stats", None) or getattr(getattr(policy, "policy", None), "stats", None)
    if stats:
        write_json(out / "policy_stats.json", dict(stats))
        print("policy counters: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                               for k, v in sorted(stats.items())))


def build_settings(cfg: DictConfig):
    """The evaluation settings, validated by key (EvalSettings refuses e.g. eval.batch_size=0)."""
    from ..evaluation.rollout import EvalSettings

    e = cfg.eval
    return EvalSettings(batch_size=e.batch_size, max_steps=e.max_steps, success_radius=float(e.success_radius),
                        no_progress_steps=e.no_progress_steps, no_progress=str(e.no_progress), max_abs=float(e.max_abs),
                        num_shards=e.num_shards, shard_index=e.shard_index, rerun=str(e.rerun),
                        sim_retries=e.sim_retries)


def label_thresholds(cfg: DictConfig):
    """The label thresholds of the run: the preset with deliberation.overrides applied. The closed
    loop's online corridor state uses the same ones as the training labels."""
    from ..deliberation.presets import get_thresholds

    return get_thresholds(cfg.deliberation.preset, OmegaConf.to_container(cfg.deliberation.overrides, resolve=True))


# what changes how, not what, is flown (or only the metrics, recomputed from the records) stays out
_FP_EVAL_KEYS = ("max_steps", "success_radius", "no_progress_steps", "no_progress", "max_abs", "num_shards", "sim_retries",
                 "protocol")
_SIM_CONNECTION_KEYS = ("factory", "endpoints", "scene_servers", "scene_ip", "gpus", "instances", "instances_per_server",
                        "rpc_timeout_s", "reconnect_attempts", "reconnect_wait_s", "scene_open_timeout_s",
                        "scene_server_timeout_s")


def eval_job_name(cfg: DictConfig) -> str:
    """The MLflow run name of an evaluation: policy (+ variant for a VLM, + stop) and seed."""
    name = cfg.policy.name + (f"-{cfg.variant.name}" if cfg.policy.name == "vlm" else "")
    if cfg.get("stop") is not None:
        name += "+" + cfg.stop._target_.rsplit(".", 1)[-1]
    return f"eval-{name}-seed{cfg.seed}"


def model_identity(cfg: DictConfig, weights: str | None = None) -> dict | None:
    """Content hashes of the evaluated weights: a trained job's export, or model.path (+ adapter)."""
    from ..evaluation.run_guard import weights_identity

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
    from pathlib import Path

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


def task(cfg: DictConfig):
    from ..evaluation.runner import evaluate, metrics_from_run, print_table, resolve_splits
    from ..evaluation.metrics import write_metrics

    out = run_dir()
    if cfg.command == "compare":
        return compare(cfg, out)
    if cfg.command == "metrics":
        metrics = metrics_from_run(out, cfg.eval.protocol, int(cfg.eval.n_boot), int(cfg.seed))
        write_metrics(out, metrics)
    else:
        from ..tracking.jobs import JobTracker

        settings = build_settings(cfg)  # refused by key before a model loads or a simulator starts
        splits = resolve_splits(cfg.data.split)
        write_json(out / "config.json", OmegaConf.to_container(cfg, resolve=True))
        tracker = JobTracker.from_config(cfg, out, name=eval_job_name(cfg), app="dbfly-eval")
        try:
            policy = build_policy(cfg)
            metrics = evaluate(policy, sim_factory(cfg), cfg.data.root, splits, out, settings,
                               thresholds=label_thresholds(cfg), skip_invalid=cfg.data.skip_invalid,
                               meta_dir=cfg.data.meta_dir, progress=bool(cfg.eval.progress), protocol=cfg.eval.protocol,
                               n_boot=int(cfg.eval.n_boot), seed=int(cfg.seed),
                               fingerprint=run_fingerprint(cfg, splits, model_identity(cfg)),
                               resume=str(cfg.eval.resume), max_target_match_m=cfg.data.max_target_match_m)
            write_policy_stats(policy, out)
            tracker.finish(ok=True)
        except BaseException:
            tracker.finish(ok=False)
            raise
    write_json(out / "config.json", OmegaConf.to_container(cfg, resolve=True))
    print(f"policy: {cfg.policy.name}" + (f" + stop={cfg.stop._target_.rsplit('.', 1)[-1]}" if cfg.get("stop") else ""))
    print_table(metrics)
    print(f"records, metrics.json and recordings in {out}")
    return metrics


def compare(cfg: DictConfig, out):
    """Paired comparison of two runs on the same episodes: SR difference with its interval."""
    from ..evaluation.metrics import load_records, paired_comparison

    if not cfg.get("a") or not cfg.get("b"):
        sys.exit("dbfly-eval compare: give +a=<run dir> +b=<run dir>")
    ra, rb = load_records(cfg.a), load_records(cfg.b)
    res = {}
    for split in sorted(set(ra) & set(rb)):
        res[split] = {m: paired_comparison(ra[split], rb[split], metric=m, n_boot=int(cfg.eval.n_boot), seed=int(cfg.seed))
                      for m in ("SR", "SPL")}
        sr = res[split]["SR"]
        print(f"{split:9s} N={sr['N']:4d}  SR a-b = {sr['diff']:+.2f} pp  95% CI [{sr['ci'][0]:+.2f}, {sr['ci'][1]:+.2f}]"
              f"  only a: {sr['only_a']}  only b: {sr['only_b']}  McNemar p = {sr['p_value']:.3g}")
    write_json(out / "comparison.json", {"a": str(cfg.a), "b": str(cfg.b), "splits": res})
    return res


def main() -> None:
    args = sys.argv[1:]
    cmd = "evaluate"
    if args and args[0] in ("evaluate", "metrics", "compare"):
        cmd = args.pop(0)
    run_hydra(task, args, "dbfly-eval", [f"command={cmd}"], config_name="eval_app")


if __name__ == "__main__":
    main()
