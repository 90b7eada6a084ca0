"""The tiny Qwen3-VL model, loading, encoding (label masking) and collation (fast, CPU)."""
from __future__ import annotations

import copy
import json
import os

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from dbfly.model.encoding import IGNORE_INDEX, Collator, encode_example, model_inputs
from dbfly.model.loading import (ModelDirError, load_model_and_processor, resize_views, resolve_dtype,
                                 visual_tokens_per_image)
from dbfly.model.tiny import (QWEN_SPECIAL_TOKENS, STAMP_FILE, TINY_DEFAULTS, build_tiny_model, ensure_tiny_model, read_stamp,
                              tiny_settings)
from dbfly.prompting import build_messages, serialize_answer, system_prompt, user_prompt
from dbfly.variants import VARIANTS

IMAGE_SIZE = 64
TOKENS_PER_IMAGE = (IMAGE_SIZE // 16) ** 2 // 4  # (64/16)^2 patches, 2x2 merged -> 4
VISION = "<|vision_start|><|image_pad|><|vision_end|>"
SEQ_KEYS = ("input_ids", "attention_mask", "mm_token_type_ids", "labels")


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    return ensure_tiny_model(tmp_path_factory.mktemp("tiny_cache"), seed=0, image_size=IMAGE_SIZE)


@pytest.fixture(scope="module")
def loaded(tiny_dir):
    return load_model_and_processor(tiny_dir)


@pytest.fixture(scope="module")
def model(loaded):
    return loaded[0]


@pytest.fixture(scope="module")
def processor(loaded):
    return loaded[1]


def _views(rng):
    return [rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8) for _ in range(2)]


def _answer(rng, variant="full"):
    return serialize_answer("front_left", "lateral_realign_left", "forward_left", "no",
                            rng.normal(0, 1.5, (5, 3)), variant, decimals=4)


INSTRUCTIONS = ("Fly to the red car on the road.",
                "Fly to the white truck on the city street near the big grey warehouse by the water.")


def _example(processor, rng, i=0, train=True, variant="full"):
    ans = _answer(rng, variant) if train else None
    msgs = build_messages(INSTRUCTIONS[i % 2], "front", "corridor_centered", variant, answer=ans)
    return encode_example(processor, msgs, _views(rng), train=train), ans


def _unbatch(ex):
    # the model's inputs and labels (the decision mask is the loss's, not the model's)
    return {k: (v[None] if k in SEQ_KEYS else v) for k, v in ex.items() if k != "decision_mask"}


# ----------------------------------------------------------------------------- build


def test_model_dir_and_stamp(tiny_dir, model, processor):
    assert tiny_dir.name.startswith("tiny-qwen3vl-")
    stamp = read_stamp(tiny_dir)
    assert stamp["hash"] == tiny_dir.name.removeprefix("tiny-qwen3vl-")
    assert stamp["settings"] == tiny_settings(0, IMAGE_SIZE)
    assert type(model).__name__ == "Qwen3VLForConditionalGeneration"
    assert type(processor).__name__ == "Qwen3VLProcessor"
    cfg = model.config
    tok = processor.tokenizer
    assert cfg.tie_word_embeddings
    assert model.lm_head.weight.data_ptr() == model.model.language_model.embed_tokens.weight.data_ptr()
    assert cfg.text_config.vocab_size == len(tok) == TINY_DEFAULTS["vocab_size"] == 3072
    ids = [tok.convert_tokens_to_ids(t) for t in QWEN_SPECIAL_TOKENS]
    assert ids == list(range(ids[0], ids[0] + len(ids))) and all(t in tok.all_special_tokens for t in QWEN_SPECIAL_TOKENS)
    assert cfg.image_token_id == tok.convert_tokens_to_ids("<|image_pad|>")
    assert cfg.video_token_id == tok.convert_tokens_to_ids("<|video_pad|>")
    assert cfg.vision_start_token_id == tok.convert_tokens_to_ids("<|vision_start|>")
    assert cfg.vision_end_token_id == tok.convert_tokens_to_ids("<|vision_end|>")
    assert tok.eos_token == "<|im_end|>" and tok.pad_token == "<|endoftext|>"
    assert model.generation_config.eos_token_id == [tok.convert_tokens_to_ids("<|im_end|>"), tok.pad_token_id]
    v = cfg.vision_config
    assert (v.patch_size, v.temporal_patch_size, v.spatial_merge_size, v.out_hidden_size) == (16, 2, 2, 64)
    ip = processor.image_processor
    assert (ip.patch_size, ip.temporal_patch_size, ip.merge_size) == (16, 2, 2)
    assert visual_tokens_per_image(processor, IMAGE_SIZE) == TOKENS_PER_IMAGE == 4


