"""dbfly-serve benchmarks (tiny model, random weights, on loopback), side by side in one run:
decisions/s of N concurrent clients against dynamic batching vs one request at a time, and the
per-request overhead (client round trip minus the server's inference, and minus the resize to
the model's input that a local policy does inside its act too) for two 128 px and two 1024 px
views, raw and PNG. Clients and server share one process (and its GIL), as on one machine."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

SIZE = 128  # the tiny model's input (conf/model/tiny.yaml)
INSTRUCTIONS = ("Fly to the red house", "Fly to the white building with a flat roof", "Fly to the tree by the road",
                "Fly to the car parked by the gate")
PRIORS = ("front", "down", "front_left", "front_right")


def scene_view(seed: int, size: int) -> np.ndarray:
    """A camera-like view (sky gradient, ground, blocks, sensor noise): PNGs of realistic size, not of noise."""
    rng = np.random.default_rng(seed)
    y = np.linspace(0, 1, size)[:, None]
    img = np.empty((size, size, 3), np.float64)
    img[...] = np.where(y < 0.45, [150, 180, 230], [90, 120, 80]) * (0.8 + 0.2 * y)[..., None]
    for _ in range(6):
        x0, y0 = rng.integers(0, size, 2)
        w, h = rng.integers(size // 16, size // 4, 2)
        img[y0:y0 + h, x0:x0 + w] = rng.integers(40, 230, 3)
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _tiny_policy(cache_dir, max_new_tokens: int):
    from omegaconf import OmegaConf

    from ..model.loading import load_model_and_processor
    from ..model.tiny import ensure_tiny_model
    from ..policy.vlm import VLMPolicy

    size = OmegaConf.to_container(OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "model" / "tiny.yaml").size)
    model_dir = ensure_tiny_model(Path(cache_dir), seed=0, image_size=SIZE, **size)  # random weights: never the pretrained base
    model, proc = load_model_and_processor(model_dir)
    return VLMPolicy(model, proc, "full", image_size=SIZE, decoding="constrained", max_new_tokens=max_new_tokens)


def _item(i: int, size: int, encoding: str, step: int = 1) -> dict:
    from ..policy.wire import encode_item

    return encode_item(f"ep{i}", step, INSTRUCTIONS[i % 4], PRIORS[i % 4], "corridor_centered", scene_view(2 * i, size),
                       scene_view(2 * i + 1, size), encoding=encoding)


def _serve(policy, **settings):
    from ..serve.served import ServedPolicy
    from ..serve.server import PolicyServer, ServeSettings
    from ..variants import get_variant

    srv = PolicyServer(ServeSettings(port=0, **settings))
    port = srv.start()
    srv.set_ready(ServedPolicy(policy, get_variant("full")))
    return srv, f"ws://127.0.0.1:{port}"


class _Mode:
    """A server (batched or one at a time) with its own connected clients."""

    def __init__(self, policy, clients: int, max_batch: int, max_wait_ms: float):
        from ..policy.remote import PolicyClient

        self.srv, url = _serve(policy, max_batch=max_batch, max_wait_ms=max_wait_ms, max_queue=4 * clients)
        self.conns = [PolicyClient(url, timeout_s=600) for _ in range(clients)]
        for c in self.conns:
            c.connect()
        self.conns[0].act([_item(0, SIZE, "raw")])  # warm-up, not timed
        self.seconds, self.batches, self.rtts, self.n = 0.0, [], [], 0

    def round(self, items: list) -> None:
        """Every client sends one request at the same moment; the round's wall time is added."""
        barrier = threading.Barrier(len(self.conns) + 1)

        def run(c, it):
            barrier.wait()
            c.act([it])
            self.batches.append(c.last_timing["batch_steps"])
            self.rtts.append(c.last_timing["roundtrip_ms"])

        threads = [threading.Thread(target=run, args=(c, it)) for c, it in zip(self.conns, items)]
        for t in threads:
            t.start()
        barrier.wait()
        t0 = time.perf_counter()
        for t in threads:
            t.join()
        self.seconds += time.perf_counter() - t0
        self.n += len(items)

    def result(self) -> dict:
        for c in self.conns:
            c.close()
        self.srv.stop()
        return {"decisions": self.n, "seconds": self.seconds, "decisions_per_s": self.n / self.seconds,
                "mean_batch_steps": float(np.mean(self.batches)), "forwards": int(self.srv.stats["batches"]) - 1,
                "roundtrip_ms_p50": float(np.median(self.rtts))}


def _throughput(policy, clients: int, rounds: int, max_wait_ms: float) -> "tuple[dict, dict]":
    """Batched vs one at a time, their rounds alternating so that the shared machine's load hits both alike."""
    batched, single = _Mode(policy, clients, clients, max_wait_ms), _Mode(policy, clients, 1, 0.0)
    for r in range(rounds):
        items = [_item(r * clients + c, SIZE, "raw") for c in range(clients)]
        for mode in (batched, single) if r % 2 == 0 else (single, batched):
            mode.round(items)
    return batched.result(), single.result()


def _overhead(policy, requests: int) -> dict:
    from ..policy.remote import PolicyClient
    from ..policy.wire import pack

    srv, url = _serve(policy, max_batch=1, max_wait_ms=0.0)
    client = PolicyClient(url, timeout_s=600)
    client.connect()
    out = {}
    # 448 px: Qwen3-VL-8B's input (a vehicle resizing before it sends); 1024 px: the released cameras
    for size, enc in ((128, "raw"), (128, "png"), (448, "png"), (1024, "raw"), (1024, "png"), (1024, "jpeg")):
        t0 = time.perf_counter()
        items = [_item(i, size, enc) for i in range(requests + 1)]
        encode_ms = 1e3 * (time.perf_counter() - t0) / len(items)
        client.act([items[0]])  # warm-up
        over, resize, decode = [], [], []
        for it in items[1:]:
            client.act([it])
            t = client.last_timing
            # the resize to the model's input is the local policy's own work (inside its act): not remote overhead
            over.append(t["roundtrip_ms"] - t["inference_ms"] - t["resize_ms"])
            resize.append(t["resize_ms"])
            decode.append(t["decode_ms"])
        out[f"{size}px_{enc}"] = {"request_kb": len(pack({"type": "act", "id": 1, "items": [items[1]]})) / 1024,
                                  "overhead_ms_p50": float(np.median(over)), "overhead_ms_max": float(np.max(over)),
                                  "server_decode_ms_p50": float(np.median(decode)),
                                  "resize_to_model_ms_p50": float(np.median(resize)),
                                  "client_encode_ms_per_request": encode_ms}
    client.close()
    srv.stop()
    return out


def bench_serve(cache_dir, clients: int = 8, requests_per_client: int = 4, max_wait_ms: float = 50.0,
                max_new_tokens: int = 256, overhead_requests: int = 8, threads: int = 1) -> dict:
    import torch

    torch.set_num_threads(int(threads))
    policy = _tiny_policy(cache_dir, max_new_tokens)
    batched, single = _throughput(policy, clients, requests_per_client, max_wait_ms)
    return {"setting": {"clients": clients, "requests_per_client": requests_per_client, "max_wait_ms": max_wait_ms,
                        "decoding": "constrained", "max_new_tokens": max_new_tokens, "torch_threads": threads,
                        "model": "tiny (random weights), 128 px views"},
            "batched": batched, "one_at_a_time": single,
            "batched_vs_one_at_a_time": batched["decisions_per_s"] / single["decisions_per_s"],
            "overhead": _overhead(policy, overhead_requests)}
