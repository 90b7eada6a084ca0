"""Model benchmarks (tiny model on CPU): training throughput and peak memory; decision latency
and generated tokens for free vs constrained decoding at batch 1 and 8, in one run."""
from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

import torch

IMAGE_SIZE = 128  # the tiny default (conf/model/tiny.yaml): 16 visual tokens per view


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _bench_root(tmp: str) -> Path:
    import yaml

    from ..sim.benchmark import generate_benchmark

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "benchmark" / "small.yaml").read_text())
    cfg.update(splits={"train": 40, "test": 8}, workers=1)
    root = Path(tmp) / "bench"
    generate_benchmark(cfg, root)
    return root


def _setup(path, root, batch_size: int, n: int):
    from ..model.datamodule import DBFlyDataModule
    from ..model.loading import load_model_and_processor
    from ..model.module import apply_finetuning
    from ..variants import get_variant

    model, proc = load_model_and_processor(path)
    model = apply_finetuning(model, "full")
    dm = DBFlyDataModule(str(root), get_variant("full"), proc, proc.tokenizer.pad_token_id, IMAGE_SIZE,
                         batch_size=batch_size, val_fraction=0.0, max_train_samples=n)
    dm.setup("fit")
    batches = list(dm.train_dataloader())  # encoded and rendered up front: measure the model alone
    return model, proc, batches


def _input_pipeline(path, root, n: int = 96) -> dict:
    """Per-sample data time of the training loop, side by side: a first epoch that renders on
    access and encodes in full, a later epoch (cached views and text), and the up-front
    prefetch of the views with 1 and 2 processes."""
    from ..data.samples import build_samples
    from ..data.uav_vln_fov import load_episodes
    from ..model.datamodule import SampleDataset
    from ..model.loading import load_model_and_processor
    from ..variants import get_variant

    _, proc = load_model_and_processor(path)
    eps = load_episodes(root, "train")
    samples = build_samples(eps, "full").samples[:n]
    out = {"samples": len(samples)}
    for workers in (1, 2):
        ds = SampleDataset(samples, eps, proc, get_variant("full"), IMAGE_SIZE)
        out[f"prefetch_{workers}_proc_ms_per_view_pair"] = 1e3 * ds.prefetch(workers)["seconds"] / len(samples)
    cold = SampleDataset(samples, eps, proc, get_variant("full"), IMAGE_SIZE)
    for name, ds in (("first_epoch", cold), ("later_epoch", cold)):
        t0 = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        out[f"{name}_ms_per_sample"] = 1e3 * (time.perf_counter() - t0) / len(samples)
    out["later_vs_first"] = out["later_epoch_ms_per_sample"] / out["first_epoch_ms_per_sample"]
    return out


def _decisions(model, proc, eps, items, decisions: int) -> dict:
    from ..policy.vlm import VLMPolicy

    out = {}
    for decoding in ("free", "constrained"):
        for bs in (1, 8):
            pol = VLMPolicy(model, proc, "full", image_size=IMAGE_SIZE, decoding=decoding, max_new_tokens=256)
            pol.reset(eps)
            t0 = time.perf_counter()
            parsed = []
            for i in range(0, len(items), bs):
                parsed += [d.parse_ok for d in pol.act(items[i:i + bs])]
            dt = time.perf_counter() - t0
            s = pol.stats
            out[f"{decoding}_b{bs}"] = {
                "latency_s_per_decision": dt / len(items), "generated_tokens_per_decision": s["generated_tokens"] / len(items),
                "model_choice_tokens_per_decision": (s["choice_tokens"] / len(items)) if decoding == "constrained" else
                s["generated_tokens"] / len(items),
                "parse_failures": int(len(parsed) - sum(parsed)), "decisions": len(items)}
    free, con = out["free_b8"], out["constrained_b8"]
    out["constrained_vs_free"] = {
        "model_choice_tokens_ratio": con["model_choice_tokens_per_decision"] / max(free["generated_tokens_per_decision"], 1e-9),
        "emitted_tokens_ratio": con["generated_tokens_per_decision"] / max(free["generated_tokens_per_decision"], 1e-9),
        "target_ratio": 0.6}
    return out