def test_from_pretrained_round_trip_identical_logits(tiny_dir, model, processor, tmp_path):
    from transformers import AutoConfig, Qwen3VLForConditionalGeneration

    ex, _ = _example(processor, np.random.default_rng(1))
    batch = _unbatch(ex)
    with torch.no_grad():
        ref = model(**batch).logits
    from dbfly.model.tiny import lowpass_patch_init

    # init with the seed (HF's init, then the low-pass patch filters drawn next) -> same weights as saved
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        fresh = Qwen3VLForConditionalGeneration(AutoConfig.from_pretrained(tiny_dir, local_files_only=True)).eval()
        lowpass_patch_init(fresh.model.visual.patch_embed.proj.weight, 0.1)
    # save -> load again
    model.save_pretrained(tmp_path / "again")
    again = type(model).from_pretrained(tmp_path / "again", local_files_only=True).eval()
    with torch.no_grad():
        assert torch.equal(fresh(**batch).logits, ref)
        assert torch.equal(again(**batch).logits, ref)
    assert torch.isfinite(ref).all()


def test_build_is_deterministic_and_cached(tiny_dir, tmp_path):
    other = build_tiny_model(tmp_path / "b", seed=0, image_size=IMAGE_SIZE)
    for name in ("model.safetensors", "tokenizer.json", "tokenizer_config.json", "config.json",
                 "processor_config.json", "chat_template.jinja", "generation_config.json", STAMP_FILE):
        assert (other / name).read_bytes() == (tiny_dir / name).read_bytes(), name
    # ensure_tiny_model reuses the directory (no rebuild)
    mtime = os.stat(tiny_dir / "model.safetensors").st_mtime_ns
    assert ensure_tiny_model(tiny_dir.parent, seed=0, image_size=IMAGE_SIZE) == tiny_dir
    assert os.stat(tiny_dir / "model.safetensors").st_mtime_ns == mtime
    assert not [p for p in tiny_dir.parent.iterdir() if p.name.startswith(".")]  # no temp dir left behind


def test_settings_are_validated():
    with pytest.raises(ValueError, match="unknown"):
        tiny_settings(0, 64, hidden=3)
    with pytest.raises(ValueError, match="mrope_section"):
        tiny_settings(0, 64, head_dim=24)  # default mrope [4,2,2] does not sum to 12
    tiny_settings(0, 64, head_dim=24, mrope_section=[4, 4, 4])
    with pytest.raises(ValueError, match="multiple of 32"):
        tiny_settings(0, 48)
    with pytest.raises(ValueError, match="deepstack"):
        tiny_settings(0, 64, deepstack_visual_indexes=[2])
    with pytest.raises(ValueError, match="patch_size"):
        tiny_settings(0, 64, patch_size=14)


