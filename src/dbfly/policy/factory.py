"""The policy of a config: a baseline (+ a stop rule), or the VLM policy of model=... and variant=..."""
from __future__ import annotations

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ..model.answer_format import check_answer_format
from ..model.factory import load, view_size
from ..variants import variant_from_config


def vlm_policy(cfg: DictConfig, model=None, processor=None, variant=None):
    """The VLM policy: model.path (+ policy.adapter), or the given (e.g. just trained) model."""
    from .vlm import VLMPolicy

    if model is None:
        trained = cfg.policy.get("adapter") or cfg.model.get("path")
        if trained:  # a fine-tuned model is decoded at the decimals it was trained to print
            check_answer_format(trained, int(cfg.decimals))
        model, processor = load(cfg, cfg.policy.get("adapter"))
    return VLMPolicy(model, processor, variant or variant_from_config(cfg.variant), image_size=view_size(cfg),
                     decoding=cfg.policy.decoding, max_new_tokens=int(cfg.policy.max_new_tokens),
                     decimals=int(cfg.decimals))


def build_policy(cfg: DictConfig):
    """policy=vlm: a model directory (+ adapter), the variant's prompts and stop; a baseline else
    (policy=random|fixed|expert|remote|openai), wrapped in the stop rule of stop=... if one is set."""
    if cfg.policy.name == "vlm":
        return vlm_policy(cfg)
    pol_cfg = OmegaConf.to_container(cfg.policy, resolve=True)
    pol_cfg.pop("name", None)
    policy = instantiate(pol_cfg)
    if cfg.get("stop") is not None:
        from .stopping import WithStop

        policy = WithStop(policy, instantiate(cfg.stop))
    return policy
