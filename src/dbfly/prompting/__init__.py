"""Prompts, answer serialisation, parsing and JSON schema: one code path for training and
evaluation. The rules by which each variant rewrites the release text are in prompts.py."""
from .answer import DEFAULT_MAX_ABS, answer_json_schema, parse_answer, serialize_answer, serialize_decision
from .prompts import (IMAGE_ORDER, IMAGE_TOKEN, SYSTEM_PROMPT, answer_keys, build_messages, constraints,
                      llamafactory_user_text, system_prompt, user_prompt)

__all__ = [
    "SYSTEM_PROMPT", "IMAGE_ORDER", "IMAGE_TOKEN", "DEFAULT_MAX_ABS",
    "system_prompt", "user_prompt", "answer_keys", "constraints", "build_messages",
    "llamafactory_user_text", "serialize_answer", "serialize_decision", "parse_answer",
    "answer_json_schema",
]
