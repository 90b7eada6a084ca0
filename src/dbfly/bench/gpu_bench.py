"""GPU check of the paper's setting without weights: a randomly initialised model with the real
Qwen3-VL-8B configuration, bf16, LoRA as in training; one optimizer step at the paper's micro-batch
(batch 1; accumulation only repeats it) and one batched decision (generation), with step time and
peak GPU memory. The goal: training with the paper's batch fits the A100 40 GB the paper used.

Inputs are synthetic but shaped like a real sample: two views of ``image_size`` pixels (Qwen3-VL
patch 16, merge 2: (448/32)^2 = 196 visual tokens each), a prompt and an answer of the lengths the
real Qwen tokenizer gives our prompts (override with ``prompt_tokens`` / ``answer_tokens``)."""
from __future__ import annotations

import time

import torch

# Qwen3-VL-8B-Instruct's published architecture (8.77B parameters); no weights are needed.
QWEN3VL_8B = {
    "text_config": {"vocab_size": 151936, "hidden_size": 4096, "intermediate_size": 12288, "num_hidden_layers": 36,
                    "num_attention_heads": 32, "num_key_value_heads": 8, "head_dim": 128,
                    "max_position_embeddings": 262144, "rms_norm_eps": 1e-6, "tie_word_embeddings": False,
                    "rope_parameters": {"rope_type": "default", "rope_theta": 5_000_000.0,
                                        "mrope_interleaved": True, "mrope_section": [24, 20, 20]}},
    "vision_config": {"depth": 27, "hidden_size": 1152, "intermediate_size": 4304, "num_heads": 16,
                      "in_channels": 3, "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2,
                      "out_hidden_size": 4096, "num_position_embeddings": 2304, "deepstack_visual_indexes": [8, 16, 24]},
    "image_token_id": 151655, "video_token_id": 151656, "vision_start_token_id": 151652, "vision_end_token_id": 151653,
    "tie_word_embeddings": False,
}
TEXT_TOKEN_LIMIT = 151643  # ids from here on are Qwen's special tokens


def build_config(base: dict = QWEN3VL_8B, text: dict | None = None, vision: dict | None = None):
    from transformers import Qwen3VLConfig

    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    cfg["text_config"].update(text or {})
    cfg["vision_config"].update(vision or {})
    return Qwen3VLConfig(**cfg)


def synthetic_sample(config, image_size: int, prompt_tokens: int, answer_tokens: int, seed: int = 0) -> dict:
    """One training example shaped like ours: system text, two images, user text, answer."""
    v = config.vision_config
    if image_size % (v.patch_size * v.spatial_merge_size):
        raise ValueError(f"image_size {image_size} is not a multiple of patch x merge = {v.patch_size * v.spatial_merge_size}")
    g = torch.Generator().manual_seed(seed)
    side = image_size // v.patch_size
    visual = side * side // v.spatial_merge_size ** 2  # tokens per image after the merger
    vocab = min(TEXT_TOKEN_LIMIT, config.text_config.vocab_size - 16)
    text = lambda n: torch.randint(0, vocab, (n,), generator=g)  # noqa: E731
    head = prompt_tokens // 3
    image = torch.cat([torch.tensor([config.vision_start_token_id]), torch.full((visual,), config.image_token_id),
                       torch.tensor([config.vision_end_token_id])])
    parts = [text(head), image, image, text(prompt_tokens - head), text(answer_tokens)]
    ids = torch.cat(parts)
    types = (ids == config.image_token_id).long()
    labels = torch.full_like(ids, -100)
    labels[-answer_tokens:] = ids[-answer_tokens:]
    patch_dim = v.in_channels * v.temporal_patch_size * v.patch_size ** 2
    return {"input_ids": ids[None], "attention_mask": torch.ones_like(ids)[None], "mm_token_type_ids": types[None],
            "labels": labels[None], "pixel_values": torch.randn(2 * side * side, patch_dim, generator=g),
            "image_grid_thw": torch.tensor([[1, side, side]] * 2)}


def _to(batch: dict, device, dtype) -> dict:
    return {k: (v.to(device, dtype) if k == "pixel_values" else v.to(device)) for k, v in batch.items()}


def _sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def _peak_gb(device) -> float | None:
    return torch.cuda.max_memory_allocated() / 2 ** 30 if torch.device(device).type == "cuda" else None


def bench_gpu(device: str = "cuda", dtype: str = "bfloat16", image_size: int = 448, prompt_tokens: int = 360,
              answer_tokens: int = 160, decision_batch: int = 8, activation_checkpointing: bool = False,
              text: dict | None = None, vision: dict | None = None, lora: dict | None = None) -> dict:
    """Step time and peak memory of one LoRA step (batch 1) and one batched decision."""
    from transformers import Qwen3VLForConditionalGeneration

    from ..model.module import answer_loss, apply_finetuning

    if torch.device(device).type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("bench gpu: device cuda asked for but torch sees no GPU (CPU check: bench.gpu.device=cpu)")
    dt = getattr(torch, dtype)
    config = build_config(text=text, vision=vision)
    t0 = time.perf_counter()
    with torch.device(device):
        model = Qwen3VLForConditionalGeneration(config).to(dt)
    build_s = time.perf_counter() - t0
    n_params = sum(p.numel() for p in model.parameters())
    model = apply_finetuning(model, "lora", lora or {"r": 8, "alpha": 16, "dropout": 0.0})
    if activation_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
        model.enable_input_require_grads()
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    batch = _to(synthetic_sample(config, image_size, prompt_tokens, answer_tokens), device, dt)
    if torch.device(device).type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    model.train()
    steps = []
    for _ in range(2):  # the first step pays for kernel selection and allocator growth
        _sync(device)
        t0 = time.perf_counter()
        loss = answer_loss(model, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(device)
        steps.append(time.perf_counter() - t0)
    train_peak = _peak_gb(device)
    # one decision step of the policy: a left-padded batch of prompts (no answer), greedy generation
    model.eval()
    opt.zero_grad(set_to_none=True)
    del opt
    one = synthetic_sample(config, image_size, prompt_tokens, 1)
    one = {k: (v[:, :-1] if k in ("input_ids", "attention_mask", "mm_token_type_ids") else v)  # prompt only
           for k, v in one.items() if k != "labels"}
    gen = _to({k: torch.cat([v] * decision_batch) for k, v in one.items()}, device, dt)
    if torch.device(device).type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        _sync(device)
        t0 = time.perf_counter()
        out = model.generate(**gen, max_new_tokens=answer_tokens, min_new_tokens=answer_tokens, do_sample=False)
        _sync(device)
        decide_s = time.perf_counter() - t0
    new = int(out.shape[1] - gen["input_ids"].shape[1])
    seq = int(batch["input_ids"].shape[1])
    return {
        "device": torch.cuda.get_device_name() if torch.device(device).type == "cuda" else device, "dtype": dtype,
        "parameters": n_params, "trainable_parameters": trainable, "build_s": build_s,
        "sequence_tokens": seq, "visual_tokens_per_image": int((batch["input_ids"] == config.image_token_id).sum()) // 2,
        "train_step_s": steps[-1], "first_train_step_s": steps[0], "train_peak_gb": train_peak,
        "fits_40gb": None if train_peak is None else bool(train_peak < 40.0),
        "activation_checkpointing": activation_checkpointing,
        "decision_batch": decision_batch, "decision_s": decide_s, "decision_s_per_episode": decide_s / decision_batch,
        "new_tokens": new, "decision_peak_gb": _peak_gb(device), "loss": float(loss.detach()),
    }
