"""The answer's grammar (exact canonical serialisation of `prompting.serialize_answer`) and
token-bitmask helpers for constrained decoding (see constrained.py)."""
from __future__ import annotations

import json
from typing import Sequence

import torch

from dbfly.vocab import ACTIONS, DIAGNOSES, DIRECTIONS, N_WAYPOINTS, STOP_VALUES
from dbfly.variants import Variant, get_variant

_ENUMS: dict[str, tuple[str, ...]] = {
    "target_direction": DIRECTIONS,
    "diagnosis": DIAGNOSES,
    "action": ACTIONS,
    "stop": STOP_VALUES,
}

WAYPOINTS_KEY = "waypoints_body"


def xgrammar_lib():
    try:
        import xgrammar
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("constrained decoding needs xgrammar: pip install 'dbfly[constrained]' "
                          "(or pip install xgrammar)") from e
    return xgrammar


def _lit(s: str) -> str:
    """An EBNF string literal (JSON escaping is a subset of what xgrammar's EBNF reads)."""
    return json.dumps(s)


# ----------------------------------------------------------------------------- grammar


def answer_grammar(variant: "str | Variant", decimals: int = 4, max_int_digits: int = 2) -> str:
    """xgrammar EBNF (GBNF) of the canonical answer of `variant` (see module docstring).

    Rules: ``root`` (the whole answer), one rule per kept enum field (``target_direction``,
    ``diagnosis``, ``action``, ``stop``), ``waypoint`` (one line: four spaces, "[", three
    numbers separated by ", ", "]") and ``num``.
    """
    v = get_variant(variant)
    if not isinstance(decimals, int) or isinstance(decimals, bool) or decimals < 0:
        raise ValueError(f"decimals must be a non-negative int, got {decimals!r}")
    if not isinstance(max_int_digits, int) or isinstance(max_int_digits, bool) or max_int_digits < 1:
        raise ValueError(f"max_int_digits must be a positive int, got {max_int_digits!r}")
    # the root: literal pieces and rule references, merged so that literals stay long
    parts: list[str] = []
    text = "{\n"
    for f in v.fields:
        text += f'  "{f}": "'
        parts += [_lit(text), f]
        text = '",\n'
    text += f'  "{WAYPOINTS_KEY}": [\n'
    parts.append(_lit(text))
    for k in range(N_WAYPOINTS):
        parts.append("waypoint")
        parts.append(_lit(",\n" if k < N_WAYPOINTS - 1 else "\n  ]\n}"))
    lines = ["root ::= " + " ".join(parts)]
    for f in v.fields:
        lines.append(f"{f} ::= " + " | ".join(_lit(x) for x in _ENUMS[f]))
    lines.append('waypoint ::= "    [" num ", " num ", " num "]"')
    frac = f' "." [0-9]{{{decimals}}}' if decimals > 0 else ""
    # no leading zero (JSON): "0" or 1..max_int_digits digits starting with 1-9
    ints = "[0-9]" if max_int_digits == 1 else f'("0" | [1-9] [0-9]{{0,{max_int_digits - 1}}})'
    lines.append(f'num ::= "-"? {ints}{frac}')
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- tokenizer side


_SHIFTS = torch.arange(32, dtype=torch.int32)


def unpack_mask(bitmask: torch.Tensor, vocab_size: int) -> torch.Tensor:
    """(..., ceil(V/32)) int32 bitmask -> (..., V) bool."""
    bits = (bitmask.unsqueeze(-1) >> _SHIFTS) & 1
    return bits.reshape(*bitmask.shape[:-1], -1)[..., :vocab_size].bool()


def pack_ids(token_ids: Sequence[int], n_words: int) -> torch.Tensor:
    """A bitmask row (int32, n_words) allowing exactly `token_ids`."""
    words = [0] * n_words
    for t in token_ids:
        words[t // 32] |= 1 << (t % 32)
    return torch.tensor([w - (1 << 32) if w >= (1 << 31) else w for w in words], dtype=torch.int32)


def allowed_ids(row_bitmask: torch.Tensor, vocab_size: int, limit: int) -> list[int]:
    """Up to `limit` allowed token ids of one bitmask row."""
    ids = torch.nonzero(unpack_mask(row_bitmask, vocab_size)).flatten()
    return ids[:limit].tolist()


def is_literal(decoded_vocab: Sequence[bytes], token_id: int, jump_forward: str) -> bool:
    if not jump_forward or token_id < 0 or token_id >= len(decoded_vocab):
        return False
    b = decoded_vocab[token_id]
    return bool(b) and jump_forward.encode("utf-8").startswith(b)


def jump_forward_text(matcher) -> str:
    """The text the grammar forces next from the matcher's state (xgrammar's
    ``find_jump_forward_string``: the longest string every continuation starts with; "" at a
    real choice -- an enum value, a sign or a digit -- or once the answer is complete).
    Does not change the matcher."""
    return str(matcher.find_jump_forward_string())
