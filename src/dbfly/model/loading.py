"""Loading a vision-language model and its processor from a local directory, and view resizing.

One code path for the tiny model (:mod:`dbfly.model.tiny`) and a real Qwen3-VL-8B /
Qwen2.5-VL-7B checkpoint directory: ``AutoModelForImageTextToText.from_pretrained`` and
``AutoProcessor.from_pretrained``, both with ``local_files_only=True`` (nothing is ever
downloaded). The tiny model's option ``patch_stem=conv`` loads with the class of
:mod:`dbfly.model.patch_stem`, still through ``from_pretrained``.

Visual tokens per image: Qwen2.5-VL and Qwen3-VL merge 2x2 patches into one token, so an
image of S x S pixels gives (S / (patch * 2))**2 tokens: (S/32)**2 for Qwen3-VL (patch 16,
e.g. 448 -> 196, 64 -> 4) and (S/28)**2 for Qwen2.5-VL (patch 14, e.g. 448 -> 256).
:func:`resize_views` fixes S (a multiple of 32) before the processor so the count is fixed;
the processor may still resize if S**2 is outside its [min_pixels, max_pixels] (Qwen3-VL's
released processor has min_pixels = 65536, i.e. S >= 256; Qwen2.5-VL's factor is 28, so use
an S that is a multiple of 28 too, e.g. 448, to avoid its rounding);
:func:`visual_tokens_per_image` asks the processor itself.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["DTYPES", "resolve_dtype", "load_model_and_processor", "load_processor", "resize_views",
           "visual_tokens_per_image", "ModelDirError"]


class ModelDirError(FileNotFoundError):
    """The model path is missing or is not a Hugging Face model directory."""


DTYPES = {
    "bf16": "bfloat16", "bfloat16": "bfloat16",
    "fp16": "float16", "float16": "float16", "half": "float16",
    "fp32": "float32", "float32": "float32", "float": "float32",
    "auto": "auto",
}


def resolve_dtype(dtype: Any):
    """"bf16"/"bfloat16", "fp16"/"float16", "fp32"/"float32", "auto" or a torch.dtype -> torch.dtype or "auto"."""
    import torch

    if isinstance(dtype, torch.dtype):
        return dtype
    key = str(dtype).lower().removeprefix("torch.")
    if key not in DTYPES:
        raise ValueError(f"unknown dtype {dtype!r}; use one of {sorted(DTYPES)} or a torch.dtype")
    name = DTYPES[key]
    return name if name == "auto" else getattr(torch, name)


def _check_model_dir(path: "str | os.PathLike", need_weights: bool) -> Path:
    p = Path(path).expanduser()
    if not p.exists():
        raise ModelDirError(f"model directory {str(p)!r} does not exist (models load from local directories only; "
                            f"build the tiny one with dbfly.model.tiny.ensure_tiny_model or point to a checkpoint)")
    if not p.is_dir():
        raise ModelDirError(f"model path {str(p)!r} is not a directory")
    if not (p / "config.json").is_file():
        raise ModelDirError(f"{str(p)!r} is not a Hugging Face model directory: no config.json")
    if need_weights and not any(p.glob("*.safetensors")) and not any(p.glob("*.bin")) \
            and not (p / "model.safetensors.index.json").is_file():
        raise ModelDirError(f"{str(p)!r} has no model weights (*.safetensors / *.bin)")
    return p


def load_processor(path: "str | os.PathLike"):
    """``AutoProcessor.from_pretrained(path, local_files_only=True)`` with a clear error."""
    from transformers import AutoProcessor

    p = _check_model_dir(path, need_weights=False)
    try:
        return AutoProcessor.from_pretrained(str(p), local_files_only=True)
    except (OSError, ValueError) as e:
        raise ModelDirError(f"cannot load a processor from {str(p)!r}: {e}") from e


def load_model_and_processor(path: "str | os.PathLike", dtype: Any = "float32", device: Any = "cpu",
                             attn_implementation: "str | None" = None):
    """(model, processor) from a local model directory; the model in eval mode on `device`.

    `dtype`: "bf16"/"bfloat16", "fp16"/"float16", "fp32"/"float32", "auto" (the checkpoint's
    dtype) or a torch.dtype. `attn_implementation`: None (transformers' default, sdpa when
    available), "eager", "sdpa", "flash_attention_2", ...
    """
    from transformers import AutoModelForImageTextToText

    p = _check_model_dir(path, need_weights=True)
    from .patch_stem import model_class_for

    try:
        cls = model_class_for(json.loads((p / "config.json").read_text())) or AutoModelForImageTextToText
    except ValueError as e:  # unreadable JSON or an unknown patch stem
        raise ModelDirError(f"{str(p / 'config.json')!r}: {e}") from e
    kwargs: dict[str, Any] = {"local_files_only": True, "dtype": resolve_dtype(dtype)}
    if attn_implementation is not None:
        kwargs["attn_implementation"] = attn_implementation
    try:
        model = cls.from_pretrained(str(p), **kwargs)
    except (OSError, ValueError) as e:
        raise ModelDirError(f"cannot load an image-text-to-text model from {str(p)!r}: {e}") from e
    processor = load_processor(p)
    model = model.to(device).eval()
    return model, processor


def resize_views(images: Sequence[np.ndarray], size: "int | None") -> list[np.ndarray]:
    """Resize RGB uint8 arrays (H, W, 3) to `size` x `size` with PIL bicubic; `size` None hands
    them on unresized (contiguous copies; the processor's own resize only, as released).

    `size` must be a positive multiple of 32 (patch 16 x merge 2): each view then gives
    (size/32)**2 visual tokens with Qwen3-VL (448 -> 196; 64 -> 4 for the tiny model).
    Images already at the size are returned as (contiguous) copies without resampling.
    """
    from PIL import Image

    if size is None:
        return [np.ascontiguousarray(im).copy() for im in images]
    if not isinstance(size, (int, np.integer)) or isinstance(size, bool) or size <= 0 or size % 32:
        raise ValueError(f"view size must be a positive multiple of 32 (patch 16 x merge 2), got {size!r}")
    size = int(size)
    out = []
    for i, im in enumerate(images):
        a = np.asarray(im)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ValueError(f"image {i}: expected an RGB uint8 array (H, W, 3), got {a.dtype} {a.shape}")
        if a.shape[:2] == (size, size):
            out.append(np.ascontiguousarray(a).copy())
            continue
        out.append(np.asarray(Image.fromarray(np.ascontiguousarray(a)).resize((size, size), Image.Resampling.BICUBIC)))
    return out


def visual_tokens_per_image(processor, height: int, width: "int | None" = None) -> int:
    """Visual tokens the processor will give an image of this size (after its own resizing)."""
    width = height if width is None else width
    ip = processor.image_processor
    merge = getattr(ip, "merge_size", 2)
    return int(ip.get_number_of_image_patches(int(height), int(width), {})) // (merge * merge)
