"""A tiny Qwen3-VL-architecture model, built locally (no downloads), for CPU tests and the demo.

:func:`build_tiny_model` writes a complete Hugging Face model directory (weights, config,
generation config, tokenizer, processor with chat template) that loads with the same
``from_pretrained`` code as a real Qwen3-VL checkpoint (:mod:`dbfly.model.loading`).
:func:`ensure_tiny_model` builds it once per setting hash into a cache directory.

What is in it
- Model: ``Qwen3VLForConditionalGeneration`` with a small ``Qwen3VLConfig`` (see
  :data:`TINY_DEFAULTS`; every key can be overridden through ``**size_overrides``).
  Random weights, deterministic given the seed (``torch.manual_seed`` before init).
  The text RoPE is Qwen3-VL's interleaved M-RoPE: ``mrope_section`` must sum to
  ``head_dim // 2`` (checked here).
- Tokenizer: a byte-level BPE trained with the ``tokenizers`` library on the project's
  own prompts and answers (every variant's system/user prompts over the 4 priors, the 4
  corridor states and templated instructions, plus many serialized answers with random
  fields and waypoints, 4 decimals), followed by Qwen's 14 special tokens in Qwen's order.
  Pre-tokenization is Qwen2's regex with one change: a number with its sign and decimals
  ("-0.0645", optionally after one space) is a single pre-token, so BPE can learn compact
  number pieces (Qwen itself splits digits one by one). It is saved as a plain
  ``TokenizersBackend`` (= ``PreTrainedTokenizerFast``) so that ``tokenizer.json`` loads
  verbatim: transformers 5's ``Qwen2Tokenizer`` would rebuild the pre-tokenizer with
  Qwen's digit-splitting regex and silently change the tokenization.
- Processor: ``Qwen3VLProcessor`` = Qwen2-VL image processor (patch 16 as Qwen3-VL, or
  the ``patch_size`` setting; temporal patch 2, merge 2, mean/std 0.5 as Qwen3-VL) with
  min_pixels = max_pixels = image_size**2, so a square image of any size becomes
  image_size x image_size: (image_size/(2*patch))**2 visual tokens (4 for 64 at patch 16);
  a Qwen3-VL video processor with the same patch settings (the
  processor's constructor takes one); the Qwen3-VL chat template (:data:`CHAT_TEMPLATE`).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .tiny_tokenizer import (CHAT_TEMPLATE, PHRASE_REGEX, PRETOKENIZE_REGEX, PRETOKENIZERS, QWEN_SPECIAL_TOKENS,
                             build_corpus, build_tokenizer)

__all__ = [
    "TINY_DEFAULTS", "QWEN_SPECIAL_TOKENS", "CHAT_TEMPLATE", "PRETOKENIZE_REGEX", "PHRASE_REGEX", "STAMP_FILE",
    "tiny_settings", "tiny_hash", "build_corpus", "build_tokenizer", "build_processor",
    "build_config", "build_tiny_model", "ensure_tiny_model", "read_stamp",
]

FORMAT_VERSION = 1  # bump when the builder changes what it writes
STAMP_FILE = "dbfly_tiny.json"

TINY_DEFAULTS: dict[str, Any] = {
    # tokenizer: total size including the 14 special tokens
    "vocab_size": 3072,  # with the pretraining texts in the corpus, 2048 merges left the prompt at ~90 tokens (3072: ~40)
    "corpus_answers": 3000,
    "pretokenize": "phrases",  # phrases: merges may span words (short fixed prompts) | words: Qwen's regex
    # text model
    "hidden_size": 64,
    "num_hidden_layers": 2,
    "num_attention_heads": 4,
    "num_key_value_heads": 2,
    "head_dim": 16,
    "intermediate_size": 192,
    "rope_theta": 5_000_000.0,
    "mrope_section": [4, 2, 2],  # sums to head_dim // 2
    "max_position_embeddings": 4096,
    # vision model
    "patch_size": 16,  # Qwen3-VL's; 8 gives 4x the visual tokens (a 128 px view: 64 instead of 16)
    "vision_depth": 2,
    "vision_hidden_size": 32,
    "vision_num_heads": 2,
    "vision_intermediate_size": 64,
    "deepstack_visual_indexes": [0, 1],  # vision layers < depth, count <= text layers
    "num_position_embeddings": 64,  # learned 8x8 position grid (interpolated per image)
    # patch embedding init: "lowpass" (mixes of the patch's mean colour, plus a small random
    # part) or "random" (HF's). Random filters see mostly ground texture: a 10 px red
    # square is then not learnt in 400 steps, with lowpass it is (reports/benchmarks/issue12_learner.md).
    "patch_init": "lowpass",
    "patch_init_residual": 0.1,  # weight of the random filters kept beside the low-pass ones
    # patch embedding: "linear" (Qwen3-VL's) or "conv" (dbfly.model.patch_stem: local colour detectors
    # max-pooled over each patch; departs from the architecture there only). conv takes patch_init=random.
    "patch_stem": "linear",
    "stem_channels": [16, 32],  # conv stem: widths of its two 1x1 layers
}
# Settings added after bases were cached: left out of the hash at these values, so those bases keep theirs.
HASH_NEUTRAL: dict[str, Any] = {"patch_stem": "linear", "stem_channels": [16, 32]}

# ----------------------------------------------------------------------------- settings


def tiny_settings(seed: int = 0, image_size: int = 64, **size_overrides) -> dict:
    """The full settings dict (defaults + overrides, validated)."""
    unknown = sorted(set(size_overrides) - set(TINY_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown tiny-model settings {unknown}; known: {sorted(TINY_DEFAULTS)}")
    s = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in TINY_DEFAULTS.items()}
    s.update({k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in size_overrides.items()})
    s["seed"] = int(seed)
    s["image_size"] = int(image_size)
    if s["patch_size"] not in (8, 16):
        raise ValueError(f"patch_size must be 8 or 16, got {s['patch_size']!r}")
    if s["image_size"] <= 0 or s["image_size"] % 32:
        raise ValueError(f"image_size must be a positive multiple of 32 (patch 16 x merge 2), got {image_size}")
    if sum(s["mrope_section"]) != s["head_dim"] // 2 or len(s["mrope_section"]) != 3:
        raise ValueError(f"mrope_section {s['mrope_section']} must be 3 ints summing to head_dim//2 = {s['head_dim'] // 2}")
    # interleaved M-RoPE: H takes frequencies 1,4,7,.. and W 2,5,8,.. (section[k] of each) of head_dim//2
    n_freq, (_, sec_h, sec_w) = s["head_dim"] // 2, s["mrope_section"]
    if 3 * sec_h - 2 >= n_freq or 3 * sec_w - 1 >= n_freq:
        raise ValueError(f"mrope_section {s['mrope_section']}: H/W sections too large for head_dim {s['head_dim']} "
                         f"(interleaved layout needs 3*h-2 < {n_freq} and 3*w-1 < {n_freq})")
    if s["num_attention_heads"] % s["num_key_value_heads"]:
        raise ValueError("num_attention_heads must be a multiple of num_key_value_heads")
    if s["vision_hidden_size"] % s["vision_num_heads"] or (s["vision_hidden_size"] // s["vision_num_heads"]) % 4:
        raise ValueError("vision head dim (vision_hidden_size / vision_num_heads) must be a multiple of 4 (axial 2D RoPE)")
    ds = s["deepstack_visual_indexes"]
    if any(not 0 <= i < s["vision_depth"] for i in ds) or len(ds) > s["num_hidden_layers"]:
        raise ValueError(f"deepstack_visual_indexes {ds}: each < vision_depth={s['vision_depth']}, "
                         f"at most num_hidden_layers={s['num_hidden_layers']} of them")
    if int(round(s["num_position_embeddings"] ** 0.5)) ** 2 != s["num_position_embeddings"]:
        raise ValueError("num_position_embeddings must be a square")
    if s["patch_init"] not in ("lowpass", "random"):
        raise ValueError(f"patch_init must be 'lowpass' or 'random', got {s['patch_init']!r}")
    if s["patch_stem"] not in ("linear", "conv"):
        raise ValueError(f"patch_stem must be 'linear' or 'conv', got {s['patch_stem']!r}")
    if s["patch_stem"] == "conv" and s["patch_init"] != "random":
        raise ValueError("patch_stem='conv' has no low-pass init: set patch_init='random' with it "
                         f"(got patch_init={s['patch_init']!r})")
    if len(s["stem_channels"]) != 2 or any(int(c) < 1 for c in s["stem_channels"]):
        raise ValueError(f"stem_channels must be 2 positive ints (the widths of the two 1x1 layers), got {s['stem_channels']!r}")
    if s["pretokenize"] not in PRETOKENIZERS:
        raise ValueError(f"pretokenize must be one of {sorted(PRETOKENIZERS)}, got {s['pretokenize']!r}")
    if s["vocab_size"] < 256 + len(QWEN_SPECIAL_TOKENS) + 64:
        raise ValueError(f"vocab_size {s['vocab_size']} too small")
    return s


def _versions() -> dict:
    import tokenizers
    import torch
    import transformers

    return {"transformers": transformers.__version__, "tokenizers": tokenizers.__version__,
            "torch": torch.__version__.split("+")[0]}


def tiny_hash(settings: dict, corpus_sha: "str | None" = None) -> str:
    """12-hex hash of the settings, the builder version, the library versions and the corpus."""
    if corpus_sha is None:
        corpus_sha = _corpus_sha(build_corpus(settings["seed"], settings["corpus_answers"]))
    if settings.get("patch_stem", "linear") == "linear":
        settings = {k: v for k, v in settings.items() if not (k in HASH_NEUTRAL and v == HASH_NEUTRAL[k])}
    payload = {"settings": settings, "format": FORMAT_VERSION, "versions": _versions(), "corpus": corpus_sha}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


def _corpus_sha(corpus: list[str]) -> str:
    h = hashlib.sha256()
    for t in corpus:
        h.update(t.encode())
        h.update(b"\x00")
    return h.hexdigest()


# ----------------------------------------------------------------------------- processor


def build_processor(tokenizer, settings: dict):
    from transformers import Qwen2VLImageProcessor, Qwen3VLProcessor, Qwen3VLVideoProcessor

    pixels = settings["image_size"] ** 2
    common = dict(patch_size=int(settings["patch_size"]), temporal_patch_size=2, merge_size=2,
                  image_mean=[0.5, 0.5, 0.5], image_std=[0.5, 0.5, 0.5])
    image_processor = Qwen2VLImageProcessor(size={"shortest_edge": pixels, "longest_edge": pixels}, **common)
    video_processor = Qwen3VLVideoProcessor(size={"shortest_edge": pixels, "longest_edge": 4 * pixels}, **common)
    return Qwen3VLProcessor(image_processor=image_processor, tokenizer=tokenizer,
                            video_processor=video_processor, chat_template=CHAT_TEMPLATE)


# ----------------------------------------------------------------------------- model


def build_config(settings: dict, tokenizer):
    from transformers import Qwen3VLConfig

    tid = tokenizer.convert_tokens_to_ids
    s = settings
    return Qwen3VLConfig(
        text_config=dict(
            vocab_size=len(tokenizer), hidden_size=s["hidden_size"], intermediate_size=s["intermediate_size"],
            num_hidden_layers=s["num_hidden_layers"], num_attention_heads=s["num_attention_heads"],
            num_key_value_heads=s["num_key_value_heads"], head_dim=s["head_dim"],
            max_position_embeddings=s["max_position_embeddings"],
            rope_parameters={"rope_type": "default", "rope_theta": float(s["rope_theta"]),
                             "mrope_section": list(s["mrope_section"]), "mrope_interleaved": True},
            bos_token_id=tid("<|endoftext|>"), eos_token_id=tid("<|im_end|>"),
            dtype="float32",
        ),
        vision_config=dict(
            depth=s["vision_depth"], hidden_size=s["vision_hidden_size"], num_heads=s["vision_num_heads"],
            intermediate_size=s["vision_intermediate_size"], out_hidden_size=s["hidden_size"],
            patch_size=int(s["patch_size"]), temporal_patch_size=2, spatial_merge_size=2,
            deepstack_visual_indexes=list(s["deepstack_visual_indexes"]),
            num_position_embeddings=s["num_position_embeddings"],
            **({"patch_stem": "conv", "stem_channels": [int(c) for c in s["stem_channels"]]}
               if s["patch_stem"] == "conv" else {}),
        ),
        image_token_id=tid("<|image_pad|>"), video_token_id=tid("<|video_pad|>"),
        vision_start_token_id=tid("<|vision_start|>"), vision_end_token_id=tid("<|vision_end|>"),
        tie_word_embeddings=True,
        dtype="float32",
    )


def lowpass_patch_init(weight, residual: float = 0.1) -> None:
    """Colour-mean patch filters, the low-frequency filters a trained vision encoder's first
    layer is dominated by: each output channel is a random mix of the patch's mean colour
    channels (unit-order features for a uniform patch), plus `residual` x the random init.
    Why: with random filters a patch token is dominated by ground texture, and colour (what
    names the target) is learnt slowly."""
    import torch

    n = weight.shape[2] * weight.shape[3] * weight.shape[4]
    with torch.no_grad():
        mix = torch.randn(weight.shape[0], weight.shape[1])
        weight.copy_(mix[:, :, None, None, None].expand_as(weight) * (4.0 / n) + residual * weight)


def build_tiny_model(out_dir: "str | os.PathLike", seed: int = 0, image_size: int = 64, **size_overrides) -> Path:
    """Build the tiny model, tokenizer and processor and save them into `out_dir`.

    Writes the usual Hugging Face files plus ``dbfly_tiny.json`` (settings, hash,
    library versions, parameter count). Deterministic: same arguments -> identical
    weights and tokenizer files. Returns `out_dir` as a Path.
    """
    import torch
    from transformers import GenerationConfig, Qwen3VLForConditionalGeneration

    settings = tiny_settings(seed, image_size, **size_overrides)
    corpus = build_corpus(settings["seed"], settings["corpus_answers"])
    digest = tiny_hash(settings, _corpus_sha(corpus))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    tokenizer = build_tokenizer(settings, corpus)
    processor = build_processor(tokenizer, settings)
    config = build_config(settings, tokenizer)

    tid = tokenizer.convert_tokens_to_ids
    with torch.random.fork_rng(devices=[]):  # leave the caller's global RNG state alone
        torch.manual_seed(settings["seed"])
        if settings["patch_stem"] == "conv":
            from .patch_stem import Qwen3VLConvStemForConditionalGeneration

            model = Qwen3VLConvStemForConditionalGeneration(config)
        else:
            model = Qwen3VLForConditionalGeneration(config)
        if settings["patch_init"] == "lowpass":
            lowpass_patch_init(model.model.visual.patch_embed.proj.weight, float(settings["patch_init_residual"]))
    model = model.to(torch.float32).eval()
    model.generation_config = GenerationConfig(
        bos_token_id=tid("<|endoftext|>"), eos_token_id=[tid("<|im_end|>"), tid("<|endoftext|>")],
        pad_token_id=tid("<|endoftext|>"), do_sample=False,
    )
    model.save_pretrained(out)
    processor.save_pretrained(out)
    n_params = sum(p.numel() for p in model.parameters())
    stamp = {"hash": digest, "settings": settings, "format": FORMAT_VERSION, "versions": _versions(),
             "n_parameters": int(n_params), "tokenizer_vocab_size": len(tokenizer),
             "visual_tokens_per_image": (settings["image_size"] // (2 * settings["patch_size"])) ** 2}
    (out / STAMP_FILE).write_text(json.dumps(stamp, indent=2, sort_keys=True) + "\n")
    return out


def read_stamp(path: "str | os.PathLike") -> "dict | None":
    p = Path(path) / STAMP_FILE
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def ensure_tiny_model(cache_dir: "str | os.PathLike", seed: int = 0, image_size: int = 64, **kw) -> Path:
    """``<cache_dir>/tiny-qwen3vl-<hash>``, built once (into a temp dir, then renamed) and reused."""
    settings = tiny_settings(seed, image_size, **kw)
    digest = tiny_hash(settings)
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    final = cache / f"tiny-qwen3vl-{digest}"
    stamp = read_stamp(final)
    if stamp is not None and stamp.get("hash") == digest:
        return final
    tmp = Path(tempfile.mkdtemp(prefix=f".tiny-qwen3vl-{digest}-", dir=cache))
    try:
        build_tiny_model(tmp, seed=seed, image_size=image_size, **kw)
        os.chmod(tmp, 0o755)  # mkdtemp makes it private
        if final.exists():  # a broken or partial directory (no valid stamp): replace it
            stamp = read_stamp(final)
            if stamp is not None and stamp.get("hash") == digest:  # another process won the race
                return final
            shutil.rmtree(final, ignore_errors=True)
        try:
            os.rename(tmp, final)
        except OSError:
            stamp = read_stamp(final)
            if stamp is None or stamp.get("hash") != digest:
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final
