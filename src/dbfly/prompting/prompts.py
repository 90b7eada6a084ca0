"""The system and user prompts of a variant (release text), and the messages built from them.

One code path for training and evaluation (DESIGN.md): the data export builds its
targets with :func:`serialize_answer` and its prompts with :func:`build_messages` /
:func:`llamafactory_user_text`; the VLM policy builds the same prompts and reads the
model's text with :func:`parse_answer`.

Release text (PROTOCOL.md section 3, appendix A.3): the full variant reproduces it
exactly. Other variants rewrite it as follows (and only so):

System prompt
- no corridor: the sentence "The current corridor state is computed from UAV odometry
  and should be respected as a soft geometric condition." is dropped and the task reads
  "a navigation decision" instead of "a corridor-consistent navigation decision";
- no deliberation field (waypoints only): the task reads "You should generate five future
  waypoints in the current UAV body frame." (the corridor sentence stays when the
  variant keeps the corridor, e.g. wo_vgsd).

User prompt
- the keys line lists only the variant's keys (always ending with "waypoints_body"; the
  wording "with keys:" is kept even when a single key remains);
- a field the variant lacks drops its constraint (1 target_direction, 3 diagnosis,
  4 action, 6 stop); without action constraint 5 is dropped too;
- without the corridor the "Current corridor state" line and constraint 2 are dropped;
- constraint 5 lists only what remains of current_corridor_state, target_direction and
  waypoints_body ("a", "a and b", "a, b, and c");
- the remaining constraints are renumbered 1..n. The initial direction prior line is kept
  by every variant (it is part of the instruction, not of the corridor).
"""
from __future__ import annotations

from typing import Any, Sequence

from ..variants import Variant, get_variant
from ..vocab import ACTIONS, CORRIDOR_STATES, DIAGNOSES, DIRECTIONS

IMAGE_ORDER = ("front", "down")  # the two images, in this order
IMAGE_TOKEN = "<image>"  # LLaMA-Factory's image placeholder

_SYS_INTRO = (
    "You are an intelligent UAV navigation agent with spatial geometric reasoning ability. "
    "You will be given two images in fixed order: (1) Current Front View, (2) Current Downward View. "
    "The UAV body frame is defined as: x forward, y right, z down."
)
_SYS_CORRIDOR = (
    "The current corridor state is computed from UAV odometry and should be respected as a "
    "soft geometric condition."
)
_SYS_TASK = "You should generate {goal} in the current UAV body frame."

SYSTEM_PROMPT = " ".join(
    [_SYS_INTRO, _SYS_CORRIDOR,
     _SYS_TASK.format(goal="a corridor-consistent navigation decision and five future waypoints")]
)

WAYPOINTS_KEY = "waypoints_body"


def as_variant(variant: "str | Variant") -> Variant:
    if variant is None:
        raise ValueError("a variant (name or Variant) is required")
    return get_variant(variant)


def system_prompt(variant: "str | Variant") -> str:
    v = as_variant(variant)
    parts = [_SYS_INTRO]
    if v.corridor:
        parts.append(_SYS_CORRIDOR)
    if not v.fields:
        goal = "five future waypoints"
    elif v.corridor:
        goal = "a corridor-consistent navigation decision and five future waypoints"
    else:
        goal = "a navigation decision and five future waypoints"
    parts.append(_SYS_TASK.format(goal=goal))
    return " ".join(parts)


def answer_keys(variant: "str | Variant") -> tuple[str, ...]:
    """The answer's keys, in order: the variant's fields, then waypoints_body."""
    return tuple(as_variant(variant).fields) + (WAYPOINTS_KEY,)


def _and_list(items: Sequence[str]) -> str:
    if len(items) == 1:
        return items[0]
    if len(items) == 2:
        return f"{items[0]} and {items[1]}"
    return ", ".join(items[:-1]) + f", and {items[-1]}"