def bench_model(steps: int = 30, batch_size: int = 8, decisions: int = 16, model_dir: str | None = None) -> dict:
    """Training: the default tiny model (phrase tokenizer, answer-window loss) against the same
    model with full-sequence logits and against the word-level tokenizer, alternating batch by
    batch so machine load hits all alike. Decisions: free vs constrained, batch 1 vs 8, both
    tokenizers."""
    from ..data.uav_vln_fov import load_episodes, set_scene_renderer
    from ..model.encoding import model_inputs
    from ..model.module import answer_loss
    from ..model.tiny import ensure_tiny_model
    from ..policy.base import StepInput
    from ..sim.procedural import ProceduralSimulator
    from ..sim.scene_io import scene_renderer

    set_scene_renderer(scene_renderer(128))
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = _bench_root(tmp)
        cache = Path(tmp) / "cache"
        paths = {"default": model_dir or ensure_tiny_model(cache, seed=0, image_size=IMAGE_SIZE)}
        if model_dir is None:
            paths["words"] = ensure_tiny_model(cache, seed=0, image_size=IMAGE_SIZE, pretokenize="words")
        out["input_pipeline"] = _input_pipeline(paths["default"], root)
        setups = {k: _setup(p, root, batch_size, steps * batch_size) for k, p in paths.items()}
        runs = {"default": ("default", answer_loss),
                "full_logits": ("default", lambda m, b: m(**model_inputs(b), labels=b["labels"]).loss)}
        if "words" in setups:
            runs["words_tokenizer"] = ("words", answer_loss)
        opts = {k: torch.optim.AdamW(setups[k][0].parameters(), lr=1e-3) for k in setups}
        for m, _, _ in setups.values():
            m.train()
        secs = {k: 0.0 for k in runs}
        for _ in range(2):
            for i in range(steps):
                for name, (which, loss_fn) in runs.items():
                    model, _, batches = setups[which]
                    t0 = time.perf_counter()
                    loss = loss_fn(model, batches[i])
                    opts[which].zero_grad()
                    loss.backward()
                    opts[which].step()
                    secs[name] += time.perf_counter() - t0
        out["training"] = {"batch_size": batch_size, "steps": 2 * steps, "peak_rss_mb": _peak_rss_mb()}
        for name, (which, _) in runs.items():
            batches = setups[which][2]
            n = 2 * sum(len(b["input_ids"]) for b in batches)
            tokens = 2 * sum(int(b["attention_mask"].sum()) for b in batches)
            sup = 2 * sum(int((b["labels"] != -100).sum()) for b in batches)
            out["training"][name] = {"samples_per_s": n / secs[name], "tokens_per_s": tokens / secs[name],
                                     "tokens_per_sample": tokens / n, "supervised_tokens_per_sample": sup / n}
        base = out["training"]["default"]["samples_per_s"]
        out["training"]["speedup_answer_window"] = base / out["training"]["full_logits"]["samples_per_s"]
        if "words_tokenizer" in runs:
            out["training"]["speedup_phrase_tokenizer"] = base / out["training"]["words_tokenizer"]["samples_per_s"]
        # decisions on the test split's start views; the briefly trained models of this benchmark
        eps = load_episodes(root, "test")
        items = []
        for ep in eps:
            sim = ProceduralSimulator(image_size=128)
            items.append(StepInput(ep, sim.reset(ep), "corridor_centered", 0))
        items = (items * (decisions // len(items) + 1))[:decisions]
        out["decoding"] = {}
        for k, (model, proc, _) in setups.items():
            model.eval()
            out["decoding"][k] = _decisions(model, proc, eps, items, decisions)
    return out
