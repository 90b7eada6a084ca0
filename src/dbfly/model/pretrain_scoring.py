"""A pretrained tiny base's held-out grounding: its greedy answers to the questions and their exact match per
question kind and per fact of the description, beside the most common gold answer's (the pretraining's report and
``dbfly-eval grounding`` both score with these)."""
from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np
import torch

from .pretrain_data import QUESTION_KINDS, pretrain_messages

__all__ = ["answer_questions", "grounding_accuracy"]


@torch.no_grad()
def answer_questions(model, processor, samples, views, batch_size: int = 32, max_new_tokens: int = 48) -> list[str]:
    """Greedy answers (the policy's decoding) to the questions, batched with left padding."""
    from .encoding import Collator, encode_example

    tok = processor.tokenizer
    collate = Collator(tok.pad_token_id, padding_side="left")
    out: list[str] = []
    for i in range(0, len(samples), batch_size):
        chunk = samples[i:i + batch_size]
        inputs = collate([encode_example(processor, pretrain_messages(s.question), list(views[s.key]), train=False)
                          for s in chunk])
        gen = model.generate(**inputs, max_new_tokens=max_new_tokens, do_sample=False)
        out += [t.strip() for t in tok.batch_decode(gen[:, inputs["input_ids"].shape[1]:], skip_special_tokens=True)]
    return out


def _fields(kind: str, text: str) -> dict:
    """The facts an answer states, for per-fact accuracy: the description's parts by name."""
    if kind != "describe":
        return {kind: text}
    parts = [p.strip(" .") for p in text.split(";")]
    if len(parts) != 5:
        return {"direction": text, "where": text, "range": text, "near": text} if text != "not visible." else \
            {k: "not visible" for k in ("direction", "where", "range", "near")}
    return {"direction": parts[0], "where": f"{parts[1]}; {parts[2]}", "range": parts[3], "near": parts[4]}


def grounding_accuracy(predicted: list[str], samples) -> dict:
    """Exact-match accuracy per question kind and per fact of the description, against the
    accuracy of always giving the kind's most common gold answer (the prior)."""
    by_kind, prior = defaultdict(list), defaultdict(Counter)
    facts = defaultdict(list)
    for p, s in zip(predicted, samples):
        by_kind[s.kind].append(p == s.answer)
        prior[s.kind][s.answer] += 1
        g, q = _fields(s.kind, s.answer), _fields(s.kind, p)
        for name in g:
            facts[name].append(q.get(name) == g[name])
    report = {"questions": len(samples), "exact_match": float(np.mean([p == s.answer for p, s in zip(predicted, samples)]))
              if samples else float("nan")}
    report["by_kind"] = {k: {"n": len(v), "accuracy": float(np.mean(v)),
                             "majority_answer_accuracy": prior[k].most_common(1)[0][1] / len(v)}
                         for k, v in sorted(by_kind.items(), key=lambda kv: QUESTION_KINDS.index(kv[0]))}
    report["by_fact"] = {k: {"n": len(v), "accuracy": float(np.mean(v))} for k, v in sorted(facts.items())}
    return report