def test_patch_8_quadruples_the_visual_tokens(tmp_path):
    """patch_size=8: (64 / (2*8))**2 = 16 visual tokens per 64 px view instead of 4, in the
    vision config, the processor and the encoded prompt alike."""
    d = build_tiny_model(tmp_path / "p8", seed=0, image_size=IMAGE_SIZE, patch_size=8)
    model, proc = load_model_and_processor(d)
    assert model.config.vision_config.patch_size == proc.image_processor.patch_size == 8
    assert visual_tokens_per_image(proc, IMAGE_SIZE) == 16
    ex, _ = _example(proc, np.random.default_rng(0))
    assert int((ex["input_ids"] == model.config.image_token_id).sum()) == 2 * 16
    assert ex["pixel_values"].shape == (2 * 8 * 8, 3 * 2 * 8 * 8)  # 8x8 patches of 8 px per view, C*T*P*P
    with torch.no_grad():
        assert torch.isfinite(model(**_unbatch(ex)).logits).all()


# ----------------------------------------------------------------------------- tokenizer / template


def test_chat_template_and_image_tokens(processor):
    tok = processor.tokenizer
    ins, prior, corr = INSTRUCTIONS[0], "front_left", "corridor_left_deviation"
    msgs = build_messages(ins, prior, corr, "full")
    text = processor.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
    expected = ("<|im_start|>system\n" + system_prompt("full") + "<|im_end|>\n<|im_start|>user\n" + VISION * 2
                + user_prompt(ins, prior, corr, "full") + "<|im_end|>\n<|im_start|>assistant\n")
    assert text == expected
    assert tok.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True) == expected
    ans = _answer(np.random.default_rng(0))
    full = processor.apply_chat_template(build_messages(ins, prior, corr, "full", answer=ans), tokenize=False)
    assert full == expected + ans + "<|im_end|>\n"
    # string content renders the same as a list of text parts
    s_msgs = [{"role": "system", "content": system_prompt("full")}] + msgs[1:]
    assert processor.apply_chat_template(s_msgs, tokenize=False, add_generation_prompt=True) == expected

    ex = encode_example(processor, msgs, _views(np.random.default_rng(0)), train=False)
    ids = ex["input_ids"].tolist()
    img, vs, ve = (tok.convert_tokens_to_ids(t) for t in ("<|image_pad|>", "<|vision_start|>", "<|vision_end|>"))
    assert ids.count(vs) == ids.count(ve) == 2
    assert ids.count(img) == 2 * TOKENS_PER_IMAGE
    for k in [i for i, t in enumerate(ids) if t == vs]:
        assert ids[k + 1:k + 1 + TOKENS_PER_IMAGE] == [img] * TOKENS_PER_IMAGE and ids[k + 1 + TOKENS_PER_IMAGE] == ve
    mm = ex["mm_token_type_ids"]
    assert torch.equal(mm == 1, ex["input_ids"] == img) and int(mm.max()) == 1
    assert ex["image_grid_thw"].tolist() == [[1, 4, 4], [1, 4, 4]]
    assert ex["pixel_values"].shape == (2 * 16, 3 * 2 * 16 * 16)
    assert tok.decode(ex["input_ids"]) == text.replace("<|image_pad|>", "<|image_pad|>" * TOKENS_PER_IMAGE)
    assert ids[-1] != tok.convert_tokens_to_ids("<|im_end|>")  # ends with the generation header


@pytest.mark.parametrize("variant", ["full", "wo_cv", "wo_smdc"])
def test_answer_tokens_are_compact(processor, variant):
    tok = processor.tokenizer
    rng = np.random.default_rng(5)
    for _ in range(20):
        ans = _answer(rng, variant)
        ids = tok(ans, add_special_tokens=False)["input_ids"]
        assert len(ids) < len(ans) / 2, (len(ids), len(ans))
        assert tok.decode(ids) == ans


