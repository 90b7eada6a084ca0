"""Mirror augmentation (``train.mirror``; issue 12, not the paper's recipe): a training sample seen in a mirror.

Reflecting the world through the UAV's x-z plane (body y -> -y) maps a labelled state to another valid one.
Both cameras' image x is the body y (sim/render.py: front axes (y, z, x), down (y, -x, z)), so the reflected
state's views are the views flipped left-right; its labels are the labels with left and right exchanged
(direction, corridor state, diagnosis, maneuver) and every waypoint's y negated; its prompt shows the
reflected prior and corridor state; the instruction names the same object. The label builder commutes with
the reflection (tests/test_mirror.py labels reflected episodes), so a mirrored sample is what the expert would
have labelled in the mirrored world, up to rendering (the lighting and textures are mirrored too).

The learner reads lateral directions from the views at range badly (reports/benchmarks/issue12_learner.md);
a mirror gives every lateral case its opposite without new renders or more steps."""
from __future__ import annotations

import dataclasses
import json
from typing import Sequence

import numpy as np

from .. import vocab
from .samples import Sample

# every left/right word of the answer and prompt vocabularies, both ways
_PAIRS = (("front_left", "front_right"), ("corridor_left_deviation", "corridor_right_deviation"),
          ("lateral_realign_left", "lateral_realign_right"), ("forward_left", "forward_right"),
          ("align_left_down", "align_right_down"))
MIRROR_NAME = {**{a: b for a, b in _PAIRS}, **{b: a for a, b in _PAIRS}}
_KNOWN = set(vocab.DIRECTIONS) | set(vocab.CORRIDOR_STATES) | set(vocab.DIAGNOSES) | set(vocab.ACTIONS)


def check_mirror(p) -> float:
    """train.mirror, validated: the probability in [0, 1] that a training access shows the mirrored sample."""
    if isinstance(p, bool):
        raise ValueError(f"train.mirror must be a probability in [0, 1], got {p!r}")
    try:
        f = float(p)
    except (TypeError, ValueError):
        raise ValueError(f"train.mirror must be a probability in [0, 1], got {p!r}") from None
    if not 0.0 <= f <= 1.0:
        raise ValueError(f"train.mirror must be a probability in [0, 1], got {p!r}")
    return f


def mirror_name(name: "str | None") -> "str | None":
    """A label name in the mirror: left <-> right, the rest (front, down, centred, descend, ...) unchanged."""
    if name is None:
        return None
    if name not in _KNOWN:
        raise ValueError(f"mirror: {name!r} is not a direction, corridor state, diagnosis or maneuver")
    return MIRROR_NAME.get(name, name)


def mirror_waypoints(waypoints_body) -> np.ndarray:
    """(K, 3) body-frame waypoints reflected through the x-z plane: y -> -y."""
    wp = np.array(waypoints_body, dtype=np.float64)
    wp[:, 1] = -wp[:, 1]
    return wp


def mirror_answer(answer: str, variant, decimals: int) -> str:
    """The answer text of the mirrored state, serialised as the expert's answers are (same keys, decimals)."""
    from ..prompting import serialize_answer

    try:
        obj = json.loads(answer)
    except json.JSONDecodeError as e:
        raise ValueError(f"mirror: the answer is not JSON ({e}): {answer[:80]!r}") from None
    if "waypoints_body" not in obj:
        raise ValueError(f"mirror: the answer has no waypoints_body: {answer[:80]!r}")
    names = {k: mirror_name(obj.get(k)) for k in ("target_direction", "diagnosis", "action")}
    return serialize_answer(names["target_direction"], names["diagnosis"], names["action"], obj.get("stop"),
                            mirror_waypoints(obj["waypoints_body"]), variant, decimals=decimals)


def mirror_sample(sample: Sample, variant, decimals: int) -> Sample:
    """The sample seen in the mirror: prior, corridor state and answer reflected; same frame and instruction."""
    return dataclasses.replace(sample, prior=mirror_name(sample.prior),
                               corridor_state=mirror_name(sample.corridor_state),
                               answer=mirror_answer(sample.answer, variant, decimals))


def mirror_views(views: Sequence[np.ndarray]) -> list[np.ndarray]:
    """(H, W, 3) views flipped left-right (image x is body y in both cameras)."""
    return [np.ascontiguousarray(np.asarray(v)[:, ::-1]) for v in views]


def mirror_token_rows(values: np.ndarray, views: int, grid: int) -> np.ndarray:
    """Per-token rows (views * grid * grid, ...) in each view's row-major token order, columns reversed:
    the token labels of the flipped views."""
    v = np.asarray(values)
    if v.shape[0] != views * grid * grid:
        raise ValueError(f"mirror: {v.shape[0]} token rows, expected {views} views x {grid}x{grid} tokens")
    return np.ascontiguousarray(v.reshape(views, grid, grid, *v.shape[1:])[:, :, ::-1].reshape(v.shape))


def mirror_grounding(token_labels: np.ndarray, target_dist: np.ndarray, views: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The fine-tuning grounding labels of the flipped views (train.grounding): the token labels and the
    target's share per token mirrored view by view; "not in view" (the last entry) unchanged."""
    n = len(token_labels)
    grid = int(round(np.sqrt(n / views)))
    if len(target_dist) != n + 1:
        raise ValueError(f"mirror: {len(target_dist)} target entries for {n} tokens (expected tokens + 1)")
    dist = np.concatenate([mirror_token_rows(target_dist[:-1], views, grid), target_dist[-1:]])
    return mirror_token_rows(token_labels, views, grid), dist


def mirror_draw(seed: int, index: int, access: int, p: float) -> bool:
    """Whether access number `access` of training sample `index` shows the mirror: a seeded draw with
    probability p, the same in every process and independent of the shuffle order's generator."""
    if p <= 0.0:
        return False
    if p >= 1.0:
        return True
    return bool(np.random.default_rng([int(seed), int(index), int(access), 0x5EF]).random() < p)
