"""`dbfly-train`: fine-tune a variant, then evaluate it closed-loop on the test splits.

    dbfly-train variant=full data.root=DIR                      # tiny model on CPU (its default recipe: grounded_dagger)
    dbfly-train variant=full recipe=plain data.root=DIR         # the tiny model's training config alone
    dbfly-train variant=wo_corr model=qwen3vl_8b model.path=CKPT trainer=gpu data=uav_vln_fov data.root=DATA
    dbfly-train merge model=qwen3vl_8b model.path=CKPT +adapter=RUN/adapter +out=MERGED
    dbfly-train pretrain                                        # build the tiny model's pretrained base once
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..vocab import resolve_splits
from .common import check_recipe_model, install_renderer, log, run_dir, run_hydra, sampling_seed, split_command, write_json


def export_weights(module, processor, out: Path, finetune: str, decimals: int) -> Path:
    """LoRA: the adapter with save_pretrained; full fine-tuning: the whole model + processor; and the answers'
    decimals it was trained at (model/answer_format.py)."""
    from ..model.answer_format import write_answer_format

    target = out / ("adapter" if finetune == "lora" else "model")
    module.model.save_pretrained(target)
    processor.save_pretrained(target)
    write_answer_format(target, decimals)
    return target


def optuna_pruning_callback():
    """Inside an Optuna sweep: report -val/loss at each validation and stop a poor trial."""
    import lightning as L

    from hydra_plugins.dbfly_optuna_sweeper import current_trial, report, should_prune

    if current_trial() is None:
        return None

    class OptunaPruning(L.Callback):
        def on_validation_end(self, trainer, pl_module):
            loss = trainer.callback_metrics.get("val/loss")
            if loss is not None:
                report(int(trainer.global_step), -float(loss))
                if should_prune():
                    import optuna

                    raise optuna.TrialPruned(f"pruned at step {trainer.global_step} (val/loss {float(loss):.4f})")

    return OptunaPruning()


def train_variant(cfg: DictConfig, out: Path, logger=None):
    """Fine-tune the configured model on the variant's samples; returns (module, processor,
    datamodule, summary). The weights are exported by the caller (after any DAgger rounds)."""
    import lightning as L
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    from ..model.datamodule import DBFlyDataModule
    from ..model.factory import load, view_size
    from ..model.module import DBFlyModule, apply_finetuning
    from ..variants import variant_from_config

    L.seed_everything(int(cfg.seed), workers=True)
    variant = variant_from_config(cfg.variant)
    t = cfg.train
    from ..model.finetune_grounding import check_grounding
    from ..model.module import vision_frozen

    grounding = check_grounding(OmegaConf.to_container(t.grounding) if t.get("grounding") is not None else None)
    try:
        frozen = vision_frozen(cfg.model.finetune, cfg.model.get("freeze_vision"))
    except ValueError as e:
        raise SystemExit(f"dbfly-train: {e}") from None
    if frozen and grounding["dense_weight"] > 0:  # its labels are the tower's own tokens: only its head would learn
        raise SystemExit("dbfly-train: train.grounding.dense_weight > 0 trains the vision tower's tokens, but the tower "
                         "is frozen (model.freeze_vision / finetune=lora); set train.grounding.dense_weight=0")
    model, processor = load(cfg)  # after the checks: it may build the base first
    model = apply_finetuning(model, cfg.model.finetune, OmegaConf.to_container(cfg.model.lora), frozen)
    vc = model.config.vision_config  # a merged visual token covers (patch x merge)^2 pixels of a view
    block = int(vc.patch_size) * int(vc.spatial_merge_size) if any(grounding.values()) else 0
    if block and view_size(cfg) is None:
        raise SystemExit("dbfly-train: train.grounding needs model.image_size (its token labels are per view pixel)")
    dm = DBFlyDataModule(cfg.data.root, variant, processor, processor.tokenizer.pad_token_id, view_size(cfg),
                         preset=cfg.deliberation.preset, overrides=OmegaConf.to_container(cfg.deliberation.overrides),
                         seed=int(cfg.seed), batch_size=int(t.batch_size), val_fraction=float(t.val_fraction),
                         max_train_samples=t.max_train_samples, max_val_samples=t.max_val_samples,
                         num_workers=int(t.num_workers), skip_invalid=bool(cfg.data.skip_invalid),
                         meta_dir=cfg.data.meta_dir, max_length=t.max_length, decimals=int(cfg.decimals),
                         prefetch_workers=int(t.prefetch_workers), max_target_match_m=cfg.data.max_target_match_m,
                         sampling_seed=sampling_seed(cfg), grounding_block=block,
                         expect_train_episodes=cfg.data.get("expect_train_episodes"),
                         prior_dropout=t.prior_dropout, mirror=t.mirror)
    module = DBFlyModule(model, processor, variant, lr=float(t.lr), weight_decay=float(t.weight_decay),
                         warmup_ratio=float(t.warmup_ratio), activation_checkpointing=bool(t.activation_checkpointing),
                         decision_weight=float(t.decision_weight), grounding=grounding,
                         visual_tokens=2 * (view_size(cfg) // block) ** 2 if block else 0)  # front + down
    ckpt = ModelCheckpoint(dirpath=out / "checkpoints", save_last=True, save_top_k=0)
    loggers = [CSVLogger(out, name="logs")] + ([logger] if logger is not None else [])
    callbacks = [ckpt] + [c for c in (optuna_pruning_callback(),) if c is not None]
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers)
    dm.setup("fit")
    log.info("training samples: %s", json.dumps({k: v for k, v in dm.report.items() if k != "load_report"}))
    from ..data.samples import label_counts

    labels = dm.sample_set.labels  # the job's label statistics (MLflow logs them as a table)
    write_json(out / "label_stats.json", {"train": {
        "samples": len(labels), "excluded": dm.report["excluded"], "labels_kept": label_counts(labels, labels.kept),
        "sampling": dm.report["sampling"]}})
    trainer.fit(module, datamodule=dm, ckpt_path=t.resume)
    summary = {"variant": variant.name, "data": dm.report,
               "train_loss": float(trainer.callback_metrics.get("train/loss", float("nan"))),
               "val": {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")},
               "global_step": int(trainer.global_step)}
    return module, processor, dm, summary


def train_step(cfg: DictConfig, out: Path, summary: dict, logger=None):
    """The job's policy: a baseline (no training), the base VLM (zero-shot), or a trained variant
    (+ DAgger rounds), its weights exported; what it did goes into `summary`."""
    from ..model.dagger import dagger_settings
    from ..policy.factory import build_policy, vlm_policy
    from ..variants import variant_from_config

    dagger = dagger_settings(cfg.train)  # checked before any training
    if dagger.rounds and (cfg.policy.name != "vlm" or not cfg.train.enabled):
        raise SystemExit("dbfly-train: train.dagger_rounds needs a trained VLM policy (policy=vlm, train.enabled=true)")
    if cfg.policy.name != "vlm" or not cfg.train.enabled:
        summary["trained"] = False  # a baseline, or zero-shot: the base model (+ policy.adapter if given)
        return build_policy(cfg)
    module, processor, dm, s = train_variant(cfg, out, logger)
    # the policy that evaluation flies; DAgger flies it too, and it sees the later rounds' weights
    policy = vlm_policy(cfg, module.model, processor, variant_from_config(cfg.variant))
    if dagger.rounds:
        from .train_dagger import run_dagger

        s["dagger"] = run_dagger(cfg, out, policy, module, dm, dagger, logger)
    if dm.mirror:  # every training access, the expert's and DAgger's, and how many showed the mirror
        s["mirror"] = {"probability": dm.mirror, **dm.train_set.mirror_counts}
    module.drop_grounding()  # the auxiliary heads are training-only: the exported model is plain
    s["weights"] = str(export_weights(module, processor, out, cfg.model.finetune, int(cfg.decimals)))
    summary.update(s, trained=True)
    return policy


def evaluate_step(cfg: DictConfig, policy, out: Path, summary: dict) -> dict:
    """Closed loop on train.eval_splits (records, metrics, recordings in the run directory)."""
    from ..evaluation.from_config import evaluate_from_config
    from ..tracking.rerun_log import record_episode

    metrics = evaluate_from_config(cfg, policy, out, resolve_splits(cfg.train.eval_splits), weights=summary.get("weights"),
                                   write_recording=record_episode)
    summary["metrics"] = {k: {m: v.get(m) for m in ("SR", "OSR", "NE", "SPL")} for k, v in metrics.items()}
    summary["policy_stats"] = dict(getattr(policy, "stats", {}))
    return metrics


def validate_step(cfg: DictConfig, policy, out: Path, summary: dict) -> None:
    """Closed-loop SR and SPL on the held-out validation episodes of train (the search objective)."""
    from ..evaluation.from_config import evaluate_from_config
    from ..tracking.rerun_log import record_episode

    val = evaluate_from_config(cfg, policy, out / "val_closed_loop", ["train"], fingerprint=False, progress=False,
                               n_boot=200, only_ids={"train": set(summary["data"]["val_episodes"])},
                               write_recording=record_episode)
    summary["val_SR"], summary["val_SPL"] = val["train"]["SR"], val["train"]["SPL"]


def check_ddp_launch(cfg: DictConfig) -> None:
    """Lightning's default DDP launcher re-executes the command line in each extra rank; with a
    Hydra multirun that re-runs the whole sweep per rank. Refuse that combination."""
    import os

    from ..tracking.jobs import sweep_dir

    strategy = cfg.trainer.get("strategy")
    name = strategy if isinstance(strategy, str) else (strategy or {}).get("_target_", "")
    launched = any(k in os.environ for k in ("SLURM_NTASKS", "LOCAL_RANK", "TORCHELASTIC_RUN_ID"))
    if sweep_dir() is not None and name and "spawn" not in str(name) and ("ddp" in str(name) or "FSDP" in str(name)) \
            and not launched:
        raise SystemExit("dbfly-train: a multirun with trainer.strategy=ddp/fsdp would re-run the sweep in every rank; "
                         "launch on SLURM (hydra/launcher=slurm_gpu, one task per GPU) or with torchrun, "
                         "or use trainer.strategy=ddp_spawn locally")


def check_train_config(cfg: DictConfig) -> None:
    """What would fail after training is refused before it: the launch, the held-out slice, eval.*."""
    from ..evaluation.from_config import build_settings

    check_ddp_launch(cfg)
    if cfg.train.get("val_closed_loop") and not float(cfg.train.val_fraction) > 0:
        raise SystemExit("dbfly-train: train.val_closed_loop flies the held-out validation episodes; "
                         "train.val_fraction=0 holds none out (train=paper trains on all): set train.val_fraction > 0")
    check_recipe_model(cfg, "dbfly-train")
    build_settings(cfg)  # an invalid eval.* setting is refused by key


def cmd_train(cfg: DictConfig) -> dict:
    """Train (or take the baseline), evaluate on the test splits, validate on the held-out episodes;
    train_summary.json once at the end."""
    from ..evaluation.runner import print_table
    from ..tracking.jobs import JobTracker

    out = run_dir()
    if cfg.get("threads"):
        import torch

        torch.set_num_threads(int(cfg.threads))
    check_train_config(cfg)
    install_renderer(cfg)  # procedural episodes render their views from scene.json
    tracker = JobTracker.from_config(cfg, out)
    summary: dict = {"job": cfg.get("job_name") or cfg.variant.name, "seed": int(cfg.seed)}
    write_json(out / "config.json", OmegaConf.to_container(cfg, resolve=True))
    try:
        policy = train_step(cfg, out, summary, tracker.lightning_logger())
        metrics = evaluate_step(cfg, policy, out, summary) if cfg.train.eval_after else None
        if cfg.train.get("val_closed_loop") and summary.get("data", {}).get("val_episodes"):
            validate_step(cfg, policy, out, summary)
        write_json(out / "train_summary.json", summary)
        tracker.finish(ok=True)
    except BaseException:
        tracker.finish(ok=False)
        raise
    if metrics is not None:
        print(f"job: {summary['job']} (seed {summary['seed']})")
        print_table(metrics)
    print(f"records, metrics.json and weights in {out}")
    return summary


def cmd_merge(cfg: DictConfig) -> Path:
    """Merge a LoRA adapter into the base model and save a deployable checkpoint."""
    from peft import PeftModel

    from ..model.answer_format import read_answer_format, write_answer_format
    from ..model.factory import load

    if not cfg.get("adapter") or not cfg.get("out"):
        sys.exit("dbfly-train merge: give +adapter=<adapter dir> and +out=<output dir>")
    model, processor = load(cfg)
    merged = PeftModel.from_pretrained(model, cfg.adapter).merge_and_unload()
    out = Path(cfg.out)
    merged.save_pretrained(out)
    processor.save_pretrained(out)
    fmt = read_answer_format(cfg.adapter)  # the adapter's trained answer format goes with the merged weights
    if fmt is not None:
        write_answer_format(out, fmt["decimals"])
    print(f"merged checkpoint written to {out}")
    return out


def task(cfg: DictConfig):
    from .pretrain import cmd_pretrain

    return {"train": cmd_train, "merge": cmd_merge, "pretrain": cmd_pretrain}[cfg.command](cfg)


COMMANDS = ("train", "merge", "pretrain")


def main() -> None:
    cmd, args = split_command(sys.argv, COMMANDS, "dbfly-train", default="train")
    run_hydra(task, args, "dbfly-train", [f"command={cmd}"], config_name="train_app")


if __name__ == "__main__":
    main()