def test_phrase_tokenizer_shortens_prompts_and_keeps_fields_and_numbers_whole(processor):
    """The default phrase pre-tokenizer: fixed prompt text merges across words, but every quoted
    field name / enum value and every number is a pre-token of its own (never merged with its
    neighbours), and decoding is exact. The word-level (Qwen regex) tokenizer is the reference."""
    from dbfly.model.tiny import build_tokenizer

    tok = processor.tokenizer
    words = build_tokenizer(tiny_settings(pretokenize="words"))
    rng = np.random.default_rng(9)
    for v, factor in (("full", 4), ("wo_cv", 1.5), ("wo_smdc", 2)):
        texts = (system_prompt(v), user_prompt(INSTRUCTIONS[1], "front_right", "corridor_left_deviation", v))
        n_phrase = sum(len(tok(t)["input_ids"]) for t in texts)
        n_words = sum(len(words(t)["input_ids"]) for t in texts)
        assert n_phrase * factor < n_words, (v, n_phrase, n_words)
        assert all(tok.decode(tok(t)["input_ids"]) == t for t in texts)
    ans = _answer(rng)
    pieces = tok.convert_ids_to_tokens(tok(ans, add_special_tokens=False)["input_ids"])
    text_pieces = [tok.convert_tokens_to_string([p]) for p in pieces]
    for quoted in ('"target_direction"', '"front_left"', '"lateral_realign_left"', '"forward_left"', '"no"'):
        assert quoted in text_pieces  # one token each
    # a token never spans a quote boundary or a digit and a letter/structure character at once
    for t in text_pieces:
        assert not (any(c.isdigit() for c in t) and any(c in '"[]{}:' or c.isalpha() for c in t)), t
    with pytest.raises(ValueError, match="pretokenize"):
        tiny_settings(pretokenize="bytes")


# ----------------------------------------------------------------------------- labels


@pytest.mark.parametrize("variant", ["full", "wo_cv"])
def test_label_masking_token_by_token(processor, variant):
    tok = processor.tokenizer
    ex, ans = _example(processor, np.random.default_rng(2), variant=variant)
    ids, labels = ex["input_ids"].tolist(), ex["labels"].tolist()
    assert len(ids) == len(labels) == int(ex["attention_mask"].sum())
    sup = [i for i, lab in enumerate(labels) if lab != IGNORE_INDEX]
    first, last = sup[0], sup[-1]
    assert sup == list(range(first, last + 1))  # one contiguous span
    assert all(labels[i] == ids[i] for i in sup)
    assert all(lab == IGNORE_INDEX for lab in labels[:first])
    assert tok.decode(ids[first:last + 1]) == ans + "<|im_end|>"
    assert ids[last] == tok.convert_tokens_to_ids("<|im_end|>")
    assert tok.decode(ids[:first]).endswith("<|im_end|>\n<|im_start|>assistant\n")
    # everything after the closing <|im_end|> (the template's newline) is not supervised
    assert tok.decode(ids[last + 1:]) == "\n" and all(lab == IGNORE_INDEX for lab in labels[last + 1:])
    # the prompt part equals the generation-time encoding of the same conversation
    msgs = build_messages(INSTRUCTIONS[0], "front", "corridor_centered", variant)
    gen = encode_example(processor, msgs, _views(np.random.default_rng(0)), train=False)
    assert gen["input_ids"].tolist() == ids[:first]
    assert "labels" not in gen


def test_encode_errors(processor):
    rng = np.random.default_rng(3)
    ans = _answer(rng)
    with_answer = build_messages(INSTRUCTIONS[0], "front", "corridor_centered", "full", answer=ans)
    prompt_only = build_messages(INSTRUCTIONS[0], "front", "corridor_centered", "full")
    ex = encode_example(processor, with_answer, _views(rng), train=True)
    n_sup = int((ex["labels"] != IGNORE_INDEX).sum())
    L = int(ex["input_ids"].shape[0])
    n_prompt = L - n_sup - 1
    with pytest.raises(ValueError, match=rf"prompt is {n_prompt} tokens.*max_length=10"):
        encode_example(processor, with_answer, _views(rng), train=True, max_length=10)
    with pytest.raises(ValueError, match=rf"= {L} tokens.*max_length={L - 1}.*not allowed"):
        encode_example(processor, with_answer, _views(rng), train=True, max_length=L - 1)
    assert encode_example(processor, with_answer, _views(rng), train=True, max_length=L)["input_ids"].shape[0] == L
    with pytest.raises(ValueError, match="max_length=10"):
        encode_example(processor, prompt_only, _views(rng), train=False, max_length=10)
    with pytest.raises(ValueError, match="assistant answer"):
        encode_example(processor, prompt_only, _views(rng), train=True)
    with pytest.raises(ValueError, match="without the assistant"):
        encode_example(processor, with_answer, _views(rng), train=False)
    with pytest.raises(ValueError, match="2 image entries but 1"):
        encode_example(processor, prompt_only, _views(rng)[:1], train=False)
    # images inside the messages are taken when `images` is None
    inline = build_messages(INSTRUCTIONS[0], "front", "corridor_centered", "full", images=_views(np.random.default_rng(9)))
    a = encode_example(processor, inline, None, train=False)
    b = encode_example(processor, prompt_only, _views(np.random.default_rng(9)), train=False)
    assert all(torch.equal(a[k], b[k]) for k in b)


