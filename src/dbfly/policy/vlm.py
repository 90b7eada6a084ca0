"""The VLM policy: the training prompts, batched left-padded greedy generation, the released
parser, and the variant's stop policy (model answer, converged waypoints or oracle detector)."""
from __future__ import annotations

import math
import time
from collections import Counter
from typing import Sequence

import numpy as np
import torch

from ..prompting import build_messages, parse_answer
from ..variants import Variant, get_variant
from .base import StepInput
from ..decision import Decision
from .stopping import DetectorStop, ThresholdStop

DETECTOR_DEPTH = {"dg3vln_style": 8.0}  # 3DG-VLN's threshold; TravelUAV's 18 m otherwise
DIRECTION_SPLIT = math.pi / 6  # azimuth split of the rewritten cue (the paper's gamma)


def detector_direction(item: StepInput, hfov: float = math.pi / 2) -> str | None:
    """Where the (oracle) detector sees the target: down view first, else the front view's
    azimuth of the mask centre; None when not seen (3DG-VLN-style online cue)."""
    ex = item.observation.extras
    oid = ex.get("target_object_id")
    if oid is None:
        return None
    if np.any(ex["down_object_id"] == oid):
        return "down"
    mask = ex["front_object_id"] == oid
    if not mask.any():
        return None
    w = mask.shape[1]
    u = np.nonzero(mask)[1].mean() + 0.5
    azimuth = math.atan((u - w / 2) / (w / 2 / math.tan(hfov / 2)))
    return "front_left" if azimuth < -DIRECTION_SPLIT else "front_right" if azimuth > DIRECTION_SPLIT else "front"


class VLMPolicy:
    def __init__(self, model, processor, variant: "str | Variant", image_size: "int | None", decoding: str = "free",
                 max_new_tokens: int = 256, decimals: int = 4, detector_max_depth: float | None = None,
                 threshold_stop: dict | None = None):
        if decoding not in ("free", "constrained"):
            raise ValueError(f"decoding must be 'free' or 'constrained', got {decoding!r}")
        self.model, self.processor, self.variant = model, processor, get_variant(variant)
        self.image_size = None if image_size is None else int(image_size)  # None: the views unresized
        self.decoding, self.max_new_tokens, self.decimals = decoding, int(max_new_tokens), decimals
        self.name = f"vlm[{self.variant.name},{decoding}]"
        sp = self.variant.stop_policy
        self.stop = None if sp == "model" else ThresholdStop(**(threshold_stop or {})) if sp == "threshold" else \
            DetectorStop(max_depth=detector_max_depth or DETECTOR_DEPTH.get(self.variant.name, 18.0))
        self.rewrite_cue = self.variant.name == "dg3vln_style"
        self.tokenizer = processor.tokenizer
        self.end_ids = sorted({i for i in (self.tokenizer.convert_tokens_to_ids("<|im_end|>"), self.tokenizer.eos_token_id)
                               if isinstance(i, int) and i >= 0})
        self.stats = Counter()  # decisions, generated tokens, forced/choice tokens, seconds
        self._cue: dict[str, str] = {}
        self._constraint = None

    def reset(self, episodes):
        for e in episodes:
            self._cue[e.id] = e.prior

    def prompt_prior(self, item: StepInput) -> str:
        if self.rewrite_cue:
            seen = detector_direction(item)
            if seen is not None:
                self._cue[item.episode.id] = seen
        return self._cue.get(item.episode.id, item.episode.prior)

    def messages(self, item: StepInput) -> list[dict]:
        ep = item.episode
        return build_messages(ep.instruction, self.prompt_prior(item), item.corridor_state if self.variant.corridor else None,
                              self.variant)

    def _logits_processors(self, batch_size: int, prompt_len: int):
        if self.decoding == "free":
            return None, None
        from transformers import LogitsProcessorList

        from ..model.constrained import AnswerConstraint, GrammarLogitsProcessor

        if self._constraint is None:
            self._constraint = AnswerConstraint(self.tokenizer, self.variant, decimals=self.decimals, end_token_ids=self.end_ids)
        proc = GrammarLogitsProcessor(self._constraint, batch_size, prompt_len)
        return LogitsProcessorList([proc]), proc

    @torch.no_grad()
    def generate(self, batch: Sequence[StepInput]) -> list[str]:
        from ..model.encoding import Collator, encode_example
        from ..model.loading import resize_views

        examples = [encode_example(self.processor, self.messages(it),
                                   resize_views((it.observation.front, it.observation.down), self.image_size), train=False)
                    for it in batch]
        inputs = Collator(self.tokenizer.pad_token_id, padding_side="left")(examples)
        device = next(self.model.parameters()).device
        inputs = {k: v.to(device) for k, v in inputs.items()}
        prompt_len = inputs["input_ids"].shape[1]
        procs, proc = self._logits_processors(len(batch), prompt_len)
        t0 = time.perf_counter()
        out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False, logits_processor=procs,
                                  eos_token_id=self.end_ids, pad_token_id=self.tokenizer.pad_token_id)
        self.stats["seconds"] += time.perf_counter() - t0
        new = out[:, prompt_len:]
        for row in new.tolist():
            n = next((i + 1 for i, t in enumerate(row) if t in self.end_ids), len(row))
            self.stats["generated_tokens"] += n
        if proc is not None:
            self.stats["forced_tokens"] += sum(proc.forced_tokens)
            self.stats["choice_tokens"] += sum(proc.choice_tokens)
        self.stats["decisions"] += len(batch)
        self.stats["calls"] += 1
        return self.tokenizer.batch_decode(new, skip_special_tokens=True)

    def act(self, batch: Sequence[StepInput]) -> list[Decision]:
        self.model.eval()
        texts = self.generate(batch)
        out = []
        for text, item in zip(texts, batch):
            d = parse_answer(text, self.variant)
            if self.stop is not None:
                d.stop = self.stop(d, item)
            out.append(d)
        return out
