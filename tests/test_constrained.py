"""Grammar-constrained decoding of the answer (dbfly.model.constrained), CPU, no downloads.

A small byte-level BPE is trained here on serialized answers plus filler text, and a tiny
random-weight Llama is sized to it.
"""
import numpy as np
import pytest
import torch

import xgrammar  # noqa: F401  (required: a broken install fails here instead of skipping)
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import LlamaConfig, LlamaForCausalLM, LogitsProcessorList, PreTrainedTokenizerFast

from dbfly.model import constrained as C
from dbfly.model.constrained import (
    AnswerConstraint,
    GrammarLogitsProcessor,
    answer_grammar,
    default_end_token_ids,
    forced_fraction,
    jump_forward_text,
    token_stats,
)
from dbfly.vocab import ACTIONS, DIAGNOSES, DIRECTIONS
from dbfly.prompting import parse_answer, serialize_answer
from dbfly.variants import VARIANTS

SPECIALS = ["<|endoftext|>", "<|im_start|>", "<|im_end|>"]
FILLER = [
    "Fly to the red car parked near the tree. It's straight ahead.",
    "Fly to the white building with a flat roof. It's off to the front-left.",
    "You are an intelligent UAV navigation agent. Return a JSON object with keys.",
    "<|im_start|>system\nYou are a helpful assistant.<|im_end|>\n<|im_start|>user\nHello<|im_end|>\n",
]


def random_waypoints(rng):
    scale = rng.choice([0.001, 0.1, 1.0, 10.0], size=(5, 3))
    return np.clip(rng.normal(0.0, 3.0, (5, 3)) * scale, -99.99, 99.99)


def random_answer(rng, variant):
    return serialize_answer(str(rng.choice(DIRECTIONS)), str(rng.choice(DIAGNOSES)), str(rng.choice(ACTIONS)),
                            bool(rng.random() < 0.3), random_waypoints(rng), variant)


def train_tokenizer(specials=SPECIALS, vocab_size=600, seed=0):
    rng = np.random.default_rng(seed)
    corpus = [random_answer(rng, v) for v in VARIANTS for _ in range(30)] + FILLER * 10
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=list(specials), show_progress=False,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(corpus, trainer)
    return PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|endoftext|>", pad_token="<|endoftext|>",
                                   padding_side="left")


@pytest.fixture(scope="module")
def tok():
    return train_tokenizer()


@pytest.fixture(scope="module")
def model(tok):
    torch.manual_seed(0)
    cfg = LlamaConfig(vocab_size=len(tok), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                      num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=1024,
                      bos_token_id=None, eos_token_id=tok.eos_token_id, pad_token_id=tok.pad_token_id)
    return LlamaForCausalLM(cfg).eval()


PROMPTS = [
    "<|im_start|>user\nFly to the red car.<|im_end|>\n<|im_start|>assistant\n",
    "<|im_start|>assistant\n",
    "<|im_start|>user\nFly to the white building with a flat roof. It's off to the front-left.<|im_end|>\n"
    "<|im_start|>assistant\n",
]


def im_end(tok):
    return tok.convert_tokens_to_ids("<|im_end|>")


# ----------------------------------------------------------------------------- the grammar


def test_grammar_text():
    g = answer_grammar("full")
    assert g.startswith("root ::= ")
    for f in ("target_direction", "diagnosis", "action", "stop"):
        assert f"\n{f} ::= " in g
    assert '"forward_left"' in g and '"yes" | "no"' in g
    g0 = answer_grammar("wo_vgsd")
    assert "diagnosis" not in g0 and "stop ::=" not in g0 and "waypoints_body" in g0
    assert answer_grammar("full", decimals=2).endswith('"." [0-9]{2}\n')
    with pytest.raises(ValueError):
        answer_grammar("full", decimals=-1)
    with pytest.raises(ValueError):
        answer_grammar("nope")


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_accepts_serialized_answers(tok, variant):
    c = AnswerConstraint(tok, variant)
    rng = np.random.default_rng(sorted(VARIANTS).index(variant))
    for k in range(8):
        wp = np.zeros((5, 3)) if k == 0 else random_waypoints(rng)
        text = random_answer(rng, variant) if k else serialize_answer("down", "fine_realign", "hover", True, wp, variant)
        assert c.accepts(text), text
        ids = tok.encode(text) + c.end_token_ids
        r = c.replay(ids)
        assert r.accepted and r.completed and r.terminated and r.n_tokens == len(ids), (r, text)
        assert r.forced + r.choice == len(ids) and 0 <= r.single_option <= r.forced
        # text without the end token: complete, not terminated
        r = c.replay(tok.encode(text))
        assert r.accepted and r.completed and not r.terminated


def _full_text():
    wp = [[0.0645, 0.0053, 0.9899], [1.5, -2.25, 3.0], [10.0, 0.0, -0.5], [-12.3456, 7.0, 0.0], [0.1, 0.2, 0.3]]
    return serialize_answer("down", "approach_and_contract", "descend", False, wp, "full")


