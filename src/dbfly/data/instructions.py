"""Instruction cue parser (PROTOCOL.md section 3, "Instruction handling").

A raw annotation reads "Fly to ... It's <cue>." The text before "It's" is the
navigation instruction and the cue gives the initial direction prior D0.

Decision on the trailing period: the instruction KEEPS it. The released code
takes ``raw.split("It's")[0].strip()``, and the paper's complete prompt box
(appendix A.3) prints "Instruction: Fly to the white truck on the city street."
with the period, while the user-prompt template appends none after
``{instruction}`` (it does append one after ``{D0}``). The appendix prose that
quotes the instruction without a period (paper line 784) is read as typography.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from dbfly.data.episode import DIRECTIONS
from dbfly.data.errors import DatasetError, UnknownCueError

# Canonical cue sentence per prior, as the annotations write them.
CUES = {
    "front": "It's straight ahead.",
    "down": "It's down below you.",
    "front_left": "It's off to the front-left.",
    "front_right": "It's off to the front-right.",
}
DEFAULT_PRIOR = "front"  # no cue at all: front, and the caller counts a warning

# "It's" as a word, any case, straight or curly apostrophe ("Biscuit's" does not match).
_CUE_START = re.compile(r"\bit['\u2019\u2018\u02bc]s\b", re.IGNORECASE)
_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "\u02bc": "'"})


def _cue_key(cue: str) -> str:
    """Compare cues ignoring case, whitespace, apostrophe style and the final period."""
    return re.sub(r"\s+", "", cue.translate(_APOSTROPHES).lower()).rstrip(".")


_PRIOR_BY_KEY = {_cue_key(c): p for p, c in CUES.items()}


@dataclass(frozen=True)
class ParsedInstruction:
    instruction: str  # text before "It's", stripped (trailing period kept)
    prior: str  # D0, one of DIRECTIONS
    cue: str  # the cue sentence as written in the source, "" when none
    cue_found: bool


def parse_instruction(raw: str, *, path: str | Path | None = None) -> ParsedInstruction:
    """Split a raw annotation into instruction and direction prior.

    The cue starts at the first "It's" (as the released code splits); what follows
    must be one of the four cues, else UnknownCueError (path names the source file).
    """
    if not isinstance(raw, str):
        raise DatasetError(f"instruction is {type(raw).__name__}, not a string", path, "missing_instruction")
    m = _CUE_START.search(raw)
    if m is None:
        return ParsedInstruction(raw.strip(), DEFAULT_PRIOR, "", False)
    cue = raw[m.start():].strip()
    prior = _PRIOR_BY_KEY.get(_cue_key(cue))
    if prior is None:
        known = ", ".join(repr(c) for c in CUES.values())
        raise UnknownCueError(f"unknown direction cue {cue!r} in {raw!r}; known cues: {known}", path)
    return ParsedInstruction(raw[: m.start()].strip(), prior, cue, True)


def cue_for_prior(prior: str) -> str:
    """Inverse of the parser's cue table: 'front' -> "It's straight ahead."."""
    try:
        return CUES[prior]
    except KeyError:
        raise ValueError(f"unknown direction prior {prior!r}; expected one of {DIRECTIONS}") from None


def make_instruction(text: str, prior: str) -> str:
    """Raw annotation for an instruction text and a prior (procedural benchmark)."""
    text = text.strip()
    if not text:
        raise ValueError("instruction text is empty")
    if _CUE_START.search(text):
        # parse_instruction would cut the text at this "It's": refuse rather than corrupt it.
        raise ValueError(f"instruction text must not contain \"It's\": {text!r}")
    return f"{text} {cue_for_prior(prior)}"
