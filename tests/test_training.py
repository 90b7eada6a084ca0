"""Training the variants (tiny model, CPU): loss goes down, checkpoints resume, LoRA targets,
constrained decoding parses with random weights, train/eval prompts identical, CLI end to end."""
import json
import subprocess
import sys

import lightning as L
import pytest
import torch

from dbfly.data import load_episodes
from dbfly.data.samples import build_samples
from dbfly.evaluation.rollout import EvalSettings, RolloutEngine
from dbfly.evaluation.records import RecordWriter
from dbfly.model.datamodule import DBFlyDataModule, sample_messages
from dbfly.model.encoding import model_inputs
from dbfly.model.loading import load_model_and_processor
from dbfly.model.module import DBFlyModule, NonFiniteLossError, answer_window, apply_finetuning, warmup_cosine
from dbfly.model.tiny import ensure_tiny_model
from dbfly.policy.base import StepInput
from dbfly.policy.vlm import VLMPolicy
from dbfly.sim.procedural import ProceduralSimulator
from dbfly.variants import PAPER_VARIANTS, get_variant


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    return ensure_tiny_model(tmp_path_factory.mktemp("cache"), seed=0, image_size=64)


@pytest.fixture(scope="module", autouse=True)
def renderer():
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.sim.scene_io import scene_renderer

    prev = set_scene_renderer(scene_renderer(128))
    yield
    set_scene_renderer(prev)


def fresh(tiny_dir, finetune="full"):
    model, proc = load_model_and_processor(tiny_dir)
    return apply_finetuning(model, finetune, {"r": 8, "alpha": 16, "dropout": 0.0}), proc


def datamodule(bench, variant, proc, n=8, batch_size=4):
    dm = DBFlyDataModule(str(bench), get_variant(variant), proc, proc.tokenizer.pad_token_id, 64, batch_size=batch_size,
                         val_fraction=0.0, max_train_samples=n, seed=0)
    dm.setup("fit")
    return dm


def overfit(module, batch, steps):
    opt = torch.optim.AdamW([p for p in module.model.parameters() if p.requires_grad], lr=3e-3)
    module.model.train()
    losses = []
    for _ in range(steps):
        loss = module.model(**model_inputs(batch), labels=batch["labels"]).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    return losses


@pytest.mark.parametrize("variant", list(PAPER_VARIANTS) + ["traveluav_style", "dg3vln_style"])
def test_each_variant_trains_and_loss_goes_down(tiny_bench, tiny_dir, variant):
    model, proc = fresh(tiny_dir)
    dm = datamodule(tiny_bench, variant, proc)
    batch = next(iter(dm.train_dataloader()))
    # only the variant's answer keys are supervised
    text = proc.tokenizer.decode(batch["labels"][0][batch["labels"][0] != -100].tolist(), skip_special_tokens=True)
    for f in ("target_direction", "diagnosis", "action", "stop"):
        assert (f'"{f}"' in text) == get_variant(variant).has(f)
    losses = overfit(DBFlyModule(model, proc, get_variant(variant)), batch, 12)
    assert losses[-1] < 0.7 * losses[0], losses


def test_answer_window_by_hand():
    ig = -100
    labels = torch.tensor([[ig, ig, ig, 5, 6, ig], [ig, ig, ig, ig, 7, 8]])
    # first supervised token at index 3 -> its predictor is position 2 -> positions 2..5 = 4
    assert answer_window(labels) == 4
    with pytest.raises(ValueError, match="without supervised tokens"):
        answer_window(torch.full((2, 4), ig))


def test_answer_window_loss_equals_the_full_sequence_loss(tiny_bench, tiny_dir):
    """The training loss computes logits only on the answer window; it must equal HF's own
    shifted cross-entropy over the whole sequence (the prompt masked), and so must its gradient."""
    model, proc = fresh(tiny_dir)
    batch = next(iter(datamodule(tiny_bench, "full", proc).train_dataloader()))
    module = DBFlyModule(model, proc, get_variant("full"))
    full = model(**model_inputs(batch), labels=batch["labels"]).loss
    g_full = torch.autograd.grad(full, [p for p in model.parameters() if p.requires_grad][-1])[0]
    windowed = module.answer_loss(batch)
    g_win = torch.autograd.grad(windowed, [p for p in model.parameters() if p.requires_grad][-1])[0]
    assert answer_window(batch["labels"]) < 0.6 * batch["labels"].shape[1]  # the prompt is about half the sequence
    assert windowed.item() == pytest.approx(full.item(), rel=1e-5)
    assert torch.allclose(g_win, g_full, rtol=1e-4, atol=1e-7)


