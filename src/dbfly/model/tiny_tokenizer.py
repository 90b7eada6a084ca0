"""The tiny model's tokenizer: a byte-level BPE trained on the project's own prompts and answers
(see model/tiny.py), with Qwen's special tokens and the Qwen3-VL chat template."""
from __future__ import annotations

import numpy as np

# Qwen2/2.5/3-VL special tokens, in Qwen's id order (151643..151656 in the real vocab).
QWEN_SPECIAL_TOKENS: tuple[str, ...] = (
    "<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|object_ref_start|>", "<|object_ref_end|>",
    "<|box_start|>", "<|box_end|>", "<|quad_start|>", "<|quad_end|>", "<|vision_start|>",
    "<|vision_end|>", "<|vision_pad|>", "<|image_pad|>", "<|video_pad|>",
)

# Qwen2-VL's pre-tokenizer regex, with numbers (sign, digits, decimals) kept whole, and "-"
# left to a following number rather than to the punctuation before it.
PRETOKENIZE_REGEX = (
    r"""(?i:'s|'t|'re|'ve|'m|'ll|'d)"""
    r"""| ?-?\p{N}+(?:\.\p{N}+)?"""
    r"""|[^\r\n\p{L}\p{N}]?\p{L}+"""
    r"""| ?(?:[^\s\p{L}\p{N}\-]|-(?!\p{N}))+[\r\n]*"""
    r"""|\s*[\r\n]+|\s+(?!\S)|\s+"""
)

# "phrases": only quoted identifiers and numbers are kept whole; the text between may merge
# across words, so the full variant's system + user prompt (340 tokens word by word) becomes ~56
# and a CPU training step is ~1.8x faster (model bench). Field names, enum values and numbers stay
# units of their own.
PHRASE_REGEX = r'"[A-Za-z_]+"| ?-?\p{N}+(?:\.\p{N}+)?'
PRETOKENIZERS = {"words": PRETOKENIZE_REGEX, "phrases": PHRASE_REGEX}

# The Qwen3-VL instruct template without the tool branches: system text (string or list
# of text parts), user/assistant content as a string or a list of image/video/text parts,
# "<|im_start|>assistant\n" on add_generation_prompt. No default system prompt (Qwen3-VL
# adds none).
CHAT_TEMPLATE = (
    "{%- set image_count = namespace(value=0) -%}"
    "{%- set video_count = namespace(value=0) -%}"
    "{%- for message in messages -%}"
    "{{- '<|im_start|>' + message['role'] + '\\n' -}}"
    "{%- if message['content'] is string -%}"
    "{{- message['content'] -}}"
    "{%- else -%}"
    "{%- for content in message['content'] -%}"
    "{%- if content['type'] == 'image' or 'image' in content or 'image_url' in content -%}"
    "{%- set image_count.value = image_count.value + 1 -%}"
    "{%- if add_vision_id -%}{{- 'Picture ' + image_count.value|string + ': ' -}}{%- endif -%}"
    "{{- '<|vision_start|><|image_pad|><|vision_end|>' -}}"
    "{%- elif content['type'] == 'video' or 'video' in content -%}"
    "{%- set video_count.value = video_count.value + 1 -%}"
    "{%- if add_vision_id -%}{{- 'Video ' + video_count.value|string + ': ' -}}{%- endif -%}"
    "{{- '<|vision_start|><|video_pad|><|vision_end|>' -}}"
    "{%- elif 'text' in content -%}"
    "{{- content['text'] -}}"
    "{%- endif -%}"
    "{%- endfor -%}"
    "{%- endif -%}"
    "{{- '<|im_end|>\\n' -}}"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}"
    "{{- '<|im_start|>assistant\\n' -}}"
    "{%- endif -%}"
)

# instruction templates of the corpus, filled with the world's words (dbfly.vocab)
_TEMPLATES = (
    "Fly to the {colour} {category} {landmark}.",
    "Fly to the {category} {landmark}.",
    "Go to the {colour} {category} {landmark}.",
    "Navigate to the {colour} {category}.",
    "Approach the {colour} {category} {landmark} and hover above it.",
    "Find the {colour} {category} {landmark}.",
)


# ----------------------------------------------------------------------------- corpus


