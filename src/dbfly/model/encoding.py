"""Encoding one example into model inputs, and the batch collator: one code path for training
and for the VLM policy.

:func:`encode_example` renders the chat messages of :func:`dbfly.prompting.build_messages`
with the processor's chat template and runs the processor on the text and the two views.
For training the labels supervise only the answer (paper eq. 13): every prompt token (the
system and user turns, the visual tokens and the ``<|im_start|>assistant\\n`` header) is
-100; the answer tokens and the closing ``<|im_end|>`` are kept; whatever the template emits
after that ``<|im_end|>`` (Qwen's newline) is -100.

transformers 5 notes: Qwen2.5-VL / Qwen3-VL need ``mm_token_type_ids`` (0 text, 1 image, 2
video) next to ``input_ids`` to build the 3-D M-RoPE positions; the processor returns it
with ``return_mm_token_type_ids=True`` and :class:`Collator` pads it with 0.
"""
from __future__ import annotations

from typing import Any, Sequence

import torch

__all__ = ["IGNORE_INDEX", "PAD_VALUES", "WAYPOINTS_KEY", "encode_example", "image_inputs", "model_inputs", "Collator",
           "count_images"]

IGNORE_INDEX = -100
# padding value per padded key (pad_token_id for input_ids is the collator's)
PAD_VALUES = {"attention_mask": 0, "labels": IGNORE_INDEX, "mm_token_type_ids": 0, "decision_mask": 0}
_SEQ_KEYS = ("input_ids", "attention_mask", "mm_token_type_ids", "labels", "decision_mask")
_LOSS_KEYS = ("labels", "decision_mask", "token_labels", "target_dist")  # training targets, never model inputs
WAYPOINTS_KEY = '"waypoints_body"'  # the answer's decision part is everything before this key
_CAT_KEYS = ("pixel_values", "image_grid_thw", "pixel_values_videos", "video_grid_thw")


def _is_image_entry(c: Any) -> bool:
    return isinstance(c, dict) and (c.get("type") == "image" or "image" in c or "image_url" in c)


def count_images(messages: Sequence[dict]) -> int:
    """Number of image entries in the messages (as the Qwen chat templates count them)."""
    n = 0
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            n += sum(1 for c in content if _is_image_entry(c))
    return n


def _images_from_messages(messages: Sequence[dict]) -> list:
    out = []
    for m in messages:
        content = m.get("content")
        if isinstance(content, list):
            out += [c["image"] for c in content if _is_image_entry(c) and c.get("image") is not None]
    return out


def _template_owner(processor):
    if getattr(processor, "chat_template", None):
        return processor
    tok = getattr(processor, "tokenizer", processor)
    if getattr(tok, "chat_template", None):
        return tok
    raise ValueError("the processor has no chat template (chat_template.jinja missing from the model directory?)")


def _render(processor, messages: Sequence[dict], add_generation_prompt: bool) -> str:
    # strip the pixel data from the entries: the template only needs their type
    clean = [{**m, "content": [({"type": "image"} if _is_image_entry(c) else c) for c in m["content"]]}
             if isinstance(m.get("content"), list) else dict(m) for m in messages]
    return _template_owner(processor).apply_chat_template(
        clean, tokenize=False, add_generation_prompt=add_generation_prompt)


