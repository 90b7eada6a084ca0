"""Grammar-constrained decoding of the answer (xgrammar >= 0.2, HF ``generate``).

The grammar (:func:`answer_grammar`) accepts exactly the canonical text of
:func:`dbfly.prompting.serialize_answer` for a variant: the keys, the punctuation, the
two-space indentation and the line breaks are literals; the enum fields are alternatives of
their vocabularies; every number is ``-?`` + 1..`max_int_digits` digits without a leading
zero (JSON) + "." + exactly `decimals` digits (so |value| < 10**max_int_digits, i.e. < 100 m
by default, within ``parse_answer``'s ``max_abs``); exactly five waypoint lines (a value
that ``serialize_answer`` rounds to 100.0000 or more is therefore outside the grammar).
Every text it accepts parses with :func:`dbfly.prompting.parse_answer` with ``parse_ok``
True ("-0.0000" is allowed and parses; ``serialize_answer`` itself never prints it).

Decoding (:class:`GrammarLogitsProcessor`): one xgrammar matcher per batch row; at each step
the row's previously generated token is fed to its matcher, the matcher's token bitmask is
applied to the row's scores. When the grammar is complete only the end tokens
(`end_token_ids`, default ``<|im_end|>`` if in the vocabulary, else eos) are allowed; after
the matcher accepted one (it is then terminated) the row is forced to an end token at every
later step (HF pads finished rows anyway when the end ids are generate's ``eos_token_id``).
Rows are independent. Pass ``eos_token_id=constraint.end_token_ids`` to ``generate``.

Decoding statistics (forced vs choice tokens): model/logits.py.
"""
from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from dbfly.variants import Variant, get_variant

from .grammar import (allowed_ids, answer_grammar, is_literal, jump_forward_text, pack_ids, unpack_mask,  # noqa: F401
                      xgrammar_lib)
from .logits import GrammarLogitsProcessor, forced_fraction, token_stats  # noqa: F401

__all__ = [
    "answer_grammar", "vocab_hash", "default_end_token_ids", "AnswerConstraint",
    "GrammarLogitsProcessor", "ReplayStats", "jump_forward_text", "forced_fraction", "token_stats",
]

def vocab_hash(tokenizer, vocab_size: "int | None" = None) -> str:
    """A digest of the tokenizer's vocabulary (token -> id), its class and the mask size."""
    items = sorted(tokenizer.get_vocab().items(), key=lambda kv: kv[1])
    h = hashlib.sha256()
    h.update(type(tokenizer).__name__.encode())
    h.update(str(vocab_size).encode())
    h.update(json.dumps(items, ensure_ascii=False).encode())
    return h.hexdigest()[:32]


def default_end_token_ids(tokenizer) -> list[int]:
    """``[id of "<|im_end|>"]`` when the vocabulary has it, else ``[eos_token_id]``."""
    vocab = tokenizer.get_vocab()
    if "<|im_end|>" in vocab:
        return [int(vocab["<|im_end|>"])]
    if tokenizer.eos_token_id is None:
        raise ValueError("the tokenizer has neither <|im_end|> nor an eos token; pass end_token_ids")
    return [int(tokenizer.eos_token_id)]


_LOCK = threading.Lock()
_INFO_CACHE: dict[tuple, Any] = {}  # (vocab hash, vocab size, end ids) -> (TokenizerInfo, GrammarCompiler, decoded vocab | None)
_GRAMMAR_CACHE: dict[tuple, Any] = {}  # (vocab key, grammar text) -> CompiledGrammar
CACHE_STATS = {"compiled": 0, "hits": 0}  # for tests / diagnostics


@dataclass
class ReplayStats:
    """Result of :meth:`AnswerConstraint.replay` (a token sequence fed to a fresh matcher)."""
    n_tokens: int  # tokens fed (up to and including the rejected one, if any)
    accepted: bool  # every token was accepted
    rejected_at: "int | None"  # index of the first rejected token
    completed: bool  # the grammar's root was fully matched after the accepted tokens
    terminated: bool  # an end token was accepted after completion
    forced: int  # positions whose token's text the grammar dictated (see module docstring)
    choice: int  # the other positions (forced + choice = n_tokens)
    single_option: int  # forced positions where the grammar allowed exactly one token / only end tokens

    @property
    def forced_fraction(self) -> float:
        return forced_fraction(self.forced, self.choice)


