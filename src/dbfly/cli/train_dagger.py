"""DAgger rounds of `dbfly-train` (train.dagger_rounds > 0; Ross et al. 2011).

After the normal training (round 0), each round r = 1..R:
1. flies the current policy (the evaluation's VLM policy object, rollout engine and eval
   settings) on a seeded subset of train episodes, never the held-out validation ones;
   records, metrics and recordings go to <run>/dagger/round_<r>/;
2. relabels the visited states with the expert (model/dagger.py), every skip counted;
3. trains on the aggregate (expert samples + all rounds' relabelled samples) for
   train.dagger_epochs passes, continuing from the current weights.
Each round's fit is a fresh Lightning fit: a new AdamW state and its own warmup + cosine
schedule over that round's steps (train.lr, train.warmup_ratio), logs in logs/dagger_round_<r>,
checkpoints in <run>/dagger/round_<r>/checkpoints."""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from .common import log, write_json


def fly_round(cfg: DictConfig, policy, ids: list[str], rdir: Path) -> tuple[dict, list[dict]]:
    """Closed loop on the round's train episodes, as evaluation flies (one shard: every episode)."""
    from ..evaluation.from_config import build_settings, evaluate_from_config
    from ..evaluation.metrics import load_records
    from ..tracking.rerun_log import record_episode

    settings = dataclasses.replace(build_settings(cfg), num_shards=1, shard_index=0)
    metrics = evaluate_from_config(cfg, policy, rdir, ["train"], settings=settings, fingerprint=False, progress=False,
                                   n_boot=200, only_ids={"train": set(ids)}, write_recording=record_episode)
    return metrics["train"], list(load_records(rdir)["train"])


def fit_round(cfg: DictConfig, out: Path, module, dm, r: int, epochs: int) -> dict:
    """One more Lightning fit on the datamodule's (aggregated) training set."""
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    ckpt = ModelCheckpoint(dirpath=out / "dagger" / f"round_{r}" / "checkpoints", save_last=True, save_top_k=0)
    trainer = instantiate(cfg.trainer, max_epochs=int(epochs), callbacks=[ckpt],
                          logger=[CSVLogger(out, name="logs", version=f"dagger_round_{r}")])
    trainer.fit(module, datamodule=dm)
    return {"train_loss": float(trainer.callback_metrics.get("train/loss", float("nan"))),
            "val": {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")},
            "global_step": int(trainer.global_step)}


def _check_world(module) -> None:
    trainer = getattr(module, "_trainer", None)
    if trainer is not None and trainer.world_size > 1:
        raise SystemExit("dbfly-train: train.dagger_rounds runs in one process (the rounds fly and relabel between "
                         "fits); train with one device, or set train.dagger_rounds=0")


def run_dagger(cfg: DictConfig, out: Path, policy, module, dm, settings, logger=None) -> dict:
    """The DAgger rounds; returns the report that train_summary.json keeps under "dagger"."""
    from ..model.dagger import aggregate, limit_new_samples, relabel_round, round_episode_ids
    from ..variants import variant_from_config

    _check_world(module)
    variant = variant_from_config(cfg.variant)
    base = dm.train_set
    episodes = list(base.episodes)  # the train split as loaded by the datamodule
    missing = [e.id for e in episodes if "scene_path" not in e.extras]
    if missing:
        raise SystemExit(f"dbfly-train: train.dagger_rounds needs episodes with scene.json (the expert plans in the "
                         f"procedural world); {len(missing)} train episodes have none, e.g. {missing[0]}")
    by_id = {e.id: e for e in episodes}
    overrides = OmegaConf.to_container(cfg.deliberation.overrides, resolve=True)
    report = {"settings": dataclasses.asdict(settings), "base_samples": len(base), "rounds": []}
    budget = settings.max_samples
    for r in range(1, settings.rounds + 1):
        rdir = out / "dagger" / f"round_{r}"
        ids = round_episode_ids(list(by_id), dm.val_episode_ids, settings.episodes, int(cfg.seed), r)
        if not ids:
            raise SystemExit("dbfly-train: no train episode outside the held-out validation slice to fly for DAgger")
        flying = policy
        if settings.teacher_stop:  # the learner flies on past a wrong stop (policy/dagger_teacher.py)
            from ..policy.dagger_teacher import TeacherAfterWrongStop

            flying = TeacherAfterWrongStop(policy, float(cfg.eval.success_radius), int(cfg.seed), r)
        t0 = time.perf_counter()
        metrics, records = fly_round(cfg, flying, ids, rdir)
        t1 = time.perf_counter()
        rs = relabel_round(by_id, records, variant, cfg.deliberation.preset, overrides, seed=int(cfg.seed), round_=r,
                           states_per_episode=settings.states_per_episode, decimals=int(cfg.decimals))
        rs = limit_new_samples(rs, budget, int(cfg.seed), r)
        budget = None if budget is None else budget - len(rs.samples)
        write_json(rdir / "states.json", rs.states)  # every visited state chosen, and what became of it
        shown, dropped = rs.samples, None
        if dm.prior_dropout:  # the relabelled states' prompts too, as the expert samples' (train.prior_dropout)
            from ..data.prior_dropout import drop_priors

            shown, dropped = drop_priors(rs.samples, dm.prior_dropout, int(cfg.seed), salt=r)
        t2 = time.perf_counter()
        # DAgger samples join as they are: the variant's rebalancing stays on the expert set only
        dm.train_set = dm.train_set.extended(*aggregate(dm.train_set.samples, dm.train_set.episodes, shown,
                                                        rs.episodes))
        prefetch = dm.train_set.prefetch(dm.prefetch_workers) if dm.prefetch_workers > 0 else None  # the new states
        t3 = time.perf_counter()
        fit = fit_round(cfg, out, module, dm, r, settings.epochs)
        t4 = time.perf_counter()
        rec = {"round": r, "episodes_flown": len(records), "SR": metrics.get("SR"), "SPL": metrics.get("SPL"),
               "end_reasons": dict(metrics.get("end_reasons") or {}),
               "decisions": metrics.get("decisions"),
               **({"teacher": dict(flying.stats)} if flying is not policy else {}),
               **({"prior_dropout": dropped} if dropped is not None else {}),
               **rs.report(), "aggregate_samples": len(dm.train_set), **fit,
               **({"prefetch": prefetch} if prefetch is not None else {}),
               "seconds": {"fly": round(t1 - t0, 2), "relabel": round(t2 - t1, 2), "render": round(t3 - t2, 2),
                           "train": round(t4 - t3, 2)}}
        report["rounds"].append(rec)
        log.info("DAgger round %d: %s", r, json.dumps({k: v for k, v in rec.items() if k != "val"}))
        if logger is not None:
            _log_round(logger, rec)
    report["aggregate_samples"] = len(dm.train_set)
    if hasattr(policy, "stats"):
        policy.stats.clear()  # the run's policy_stats then describe the evaluation flights alone
    return report


def _log_round(logger, rec: dict) -> None:
    """The round's numbers as MLflow metrics dagger/<name>, step = round."""
    flat = {"SR": rec["SR"], "states_visited": rec["states_visited"], "kept": rec["kept"], "added": rec["added"],
            "aggregate_samples": rec["aggregate_samples"], "train_loss": rec["train_loss"],
            **{f"skipped_{k}": v for k, v in rec["skipped"].items()},
            **{f"seconds_{k}": v for k, v in rec["seconds"].items()}}
    logger.log_metrics({f"dagger/{k}": float(v) for k, v in flat.items() if v is not None}, step=rec["round"])