def test_decision_mask_covers_exactly_the_fields_before_the_waypoints(tiny_bench, tiny_dir):
    """The decision part of each encoded answer decodes to the answer's text up to the
    waypoints key, for a variant with all fields and for the waypoints-only one."""
    _, proc = fresh(tiny_dir)
    tok = proc.tokenizer
    for variant in ("full", "traveluav_style"):
        dm = datamodule(tiny_bench, variant, proc, n=4)
        for i in range(len(dm.train_set)):
            ex, s = dm.train_set[i], dm.train_set.samples[i]
            m = ex["decision_mask"].bool()
            assert not (m & (ex["labels"] == -100)).any()  # only supervised tokens
            prefix = s.answer[:s.answer.index('"waypoints_body"')]
            assert tok.decode(ex["input_ids"][m].tolist()) == prefix
            if variant == "full":
                assert '"stop"' in prefix and '"diagnosis"' in prefix
            else:
                assert prefix.strip() == "{"


def test_decision_weight_reweighs_the_token_losses(tiny_bench, tiny_dir):
    """The weighted loss equals sum(w * nll) / sum(w) computed by hand from the full-sequence
    logits, with w on the decision tokens and 1 elsewhere; weight 1 is the plain mean."""
    import torch.nn.functional as F

    from dbfly.model.module import answer_loss

    model, proc = fresh(tiny_dir)
    batch = next(iter(datamodule(tiny_bench, "full", proc).train_dataloader()))
    with torch.no_grad():
        logits = model(**model_inputs(batch)).logits
        nll = F.cross_entropy(logits[:, :-1].transpose(1, 2), batch["labels"][:, 1:], ignore_index=-100, reduction="none")
        sup = batch["labels"][:, 1:] != -100
        dec = batch["decision_mask"][:, 1:].bool()
        assert dec.any() and (sup & ~dec).any()
        for w in (1.0, 5.0):
            weights = torch.where(dec, w, 1.0) * sup
            expected = (nll * weights).sum() / weights.sum()
            parts = {}
            got = answer_loss(model, batch, decision_weight=w, parts=parts)
            assert got.item() == pytest.approx(expected.item(), rel=1e-5)
            assert parts["decision"].item() == pytest.approx(nll[dec].mean().item(), rel=1e-5)
            assert parts["waypoints"].item() == pytest.approx(nll[sup & ~dec].mean().item(), rel=1e-5)
        # a decision part with a higher loss than the rest pulls the weighted loss up
        assert (answer_loss(model, batch, 5.0) > answer_loss(model, batch, 1.0)) == (nll[dec].mean() > nll[sup & ~dec].mean())
    with pytest.raises(ValueError, match="decision_weight"):
        DBFlyModule(model, proc, get_variant("full"), decision_weight=0.0)
    with pytest.raises(ValueError, match="decision_mask"):
        answer_loss(model, {k: v for k, v in batch.items() if k != "decision_mask"}, decision_weight=2.0)


def test_lora_adapts_only_language_projections(tiny_dir):
    model, _ = fresh(tiny_dir, "lora")
    trainable = [n for n, p in model.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n and "language_model" in n for n in trainable)
    assert not any("visual" in n for n in trainable)
    kinds = {n.split(".lora_")[0].rsplit(".", 1)[-1] for n in trainable}
    assert kinds == {"q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"}
    assert model.peft_config["default"].r == 8 and model.peft_config["default"].lora_alpha == 16


def test_warmup_cosine_schedule():
    assert warmup_cosine(0, 100, 10) == pytest.approx(0.1)
    assert warmup_cosine(9, 100, 10) == pytest.approx(1.0)
    assert warmup_cosine(10, 100, 10) == pytest.approx(1.0)
    assert warmup_cosine(55, 100, 10) == pytest.approx(0.5)  # half way through the decay
    assert warmup_cosine(100, 100, 10) == pytest.approx(0.0)


class ResumeProbe(L.Callback):
    """Counts the fit's training batches; keeps the trainable weights and optimizer steps at its start."""

    def __init__(self):
        self.batches, self.weights, self.opt_steps = 0, None, None

    def on_train_start(self, trainer, pl_module):
        keep = pl_module.trainable_names()
        self.weights = {k: v.detach().clone() for k, v in pl_module.state_dict().items() if k in keep}
        self.opt_steps = {float(s["step"]) for s in trainer.optimizers[0].state_dict()["state"].values()}

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.batches += 1