MALFORMED = {
    "missing_key": lambda t: t.replace('  "stop": "no",\n', ""),
    "sixth_waypoint": lambda t: t.replace("[0.1000, 0.2000, 0.3000]", "[0.1000, 0.2000, 0.3000],\n    [0.1000, 0.2000, 0.3000]"),
    "four_waypoints": lambda t: t.replace(",\n    [0.1000, 0.2000, 0.3000]", ""),
    "exponent": lambda t: t.replace("0.9899", "1e9"),
    "exponent_after_decimals": lambda t: t.replace("0.9899", "0.9899e9"),
    "nan": lambda t: t.replace("0.9899", "NaN"),
    "infinity": lambda t: t.replace("0.9899", "Infinity"),
    "wrong_enum": lambda t: t.replace('"descend"', '"climb"'),
    "enum_case": lambda t: t.replace('"descend"', '"Descend"'),
    "stop_bool": lambda t: t.replace('"no"', "false"),
    "extra_key": lambda t: t.replace('  "stop"', '  "note": "x",\n  "stop"'),
    "three_decimals": lambda t: t.replace("0.9899", "0.989"),
    "too_large": lambda t: t.replace("-12.3456", "-123.3456"),
    "leading_zero": lambda t: t.replace("1.5000", "01.5000"),
    "compact_json": lambda t: t.replace("\n  ", "").replace("\n", ""),
    "single_quotes": lambda t: t.replace('"down"', "'down'"),
    "trailing_text": lambda t: t + "\nDone.",
}


def test_rejects_malformed(tok):
    c = AnswerConstraint(tok, "full")
    good = _full_text()
    assert c.accepts(good)
    for name, f in MALFORMED.items():
        bad = f(good)
        assert bad != good, name
        assert not c.accepts(bad), name
        r = c.replay(tok.encode(bad) + c.end_token_ids)
        assert not (r.accepted and r.terminated), name
    # without fields: a stray deliberation key is not accepted
    c0 = AnswerConstraint(tok, "wo_vgsd")
    assert not c0.accepts(good)
    assert c0.accepts(serialize_answer(None, None, None, None, np.ones((5, 3)), "wo_vgsd"))


def test_negative_zero_allowed_and_parses(tok):
    c = AnswerConstraint(tok, "wo_vgsd")
    text = serialize_answer(None, None, None, None, np.ones((5, 3)), "wo_vgsd").replace("1.0000", "-0.0000", 1)
    assert c.accepts(text)
    assert parse_answer(text, "wo_vgsd").parse_ok


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_grammar_output_parses(tok, variant):
    """Random walks over the allowed tokens: each finished text parses with parse_ok."""
    c = AnswerConstraint(tok, variant)
    gen = torch.Generator().manual_seed(1)
    bitmask = C.xgrammar_lib().allocate_token_bitmask(1, c.vocab_size)
    for _ in range(3):
        m = c.new_matcher()
        ids = []
        while not m.is_terminated():
            m.fill_next_token_bitmask(bitmask, 0)
            allowed = torch.nonzero(C.unpack_mask(bitmask[0], c.vocab_size)).flatten()
            t = int(allowed[torch.randint(len(allowed), (1,), generator=gen)])
            assert m.accept_token(t)
            ids.append(t)
            assert len(ids) < 2000
        assert ids[-1] in c.end_token_ids
        text = tok.decode(ids[:-1])
        d = parse_answer(text, variant)
        assert d.parse_ok, (d.fallbacks, text)
        assert c.accepts(text)


def test_jump_forward_text(tok):
    c = AnswerConstraint(tok, "full")
    m = c.new_matcher()
    assert jump_forward_text(m) == '{\n  "target_direction": "'
    assert m.accept_string('{\n  "target_direction": "d')
    assert jump_forward_text(m) == 'own",\n  "diagnosis": "'
    assert m.accept_string('own",\n  "diagnosis": "')
    assert jump_forward_text(m) == ""  # a real choice
    c0 = AnswerConstraint(tok, "wo_vgsd")
    m0 = c0.new_matcher()
    assert jump_forward_text(m0) == '{\n  "waypoints_body": [\n    ['
    assert m0.accept_string('{\n  "waypoints_body": [\n    [12')
    assert jump_forward_text(m0) == "."  # two integer digits at most


def test_compiled_grammar_cache(tok):
    a = AnswerConstraint(tok, "wo_corr")
    before = dict(C.CACHE_STATS)
    b = AnswerConstraint(tok, "wo_corr")
    assert b.compiled is a.compiled and C.CACHE_STATS["hits"] == before["hits"] + 1
    assert C.CACHE_STATS["compiled"] == before["compiled"]
    d = AnswerConstraint(tok, "wo_corr", decimals=3)
    assert d.compiled is not a.compiled and C.CACHE_STATS["compiled"] == before["compiled"] + 1
    assert len(a.new_matchers(4)) == 4