def constraints(variant: "str | Variant") -> list[str]:
    """The variant's constraints, unnumbered, in the appendix order."""
    v = as_variant(variant)
    out: list[str] = []
    if v.has("target_direction"):
        out.append("target_direction describes the target's current coarse region relative to the "
                   "UAV body frame. It must be one of: " + ", ".join(DIRECTIONS) + ".")
    if v.corridor:
        out.append("current_corridor_state is an input condition and is one of: "
                   + ", ".join(CORRIDOR_STATES) + ".")
    if v.has("diagnosis"):
        out.append("diagnosis must be one of: " + ", ".join(DIAGNOSES) + ".")
    if v.has("action"):
        out.append("action must be one of: " + ", ".join(ACTIONS) + ".")
        refs = (["current_corridor_state"] if v.corridor else []) \
            + (["target_direction"] if v.has("target_direction") else []) + [WAYPOINTS_KEY]
        out.append("action must be geometrically consistent with " + _and_list(refs) + ".")
    if v.has("stop"):
        out.append("stop must be yes only when the UAV is close to the target and the motion is "
                   "stably converging; otherwise no.")
    out.append("waypoints_body must contain exactly 5 future waypoints in the current UAV body frame.")
    out.append("Output valid JSON only.")
    return out


def user_prompt(instruction: str, prior: str, corridor_state: "str | None",
                variant: "str | Variant") -> str:
    """The per-step user text (the images come before it, see :func:`build_messages`).

    `corridor_state` is ignored (may be None) for a variant without the corridor.
    """
    v = as_variant(variant)
    if prior not in DIRECTIONS:
        raise ValueError(f"prior {prior!r} not in {DIRECTIONS}")
    lines = [f"Instruction: {instruction}", f"Initial direction prior: {prior}."]
    if v.corridor:
        if corridor_state not in CORRIDOR_STATES:
            raise ValueError(f"corridor_state {corridor_state!r} not in {CORRIDOR_STATES}")
        lines.append(f"Current corridor state: {corridor_state}.")
    keys = ", ".join(f'"{k}"' for k in answer_keys(v))
    lines.append(f"Return a JSON object with keys: {keys}.")
    lines.append("Constraints:")
    lines += [f"{i}. {c}" for i, c in enumerate(constraints(v), start=1)]
    return "\n".join(lines)


def build_messages(instruction: str, prior: str, corridor_state: "str | None",
                   variant: "str | Variant", images: "Sequence[Any] | None" = None,
                   answer: "str | None" = None) -> list[dict]:
    """HF chat messages: system, then user = [front image, down image, text].

    `images`: None gives bare ``{"type": "image"}`` placeholders (images passed to the
    processor separately); otherwise exactly two images, front then down, each put under
    the entry's "image" key. `answer` (training) appends the assistant message.
    """
    if images is None:
        image_entries = [{"type": "image"} for _ in IMAGE_ORDER]
    else:
        images = list(images)
        if len(images) != len(IMAGE_ORDER):
            raise ValueError(f"expected {len(IMAGE_ORDER)} images {IMAGE_ORDER}, got {len(images)}")
        image_entries = [{"type": "image", "image": im} for im in images]
    msgs = [
        {"role": "system", "content": [{"type": "text", "text": system_prompt(variant)}]},
        {"role": "user", "content": image_entries + [
            {"type": "text", "text": user_prompt(instruction, prior, corridor_state, variant)}]},
    ]
    if answer is not None:
        msgs.append({"role": "assistant", "content": [{"type": "text", "text": answer}]})
    return msgs


def llamafactory_user_text(instruction: str, prior: str, corridor_state: "str | None",
                           variant: "str | Variant") -> str:
    """User text in LLaMA-Factory's multimodal format: "<image><image>" + user prompt.

    No newline between the placeholders and the text: the HF chat template renders the
    image entries of :func:`build_messages` back to back, directly followed by the text,
    and LLaMA-Factory replaces each "<image>" in place, so both give the same tokens.
    """
    return IMAGE_TOKEN * len(IMAGE_ORDER) + user_prompt(instruction, prior, corridor_state, variant)
