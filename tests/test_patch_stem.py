"""The conv patch stem option of the tiny model (dbfly.model.patch_stem)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from dbfly.model.loading import ModelDirError, load_model_and_processor
from dbfly.model.patch_stem import ConvPatchStem, Qwen3VLConvStemForConditionalGeneration
from dbfly.model.tiny import build_tiny_model, tiny_hash, tiny_settings

SIZE = 64  # 4 x 4 patches of 16 px per view
CONV = {"patch_stem": "conv", "patch_init": "random"}


@pytest.fixture(scope="module")
def conv_dir(tmp_path_factory):
    return build_tiny_model(tmp_path_factory.mktemp("conv") / "m", seed=0, image_size=SIZE, **CONV)


@pytest.fixture(scope="module")
def conv_loaded(conv_dir):
    return load_model_and_processor(conv_dir)


def test_conv_model_saves_and_loads_with_its_stem(conv_dir, conv_loaded, tmp_path):
    model, _ = conv_loaded
    assert type(model) is Qwen3VLConvStemForConditionalGeneration
    assert isinstance(model.model.visual.patch_embed, ConvPatchStem)
    cfg = json.loads((conv_dir / "config.json").read_text())
    assert cfg["vision_config"]["patch_stem"] == "conv" and cfg["vision_config"]["stem_channels"] == [16, 32]
    from safetensors.torch import load_file

    saved = load_file(str(conv_dir / "model.safetensors"))
    stem = {k for k in saved if ".patch_embed." in k}
    assert stem == {f"model.visual.patch_embed.{m}.{p}" for m in ("local", "mix", "proj") for p in ("weight", "bias")}
    state = model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in saved.items())  # every saved tensor loaded, none re-initialised
    again = build_tiny_model(tmp_path / "again", seed=0, image_size=SIZE, **CONV)
    assert (again / "model.safetensors").read_bytes() == (conv_dir / "model.safetensors").read_bytes()


def _patch_order(grid_h: int, grid_w: int, merge: int = 2) -> list[tuple[int, int]]:
    """(row, col) of each flattened patch, Qwen2-VL's processor order written out by hand:
    merge windows row-major, and inside each window its patches row-major."""
    return [(bh * merge + mh, bw * merge + mw) for bh in range(grid_h // merge) for bw in range(grid_w // merge)
            for mh in range(merge) for mw in range(merge)]


def test_stem_reads_each_patch_where_the_processor_put_it(conv_loaded):
    """The tokens equal the stem's layers applied by hand to 16 x 16 crops of the normalised image."""
    model, processor = conv_loaded
    stem = model.model.visual.patch_embed
    image = np.random.default_rng(3).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    pixel_values = processor.image_processor(images=[image], return_tensors="pt")["pixel_values"]
    x = torch.from_numpy(image).permute(2, 0, 1).float() / 255.0 * 2 - 1  # mean = std = 0.5
    with torch.no_grad():
        tokens = stem(pixel_values)
        for i, (r, c) in enumerate(_patch_order(SIZE // 16, SIZE // 16)):
            cells = F.avg_pool2d(x[None, :, r * 16:(r + 1) * 16, c * 16:(c + 1) * 16], 2)[0]  # (3, 8, 8)
            h = torch.stack([F.gelu(stem.mix(F.gelu(stem.local(cells[:, i, j])))) for i in range(8) for j in range(8)])
            want = stem.proj(torch.cat([h.max(0).values, h.mean(0)]))
            torch.testing.assert_close(tokens[i], want, rtol=1e-4, atol=1e-5)


def test_max_pool_keeps_a_small_blob_wherever_it_is_in_the_patch(conv_loaded):
    """A 4 px red blob on flat grey: the token does not depend on where in the patch it sits (on
    the 2 px cell grid); per detector, the max moves by max(b, g) - g and the mean by (b - g) / 16
    (the blob is 4 of 64 cells), b and g the detector on a blob cell and on a grey one."""
    stem = conv_loaded[0].model.visual.patch_embed
    c_mix = stem.mix.out_features
    seen = []
    hook = stem.proj.register_forward_hook(lambda mod, inp, out: seen.append(inp[0][0]))
    blob, grey = torch.tensor([0.8, -0.8, -0.8]), torch.zeros(3)  # after the processor's normalisation

    def token(r=None, c=None):
        x = torch.zeros(1, 3, 2, 16, 16)
        if r is not None:
            x[0, :, :, r:r + 4, c:c + 4] = blob[:, None, None, None]
        with torch.no_grad():
            return stem(x.flatten(1))[0]

    try:
        tokens = [token(r, c) for r, c in [(2, 2), (8, 10), (12, 4)]]
        token()
    finally:
        hook.remove()
    for t in tokens[1:]:
        torch.testing.assert_close(t, tokens[0], rtol=1e-5, atol=1e-6)
    with torch.no_grad():
        b, g = (F.gelu(stem.mix(F.gelu(stem.local(v)))) for v in (blob, grey))
    delta = seen[0] - seen[-1]
    torch.testing.assert_close(delta[:c_mix], torch.maximum(b, g) - g, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(delta[c_mix:], (b - g) / 16, rtol=1e-4, atol=1e-5)


def test_conv_stem_trains_end_to_end(conv_loaded):
    from dbfly.model.encoding import Collator, encode_example
    from dbfly.model.pretrain_data import pretrain_messages

    model, processor = conv_loaded
    rng = np.random.default_rng(0)
    views = [rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8) for _ in range(2)]
    msgs = pretrain_messages("Is the red car visible?", "yes")
    batch = Collator(processor.tokenizer.pad_token_id)([encode_example(processor, msgs, views, train=True)])
    model.train()
    model.zero_grad(set_to_none=True)
    model(**batch).loss.backward()
    model.eval()
    for name in ("local", "mix", "proj"):
        assert getattr(model.model.visual.patch_embed, name).weight.grad.abs().sum() > 0, name


def test_stem_settings_are_checked_and_the_linear_hash_is_kept():
    with pytest.raises(ValueError, match="patch_init='random'"):
        tiny_settings(0, SIZE, patch_stem="conv")  # low-pass init is the linear embedding's
    with pytest.raises(ValueError, match="patch_stem"):
        tiny_settings(0, SIZE, patch_stem="resnet")
    with pytest.raises(ValueError, match="stem_channels"):
        tiny_settings(0, SIZE, stem_channels=[16])
    default = tiny_hash(tiny_settings(0, SIZE))
    assert tiny_hash(tiny_settings(0, SIZE, **CONV)) != default
    # the settings of before the stem existed hash as the linear default does now: cached bases stay valid
    before = {k: v for k, v in tiny_settings(0, SIZE).items() if k not in ("patch_stem", "stem_channels")}
    assert tiny_hash(before) == default


def test_unknown_stem_in_a_model_dir_is_refused(conv_dir, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(conv_dir, bad)
    cfg = json.loads((bad / "config.json").read_text())
    cfg["vision_config"]["patch_stem"] = "resnet"
    (bad / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ModelDirError, match="patch_stem 'resnet'"):
        load_model_and_processor(bad)
