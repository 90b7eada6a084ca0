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

Statistics ("generated tokens: free vs constrained"). Every generated position of a row,
from its first generated token up to and including the end token (or the last token when
``max_new_tokens`` cut the answer), is counted once, as one of

- ``forced_tokens[i]``: the token's text was entirely dictated by the grammar -- it lies
  inside the text the grammar forced at that point (xgrammar's jump-forward string,
  :func:`jump_forward_text`), or the grammar allowed a single token (or only end tokens);
- ``choice_tokens[i]``: the token carried a decision -- (part of) an enum value, a sign, a
  digit, or a token that runs from forced text into such a choice;

so ``forced_tokens[i] + choice_tokens[i]`` is the row's generated length. That is the meaning
of constrained decoding here: the model only chooses the enum values and the digits; the
keys, punctuation and whitespace are forced by the grammar (the model at most picks how a
forced piece of text is split into tokens). ``single_option_tokens[i]`` (a subset of the
forced positions) is the strict count: positions where the grammar allowed exactly one token
(or only end tokens). With a BPE vocabulary a forced literal usually still admits several
tokens (a shorter prefix token or a longer merge), so the strict count is much smaller: for
the canonical tokenization of a full answer with the 600-token BPE of the tests, about 30 of
140 tokens, where the text-level count gives about 77 forced and 63 choice.