# ----------------------------------------------------------------------------- batching


def test_collator_padding(processor):
    rng = np.random.default_rng(4)
    exs = [_example(processor, rng, i)[0] for i in range(2)]
    lens = [int(e["input_ids"].shape[0]) for e in exs]
    assert lens[0] != lens[1]
    pad = processor.tokenizer.pad_token_id
    n = max(lens)
    for side in ("right", "left"):
        b = Collator(pad, padding_side=side)(exs)
        assert set(b) == {"input_ids", "attention_mask", "mm_token_type_ids", "labels", "decision_mask", "pixel_values",
                          "image_grid_thw"}
        for k in SEQ_KEYS + ("decision_mask",):
            assert b[k].shape == (2, n)
        for i, (e, L) in enumerate(zip(exs, lens)):
            sl = slice(0, L) if side == "right" else slice(n - L, n)
            rest = slice(L, n) if side == "right" else slice(0, n - L)
            for k, fill in (("input_ids", pad), ("attention_mask", 0), ("labels", -100), ("mm_token_type_ids", 0),
                            ("decision_mask", 0)):
                assert torch.equal(b[k][i, sl], e[k])
                assert (b[k][i, rest] == fill).all()
        assert torch.equal(b["pixel_values"], torch.cat([e["pixel_values"] for e in exs]))
        assert torch.equal(b["image_grid_thw"], torch.cat([e["image_grid_thw"] for e in exs]))
    with pytest.raises(ValueError):
        Collator(pad, padding_side="middle")
    with pytest.raises(ValueError, match="keys"):
        Collator(pad)([exs[0], {k: v for k, v in exs[1].items() if k != "labels"}])


def _per_example_loss(logits, labels):
    lg, lb = logits[:, :-1], labels[:, 1:]
    tok_loss = F.cross_entropy(lg.transpose(1, 2), lb, ignore_index=IGNORE_INDEX, reduction="none")
    n = (lb != IGNORE_INDEX).sum(1)
    return tok_loss.sum(1) / n, n


def test_batched_loss_matches_unbatched(model, processor):
    rng = np.random.default_rng(6)
    exs = [_example(processor, rng, i)[0] for i in range(2)]
    assert exs[0]["input_ids"].shape != exs[1]["input_ids"].shape
    batch = Collator(processor.tokenizer.pad_token_id, padding_side="right")(exs)
    with torch.no_grad():
        out = model(**model_inputs(batch), labels=batch["labels"])
        per, n = _per_example_loss(out.logits, batch["labels"])
        assert torch.isfinite(out.loss)
        # HF's loss is the token-weighted mean over the batch
        torch.testing.assert_close(out.loss, (per * n).sum() / n.sum(), rtol=1e-5, atol=1e-6)
        for i, ex in enumerate(exs):
            single = model(**_unbatch(ex))
            torch.testing.assert_close(per[i], single.loss, rtol=1e-5, atol=1e-5)
            L = ex["input_ids"].shape[0]
            torch.testing.assert_close(out.logits[i, :L], single.logits[0], rtol=1e-4, atol=1e-5)