class AnswerConstraint:
    """The answer grammar of `variant`, compiled for `tokenizer` (a HF fast tokenizer).

    `end_token_ids`: the tokens allowed once the answer is complete (default
    :func:`default_end_token_ids`). `vocab_size`: the model's vocabulary (lm_head) size when it
    differs from the tokenizer's; default the tokenizer's (max id + 1, as xgrammar detects it);
    score columns beyond the mask are set to -inf (a padded lm_head). `backend`: xgrammar's ``apply_token_bitmask_inplace`` backend;
    "auto" = "cpu" for CPU scores and "torch_native" otherwise.

    Compiled grammars are cached per (vocabulary hash, mask size, end ids, grammar text), i.e.
    per (tokenizer, variant fields, decimals, max_int_digits), across instances.
    """

    def __init__(self, tokenizer, variant: "str | Variant", *, decimals: int = 4, max_int_digits: int = 2,
                 end_token_ids: "int | Sequence[int] | None" = None, vocab_size: "int | None" = None,
                 backend: str = "auto"):
        xgr = xgrammar_lib()
        self.tokenizer = tokenizer
        self.variant = get_variant(variant)
        self.decimals, self.max_int_digits = decimals, max_int_digits
        if end_token_ids is None:
            end_token_ids = default_end_token_ids(tokenizer)
        elif isinstance(end_token_ids, int):
            end_token_ids = [end_token_ids]
        self.end_token_ids: list[int] = sorted({int(i) for i in end_token_ids})
        if not self.end_token_ids:
            raise ValueError("end_token_ids cannot be empty")
        self.backend = backend
        self.grammar = answer_grammar(self.variant, decimals=decimals, max_int_digits=max_int_digits)
        self.vocab_hash = vocab_hash(tokenizer, vocab_size)
        info_key = (self.vocab_hash, vocab_size, tuple(self.end_token_ids))
        with _LOCK:
            if info_key not in _INFO_CACHE:
                info = xgr.TokenizerInfo.from_huggingface(tokenizer, vocab_size=vocab_size,
                                                          stop_token_ids=list(self.end_token_ids))
                _INFO_CACHE[info_key] = (info, xgr.GrammarCompiler(info), None)
            info, compiler, decoded = _INFO_CACHE[info_key]
            key = (info_key, self.grammar)
            if key in _GRAMMAR_CACHE:
                CACHE_STATS["hits"] += 1
            else:
                _GRAMMAR_CACHE[key] = compiler.compile_grammar(self.grammar)
                CACHE_STATS["compiled"] += 1
            self.compiled = _GRAMMAR_CACHE[key]
        self.tokenizer_info = info
        self.vocab_size: int = int(info.vocab_size)
        if max(self.end_token_ids) >= self.vocab_size:
            raise ValueError(f"end token ids {self.end_token_ids} outside the vocabulary ({self.vocab_size})")
        self._info_key = info_key
        self._decoded: "list[bytes] | None" = decoded

    # -- matchers

    def new_matcher(self):
        """A fresh xgrammar ``GrammarMatcher`` whose stop tokens are `end_token_ids`."""
        return xgrammar_lib().GrammarMatcher(self.compiled, override_stop_tokens=list(self.end_token_ids))

    def new_matchers(self, batch_size: int) -> list:
        return [self.new_matcher() for _ in range(int(batch_size))]

    def logits_processor(self, batch_size: int, prompt_length: "int | None" = None) -> "GrammarLogitsProcessor":
        return GrammarLogitsProcessor(self, batch_size, prompt_length)

    @property
    def decoded_vocab(self) -> list[bytes]:
        """The vocabulary as raw bytes (xgrammar's decoding), cached per tokenizer."""
        if self._decoded is None:
            decoded = [bytes(b) for b in self.tokenizer_info.decoded_vocab]
            with _LOCK:
                info, compiler, _ = _INFO_CACHE[self._info_key]
                _INFO_CACHE[self._info_key] = (info, compiler, decoded)
            self._decoded = decoded
        return self._decoded

    # -- offline checks

    def accepts(self, text: str) -> bool:
        """Whether `text` is exactly a complete answer (string-level, tokenizer-independent)."""
        m = self.new_matcher()
        return bool(m.accept_string(text)) and m.is_completed()

    def replay(self, token_ids: Iterable[int]) -> ReplayStats:
        """Feed `token_ids` (generated tokens, without the prompt) to a fresh matcher, counting
        forced / choice / single-option positions as the logits processor does; stops at the
        first rejected token or at termination (the rejected token is counted)."""
        m = self.new_matcher()
        bitmask = xgrammar_lib().allocate_token_bitmask(1, self.vocab_size)
        ends = set(self.end_token_ids)
        forced = choice = single = n = 0
        rejected = None
        for t in token_ids:
            if m.is_terminated():
                break
            t = int(t)
            m.fill_next_token_bitmask(bitmask, 0)
            allowed = allowed_ids(bitmask[0], self.vocab_size, limit=len(ends) + 1)
            if len(allowed) == 1 or (allowed and set(allowed) <= ends):
                forced += 1
                single += 1
            elif is_literal(self.decoded_vocab, t, jump_forward_text(m)):
                forced += 1
            else:
                choice += 1
            n += 1
            if not m.accept_token(t):
                rejected = n - 1
                break
        return ReplayStats(n_tokens=n, accepted=rejected is None, rejected_at=rejected,
                           completed=bool(m.is_completed()), terminated=bool(m.is_terminated()),
                           forced=forced, choice=choice, single_option=single)