def test_checkpoint_holds_adapter_and_optimizer_and_resumes(tiny_bench, tiny_dir, tmp_path):
    from lightning.pytorch.callbacks import ModelCheckpoint

    def trainer(steps, *extra):
        return L.Trainer(max_steps=steps, accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False, num_sanity_val_steps=0, limit_val_batches=0,
                         callbacks=[ModelCheckpoint(dirpath=tmp_path, save_last=True, save_top_k=0), *extra])

    model, proc = fresh(tiny_dir, "lora")
    dm = datamodule(tiny_bench, "full", proc, n=16)
    module = DBFlyModule(model, proc, get_variant("full"))
    trainer(2).fit(module, datamodule=dm)
    ck = torch.load(tmp_path / "last.ckpt", weights_only=False)
    assert ck["dbfly_trainable_only"] and ck["state_dict"] and all("lora_" in k for k in ck["state_dict"])
    assert ck["optimizer_states"] and ck["global_step"] == 2
    # resume in a fresh module: its own adapter differs from the saved one (LoRA B starts at zero)
    model2, proc2 = fresh(tiny_dir, "lora")
    module2 = DBFlyModule(model2, proc2, get_variant("full"))
    own = module2.state_dict()
    assert any(not torch.equal(own[k], v) for k, v in ck["state_dict"].items())
    probe = ResumeProbe()
    t = trainer(3, probe)
    t.fit(module2, datamodule=datamodule(tiny_bench, "full", proc2, n=16), ckpt_path=tmp_path / "last.ckpt")
    # continues from step 2: one batch left of 3, from the saved adapter and the optimizer's 2 steps
    assert probe.batches == 1 and t.global_step == 3
    assert probe.weights.keys() == ck["state_dict"].keys()
    for k, v in ck["state_dict"].items():
        assert torch.equal(probe.weights[k], v), k
    assert probe.opt_steps == {2.0}


def test_non_finite_loss_stops_with_the_step(tiny_bench, tiny_dir):
    model, proc = fresh(tiny_dir)
    module = DBFlyModule(model, proc, get_variant("full"))
    with torch.no_grad():
        next(p for p in model.parameters() if p.requires_grad).fill_(float("nan"))
    dm = datamodule(tiny_bench, "full", proc)
    t = L.Trainer(max_steps=2, accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False,
                  limit_val_batches=0, enable_checkpointing=False)
    with pytest.raises(NonFiniteLossError, match="global step 0"):
        t.fit(module, datamodule=dm)


def test_constrained_decoding_parses_with_random_weights(tiny_bench, tiny_dir):
    model, proc = load_model_and_processor(tiny_dir)
    eps = load_episodes(tiny_bench, "test")[:3]
    for variant in ("full", "wo_vgsd", "dg3vln_style"):
        pol = VLMPolicy(model, proc, variant, image_size=64, decoding="constrained", max_new_tokens=200)
        eng = RolloutEngine(pol, lambda: ProceduralSimulator(image_size=128), EvalSettings(batch_size=3, max_steps=2))
        with RecordWriter(tiny_bench.parent / f"c_{variant}.jsonl") as w:
            recs = eng.run(list(enumerate(eps)), w)
        decisions = [d for r in recs for d in r["decisions"]]
        assert decisions and all(d["parse_ok"] for d in decisions), [d["reason"] for d in decisions]
        assert pol.stats["forced_tokens"] > 0 and pol.stats["choice_tokens"] > 0
        (tiny_bench.parent / f"c_{variant}.jsonl").unlink()


def test_training_and_policy_prompts_are_identical(tiny_bench, tiny_dir):
    _, proc = load_model_and_processor(tiny_dir)
    eps = load_episodes(tiny_bench, "train")
    ss = build_samples(eps, "full")
    s = next(x for x in ss.samples if x.t > 3 and x.corridor_state != "corridor_centered") if any(
        x.corridor_state != "corridor_centered" for x in ss.samples) else ss.samples[5]
    ep = eps[s.episode_index]
    pol = VLMPolicy(None, proc, "full", image_size=64)
    pol.reset([ep])
    from dbfly.sim.render import observe
    from dbfly.sim.scene_io import load_scene

    obs = observe(load_scene(ep.extras["scene_path"])[0], (ep.positions[s.t], ep.orientations[s.t]), 128)
    item = StepInput(ep, obs, s.corridor_state, s.t)
    assert pol.messages(item) == sample_messages(s, get_variant("full"))
    # the corridor the engine computes online from odometry equals the label's
    from dbfly.deliberation.corridor import corridor_state_online
    from dbfly.deliberation import PAPER, CORRIDOR_STATES

    c = corridor_state_online(ep.positions[s.t], ep.positions[0], ep.orientations[0], ep.prior, PAPER)
    assert CORRIDOR_STATES[int(c)] == s.corridor_state