def test_backward_reaches_vision_and_text(model, processor):
    m = copy.deepcopy(model).train()
    rng = np.random.default_rng(7)
    batch = Collator(processor.tokenizer.pad_token_id)([_example(processor, rng, i)[0] for i in range(2)])
    m(**model_inputs(batch), labels=batch["labels"]).loss.backward()
    assert m.model.visual.patch_embed.proj.weight.grad.abs().sum() > 0
    assert m.model.language_model.layers[0].self_attn.q_proj.weight.grad.abs().sum() > 0


def test_left_padded_generate_matches_unbatched(model, processor):
    # random small-init weights just repeat the last token; spread them so the output depends on the input
    m = copy.deepcopy(model).eval()
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in m.parameters():
            if p.ndim >= 2:
                p.copy_(torch.randn(p.shape, generator=g) * 0.3)
    rng = np.random.default_rng(8)
    exs = [_example(processor, rng, i, train=False)[0] for i in range(3)]
    tok = processor.tokenizer
    batch = Collator(tok.pad_token_id, padding_side="left")(exs)
    kw = dict(max_new_tokens=6, do_sample=False)
    with torch.no_grad():
        out = m.generate(**batch, **kw)
        rows = []
        for i, ex in enumerate(exs):
            one = _unbatch(ex)
            new = m.generate(**one, **kw)[0, one["input_ids"].shape[1]:].tolist()
            got = out[i, batch["input_ids"].shape[1]:].tolist()
            assert got[:len(new)] == new
            assert all(t == tok.pad_token_id for t in got[len(new):])
            rows.append(new)
    assert len({tuple(r) for r in rows}) > 1  # the rows really differ (the test is not vacuous)


# ----------------------------------------------------------------------------- loading helpers


def test_load_errors(tmp_path):
    with pytest.raises(ModelDirError, match="nope"):
        load_model_and_processor(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelDirError, match="empty.*config.json"):
        load_model_and_processor(tmp_path / "empty")


def test_resolve_dtype():
    assert resolve_dtype("bf16") is torch.bfloat16 and resolve_dtype("bfloat16") is torch.bfloat16
    assert resolve_dtype("fp16") is torch.float16
    assert resolve_dtype("fp32") is torch.float32 and resolve_dtype("float32") is torch.float32
    assert resolve_dtype("auto") == "auto" and resolve_dtype(torch.float64) is torch.float64
    with pytest.raises(ValueError):
        resolve_dtype("int3")


def test_load_bf16(tiny_dir):
    m, _ = load_model_and_processor(tiny_dir, dtype="bf16")
    assert next(m.parameters()).dtype == torch.bfloat16


def test_resize_views():
    rng = np.random.default_rng(0)
    ims = [rng.integers(0, 256, (120, 90, 3), dtype=np.uint8), rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)]
    out = resize_views(ims, 64)
    assert [o.shape for o in out] == [(64, 64, 3)] * 2 and all(o.dtype == np.uint8 for o in out)
    assert np.array_equal(out[1], ims[1])
    assert resize_views(ims, 448)[0].shape == (448, 448, 3)
    for bad in (0, 48, 100, 64.0):
        with pytest.raises(ValueError, match="multiple of 32"):
            resize_views(ims, bad)
    with pytest.raises(ValueError, match="RGB uint8"):
        resize_views([np.zeros((8, 8), np.uint8)], 32)


def test_stamp_is_json(tiny_dir):
    stamp = json.loads((tiny_dir / STAMP_FILE).read_text())
    assert {"hash", "settings", "versions", "n_parameters"} <= set(stamp)


def test_every_variant_encodes(processor):
    rng = np.random.default_rng(10)
    for name in VARIANTS:
        ex, ans = _example(processor, rng, variant=name)
        sup = ex["labels"] != IGNORE_INDEX
        assert processor.tokenizer.decode(ex["input_ids"][sup]) == ans + "<|im_end|>"
