"""model.freeze_vision: full fine-tuning of everything but the vision tower (as the paper's LoRA leaves
it), in the module and through dbfly-train; the refusals name what is wrong."""
import subprocess
import sys

import numpy as np
import pytest
import torch

from dbfly.model.module import answer_loss, apply_finetuning, vision_frozen


@pytest.mark.parametrize("finetune, flag, frozen", [("full", None, False), ("full", False, False), ("full", True, True),
                                                    ("lora", None, True), ("lora", True, True)])
def test_vision_frozen_follows_the_mode_unless_told(finetune, flag, frozen):
    assert vision_frozen(finetune, flag) is frozen


def test_vision_frozen_refuses_what_cannot_be_done():
    with pytest.raises(ValueError, match="freeze_vision=false with finetune=lora"):
        vision_frozen("lora", False)
    with pytest.raises(ValueError, match="must be true, false or null, got 'yes'"):
        vision_frozen("full", "yes")
    with pytest.raises(ValueError, match="finetune must be 'lora' or 'full', got 'partial'"):
        vision_frozen("partial", None)


@pytest.fixture(scope="module")
def batch(tiny_bench):
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.model.datamodule import DBFlyDataModule
    from dbfly.model.loading import load_processor
    from dbfly.model.tiny import ensure_tiny_model
    from dbfly.sim.scene_io import scene_renderer
    from dbfly.variants import get_variant

    prev = set_scene_renderer(scene_renderer(64))
    try:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            proc = load_processor(ensure_tiny_model(tmp, seed=0, image_size=64))
            dm = DBFlyDataModule(str(tiny_bench), get_variant("full"), proc, proc.tokenizer.pad_token_id, 64,
                                 batch_size=3, val_fraction=0.0, max_train_samples=6, seed=0)
            dm.setup("fit")
            return next(iter(dm.train_dataloader()))
    finally:
        set_scene_renderer(prev)


def _step(model, batch):
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    answer_loss(model, batch).backward()
    opt.step()
    return {n: not torch.equal(before[n], p.detach()) for n, p in model.named_parameters()}


@pytest.mark.parametrize("freeze", [False, True])
def test_a_step_moves_the_vision_tower_only_when_it_is_not_frozen(batch, tmp_path, freeze):
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.tiny import ensure_tiny_model

    model, _ = load_model_and_processor(ensure_tiny_model(tmp_path, seed=0, image_size=64))
    moved = _step(apply_finetuning(model, "full", freeze_vision=freeze), batch)
    visual = [n for n in moved if n.startswith("model.visual.")]
    language = [n for n in moved if n.startswith("model.language_model.")]
    assert visual and language
    assert all(moved[n] for n in language)  # every language-model tensor gets a gradient and moves
    if freeze:
        assert not any(moved[n] for n in visual)
        assert not any(p.requires_grad for p in model.model.visual.parameters())
    else:
        assert sum(moved[n] for n in visual) >= len(visual) // 2  # the tower learns (a few tensors may get no grad)


def test_dbfly_train_with_a_frozen_tower_exports_the_base_tower_unchanged(tiny_bench, tmp_path):
    from safetensors.numpy import load_file

    base = [sys.executable, "-m", "dbfly.cli.train", "variant=full", "recipe=plain", f"data.root={tiny_bench}",
            "tracking=none", f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false",
            "model.image_size=64", "train.max_train_samples=8", "+trainer.max_steps=2", "train.batch_size=4",
            "train.eval_after=false", "trainer.enable_progress_bar=false", "train.prefetch_workers=1",
            "model.freeze_vision=true"]
    bad = subprocess.run([*base, "train.grounding.dense_weight=1", f"hydra.run.dir={tmp_path / 'bad'}"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "set train.grounding.dense_weight=0" in bad.stdout + bad.stderr
    assert not (tmp_path / "cache").exists()  # refused before the base is built or loaded
    r = subprocess.run([*base, "train.grounding.target_weight=1", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    trained = load_file(tmp_path / "run" / "model" / "model.safetensors")
    start = load_file(next((tmp_path / "cache").glob("tiny-qwen3vl-*")) / "model.safetensors")
    assert trained.keys() == start.keys()
    visual = [k for k in start if ".visual." in k]
    language = [k for k in start if ".language_model." in k and k.endswith("weight")]
    assert visual and language
    assert all(np.array_equal(trained[k], start[k]) for k in visual)
    assert any(not np.array_equal(trained[k], start[k]) for k in language)


def test_the_freeze_suite_steps_two_copies_and_keeps_the_frozen_tower():
    """dbfly-bench bench.suites=[freeze] on the default recipe's sizes (read from the config files): the two copies
    start from the same weights, so their first losses agree exactly; the frozen copy's tower is bit for bit the same
    after its steps; the tower is a part of the model, not all of it."""
    import yaml

    from dbfly.bench.freeze_bench import bench_freeze_vision
    from dbfly.cli.bench import SUITES
    from test_platform import CONF

    size = {**yaml.safe_load((CONF / "model" / "tiny.yaml").read_text())["size"],
            **yaml.safe_load((CONF / "recipe" / "grounded.yaml").read_text())["model"]["size"]}
    out = bench_freeze_vision(size, steps=2, warmup_steps=1, batch_size=2)
    assert "freeze" in SUITES
    assert out["tower_unchanged"] is True and out["first_loss_abs_diff"] == 0.0
    assert 0 < out["tower_params"] < out["params"]
    assert out["trained_step_ms"] > 0 and out["frozen_step_ms"] > 0 and out["tower_forward_ms"] > 0