def test_dbfly_train_cli_end_to_end(tiny_bench, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "variant=full", "recipe=plain", f"data.root={tiny_bench}",
                        "tracking=none", f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false",
                        "train.max_train_samples=16", "+trainer.max_steps=3",
                        "train.batch_size=4", "trainer.log_every_n_steps=1", "train.eval_splits=test", "eval.max_steps=2",
                        "eval.rerun=first:1",
                        "eval.progress=false", "trainer.enable_progress_bar=false", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    run = tmp_path / "run"
    assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "model" / "config.json").is_file()
    metrics = json.loads((run / "metrics.json").read_text())
    recs = [json.loads(x) for x in (run / "records" / "test.jsonl").read_text().splitlines()]
    assert metrics["test"]["N"] == len(recs) == len(load_episodes(tiny_bench, "test"))
    assert all(r["steps"] <= 2 for r in recs)
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["global_step"] == 3 and summary["policy_stats"]["decisions"] == sum(r["steps"] for r in recs)
    # the tiny model's decision weight reaches the module, and both answer parts' losses are logged
    import yaml

    assert yaml.safe_load((run / "logs" / "version_0" / "hparams.yaml").read_text())["decision_weight"] == 5.0
    header = (run / "logs" / "version_0" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"train/loss_decision", "train/loss_waypoints"} <= set(header)


def test_lora_adapter_merge_and_release_evaluation(tiny_bench, tmp_path):
    """LoRA training exports an adapter; merge-and-save gives a checkpoint that evaluates with
    deliberation=release and the release prompts, like a released DBFly-style checkpoint."""
    cache = tmp_path / "cache"
    base = [f"data.root={tiny_bench}", f"paths.cache_dir={cache}", "eval.progress=false", "tracking=none", "recipe=plain",
            "trainer.enable_progress_bar=false", "model.pretrain.enabled=false"]
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", *base, "model.finetune=lora", "train.max_train_samples=8",
                        "+trainer.max_steps=2", "train.batch_size=4", "train.eval_after=false",
                        f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    adapter = tmp_path / "run" / "adapter"
    assert (adapter / "adapter_config.json").is_file()
    merged = tmp_path / "merged"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "merge", *base, f"+adapter={adapter}", f"+out={merged}",
                        f"hydra.run.dir={tmp_path / 'merge'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    # the adapter's trained answer format (recipe=plain: the paper's 4 decimals) goes with the merged weights
    assert json.loads((adapter / "dbfly_answer.json").read_text()) == json.loads((merged / "dbfly_answer.json").read_text()) \
        == {"decimals": 4}
    # the merged model equals base + adapter
    from peft import PeftModel

    tiny = next(cache.glob("tiny-qwen3vl-*"))
    m_base, proc = load_model_and_processor(tiny)
    dm = datamodule(tiny_bench, "full", proc, n=2, batch_size=2)
    inputs = model_inputs(next(iter(dm.train_dataloader())))
    with torch.no_grad():
        base_logits = m_base(**inputs).logits  # before PeftModel injects the adapter into m_base
    with_adapter = PeftModel.from_pretrained(m_base, adapter)
    m_merged, _ = load_model_and_processor(merged)
    with torch.no_grad():
        merged_logits = m_merged(**inputs).logits
        torch.testing.assert_close(with_adapter(**inputs).logits, merged_logits, atol=1e-4, rtol=1e-4)
    # and the adapter is no identity: two LoRA steps at lr 3e-3 move the logits far beyond that tolerance
    change = float((merged_logits - base_logits).abs().max())
    assert change > 1e-2, change
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "tracking=none", "policy=vlm", f"model.path={merged}", "recipe=plain", "deliberation=release",
                        "data.split=test", f"data.root={tiny_bench}", "eval.max_steps=1", "eval.rerun=none",
                        "eval.progress=false", f"hydra.run.dir={tmp_path / 'eval'}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    cfg = json.loads((tmp_path / "eval" / "config.json").read_text())
    assert cfg["deliberation"]["preset"] == "release" and cfg["model"]["path"] == str(merged)
    recs = [json.loads(x) for x in (tmp_path / "eval" / "records" / "test.jsonl").read_text().splitlines()]
    assert len(recs) == len(load_episodes(tiny_bench, "test")) and all(r["steps"] == 1 for r in recs)


