"""Grammar-constrained decoding inside HF ``generate``: the logits processor of an
:class:`~dbfly.model.constrained.AnswerConstraint`, and its token statistics.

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

import math
import warnings
from typing import Sequence

import torch
from transformers import LogitsProcessor

from .grammar import is_literal, pack_ids, unpack_mask, xgrammar_lib, jump_forward_text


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

    def __init__(self, constraint, batch_size: int, prompt_length: "int | None" = None):
        xgr = xgrammar_lib()
        self.constraint = constraint  # an AnswerConstraint (model/constrained.py)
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
        self._end_only = pack_ids(self.end_token_ids, self.bitmask.shape[1])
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
            if is_literal(self.constraint.decoded_vocab, token, jf):  # counted as a choice so far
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
        xgr = xgrammar_lib()
        if input_ids.shape[0] != self.batch_size:
            raise RuntimeError(f"batch of {input_ids.shape[0]} rows, processor built for {self.batch_size} "
                               "(one GrammarLogitsProcessor per generate call; no beams)")
        self._sync(input_ids)
        self.steps += 1
        active = [i for i in range(self.batch_size) if not self._done[i]]
        for i in active:
            self.matchers[i].fill_next_token_bitmask(self.bitmask, i)
        if active:
            allowed = unpack_mask(self.bitmask[active], self.vocab_size)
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
