"""Grounding during fine-tuning (``train.grounding``; issue 12). Not the paper's recipe: eq. 13
plus two auxiliary terms, both 0 (off) by default, and when on every variant gets the same.

- ``dense_weight``: the pretraining's dense term (:class:`dbfly.model.dense_grounding.DenseGrounding`)
  on the train scenes' own views: each merged visual token's (category, colour) of the named
  object covering most of it, so fine-tuning does not overwrite what the base learnt to see.
- ``target_weight``: the instruction-conditional lookup. At the prompt's last position (the
  predictor of the answer's first token, which has read the views and the instruction) a linear
  head predicts which visual token covers the instruction's target, as the share of the target's
  pixels in each token, or "not in view". The direction and the stop need exactly that lookup;
  the answer's one coarse direction word, equal to the prompt's prior in most states, teaches it
  too weakly (reports/benchmarks/issue12_learner.md).

The labels come from the renderer's object masks, so both need procedural episodes (scene.json
with its target_object_id). The heads are dropped after training: the exported model is plain.
"""
from __future__ import annotations

import numpy as np
import torch

from .dense_grounding import DenseGrounding
from ..sim.world import KIND_OBJECT
from .pretrain_data import MIN_PIXELS, object_label, render_token_labels

__all__ = ["FinetuneGrounding", "block_pixels", "check_grounding", "frame_grounding", "scene_named",
           "target_distribution", "target_in_view"]


def check_grounding(settings) -> dict:
    """{dense_weight, target_weight} as floats >= 0 (a ValueError naming a bad one); None: both 0."""
    s = dict(settings or {})
    unknown = set(s) - {"dense_weight", "target_weight"}
    if unknown:
        raise ValueError(f"train.grounding: unknown keys {sorted(unknown)} (known: dense_weight, target_weight)")
    out = {}
    for k in ("dense_weight", "target_weight"):
        v = s.get(k, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
            raise ValueError(f"train.grounding.{k} must be a number >= 0, got {v!r}")
        out[k] = float(v)
    return out


def block_pixels(mask: np.ndarray, block: int) -> np.ndarray:
    """(tokens,) pixel count of `mask` in each block x block square, row-major (the merger's token order)."""
    h, w = mask.shape[0] // block, mask.shape[1] // block
    return mask[:h * block, :w * block].reshape(h, block, w, block).sum(axis=(1, 3)).reshape(-1).astype(np.int64)


def target_distribution(pixels: np.ndarray, min_pixels: int = MIN_PIXELS) -> np.ndarray:
    """(tokens + 1,) float32: each token's share of the target's visible pixels; the last entry is
    "not in view", 1 when fewer than `min_pixels` of the target are visible in all views together."""
    pixels = np.asarray(pixels, np.float64)
    out = np.zeros(len(pixels) + 1, np.float32)
    total = pixels.sum()
    if total < min_pixels:
        out[-1] = 1.0
    else:
        out[:-1] = pixels / total
    return out


def scene_named(world) -> dict:
    """{object id: (1 + category index, 1 + colour index)} of the world's named objects, the
    pretraining's label space (:func:`dbfly.model.pretrain_data.object_label`)."""
    named = {}
    for oid, kind, cat, col in zip(world.box_id.tolist(), world.box_kind.tolist(), world.box_category,
                                   world.box_colour_name):
        if kind == KIND_OBJECT and oid not in named:  # an object's parts share its id
            try:
                named[int(oid)] = object_label(cat, col)
            except ValueError as e:
                raise ValueError(f"object {oid}: {e}") from None
    return named


def frame_grounding(episode, t: int, size: int, block: int) -> tuple[np.ndarray, np.ndarray]:
    """(token_labels (tokens, 2) int64, target_dist (tokens + 1,) float32) of frame t's front then
    down view rendered at `size` from the episode's scene.json (tokens: both views' merged tokens)."""
    from ..sim.render import render_views
    from ..sim.render_store import active_render_store
    from ..sim.scene_io import load_scene

    path = episode.extras.get("scene_path")
    if not path:
        raise ValueError(f"train.grounding needs procedural episodes (scene.json): episode {episode.id} has none")
    world, meta = load_scene(str(path))
    oid = meta.get("target_object_id")
    if oid is None:
        raise ValueError(f"train.grounding: the scene of episode {episode.id} has no target_object_id ({path})")
    pose = (episode.positions[t], episode.orientations[t])
    store = active_render_store()
    if store is not None:  # the same renders as the views' (one pass for both, and none in a later job)
        ids = [i for _, i in store.views(path, *pose, int(size), lambda: render_views(world, pose, size=int(size)))]
    else:
        ids = [v.object_id for v in render_views(world, pose, size=int(size))]
    named = scene_named(world)
    labels = np.concatenate([render_token_labels(i, block, named) for i in ids]).astype(np.int64)
    pixels = np.concatenate([block_pixels(i == int(oid), block) for i in ids])
    return labels, target_distribution(pixels)


def _submodule(model, suffix: str):
    """The one module whose qualified name ends with `suffix` (plain or LoRA-wrapped models)."""
    hits = [m for n, m in model.named_modules() if n == suffix or n.endswith("." + suffix)]
    if len(hits) != 1:
        raise ValueError(f"train.grounding: expected one module named *{suffix}, found {len(hits)}")
    return hits[0]


class FinetuneGrounding(torch.nn.Module):
    """The two auxiliary heads (hooks keep the vision tower's merged tokens and the language
    model's final hidden states of the latest forward). :meth:`loss` -> (weighted sum, parts)."""

    def __init__(self, model, dense_weight: float, target_weight: float, tokens: int):
        super().__init__()
        self.dense_weight, self.target_weight, self.tokens = float(dense_weight), float(target_weight), int(tokens)
        self.dense = DenseGrounding(model, 1.0, visual=_submodule(model, "visual")) if self.dense_weight > 0 else None
        hidden = int(model.config.text_config.hidden_size)
        self.target = torch.nn.Linear(hidden, self.tokens + 1) if self.target_weight > 0 else None
        self._hidden = None
        self._hook = _submodule(model, "language_model.norm").register_forward_hook(self._keep) \
            if self.target is not None else None

    def _keep(self, mod, inp, out):
        self._hidden = out

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        total, parts = 0.0, {}
        if self.dense is not None:
            parts["grounding_dense"] = self.dense.loss(batch["token_labels"])
            total = total + self.dense_weight * parts["grounding_dense"]
        if self.target is not None:
            dist, hidden, self._hidden = batch["target_dist"], self._hidden, None
            if dist.shape[1] != self.tokens + 1:
                raise ValueError(f"train.grounding: target labels over {dist.shape[1] - 1} visual tokens, "
                                 f"the head has {self.tokens}")
            sup = batch["labels"] != -100
            last = sup.int().argmax(1) - 1  # the prompt's last position: it predicts the answer's first token
            h = hidden[torch.arange(len(last), device=hidden.device), last]
            logp = torch.log_softmax(self.target(h).float(), -1)
            parts["grounding_target"] = -(dist * logp).sum(-1).mean()
            total = total + self.target_weight * parts["grounding_target"]
        return total, parts

    def remove(self) -> None:
        if self.dense is not None:
            self.dense.remove()
        if self._hook is not None:
            self._hook.remove()
        self._hidden = None


def target_in_view(dists) -> dict:
    """How many of a set of states' target labels see the target at all (for the run's report)."""
    dists = np.asarray(list(dists))
    return {"states": int(len(dists)), "target_in_view": int((dists[:, -1] < 1).sum()) if len(dists) else 0}

