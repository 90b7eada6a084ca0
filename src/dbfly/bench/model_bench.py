"""Model benchmarks (tiny model on CPU): training throughput and peak memory; decision latency
and generated tokens for free vs constrained decoding at batch 1 and 8, in one run."""
from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path

import torch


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


def bench_model(steps: int = 30, batch_size: int = 8, decisions: int = 16, model_dir: str | None = None) -> dict:
    from ..data.uav_vln_fov import load_episodes, set_scene_renderer
    from ..model.datamodule import DBFlyDataModule
    from ..model.loading import load_model_and_processor
    from ..model.module import DBFlyModule, apply_finetuning
    from ..model.tiny import ensure_tiny_model
    from ..policy.base import StepInput
    from ..policy.vlm import VLMPolicy
    from ..sim.procedural import ProceduralSimulator
    from ..sim.scene_io import scene_renderer
    from ..variants import get_variant

    set_scene_renderer(scene_renderer(128))
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = _bench_root(tmp)
        path = model_dir or ensure_tiny_model(Path(tmp) / "cache", seed=0, image_size=64)
        model, proc = load_model_and_processor(path)
        model = apply_finetuning(model, "full")
        dm = DBFlyDataModule(str(root), get_variant("full"), proc, proc.tokenizer.pad_token_id, 64,
                             batch_size=batch_size, val_fraction=0.0, max_train_samples=steps * batch_size)
        dm.setup("fit")
        batches = list(dm.train_dataloader())  # encoded and rendered up front: measure the model alone
        module = DBFlyModule(model, proc, get_variant("full"))
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
        model.train()
        # the two losses alternate over the same batches so machine load hits both alike
        losses = {"answer_window": module.answer_loss, "full_logits": lambda b: model(**b).loss}
        secs = {k: 0.0 for k in losses}
        tokens = sup = 0
        for rnd in range(2):
            for b in batches:
                for name, fn in losses.items():
                    t0 = time.perf_counter()
                    loss = fn(b)
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    secs[name] += time.perf_counter() - t0
                if rnd == 0:
                    tokens += int(b["attention_mask"].sum())
                    sup += int((b["labels"] != -100).sum())
        n = 2 * sum(len(b["input_ids"]) for b in batches)
        tokens, sup = 2 * tokens, 2 * sup
        dt = secs["answer_window"]
        out["training"] = {"samples_per_s": n / dt, "tokens_per_s": tokens / dt, "supervised_tokens_per_s": sup / dt,
                           "batch_size": batch_size, "steps": len(batches), "peak_rss_mb": _peak_rss_mb(),
                           "tokens_per_sample": tokens / n, "supervised_tokens_per_sample": sup / n,
                           "full_logits_samples_per_s": n / secs["full_logits"],
                           "answer_window_speedup": secs["full_logits"] / dt}
        # decisions on the test split's start views; the briefly trained model of this benchmark
        model.eval()
        eps = load_episodes(root, "test")
        items = []
        for ep in eps:
            sim = ProceduralSimulator(image_size=128)
            items.append(StepInput(ep, sim.reset(ep), "corridor_centered", 0))
        items = (items * (decisions // len(items) + 1))[:decisions]
        out["decoding"] = {}
        for decoding in ("free", "constrained"):
            for bs in (1, 8):
                pol = VLMPolicy(model, proc, "full", image_size=64, decoding=decoding, max_new_tokens=256)
                pol.reset(eps)
                t0 = time.perf_counter()
                parsed = []
                for i in range(0, len(items), bs):
                    parsed += [d.parse_ok for d in pol.act(items[i:i + bs])]
                dt = time.perf_counter() - t0
                s = pol.stats
                out["decoding"][f"{decoding}_b{bs}"] = {
                    "latency_s_per_decision": dt / len(items), "generated_tokens_per_decision": s["generated_tokens"] / len(items),
                    "model_choice_tokens_per_decision": (s["choice_tokens"] / len(items)) if decoding == "constrained" else
                    s["generated_tokens"] / len(items),
                    "parse_failures": int(len(parsed) - sum(parsed)), "decisions": len(items)}
        free, con = out["decoding"]["free_b8"], out["decoding"]["constrained_b8"]
        out["constrained_vs_free"] = {
            "model_choice_tokens_ratio": con["model_choice_tokens_per_decision"] / max(free["generated_tokens_per_decision"], 1e-9),
            "emitted_tokens_ratio": con["generated_tokens_per_decision"] / max(free["generated_tokens_per_decision"], 1e-9),
            "target_ratio": 0.6}
    return out
