"""Held-out grounding of pretrained tiny bases, each alone and two side by side, paired by question.

`dbfly-train pretrain` reports a base's held-out accuracy on a draw of ``heldout_questions`` questions (360 by
default): enough to see a base that grounds from one that does not, not to tell two bases a few points apart.
:func:`compare_bases` answers every question of the held-out worlds with each base (greedy, the pretraining's
own decoding) and compares the answers question by question: the exact McNemar p of the discordant questions and
a bootstrap interval of the difference, per question kind and over all of them. The two bases must share their
held-out questions (the same pretraining seed, held-out worlds and poses); otherwise nothing is paired and it is
an error that names the first question that differs.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Sequence

import numpy as np

from .metrics import _boot_index, _mcnemar_p, _percentile

__all__ = ["base_settings", "heldout_questions", "answers_correct", "accuracy_with_interval", "paired_accuracy",
           "compare_bases"]

REPORT_FILE = "pretrain_report.json"


def base_settings(base_dir) -> tuple[dict, int]:
    """(pretraining settings, view size) of a pretrained tiny base, from its report and stamp."""
    from ..model.tiny import read_stamp

    base = Path(base_dir)
    report = base / REPORT_FILE
    if not report.is_file():
        raise ValueError(f"{base}: no {REPORT_FILE}, so not a pretrained tiny base (dbfly-train pretrain builds one)")
    stamp = read_stamp(base)
    if stamp is None:
        raise ValueError(f"{base}: no tiny-model stamp (dbfly_tiny.json)")
    return json.loads(report.read_text())["settings"], int(stamp["settings"]["image_size"])


def heldout_questions(settings: dict, image_size: int) -> tuple[list, list]:
    """(every question of the held-out worlds, their views, indexed by a question's key): the set `heldout_questions` draws from."""
    from ..model.pretrain import generate_vqa

    views, samples, _, _ = generate_vqa(settings, image_size, heldout=True)
    return samples, views


def answers_correct(base_dir, samples: Sequence, views: Sequence, batch_size: int = 32) -> np.ndarray:
    """Whether the base's greedy answer to each question is exactly the gold answer."""
    import torch

    from ..model.loading import load_model_and_processor
    from ..model.pretrain_scoring import answer_questions

    model, processor = load_model_and_processor(Path(base_dir), dtype="float32", device="cpu")
    with torch.no_grad():
        predicted = answer_questions(model, processor, list(samples), views, batch_size=batch_size)
    return np.array([p == s.answer for p, s in zip(predicted, samples)], dtype=bool)


def accuracy_with_interval(correct: np.ndarray, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05) -> dict:
    """Exact-match accuracy (%) with a bootstrap interval over the questions."""
    v = 100.0 * np.asarray(correct, dtype=float)
    if not len(v):
        raise ValueError("no questions")
    return {"n": len(v), "accuracy": float(v.mean()), "ci": list(_percentile(v, _boot_index(len(v), n_boot, seed), alpha))}


def paired_accuracy(a: np.ndarray, b: np.ndarray, n_boot: int = 2000, seed: int = 0, alpha: float = 0.05) -> dict:
    """a - b accuracy (pp) over the same questions: bootstrap interval of the per-question differences and the
    exact McNemar p of the discordant ones (as dbfly-eval compare's for episodes)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape or not len(a):
        raise ValueError(f"paired accuracy needs the same questions on both sides, got {a.shape} and {b.shape}")
    d = 100.0 * (a.astype(float) - b.astype(float))
    only_a, only_b = int((a & ~b).sum()), int((~a & b).sum())
    return {"n": len(a), "a": float(100.0 * a.mean()), "b": float(100.0 * b.mean()), "diff": float(d.mean()),
            "ci": list(_percentile(d, _boot_index(len(d), n_boot, seed), alpha)), "only_a": only_a, "only_b": only_b,
            "p_value": _mcnemar_p(only_a, only_b)}


def _question_key(s) -> tuple:
    return (s.key, s.kind, s.question, s.answer)


def _by_kind(kinds: Sequence[str], fn) -> dict:
    """{kind: fn(indices of its questions)}, the kinds in the pretraining's order."""
    from ..model.pretrain_data import QUESTION_KINDS

    return {k: fn(np.flatnonzero(np.asarray(kinds) == k)) for k in QUESTION_KINDS if k in set(kinds)}


def compare_bases(base_dirs: Sequence, n_boot: int = 2000, seed: int = 0, log=print) -> dict:
    """Every held-out question answered by each base; with two bases, their paired difference (first - second)."""
    base_dirs = [str(b) for b in base_dirs]
    if not 1 <= len(base_dirs) <= 2:
        raise ValueError(f"give one base or two (to compare), got {len(base_dirs)}")
    sets = [heldout_questions(*base_settings(b)) for b in base_dirs]
    samples, views = sets[0]
    if len(sets) == 2:
        other = sets[1][0]
        diff = next((i for i, (x, y) in enumerate(zip(samples, other)) if _question_key(x) != _question_key(y)), None)
        if len(other) != len(samples) or diff is not None:
            at = f"question {diff}: {_question_key(samples[diff])} vs {_question_key(other[diff])}" if diff is not None \
                else f"{len(samples)} vs {len(other)} questions"
            raise ValueError(f"the two bases' held-out questions differ ({at}): their pretraining seed, held-out "
                             "worlds or poses differ, so nothing can be paired")
    kinds = [s.kind for s in samples]
    correct = {}
    for b in base_dirs:
        log(f"answering {len(samples)} held-out questions with {b}")
        correct[b] = answers_correct(b, samples, views)
    out = {"bases": base_dirs, "questions": len(samples),
           "majority_answer": _by_kind(kinds, lambda i: float(100.0 * Counter(samples[j].answer for j in i)
                                                               .most_common(1)[0][1] / len(i))),
           "per_base": {b: {"all": accuracy_with_interval(c, n_boot, seed),
                            "by_kind": _by_kind(kinds, lambda i, c=c: accuracy_with_interval(c[i], n_boot, seed))}
                        for b, c in correct.items()}}
    if len(base_dirs) == 2:
        a, b = (correct[d] for d in base_dirs)
        out["paired"] = {"all": paired_accuracy(a, b, n_boot, seed),
                         "by_kind": _by_kind(kinds, lambda i: paired_accuracy(a[i], b[i], n_boot, seed))}
    return out
