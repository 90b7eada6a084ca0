"""`dbfly-data`: generate the procedural benchmark, label statistics, contact sheets, export.

    dbfly-data generate benchmark=small data.root=DIR
    dbfly-data stats data.root=DIR [data.split=train|test,unobject|all] [variant=...] [deliberation=release]
    dbfly-data preview data.root=DIR [preview.split=test preview.episode=3]
    dbfly-data export format=llamafactory data.root=DIR variant=full
"""
from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..vocab import SPLITS, resolve_splits
from .common import install_renderer, log, run_dir, run_hydra, sampling_seed, split_command, write_json

COMMANDS = ("generate", "stats", "preview", "export")


def _on_command_line(key: str) -> bool:
    from hydra.core.hydra_config import HydraConfig

    return any(o.split("=", 1)[0].lstrip("+~") == key for o in HydraConfig.get().overrides.task)


def _stats_splits(cfg: DictConfig) -> list[str]:
    """data.split when given on the command line; else stats.splits (default: every split present).

    data.split always has a value (train), so only an explicit one can mean "these splits"."""
    if _on_command_line("data.split"):
        return resolve_splits(cfg.data.split)
    want = cfg.stats.splits
    if want == "present":
        return [s for s in SPLITS if (Path(cfg.data.root) / s).is_dir()]
    return resolve_splits(want)


def _load(cfg: DictConfig, split: str):
    from ..data.uav_vln_fov import load_episodes

    install_renderer(cfg)
    eps = load_episodes(cfg.data.root, split, skip_invalid=cfg.data.skip_invalid, meta_dir=cfg.data.meta_dir,
                        max_target_match_m=cfg.data.max_target_match_m)
    if eps.report.total_skipped or eps.report.warnings:
        log.warning("%s: %s", split, eps.report.summary())
    return eps


def cmd_generate(cfg: DictConfig) -> dict:
    from ..sim.benchmark import generate_benchmark

    summary = generate_benchmark(cfg.benchmark, cfg.data.root)
    write_json(run_dir() / "generate.json", summary)
    print(f"wrote {summary['episodes']} episodes to {cfg.data.root} in {summary['seconds']:.1f} s "
          f"({summary['disk_mb']:.1f} MB): " + ", ".join(f"{k}={v}" for k, v in summary["splits"].items()))
    return summary


def cmd_stats(cfg: DictConfig) -> dict:
    from ..data.stats import format_stats, split_stats
    from ..sim.scene_io import start_visibility
    from ..variants import variant_from_config

    variant = variant_from_config(cfg.variant)
    out = {"_config": {"variant": variant.name, "preset": cfg.deliberation.preset,
                       "overrides": OmegaConf.to_container(cfg.deliberation.overrides),
                       "sampling_seed": sampling_seed(cfg)}}
    splits = _stats_splits(cfg)
    if not splits:
        sys.exit(f"dbfly-data stats: no split directory under {cfg.data.root}")
    for split in splits:
        eps = _load(cfg, split)
        out[split] = split_stats(eps, variant, cfg.deliberation.preset, cfg.deliberation.overrides, seed=sampling_seed(cfg),
                                 visibility=start_visibility)
        out[split]["load_report"] = eps.report.as_dict()
    path = write_json(run_dir() / "label_stats.json", out)
    print(format_stats(out))
    print(f"label statistics written to {path}")
    return out


def cmd_preview(cfg: DictConfig) -> Path:
    from ..sim.preview import contact_sheet

    eps = _load(cfg, cfg.preview.split)
    sel = cfg.preview.episode
    matches = [e for e in eps if e.id == str(sel)] if not isinstance(sel, int) else eps[sel:sel + 1]
    if not matches:
        sys.exit(f"dbfly-data preview: no episode {sel!r} in split {cfg.preview.split} ({len(eps)} episodes)")
    path = contact_sheet(matches[0], run_dir() / f"preview_{matches[0].id}.png", frames=int(cfg.preview.frames))
    print(f"contact sheet written to {path}")
    return path


def cmd_export(cfg: DictConfig) -> dict:
    from ..data.export import FORMATS, export_llamafactory
    from ..data.samples import build_samples
    from ..variants import variant_from_config

    if cfg.format not in FORMATS:
        sys.exit(f"dbfly-data export: unknown format {cfg.format!r}; expected one of {FORMATS}")
    variant = variant_from_config(cfg.variant)
    split = cfg.data.split
    eps = _load(cfg, split)
    ss = build_samples(eps, variant, cfg.deliberation.preset, cfg.deliberation.overrides, seed=sampling_seed(cfg),
                       decimals=int(cfg.decimals))
    name = f"dbfly_{variant.name}_{split}"
    res = export_llamafactory(ss, eps, run_dir() / "llamafactory", name)
    res["sampling"] = ss.report()
    write_json(run_dir() / "export.json", res)
    print(f"exported {res['samples']} samples ({res['frames']} frames) to {res['file']}; "
          f"dataset_info.json entry {name!r}")
    return res


def task(cfg: DictConfig):
    handlers = {"generate": cmd_generate, "stats": cmd_stats, "preview": cmd_preview, "export": cmd_export}
    if cfg.command not in handlers:
        sys.exit(f"dbfly-data: give a command first: {', '.join(COMMANDS)}")
    return handlers[cfg.command](cfg)


def main() -> None:
    cmd, rest = split_command(sys.argv, COMMANDS, "dbfly-data")
    run_hydra(task, rest, "dbfly-data", [f"command={cmd}"] if cmd else [])


if __name__ == "__main__":
    main()
