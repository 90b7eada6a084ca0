"""The model of a config: its directory (a local checkpoint, or the tiny model built into the cache) and its loading."""
from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig


def model_path(cfg: DictConfig) -> Path:
    """The model directory: a local checkpoint, or the tiny model built once into the cache."""
    if cfg.model.path:
        return Path(cfg.model.path)
    if cfg.model.name != "tiny":
        raise ValueError(f"model={cfg.model.name} needs model.path=<local checkpoint directory> (nothing is downloaded)")
    from .tiny import ensure_tiny_model

    from omegaconf import OmegaConf

    size = OmegaConf.to_container(cfg.model.size, resolve=True) if cfg.model.get("size") else {}
    pre = cfg.model.get("pretrain")
    if pre is not None and pre.get("enabled", False):  # the pretrained base (grounding / VQA stage), built once
        import logging

        from .pretrain import ensure_pretrained_tiny

        settings = {k: v for k, v in OmegaConf.to_container(pre, resolve=True).items() if k != "enabled"}
        return ensure_pretrained_tiny(cfg.paths.cache_dir, int(cfg.model.image_size), {"seed": int(cfg.model.seed), **size},
                                      settings, log=logging.getLogger("dbfly.pretrain").info)
    return ensure_tiny_model(cfg.paths.cache_dir, seed=int(cfg.model.seed), image_size=view_size(cfg), **size)


def view_size(cfg: DictConfig) -> "int | None":
    """The model's input view size; None: the views go to the processor unresized (model=dbfly_release)."""
    return None if cfg.model.image_size is None else int(cfg.model.image_size)


def load(cfg: DictConfig, adapter: str | None = None):
    """(model, processor) from model.path (+ an optional LoRA adapter, not merged)."""
    from .loading import load_model_and_processor

    model, processor = load_model_and_processor(model_path(cfg), dtype=cfg.model.dtype, device=cfg.model.device)
    if adapter:
        from peft import PeftModel

        model = PeftModel.from_pretrained(model, adapter, is_trainable=False)
    return model, processor

