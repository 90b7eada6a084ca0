"""Prompts (prompts.py), answer serialisation, parsing and JSON schema (answer.py).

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
from .answer import DEFAULT_MAX_ABS, answer_json_schema, parse_answer, serialize_answer, serialize_decision
from .prompts import (IMAGE_ORDER, IMAGE_TOKEN, SYSTEM_PROMPT, answer_keys, build_messages, constraints,
                      llamafactory_user_text, system_prompt, user_prompt)

__all__ = [
    "SYSTEM_PROMPT", "IMAGE_ORDER", "IMAGE_TOKEN", "DEFAULT_MAX_ABS",
    "system_prompt", "user_prompt", "answer_keys", "constraints", "build_messages",
    "llamafactory_user_text", "serialize_answer", "serialize_decision", "parse_answer",
    "answer_json_schema",
]
