"""Dense grounding in the tiny model's pretraining (``model.pretrain.dense_weight``).

Beside the answers, linear heads on the vision tower's merged tokens learn each token's
(category, colour) of the named object covering most of its pixels
(:func:`dbfly.model.pretrain_data.render_token_labels`, from the renderer's object masks).
A real VLM's vision encoder arrives knowing what is where; the answers alone teach the tiny one
too slowly. The heads are dropped after pretraining: the saved base is a plain Qwen3-VL.
"""
from __future__ import annotations

import torch

__all__ = ["DenseCollator", "DenseGrounding"]


class DenseCollator:
    """The Collator, with the examples' token labels concatenated in example order (the order of their
    tokens) and, in fine-tuning, their target distributions stacked one row per example."""

    def __init__(self, collate):
        self.collate = collate

    def __call__(self, examples):
        examples = [dict(ex) for ex in examples]
        labels = [ex.pop("token_labels") for ex in examples] if "token_labels" in examples[0] else None
        dists = [ex.pop("target_dist") for ex in examples] if "target_dist" in examples[0] else None
        batch = self.collate(examples)
        if labels is not None:
            batch["token_labels"] = torch.cat(labels)
        if dists is not None:  # fine-tuning's target labels (dbfly.model.finetune_grounding), one row per example
            batch["target_dist"] = torch.stack(dists)
        return batch


class DenseGrounding(torch.nn.Module):
    """The dense grounding heads on the vision tower's merged tokens (a forward hook keeps them):
    cross-entropy of each token's category and colour, averaged. Dropped after pretraining."""

    def __init__(self, model, weight: float, visual=None):
        from .pretrain_data import COLOURS, OBJECT_CATEGORIES

        super().__init__()
        hidden = int(model.config.text_config.hidden_size)
        self.category = torch.nn.Linear(hidden, 1 + len(OBJECT_CATEGORIES))
        self.colour = torch.nn.Linear(hidden, 1 + len(COLOURS))
        self.weight, self._merged = float(weight), []
        # only the latest forward's tokens are kept (a forward without a loss, e.g. validation, must not pile up)
        visual = model.model.visual if visual is None else visual
        self._hook = visual.register_forward_hook(lambda mod, inp, out: self._merged.__setitem__(slice(None), [out.pooler_output]))

    def loss(self, labels: torch.Tensor) -> torch.Tensor:
        tokens, self._merged = self._merged[-1], []
        if tokens.shape[0] != labels.shape[0]:
            raise ValueError(f"dense grounding: {tokens.shape[0]} visual tokens, {labels.shape[0]} token labels")
        f = torch.nn.functional.cross_entropy
        return 0.5 * (f(self.category(tokens), labels[:, 0]) + f(self.colour(tokens), labels[:, 1]))

    def remove(self) -> None:
        self._hook.remove()