def test_end_tokens(tok):
    assert default_end_token_ids(tok) == [im_end(tok)]
    assert AnswerConstraint(tok, "full").end_token_ids == [im_end(tok)]
    c = AnswerConstraint(tok, "full", end_token_ids=tok.eos_token_id)
    assert c.end_token_ids == [tok.eos_token_id]
    text = _full_text()
    assert c.replay(tok.encode(text) + [tok.eos_token_id]).terminated
    r = c.replay(tok.encode(text) + [im_end(tok)])
    assert not r.accepted and r.completed and not r.terminated
    # a tokenizer without <|im_end|>: eos
    plain = train_tokenizer(specials=["<|endoftext|>"], vocab_size=400)
    assert default_end_token_ids(plain) == [plain.eos_token_id]


def test_forced_fraction():
    assert forced_fraction(3, 1) == 0.75
    assert forced_fraction([2, 1], [1, 0]) == 0.75
    assert np.isnan(forced_fraction(0, 0))


# ----------------------------------------------------------------------------- generate


def _generate(model, tok, constraint, max_new_tokens=400, eos=None):
    enc = tok(PROMPTS, return_tensors="pt", padding=True)
    assert (enc["attention_mask"][:, 0] == 0).any()  # left padding in use
    plen = enc["input_ids"].shape[1]
    proc = GrammarLogitsProcessor(constraint, len(PROMPTS), plen)
    out = model.generate(**enc, max_new_tokens=max_new_tokens, do_sample=False,
                         logits_processor=LogitsProcessorList([proc]),
                         eos_token_id=constraint.end_token_ids if eos is None else eos,
                         pad_token_id=tok.pad_token_id)
    proc.finalize(out)
    return out[:, plen:], proc


def _length_to_end(row, end_ids):
    return next((i + 1 for i, t in enumerate(row) if t in end_ids), len(row))


@pytest.mark.parametrize("variant", ["full", "wo_vgsd"])
def test_generate_constrained_parses(tok, model, variant):
    c = AnswerConstraint(tok, variant)
    new, proc = _generate(model, tok, c)
    assert proc.terminated == [True] * 3 and proc.rejected == [None] * 3
    for i, row in enumerate(new.tolist()):
        text = tok.decode(row, skip_special_tokens=True)
        d = parse_answer(text, variant)
        assert d.parse_ok, (d.fallbacks, text)
        n = _length_to_end(row, c.end_token_ids)
        assert row[n - 1] == im_end(tok)
        assert proc.forced_tokens[i] + proc.choice_tokens[i] == n
        assert proc.generated_tokens[i] == n
        assert 0 < proc.single_option_tokens[i] <= proc.forced_tokens[i]
        r = c.replay(row[:n])  # the offline count agrees with the processor's
        assert (r.forced, r.choice, r.single_option) == (proc.forced_tokens[i], proc.choice_tokens[i],
                                                         proc.single_option_tokens[i])
        if variant == "full":
            assert proc.forced_tokens[i] > proc.choice_tokens[i]
    s = token_stats(proc)
    assert s["generated"] == s["forced"] + s["choice"] == sum(_length_to_end(r, c.end_token_ids) for r in new.tolist())
    assert s["completed"] == s["terminated"] == 3 and s["rejected"] == 0 and s["unresolved"] == 0
    assert 0 < s["forced_fraction"] < 1


def test_free_decoding_does_not_parse(tok, model):
    enc = tok(PROMPTS, return_tensors="pt", padding=True)
    plen = enc["input_ids"].shape[1]
    out = model.generate(**enc, max_new_tokens=80, do_sample=False, pad_token_id=tok.pad_token_id)
    for variant in ("full", "wo_vgsd"):
        for row in out[:, plen:]:
            assert not parse_answer(tok.decode(row, skip_special_tokens=True), variant).parse_ok


def test_end_forced_after_termination(tok, model):
    """generate not told to stop on <|im_end|>: after the answer the rows repeat the end token."""
    c = AnswerConstraint(tok, "wo_vgsd")
    new, proc = _generate(model, tok, c, max_new_tokens=160, eos=tok.eos_token_id)
    for i, row in enumerate(new.tolist()):
        n = _length_to_end(row, c.end_token_ids)
        assert n < len(row) and set(row[n - 1:]) == {im_end(tok)}
        assert parse_answer(tok.decode(row[:n - 1]), "wo_vgsd").parse_ok
        assert proc.generated_tokens[i] == n  # positions after termination are not counted


def test_cut_by_max_new_tokens(tok, model):
    c = AnswerConstraint(tok, "full")
    new, proc = _generate(model, tok, c, max_new_tokens=30)
    assert proc.terminated == [False] * 3 and proc.completed == [False] * 3
    assert proc.generated_tokens == [30] * 3 and token_stats(proc)["unresolved"] == 0
    for row in new.tolist():
        r = c.replay(row)
        assert r.accepted and not r.completed