def encode_example(processor, messages: Sequence[dict], images: "Sequence[Any] | None", *, train: bool,
                   max_length: "int | None" = None) -> dict:
    """Model inputs for one example, each a tensor without the batch dimension.

    `messages`: :func:`dbfly.prompting.build_messages` output; with the assistant answer
    (``answer=...``) when `train`, without it otherwise (the generation prompt
    ``<|im_start|>assistant\\n`` is then appended). `images`: the views (RGB uint8 arrays
    or PIL images, already resized, see :func:`dbfly.model.loading.resize_views`), one per
    image entry in order; None takes them from the entries' "image" keys.

    Returns ``input_ids`` (L,), ``attention_mask`` (L,), ``mm_token_type_ids`` (L,),
    ``pixel_values`` (patches, C*T*P*P), ``image_grid_thw`` (n_images, 3) and, when `train`,
    ``labels`` (L,) (-100 except the answer tokens and the closing ``<|im_end|>``) and
    ``decision_mask`` (L,) (1 on the supervised tokens of the answer's decision part, the
    fields before ``"waypoints_body"``; 0 elsewhere), which the optional decision weight of
    :func:`dbfly.model.module.answer_loss` uses.

    `max_length`: a ValueError (naming the lengths) if the prompt alone, or when `train` the
    prompt plus the answer, is longer; nothing is ever truncated.
    """
    messages = list(messages)
    if not messages:
        raise ValueError("no messages")
    has_answer = messages[-1].get("role") == "assistant"
    if train and not has_answer:
        raise ValueError("train=True needs the assistant answer as the last message (build_messages(..., answer=...))")
    if not train and has_answer:
        raise ValueError("train=False (generation) takes the messages without the assistant answer")
    if images is None:
        images = _images_from_messages(messages)
    images = list(images)
    n_entries = count_images(messages)
    if len(images) != n_entries:
        raise ValueError(f"the messages have {n_entries} image entries but {len(images)} images were given")

    prompt_msgs = messages[:-1] if train else messages
    prompt_text = _render(processor, prompt_msgs, add_generation_prompt=True)
    if train:
        text = _render(processor, messages, add_generation_prompt=False)
        if not text.startswith(prompt_text):
            raise ValueError("the chat template renders the conversation with the answer differently from the "
                             "generation prompt; cannot separate prompt and answer tokens:\n"
                             f"prompt ends {prompt_text[-80:]!r}\nfull at that point {text[len(prompt_text) - 80:len(prompt_text) + 20]!r}")
    else:
        text = prompt_text

    enc = processor(text=[text], images=images if images else None, return_tensors="pt",
                    return_mm_token_type_ids=True)
    input_ids = enc["input_ids"][0]
    out = {
        "input_ids": input_ids,
        "attention_mask": enc["attention_mask"][0],
        "mm_token_type_ids": enc["mm_token_type_ids"][0] if "mm_token_type_ids" in enc
        else torch.zeros_like(input_ids),
    }
    for k in ("pixel_values", "image_grid_thw"):
        if k in enc:
            out[k] = enc[k]
    L = int(input_ids.shape[0])

    if not train:
        if max_length is not None and L > max_length:
            raise ValueError(f"prompt is {L} tokens, longer than max_length={max_length}")
        return out

    # the answer part (answer + "<|im_end|>" + whatever the template adds) has no images:
    # the tokenizer alone gives its ids, which must end the full sequence
    tok = getattr(processor, "tokenizer", processor)
    suffix = text[len(prompt_text):]
    suffix_enc = tok(suffix, add_special_tokens=False, return_offsets_mapping=True)
    suffix_ids = suffix_enc["input_ids"]
    n_suffix = len(suffix_ids)
    n_prompt = L - n_suffix
    if n_suffix == 0 or n_prompt <= 0 or input_ids[n_prompt:].tolist() != list(suffix_ids):
        raise ValueError("the answer does not tokenize the same inside the conversation as alone "
                         "(prompt/answer token boundary is not clean); cannot build the labels")
    end_id = tok.convert_tokens_to_ids("<|im_end|>")
    ends = [i for i, t in enumerate(suffix_ids) if t == end_id]
    if not ends:
        raise ValueError("the rendered answer has no closing <|im_end|> token")
    n_sup = ends[-1] + 1  # answer tokens + <|im_end|>; the template's trailing newline is not supervised
    if max_length is not None and n_prompt > max_length:
        raise ValueError(f"prompt is {n_prompt} tokens, longer than max_length={max_length} "
                         f"(answer {n_sup} tokens; truncation is not allowed)")
    if max_length is not None and L > max_length:
        raise ValueError(f"prompt ({n_prompt} tokens) + answer ({n_suffix} tokens) = {L} tokens, longer than "
                         f"max_length={max_length}; truncating the answer is not allowed")
    labels = torch.full_like(input_ids, IGNORE_INDEX)
    labels[n_prompt:n_prompt + n_sup] = input_ids[n_prompt:n_prompt + n_sup]
    out["labels"] = labels
    cut = suffix.find(WAYPOINTS_KEY)  # -1 (no waypoints): the whole answer is the decision part
    cut = len(suffix) if cut < 0 else cut
    decision = torch.zeros_like(input_ids)
    decision[n_prompt:n_prompt + n_sup] = torch.tensor([int(a < cut) for a, _ in suffix_enc["offset_mapping"][:n_sup]])
    out["decision_mask"] = decision
    return out


