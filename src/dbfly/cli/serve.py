"""`dbfly-serve`: serve a policy over websockets + msgpack for the evaluator (policy=remote) and for
vehicles, with dynamic batching across clients.

    dbfly-serve                                             # the tiny model on 127.0.0.1:8765
    dbfly-serve model=qwen3vl_8b model.path=CKPT policy.adapter=RUN/adapter variant=full
    DBFLY_SERVE_API_KEY=... dbfly-serve serve.host=0.0.0.0 ...  # other machines: an API key is required
    dbfly-serve policy=fixed serve.port=0                  # a baseline (tests)

The server listens at once; /healthz reports "loading" (and /readyz 503) until the policy is
built, then "ready". SIGINT / SIGTERM stop it; its counters go to <run dir>/serve_stats.json.
"""
from __future__ import annotations

import signal
import sys
import threading

from omegaconf import DictConfig, OmegaConf

from .common import check_recipe_model, log, run_dir, run_hydra, write_json

NOT_SERVABLE = {"expert": "the expert replays the episode's own trajectory, which a client does not send",
                "remote": "a server of a server", "openai": "serve the model with vLLM/SGLang directly"}


def settings_from(cfg: DictConfig):
    from ..serve.server import ServeSettings

    s = OmegaConf.to_container(cfg.serve, resolve=True)
    if "api_key" in s:
        raise SystemExit("dbfly-serve: an API key is never given on the command line (shell history, process list): "
                         "use the environment variable serve.api_key_env names, or serve.api_key_file")
    for k in ("api_key_env", "api_key_file"):
        s.pop(k, None)
    return ServeSettings(**s)


def model_info(cfg: DictConfig) -> "dict | None":
    """Name and content revision of the served weights (the handshake's model)."""
    if cfg.policy.name != "vlm":
        return None
    from ..evaluation.run_guard import weights_identity
    from ..model.factory import model_path

    base = weights_identity(model_path(cfg))
    adapter = cfg.policy.get("adapter")
    ad = weights_identity(adapter) if adapter else None
    return {"name": cfg.model.name, "path": base["path"], "revision": base["sha256"][:16],
            "adapter": None if ad is None else {"path": ad["path"], "revision": ad["sha256"][:16]}}


def build_served(cfg: DictConfig):
    from ..serve.served import ServedPolicy
    from ..variants import variant_from_config
    from ..policy.factory import build_policy

    if cfg.policy.name in NOT_SERVABLE:
        raise SystemExit(f"dbfly-serve: policy={cfg.policy.name} cannot be served: {NOT_SERVABLE[cfg.policy.name]}")
    variant = variant_from_config(cfg.variant) if cfg.policy.name == "vlm" else None
    if variant is not None and variant.stop_policy == "detector":
        raise SystemExit(f"dbfly-serve: variant {variant.name} stops by the oracle detector (the simulator's masks); "
                         f"serve a model/threshold-stop variant")
    info = model_info(cfg)
    return ServedPolicy(build_policy(cfg), variant, info)


def task(cfg: DictConfig):
    from ..serve.auth import ServeConfigError, load_api_key
    from ..serve.server import PolicyServer

    if cfg.get("threads"):
        import torch

        torch.set_num_threads(int(cfg.threads))
    check_recipe_model(cfg, "dbfly-serve")
    settings = settings_from(cfg)
    try:
        key, where = load_api_key(cfg.serve.api_key_env, cfg.serve.api_key_file)
        server = PolicyServer(settings, api_key=key)
    except ServeConfigError as e:
        raise SystemExit(f"dbfly-serve: {e}") from None
    out = run_dir()
    port = server.start()
    url = f"ws://{settings.host}:{port}"
    write_json(out / "serve.json", {"url": url, "api_key": where, "status": "loading"})
    print(f"dbfly-serve: listening on {url} (API key: {where}); loading policy={cfg.policy.name} ...", flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        server.set_ready(build_served(cfg))
    except BaseException as e:
        server.set_failed(f"{type(e).__name__}: {e}")
        server.stop()
        raise
    meta = server.metadata()
    write_json(out / "serve.json", {"url": url, "api_key": where, "status": "ready", "handshake": meta})
    print(f"dbfly-serve: ready: {meta['policy']} variant={(meta['variant'] or {}).get('name')} "
          f"image_size={meta['image_size']} max_batch={settings.max_batch} max_wait_ms={settings.max_wait_ms}", flush=True)
    while not done.wait(0.5):  # a timed wait: signals are handled promptly
        pass
    server.stop()
    write_json(out / "serve_stats.json", dict(server.stats))
    log.info("stopped; counters: %s", dict(server.stats))
    print(f"dbfly-serve: stopped; counters in {out / 'serve_stats.json'}", flush=True)


def main() -> None:
    run_hydra(task, sys.argv[1:], "dbfly-serve", ["command=serve"], config_name="serve_app")


if __name__ == "__main__":
    main()