def _random_waypoints(rng: np.random.Generator) -> np.ndarray:
    scale = rng.choice([0.05, 0.3, 1.0, 3.0], p=[0.2, 0.3, 0.35, 0.15])
    steps = rng.normal(0.0, 1.0, (5, 3)) * scale
    if rng.random() < 0.5:
        steps[:, 0] = np.abs(steps[:, 0])  # mostly forward
    return np.clip(np.cumsum(steps, axis=0), -60.0, 60.0)


def build_corpus(seed: int = 0, n_answers: int = 3000) -> list[str]:
    """Training texts: every variant's system prompt, user prompts (all priors x corridor
    states over templated instructions), the pretraining stage's questions and answers, and
    `n_answers` serialized answers (random valid fields, random waypoints, 4 decimals).
    Deterministic in `seed`."""
    from ..prompting import serialize_answer, system_prompt, user_prompt
    from ..variants import VARIANTS
    from ..vocab import ACTIONS, CATEGORY_NAMES, COLOUR_NAMES, CORRIDOR_STATES, DIAGNOSES, DIRECTIONS, LANDMARK_PHRASES

    rng = np.random.default_rng([seed, 0x7179])
    cats, cols = list(CATEGORY_NAMES), list(COLOUR_NAMES)
    out: list[str] = []
    variants = list(VARIANTS.values())
    for v in variants:
        out += [system_prompt(v)] * 4
    instructions = []
    for _ in range(240):
        t = _TEMPLATES[rng.integers(len(_TEMPLATES))]
        instructions.append(t.format(colour=cols[rng.integers(len(cols))], category=cats[rng.integers(len(cats))],
                                     landmark=LANDMARK_PHRASES[rng.integers(len(LANDMARK_PHRASES))]))
    for k, ins in enumerate(instructions):
        v = variants[k % len(variants)]
        prior = DIRECTIONS[k % len(DIRECTIONS)]
        corr = CORRIDOR_STATES[(k // len(DIRECTIONS)) % len(CORRIDOR_STATES)]
        out.append(user_prompt(ins, prior, corr, v))
    from .pretrain_data import corpus_texts

    out += corpus_texts(seed, n=300)  # the pretraining questions and answers (few: the prompts keep their long merges)
    for _ in range(n_answers):
        v = variants[rng.integers(len(variants))]
        out.append(serialize_answer(
            DIRECTIONS[rng.integers(len(DIRECTIONS))], DIAGNOSES[rng.integers(len(DIAGNOSES))],
            ACTIONS[rng.integers(len(ACTIONS))], bool(rng.random() < 0.2), _random_waypoints(rng), v, decimals=4))
    return out


# ----------------------------------------------------------------------------- tokenizer


def build_tokenizer(settings: dict, corpus: "list[str] | None" = None):
    """The trained tokenizer wrapped as a transformers ``PreTrainedTokenizerFast``."""
    from tokenizers import AddedToken, Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    if corpus is None:
        corpus = build_corpus(settings["seed"], settings["corpus_answers"])
    tok = Tokenizer(models.BPE(unk_token=None, fuse_unk=False, byte_fallback=False))
    tok.normalizer = normalizers.NFC()
    tok.pre_tokenizer = pre_tokenizers.Sequence([
        pre_tokenizers.Split(Regex(PRETOKENIZERS[settings["pretokenize"]]), behavior="isolated", invert=False),
        pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
    ])
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=settings["vocab_size"] - len(QWEN_SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False, min_frequency=2, special_tokens=[],
    )
    tok.train_from_iterator(corpus, trainer=trainer)
    n_base = tok.get_vocab_size()
    tok.add_special_tokens([AddedToken(t, special=True, normalized=False) for t in QWEN_SPECIAL_TOKENS])
    ids = [tok.token_to_id(t) for t in QWEN_SPECIAL_TOKENS]
    if ids != list(range(n_base, n_base + len(ids))):
        raise RuntimeError(f"special tokens got unexpected ids {ids}")
    hf = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|im_end|>", pad_token="<|endoftext|>", unk_token=None, bos_token=None,
        extra_special_tokens=list(QWEN_SPECIAL_TOKENS[1:]),
        model_max_length=settings["max_position_embeddings"],
        padding_side="right", clean_up_tokenization_spaces=False, split_special_tokens=False,
    )
    hf.chat_template = CHAT_TEMPLATE
    return hf


