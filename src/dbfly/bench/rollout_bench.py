"""Closed-loop engine throughput: batching gain with a fixed-cost policy, and the engine's own
cost per decision step (rendering, flight, bookkeeping), measured side by side in one run."""
from __future__ import annotations

import tempfile
import time
from collections import Counter
from pathlib import Path

from ..data.uav_vln_fov import load_episodes
from ..evaluation.records import RecordWriter
from ..evaluation.rollout import EvalSettings, RolloutEngine
from ..policy.baselines import FixedPolicy
from ..sim.procedural import ProceduralSimulator


class FixedCostPolicy:
    """A policy whose call costs ``seconds`` whatever the batch size (as a GPU forward pass
    roughly does), flying the fixed forward path."""

    name = "fixed_cost"

    def __init__(self, seconds: float):
        self.seconds, self.inner, self.calls = float(seconds), FixedPolicy(), 0

    def reset(self, episodes):
        pass

    def act(self, batch):
        self.calls += 1
        time.sleep(self.seconds)
        return self.inner.act(batch)


def _bench_root(tmp: str, n: int) -> Path:
    import yaml

    from ..sim.benchmark import generate_benchmark

    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "conf" / "benchmark" / "small.yaml").read_text())
    cfg.update(splits={"test": n}, workers=1)
    root = Path(tmp) / "bench"
    generate_benchmark(cfg, root)
    return root


def _run(policy, episodes, batch_size: int, steps: int, size: int, tmp: str, tag: str):
    timing = Counter()
    s = EvalSettings(batch_size=batch_size, max_steps=steps, no_progress_steps=10**6)
    eng = RolloutEngine(policy, lambda: ProceduralSimulator(image_size=size, timing=timing), s)
    t0 = time.perf_counter()
    with RecordWriter(Path(tmp) / f"{tag}.jsonl") as w:
        eng.run(list(enumerate(episodes)), w)
    wall = time.perf_counter() - t0
    return eng.steps_done, wall, eng.timing, timing


def bench_rollout(n_episodes: int = 16, steps: int = 8, policy_seconds: float = 0.2, size: int = 128) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        eps = load_episodes(_bench_root(tmp, n_episodes), "test")
        out = {"episodes": n_episodes, "steps_per_episode": steps, "policy_seconds_per_call": policy_seconds,
               "image_size": size}
        for bs in (1, 16):
            n, wall, _, _ = _run(FixedCostPolicy(policy_seconds), eps, bs, steps, size, tmp, f"b{bs}")
            out[f"batch{bs}_steps_per_s"] = n / wall
        out["batching_speedup"] = out["batch16_steps_per_s"] / out["batch1_steps_per_s"]
        n, wall, eng_t, sim_t = _run(FixedPolicy(), eps, 16, steps, size, tmp, "zero")
        flight_observe = eng_t["flight+observe"]
        per_ms = lambda x: 1000.0 * x / n  # noqa: E731
        out["engine_ms_per_step"] = {
            "total": per_ms(wall), "render": per_ms(sim_t["render"]), "flight": per_ms(sim_t["flight"]),
            "bookkeeping": per_ms(wall - flight_observe - eng_t["policy"]), "policy": per_ms(eng_t["policy"]),
        }
        out["targets"] = {"batching_speedup": 8, "engine_ms_per_step": 20}
    return out