def test_cached_encodings_and_prefetched_views_equal_fresh_ones(tiny_bench, tiny_dir):
    """A second epoch reuses the cached text encoding and recomputes only pixel_values; views
    prefetched by forked processes equal views rendered on access. Both must give exactly the
    tensors of a fresh, uncached encoding."""
    from dbfly.model.datamodule import SampleDataset
    from dbfly.model.encoding import encode_example

    _, proc = load_model_and_processor(tiny_dir)
    eps = load_episodes(tiny_bench, "train")
    ss = build_samples(eps, "full")
    picks = ss.samples[:3] + ss.samples[-3:]
    variant = get_variant("full")
    cached = SampleDataset(picks, eps, proc, variant, 64)
    report = cached.prefetch(workers=2)
    assert report["views"] == len({(s.episode_index, s.t) for s in picks}) and report["workers"] == report["workers_asked"] == 2
    assert cached.prefetch(workers=2)["views"] == 0  # nothing left to load
    plain = SampleDataset(picks, eps, proc, variant, 64, cache_images=False, cache_text=False)
    for i, s in enumerate(picks):
        first, second = cached[i], cached[i]  # second: from the text cache
        from dbfly.data.uav_vln_fov import load_frame_images
        from dbfly.model.loading import resize_views

        fresh_ex = encode_example(proc, sample_messages(s, variant, s.answer),
                                  resize_views(load_frame_images(eps[s.episode_index], s.t), 64), train=True)
        for ex in (first, second, plain[i]):
            assert set(ex) == set(fresh_ex)
            for k in fresh_ex:
                assert torch.equal(ex[k], fresh_ex[k]), (i, k)
    assert i in cached._text and plain._text is None


def test_cached_encoding_refuses_views_of_another_size(tiny_bench, tiny_dir):
    from dbfly.model.encoding import image_inputs
    from dbfly.model.datamodule import SampleDataset

    _, proc = load_model_and_processor(tiny_dir)
    eps = load_episodes(tiny_bench, "train")
    s = build_samples(eps, "full").samples[0]
    ds = SampleDataset([s], eps, proc, get_variant("full"), 64)
    grid = ds[0]["image_grid_thw"]
    import numpy as np

    with pytest.raises(ValueError, match="image grids"):
        image_inputs(proc, [np.zeros((64, 128, 3), np.uint8)] * 2, expect_grid=grid)


def test_input_pipeline_bench_reports_each_path(tiny_bench, tiny_dir, monkeypatch):
    """The model bench's data-time comparison runs on a benchmark and covers every path."""
    from dbfly.bench import model_bench

    monkeypatch.setattr(model_bench, "IMAGE_SIZE", 64)
    r = model_bench._input_pipeline(tiny_dir, tiny_bench, n=6)
    assert r["samples"] == 6
    for k in ("prefetch_1_proc_ms_per_view_pair", "prefetch_2_proc_ms_per_view_pair", "first_epoch_ms_per_sample",
              "later_epoch_ms_per_sample"):
        assert r[k] > 0, k
    assert r["later_vs_first"] == pytest.approx(r["later_epoch_ms_per_sample"] / r["first_epoch_ms_per_sample"])


def test_expected_train_size_is_checked_before_any_label_is_built(tiny_bench, tiny_dir):
    # data.expect_train_episodes: a job measured on one benchmark (job=..._wide) refuses another's train split
    n = len(load_episodes(tiny_bench, "train"))
    _, proc = fresh(tiny_dir)

    def dm(expected):
        return DBFlyDataModule(str(tiny_bench), get_variant("full"), proc, proc.tokenizer.pad_token_id, 64,
                               val_fraction=0.0, max_train_samples=4, expect_train_episodes=expected)

    ok = dm(n)
    ok.setup("fit")
    assert len({s.episode_id for s in ok.sample_set.samples}) == n
    bad = dm(n + 1)
    with pytest.raises(ValueError, match=rf"data.expect_train_episodes={n + 1} but the train split of .* has {n} "):
        bad.setup("fit")
    assert not hasattr(bad, "sample_set")  # refused before labelling


def test_dbfly_train_refuses_a_train_split_of_another_size(tiny_bench, tmp_path):
    n = len(load_episodes(tiny_bench, "train"))
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "variant=full", f"data.root={tiny_bench}", "tracking=none",
                        f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false",
                        f"data.expect_train_episodes={4 * n}", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode != 0
    assert f"data.expect_train_episodes={4 * n} but the train split of {tiny_bench} has {n} episodes" in r.stdout + r.stderr
    assert not (tmp_path / "run" / "checkpoints").exists() and not (tmp_path / "run" / "model").exists()