def model_inputs(batch: dict) -> dict:
    """The batch without its training targets (labels, decision mask): what the model takes."""
    return {k: v for k, v in batch.items() if k not in _LOSS_KEYS}


def image_inputs(processor, images: Sequence[Any], expect_grid: "torch.Tensor | None" = None) -> dict:
    """``pixel_values`` and ``image_grid_thw`` of the views alone: the processor's image step,
    the same tensors :func:`encode_example` returns for them. `expect_grid`: the grid a cached
    text encoding was built for (a ValueError if the views now give another)."""
    out = processor.image_processor(images=list(images), return_tensors="pt")
    grid = out["image_grid_thw"]
    if expect_grid is not None and not torch.equal(grid, expect_grid):
        raise ValueError(f"the views give image grids {grid.tolist()}, the cached encoding has {expect_grid.tolist()}")
    return {"pixel_values": out["pixel_values"], "image_grid_thw": grid}


class Collator:
    """Pads the per-example sequences to the batch maximum and concatenates the vision inputs.

    input_ids -> `pad_token_id`, attention_mask -> 0, labels -> -100, mm_token_type_ids -> 0,
    on the right (training) or on the left (``padding_side="left"``, for ``model.generate``).
    pixel_values / image_grid_thw (and video inputs, if any) are concatenated along dim 0 in
    example order, which is the order the model consumes them. The result goes straight
    into ``model(**batch)`` / ``model.generate(**batch)``.
    """

    def __init__(self, pad_token_id: int, padding_side: str = "right"):
        if padding_side not in ("right", "left"):
            raise ValueError(f"padding_side must be 'right' or 'left', got {padding_side!r}")
        if pad_token_id is None:
            raise ValueError("pad_token_id is required")
        self.pad_token_id = int(pad_token_id)
        self.padding_side = padding_side

    def _pad(self, seqs: list[torch.Tensor], value: int) -> torch.Tensor:
        n = max(int(s.shape[0]) for s in seqs)
        out = torch.full((len(seqs), n), value, dtype=seqs[0].dtype)
        for i, s in enumerate(seqs):
            if self.padding_side == "right":
                out[i, :s.shape[0]] = s
            else:
                out[i, n - s.shape[0]:] = s
        return out

    def __call__(self, examples: Sequence[dict]) -> dict:
        examples = list(examples)
        if not examples:
            raise ValueError("empty batch")
        keys = set(examples[0])
        for i, ex in enumerate(examples[1:], start=1):
            if set(ex) != keys:
                raise ValueError(f"example {i} has keys {sorted(ex)}, example 0 has {sorted(keys)}")
        unknown = keys - set(_SEQ_KEYS) - set(_CAT_KEYS)
        if unknown:
            raise ValueError(f"unknown example keys {sorted(unknown)}")
        batch: dict[str, torch.Tensor] = {}
        for k in _SEQ_KEYS:
            if k in keys:
                batch[k] = self._pad([ex[k] for ex in examples], self.pad_token_id if k == "input_ids" else PAD_VALUES[k])
        for k in _CAT_KEYS:
            if k in keys:
                batch[k] = torch.cat([ex[k] for ex in examples], dim=0)
        return batch
