"""A convolutional patch stem for the tiny model: an option (``model.size.patch_stem=conv``), off by default.

Qwen3-VL embeds each 16 x 16 patch with one linear filter bank (a Conv3d whose kernel is the
patch). A patch token is then a linear function of all its pixels: a target of a few pixels is
diluted by the ground around it, and the ground of the procedural scenes varies more than the
target's share of the mean does (reports/benchmarks/issue12_learner.md, the vision probe on scene
backgrounds). A real VLM's encoder has learnt, from billions of images, features that survive
that dilution; the tiny model has minutes. The conv stem gives it the inductive bias instead
(as the convolutional stems of Xiao et al. 2021, "Early convolutions help transformers see better"):
inside each patch, colour detectors on 2 x 2 cells (two 1 x 1 convolutions), then the max and the
mean of each detector over the patch. The max keeps "a small blob of this colour is somewhere in
the patch" at full strength, whatever the rest of the patch is.

It departs from Qwen3-VL's architecture in the patch embedding only: same processor (the same
flattened patches in), same token count and everything after the embedding unchanged. A real
checkpoint never has it. It is saved as a ``Qwen3VLForConditionalGeneration`` config with
``vision_config.patch_stem = "conv"`` and loaded by :func:`model_class_for` (from
:func:`dbfly.model.loading.load_model_and_processor`), still with ``from_pretrained``.
"""
from __future__ import annotations

import torch
from torch import nn
from transformers import Qwen3VLForConditionalGeneration

__all__ = ["PATCH_STEMS", "ConvPatchStem", "Qwen3VLConvStemForConditionalGeneration", "patch_stem_of",
           "model_class_for"]

PATCH_STEMS = ("linear", "conv")


class ConvPatchStem(nn.Module):
    """(N, C*T*P*P) flattened patches -> (N, embed_dim) tokens, as Qwen3VLVisionPatchEmbed's contract.

    Inside each patch: 2 x 2 average pooling (a 3 px blob always covers one whole cell), a
    per-cell colour MLP (two 1 x 1 convolutions: a colour is an intersection of half-spaces,
    so two layers), then the max and the mean of each detector over the patch's cells."""

    def __init__(self, config) -> None:
        super().__init__()
        self.patch_size = int(config.patch_size)
        self.temporal_patch_size = int(config.temporal_patch_size)
        self.in_channels = int(config.in_channels)
        self.embed_dim = int(config.hidden_size)
        c_local, c_mix = (int(c) for c in config.stem_channels)
        self.local = nn.Linear(self.in_channels, c_local)  # 1 x 1 convolutions, as matmuls over the cells
        self.mix = nn.Linear(c_local, c_mix)
        self.proj = nn.Linear(2 * c_mix, self.embed_dim)  # [max, mean] of each detector over the patch

    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        p, c = self.patch_size, self.in_channels
        x = hidden_states.view(-1, c, self.temporal_patch_size, p // 2, 2, p // 2, 2).to(self.local.weight.dtype)
        x = x.mean(dim=(2, 4, 6))  # a still image is its temporal patch repeated; then 2 x 2 cells
        x = x.flatten(2).transpose(1, 2)  # (N, cells, C)
        h = nn.functional.gelu(self.mix(nn.functional.gelu(self.local(x))))
        return self.proj(torch.cat([h.amax(dim=1), h.mean(dim=1)], dim=1))


def patch_stem_of(config) -> str:
    """"linear" (Qwen3-VL's own) or "conv", from a Qwen3-VL config (its vision_config)."""
    vision = getattr(config, "vision_config", config)
    stem = getattr(vision, "patch_stem", "linear")
    if stem not in PATCH_STEMS:
        raise ValueError(f"vision_config.patch_stem {stem!r}: one of {PATCH_STEMS}")
    return stem


class Qwen3VLConvStemForConditionalGeneration(Qwen3VLForConditionalGeneration):
    """Qwen3-VL with :class:`ConvPatchStem` in place of the linear patch embedding."""

    def __init__(self, config) -> None:
        super().__init__(config)
        if patch_stem_of(config) != "conv":
            raise ValueError("Qwen3VLConvStemForConditionalGeneration needs vision_config.patch_stem='conv'")
        self.model.visual.patch_embed = ConvPatchStem(config.vision_config)


def model_class_for(config_dict: dict):
    """The class that loads a saved model directory's config.json, or None for the Auto classes."""
    stem = (config_dict.get("vision_config") or {}).get("patch_stem", "linear")
    if stem not in PATCH_STEMS:
        raise ValueError(f"config.json vision_config.patch_stem {stem!r}: one of {PATCH_STEMS}")
    return Qwen3VLConvStemForConditionalGeneration if stem == "conv" else None