Classification happens when the chosen token is seen, i.e. at the next step; a row's last
token (cut by ``max_new_tokens``) is counted as a choice unless
:meth:`GrammarLogitsProcessor.finalize` gets generate's output (an end token is always
classified at once: the grammar allows nothing else).
"""
from __future__ import annotations

import hashlib
import json
import math
import threading
import warnings
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import torch
from transformers import LogitsProcessor

from dbfly.variants import Variant, get_variant

from .grammar import _allowed_ids, _is_literal, _pack, _unpack, answer_grammar, jump_forward_text  # noqa: F401

__all__ = [
    "answer_grammar", "vocab_hash", "default_end_token_ids", "AnswerConstraint",
    "GrammarLogitsProcessor", "ReplayStats", "jump_forward_text", "forced_fraction", "token_stats",
]

def _xgr():
    try:
        import xgrammar
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("constrained decoding needs xgrammar: pip install 'dbfly[constrained]' "
                          "(or pip install xgrammar)") from e
    return xgrammar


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
        xgr = _xgr()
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
        return _xgr().GrammarMatcher(self.compiled, override_stop_tokens=list(self.end_token_ids))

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
        bitmask = _xgr().allocate_token_bitmask(1, self.vocab_size)
        ends = set(self.end_token_ids)
        forced = choice = single = n = 0
        rejected = None
        for t in token_ids:
            if m.is_terminated():
                break
            t = int(t)
            m.fill_next_token_bitmask(bitmask, 0)
            allowed = _allowed_ids(bitmask[0], self.vocab_size, limit=len(ends) + 1)
            if len(allowed) == 1 or (allowed and set(allowed) <= ends):
                forced += 1
                single += 1
            elif _is_literal(self.decoded_vocab, t, jump_forward_text(m)):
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


# ----------------------------------------------------------------------------- helpers


def forced_fraction(forced: "int | Sequence[int] | GrammarLogitsProcessor",
                    choice: "int | Sequence[int] | None" = None) -> float:
    """forced / (forced + choice) over all rows (lists are summed); a
    :class:`GrammarLogitsProcessor` alone gives its own counts. NaN when nothing was counted."""
    if isinstance(forced, GrammarLogitsProcessor):
        forced, choice = forced.forced_tokens, forced.choice_tokens
    if choice is None:
        raise TypeError("forced_fraction needs choice counts (or a GrammarLogitsProcessor)")
    f = forced if isinstance(forced, (int, float)) else sum(forced)
    c = choice if isinstance(choice, (int, float)) else sum(choice)
    return f / (f + c) if f + c else math.nan


def token_stats(proc: "GrammarLogitsProcessor") -> dict:
    """Totals of a processor after generate (call :meth:`GrammarLogitsProcessor.finalize` first
    for rows cut by max_new_tokens): rows, generated (= forced + choice), forced, choice,
    forced_fraction, single_option (strict count, subset of forced), unresolved (last
    positions not yet classified, counted as choice), completed / terminated / rejected rows."""
    return proc.stats()


# ----------------------------------------------------------------------------- logits processor


class GrammarLogitsProcessor(LogitsProcessor):
    """Constrains a batch of rows (left padding) to the answer grammar; see the module docstring.

    `prompt_length`: the (padded) prompt length, i.e. ``input_ids.shape[1]`` given to
    ``generate``; None takes it from the first call. One instance per ``generate`` call.

    Per-row attributes: ``forced_tokens``, ``choice_tokens`` (sum = positions constrained so
    far = generated length up to and including the end token), ``single_option_tokens``,
    ``terminated`` (end token accepted), ``rejected`` (position of a token the matcher refused
    -- only possible if something outside the processor altered the choice; the row is then
    forced to the end token), ``matchers``.
    """

    supports_continuous_batching = False  # one matcher per fixed batch row

    def __init__(self, constraint: AnswerConstraint, batch_size: int, prompt_length: "int | None" = None):
        xgr = _xgr()
        self.constraint = constraint
        self.batch_size = int(batch_size)
        self.prompt_length = None if prompt_length is None else int(prompt_length)
        self.matchers = constraint.new_matchers(self.batch_size)
        self.vocab_size = constraint.vocab_size
        self.end_token_ids = list(constraint.end_token_ids)
        self._ends = set(self.end_token_ids)
        self.bitmask = xgr.allocate_token_bitmask(self.batch_size, self.vocab_size)
        self.forced_tokens = [0] * self.batch_size
        self.choice_tokens = [0] * self.batch_size
        self.single_option_tokens = [0] * self.batch_size
        self.rejected: "list[int | None]" = [None] * self.batch_size
        self._fed = [0] * self.batch_size  # generated tokens handled per row
        self._done = [False] * self.batch_size  # terminated or rejected: nothing more is fed
        self._pending: "list[str | None]" = [None] * self.batch_size  # forced text at a position not yet classified
        self._end_only = _pack(self.end_token_ids, self.bitmask.shape[1])
        self.steps = 0

    def _is_forced(self, allowed_row: torch.Tensor, count: int) -> bool:
        """Exactly one allowed token, or only end tokens."""
        if count == 1:
            return True
        if 0 < count <= len(self._ends):
            return set(torch.nonzero(allowed_row).flatten().tolist()) <= self._ends
        return False

    # -- state

    @property
    def terminated(self) -> list[bool]:
        return [bool(m.is_terminated()) for m in self.matchers]

    @property
    def completed(self) -> list[bool]:
        return [bool(m.is_completed()) for m in self.matchers]

    @property
    def generated_tokens(self) -> list[int]:
        return [f + c for f, c in zip(self.forced_tokens, self.choice_tokens)]

    def _feed(self, i: int, token: int) -> None:
        """Give row i's next generated token to its matcher."""
        self._fed[i] += 1
        if self._done[i]:
            return
        jf = self._pending[i]
        if jf is not None:
            if _is_literal(self.constraint.decoded_vocab, token, jf):  # counted as a choice so far
                self.choice_tokens[i] -= 1
                self.forced_tokens[i] += 1
            self._pending[i] = None
        m = self.matchers[i]
        if not m.accept_token(int(token)):
            self.rejected[i] = self._fed[i] - 1
            self._done[i] = True
            warnings.warn(f"row {i}: token {token} rejected by the answer grammar at generated position "
                          f"{self._fed[i] - 1}; forcing the end token", RuntimeWarning, stacklevel=3)
        elif m.is_terminated():
            self._done[i] = True

    def _sync(self, input_ids: torch.Tensor) -> None:
        if self.prompt_length is None:
            self.prompt_length = int(input_ids.shape[1])
        n_gen = int(input_ids.shape[1]) - self.prompt_length
        if n_gen < 0:
            raise RuntimeError(f"input_ids shorter ({input_ids.shape[1]}) than prompt_length ({self.prompt_length})")
        lo = min(self._fed)
        if n_gen > lo:
            new = input_ids[:, self.prompt_length + lo:].tolist()
            for i in range(self.batch_size):
                for t in new[i][self._fed[i] - lo:]:
                    self._feed(i, t)

    def __call__(self, input_ids: torch.LongTensor, scores: torch.FloatTensor) -> torch.FloatTensor:
        xgr = _xgr()
        if input_ids.shape[0] != self.batch_size:
            raise RuntimeError(f"batch of {input_ids.shape[0]} rows, processor built for {self.batch_size} "
                               "(one GrammarLogitsProcessor per generate call; no beams)")
        self._sync(input_ids)
        self.steps += 1
        active = [i for i in range(self.batch_size) if not self._done[i]]
        for i in active:
            self.matchers[i].fill_next_token_bitmask(self.bitmask, i)
        if active:
            allowed = _unpack(self.bitmask[active], self.vocab_size)
            counts = allowed.sum(-1).tolist()
            for k, i in enumerate(active):
                if self._is_forced(allowed[k], counts[k]):
                    self.forced_tokens[i] += 1
                    self.single_option_tokens[i] += 1
                else:  # provisionally a choice; forced if the chosen token is inside the forced text
                    self.choice_tokens[i] += 1
                    self._pending[i] = jump_forward_text(self.matchers[i]) or None
        for i in range(self.batch_size):
            if self._done[i]:  # after termination (or a rejection): only an end token
                self.bitmask[i] = self._end_only
        if scores.shape[-1] > self.vocab_size:  # model vocabulary padded beyond the mask
            scores[:, self.vocab_size:] = -math.inf
        backend = self.constraint.backend
        if backend == "auto":
            backend = "cpu" if scores.device.type == "cpu" else "torch_native"
        bitmask = self.bitmask if scores.device.type == "cpu" else self.bitmask.to(scores.device)
        xgr.apply_token_bitmask_inplace(scores, bitmask, vocab_size=min(self.vocab_size, scores.shape[-1]),
                                        backend=backend)
        return scores

    # -- after generate

    def finalize(self, sequences: "torch.Tensor | None" = None) -> "GrammarLogitsProcessor":
        """Feed the tokens generate produced after the last call (the last token of each row)
        so that the last position of a row cut by max_new_tokens is classified and
        ``completed`` / ``terminated`` are up to date.
        `sequences`: generate's output (prompt included). Idempotent."""
        if sequences is not None:
            self._sync(sequences)
        return self

    def stats(self) -> dict:
        """Totals over the rows (see :func:`token_stats`)."""
        forced, choice = sum(self.forced_tokens), sum(self.choice_tokens)
        return {
            "rows": self.batch_size,
            "generated": forced + choice,
            "forced": forced,
            "choice": choice,
            "forced_fraction": forced_fraction(forced, choice),
            "single_option": sum(self.single_option_tokens),
            "unresolved": sum(p is not None for p in self._pending),
            "completed": sum(self.completed),
            "terminated": sum(self.terminated),
            "rejected": sum(r is not None for r in self.rejected),
        }
