"""The answer format a fine-tuned model was trained to emit, saved beside its weights.

A model fine-tuned at ``decimals=1`` (the tiny default since issue 12's fifteenth session) and decoded with the
grammar of ``decimals=4`` is forced into answers it never saw, and nothing in its weights says so. ``dbfly-train``
therefore writes ``dbfly_answer.json`` into the exported model (or adapter) directory, and the VLM policy refuses a
run whose ``decimals`` differs from it, naming both. A directory without the file (a base, a real checkpoint, a
model exported before the file existed) is loaded as it is: there is no trained format to keep.
"""
from __future__ import annotations

import json
from pathlib import Path

ANSWER_FORMAT_FILE = "dbfly_answer.json"

__all__ = ["ANSWER_FORMAT_FILE", "AnswerFormatError", "write_answer_format", "read_answer_format",
           "check_answer_format"]


class AnswerFormatError(ValueError):
    """A model directory's recorded answer format is unreadable or differs from the run's."""


def write_answer_format(directory: "str | Path", decimals: int) -> Path:
    """Record the decimals the model at `directory` was trained to print."""
    path = Path(directory) / ANSWER_FORMAT_FILE
    path.write_text(json.dumps({"decimals": int(decimals)}, indent=2) + "\n")
    return path


def read_answer_format(directory: "str | Path") -> "dict | None":
    """The recorded format of `directory`, or None when it has none."""
    path = Path(directory) / ANSWER_FORMAT_FILE
    if not path.is_file():
        return None
    try:
        fmt = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise AnswerFormatError(f"{path}: not JSON ({e})") from e
    d = fmt.get("decimals") if isinstance(fmt, dict) else None
    if not isinstance(d, int) or isinstance(d, bool) or d < 0:
        raise AnswerFormatError(f"{path}: 'decimals' must be a non-negative int, got {d!r}")
    return fmt


def check_answer_format(directory: "str | Path", decimals: int) -> "dict | None":
    """Refuse decoding `directory`'s model at other decimals than it was trained at; its format (or None)."""
    fmt = read_answer_format(directory)
    if fmt is not None and fmt["decimals"] != int(decimals):
        raise AnswerFormatError(
            f"{Path(directory)} was trained to answer with {fmt['decimals']} decimals ({ANSWER_FORMAT_FILE}), and this "
            f"run decodes with decimals={int(decimals)}: pass decimals={fmt['decimals']} (or the recipe it was "
            f"trained with)")
    return fmt
