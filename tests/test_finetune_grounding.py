"""Grounding terms during fine-tuning (train.grounding, dbfly.model.finetune_grounding): labels
checked by hand against the renderer's masks, the loss against a second computation from the
model's own outputs, and the CLI path end to end (the exported model stays plain)."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from dbfly.data import load_episodes
from dbfly.model.finetune_grounding import (FinetuneGrounding, block_pixels, check_grounding, frame_grounding,
                                            scene_named, target_distribution)
from dbfly.model.pretrain_data import MIN_PIXELS
from dbfly.sim.world import COLOURS, OBJECT_CATEGORIES


def test_block_pixels_count_each_merged_token_square_row_major():
    mask = np.zeros((64, 64), bool)
    mask[0:3, 0:2] = True  # 6 px, top-left square (token 0)
    mask[40:42, 10:15] = True  # 10 px, bottom-left (token 2)
    mask[33, 63] = True  # 1 px, bottom-right (token 3)
    assert block_pixels(mask, 32).tolist() == [6, 0, 10, 1]


def test_target_distribution_is_the_pixel_share_or_not_in_view():
    d = target_distribution(np.array([6, 0, 10, 1]))
    assert d.shape == (5,) and d[-1] == 0 and np.allclose(d[:4], [6 / 17, 0, 10 / 17, 1 / 17])
    assert target_distribution(np.array([1, 0, 0, 0]), min_pixels=2).tolist() == [0, 0, 0, 0, 1]
    assert target_distribution(np.zeros(3)).tolist() == [0, 0, 0, 1]


def test_check_grounding_names_what_is_wrong():
    assert check_grounding(None) == {"dense_weight": 0.0, "target_weight": 0.0}
    assert check_grounding({"target_weight": 2}) == {"dense_weight": 0.0, "target_weight": 2.0}
    with pytest.raises(ValueError, match="target_weight must be a number >= 0"):
        check_grounding({"target_weight": -1})
    with pytest.raises(ValueError, match="dense_weight"):
        check_grounding({"dense_weight": True})
    with pytest.raises(ValueError, match=r"unknown keys \['weight'\]"):
        check_grounding({"weight": 1})


def _views(ep, t, size):
    from dbfly.sim.render import render_views
    from dbfly.sim.scene_io import load_scene

    world, meta = load_scene(ep.extras["scene_path"])
    return world, meta["target_object_id"], render_views(world, (ep.positions[t], ep.orientations[t]), size=size)


def test_frame_grounding_matches_the_masks_counted_by_hand(tiny_bench):
    eps = load_episodes(tiny_bench, "train")
    cats, cols = list(OBJECT_CATEGORIES), list(COLOURS)
    seen = not_seen = 0
    for ep in eps[:3]:
        for t in range(0, ep.num_frames, 3):
            labels, dist = frame_grounding(ep, t, 64, 32)
            world, oid, views = _views(ep, t, 64)
            assert labels.shape == (8, 2) and dist.shape == (9,) and np.isclose(dist.sum(), 1)
            counts = [int((v.object_id[r:r + 32, c:c + 32] == oid).sum()) for v in views
                      for r in (0, 32) for c in (0, 32)]  # front then down, row-major, written out
            if sum(counts) < MIN_PIXELS:
                assert dist[-1] == 1
                not_seen += 1
                continue
            seen += 1
            assert dist[-1] == 0 and np.allclose(dist[:-1], np.array(counts) / sum(counts))
            k = world.box_id.tolist().index(oid)
            mine = (cats.index(world.box_category[k]) + 1, cols.index(world.box_colour_name[k]) + 1)
            for tok, n in enumerate(counts):  # a token the target fills more than half of is labelled the target
                if n > 32 * 32 // 2:
                    assert tuple(labels[tok]) == mine
    assert seen > 0


def test_scene_named_and_a_scene_less_episode_are_errors_that_name_it(tiny_bench):
    ep = load_episodes(tiny_bench, "train")[0]
    world, oid, _ = _views(ep, 0, 64)
    named = scene_named(world)
    assert oid in named and all(k in world.box_id.tolist() for k in named)
    import dataclasses

    names = list(world.box_colour_name)
    names[world.box_id.tolist().index(oid)] = "mauve"
    with pytest.raises(ValueError, match="'mauve'"):
        scene_named(dataclasses.replace(world, box_colour_name=names))  # a copy: the loaded scene is cached
    bare = dataclasses.replace(ep, extras={})
    with pytest.raises(ValueError, match=f"episode {ep.id} has none"):
        frame_grounding(bare, 0, 64, 32)


@pytest.fixture(scope="module")
def model_and_batch(tiny_bench, tmp_path_factory):
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.model.datamodule import DBFlyDataModule
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.tiny import ensure_tiny_model
    from dbfly.sim.scene_io import scene_renderer
    from dbfly.variants import get_variant

    prev = set_scene_renderer(scene_renderer(64))
    try:
        model, proc = load_model_and_processor(ensure_tiny_model(tmp_path_factory.mktemp("g"), seed=0, image_size=64))
        dm = DBFlyDataModule(str(tiny_bench), get_variant("full"), proc, proc.tokenizer.pad_token_id, 64, batch_size=3,
                             val_fraction=0.0, max_train_samples=6, seed=0, grounding_block=32)
        dm.setup("fit")
        batch = next(iter(dm.train_dataloader()))
    finally:
        set_scene_renderer(prev)
    return model, batch


def test_grounding_loss_equals_a_second_computation_from_the_model_outputs(model_and_batch):
    from dbfly.model.encoding import model_inputs
    from dbfly.model.module import answer_loss

    model, batch = model_and_batch
    assert batch["token_labels"].shape == (3 * 8, 2) and batch["target_dist"].shape == (3, 9)
    torch.manual_seed(0)
    g = FinetuneGrounding(model, 0.5, 2.0, tokens=8)
    try:
        model.eval()
        with torch.no_grad():
            answer_loss(model, batch)  # the forward the training step runs; the hooks keep its tensors
            total, parts = g.loss(batch)
            inputs = model_inputs(batch)
            out = model.model(**inputs)  # second path: the language model's final (normed) states
            first = [int((row != -100).nonzero()[0, 0]) for row in batch["labels"]]
            h = torch.stack([out.last_hidden_state[i, p - 1] for i, p in enumerate(first)])
            logp = torch.log_softmax(g.target(h), -1)
            target = float(-(batch["target_dist"] * logp).sum(-1).mean())
            merged = model.model.visual(inputs["pixel_values"], grid_thw=inputs["image_grid_thw"]).pooler_output
            f = torch.nn.functional.cross_entropy
            lab = batch["token_labels"]
            dense = 0.5 * float(f(g.dense.category(merged), lab[:, 0]) + f(g.dense.colour(merged), lab[:, 1]))
        assert np.isclose(float(parts["grounding_target"]), target, rtol=1e-5)
        assert np.isclose(float(parts["grounding_dense"]), dense, rtol=1e-5)
        assert np.isclose(float(total), 0.5 * dense + 2.0 * target, rtol=1e-5)
    finally:
        g.remove()
    wrong = FinetuneGrounding(model, 0.0, 1.0, tokens=7)
    try:
        with torch.no_grad():
            answer_loss(model, batch)
        with pytest.raises(ValueError, match="target labels over 8 visual tokens, the head has 7"):
            wrong.loss(batch)
    finally:
        wrong.remove()
    assert not model.model.visual._forward_hooks and not model.model.language_model.norm._forward_hooks


def test_dense_heads_keep_only_the_latest_forward(model_and_batch):
    """Validation and closed-loop forwards run with the hooks on: nothing may pile up."""
    from dbfly.model.dense_grounding import DenseGrounding
    from dbfly.model.encoding import model_inputs

    model, batch = model_and_batch
    heads = DenseGrounding(model, 1.0)
    try:
        inputs = model_inputs(batch)
        with torch.no_grad():
            for _ in range(3):
                model.model.visual(inputs["pixel_values"], grid_thw=inputs["image_grid_thw"])
        assert len(heads._merged) == 1 and heads._merged[0].shape[0] == batch["token_labels"].shape[0]
    finally:
        heads.remove()


def test_dbfly_train_with_grounding_logs_both_terms_and_exports_a_plain_model(tiny_bench, tmp_path):
    from safetensors.numpy import load_file

    base = [sys.executable, "-m", "dbfly.cli.train", "variant=full", "recipe=plain", f"data.root={tiny_bench}", "tracking=none",
            f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false", "model.image_size=64",
            "train.max_train_samples=8", "+trainer.max_steps=2", "train.batch_size=4", "trainer.log_every_n_steps=1",
            "train.eval_after=false", "trainer.enable_progress_bar=false", "train.prefetch_workers=1"]
    r = subprocess.run([*base, "train.grounding.dense_weight=1", "train.grounding.target_weight=1",
                        f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    run = tmp_path / "run"
    header = (run / "logs" / "version_0" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train/loss_grounding_dense", "train/loss_grounding_target", "train/loss_decision"} <= set(header)
    prefetch = json.loads((run / "train_summary.json").read_text())["data"]["prefetch"]["train"]
    g = prefetch["grounding"]  # per distinct state (episode, frame), as the views
    assert g["states"] == g["labelled"] == prefetch["views"] and 0 <= g["target_in_view"] <= g["states"]
    base_dir = next((tmp_path / "cache").glob("tiny-qwen3vl-*"))
    assert load_file(run / "model" / "model.safetensors").keys() == load_file(base_dir / "model.safetensors").keys()
    bad = subprocess.run([*base, "train.grounding.target_weight=-1", f"hydra.run.dir={tmp_path / 'bad'}"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "train.grounding.target_weight must be a number >= 0" in bad.stdout + bad.stderr


def test_grounding_finds_its_modules_inside_a_lora_model(model_and_batch, tmp_path):
    """With model.finetune=lora the vision tower and the final norm sit deeper (PEFT wraps the model):
    the heads must still hook them, and the target term must move the LoRA weights."""
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.module import answer_loss, apply_finetuning
    from dbfly.model.tiny import ensure_tiny_model

    _, batch = model_and_batch
    model, _ = load_model_and_processor(ensure_tiny_model(tmp_path, seed=0, image_size=64))
    model = apply_finetuning(model, "lora", {"r": 4, "alpha": 8, "dropout": 0.0})
    g = FinetuneGrounding(model, 1.0, 1.0, tokens=8)
    try:
        answer_loss(model, batch)
        total, parts = g.loss(batch)
        assert set(parts) == {"grounding_dense", "grounding_target"} and torch.isfinite(total)
        total.backward()
        lora = [p for n, p in model.named_parameters() if "lora_" in n and "language_model" in n]
        assert lora and any(p.grad is not None and p.grad.abs().sum() > 0 for p in lora)
    finally:
        g.remove()


@pytest.mark.parametrize("stem", ["linear", "conv"])
def test_each_token_label_is_the_token_the_merger_emits_for_its_square(tmp_path, stem):
    """End to end through the processor, the patch stem and the merger: a square painted into one
    view changes exactly the merged token that block_pixels (front view first, then down) labels
    with it. The attention blocks are removed, so no token mixes with another; a row/column swap,
    a wrong view order or a wrong merge grouping moves the changed token away from the label."""
    from dbfly.model.encoding import image_inputs
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.tiny import ensure_tiny_model

    size = 96  # 3 x 3 merged tokens per view: off-diagonal squares tell rows from columns
    kw = {"patch_stem": "conv", "patch_init": "random"} if stem == "conv" else {}
    model, proc = load_model_and_processor(ensure_tiny_model(tmp_path, seed=0, image_size=size, **kw))
    vc = model.config.vision_config
    block = int(vc.patch_size) * int(vc.spatial_merge_size)  # as dbfly-train derives it
    visual = model.model.visual
    visual.blocks = torch.nn.ModuleList()  # patch stem + position embedding -> merger, token by token
    grey = np.full((size, size, 3), 90, np.uint8)

    def merged(front, down):
        with torch.no_grad():
            x = image_inputs(proc, [front, down])
            return visual(x["pixel_values"], grid_thw=x["image_grid_thw"]).pooler_output

    base = merged(grey, grey)
    tokens = (size // block) ** 2
    assert base.shape[0] == 2 * tokens
    for view in (0, 1):
        for r, c in ((0, 2), (2, 0), (1, 1), (2, 1)):
            mask = np.zeros((size, size), bool)
            mask[r * block + 4:r * block + 20, c * block + 9:c * block + 27] = True
            img = grey.copy()
            img[mask] = (230, 30, 40)
            out = merged(img, grey) if view == 0 else merged(grey, img)
            changed = ((out - base).abs().amax(dim=1) > 1e-6).nonzero().flatten().tolist()
            label = view * tokens + int(np.argmax(block_pixels(mask, block)))
            assert label == view * tokens + r * (size // block) + c  # by hand: row-major squares
            assert changed == [label], (view, r, c, changed)
