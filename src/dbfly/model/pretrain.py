"""The tiny model's pretraining stage: grounding / VQA on procedural renders
(:mod:`dbfly.model.pretrain_data`), built once into the cache and loaded with
``from_pretrained`` like a real pretrained checkpoint.

:func:`ensure_pretrained_tiny` builds the random-init tiny model (:mod:`dbfly.model.tiny`),
trains it on the questions with the same chat template, processor, tokenizer and answer-only
loss as fine-tuning (eq. 13's masked mean, plain), measures its held-out grounding accuracy
on renders of other worlds, and saves it into ``<cache>/tiny-qwen3vl-<tiny hash>-pre-<hash>``
with ``pretrain_report.json``. The hash covers the tiny model's settings and every pretraining
setting, so a change rebuilds and an unchanged setting reuses. Deterministic: the same
settings and thread count give byte-identical weights.

``dense_weight`` > 0 adds a dense grounding loss beside the answers (:class:`DenseGrounding`):
the vision tower's merged tokens learn, through linear heads dropped afterwards, the category
and colour of the named object each token covers (from the renderer's object masks). A real
VLM's vision encoder arrives knowing what is where; the answers alone teach the tiny one too
slowly (the vision probe on scene backgrounds: 55 / 71 / 49 % without, 78 / 88 / 75 % with).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .dense_grounding import DenseCollator, DenseGrounding
from .pretrain_data import KIND_SHARES, MAX_DISTANCE, check_shares, make_world_samples, pretrain_messages, vocabulary
from .pretrain_scoring import answer_questions, grounding_accuracy

__all__ = ["PRETRAIN_DEFAULTS", "pretrain_settings", "pretrain_hash", "generate_vqa", "VQADataset", "pretrain_model",
           "ensure_pretrained_tiny", "REPORT_FILE"]

FORMAT_VERSION = 1
REPORT_FILE = "pretrain_report.json"
PRETRAIN_DEFAULTS: dict = {
    "seed": 0,
    "vocabulary": "open",  # open: every category and style of the simulator | closed: without the benchmark's unseen ones
    "unseen_categories": [],  # closed vocabulary: left out (the benchmark config's unseen_categories)
    "unseen_style": None,
    "worlds": 160,
    "poses_per_world": 40,
    "questions_per_view": 3,
    "heldout_worlds": 12,
    "heldout_questions": 360,
    "epochs": 2,
    "batch_size": 16,
    "lr": 1.0e-3,
    "warmup_ratio": 0.05,
    "weight_decay": 0.0,
    "workers": 2,  # processes rendering the worlds
    "kinds": dict(KIND_SHARES),  # share of each question kind
    "pose_max_distance": MAX_DISTANCE,  # m: the main stage's poses are drawn up to this far from their object
    # stages trained before the main one, in order, each on its own poses of the same worlds:
    # [{pose_max_distance: 25, epochs: 1}] first shows the objects near (a large share of the view)
    "curriculum": [],
    # > 0: beside the answers, a dense grounding loss of this weight: linear heads on the vision
    # tower's merged tokens learn each token's (category, colour) from the renderer's object masks
    # (pretrain_data.render_token_labels). It stands in for the pretrained vision encoder a VLM
    # arrives with; the heads are dropped, the saved base is a plain Qwen3-VL.
    "dense_weight": 0.0,
}


def pretrain_settings(**overrides) -> dict:
    unknown = sorted(set(overrides) - set(PRETRAIN_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown pretrain settings {unknown}; known: {sorted(PRETRAIN_DEFAULTS)}")
    s = {**PRETRAIN_DEFAULTS, **overrides}
    s["unseen_categories"] = sorted(s["unseen_categories"] or [])
    s["kinds"] = check_shares(dict(s["kinds"]))
    for k in ("worlds", "poses_per_world", "questions_per_view", "heldout_worlds", "epochs", "batch_size", "workers"):
        if not isinstance(s[k], int) or isinstance(s[k], bool) or s[k] < (0 if k == "heldout_worlds" else 1):
            raise ValueError(f"model.pretrain.{k} must be an integer >= {0 if k == 'heldout_worlds' else 1}, got {s[k]!r}")
    if isinstance(s["dense_weight"], bool) or not isinstance(s["dense_weight"], (int, float)) or s["dense_weight"] < 0:
        raise ValueError(f"model.pretrain.dense_weight must be a number >= 0, got {s['dense_weight']!r}")
    s["dense_weight"] = float(s["dense_weight"])
    if not s["lr"] > 0:
        raise ValueError(f"model.pretrain.lr must be > 0, got {s['lr']!r}")
    s["pose_max_distance"] = _distance("model.pretrain.pose_max_distance", s["pose_max_distance"])
    s["curriculum"] = [_stage(i, st) for i, st in enumerate(s["curriculum"] or [])]
    vocabulary(s["vocabulary"], s["unseen_categories"], s["unseen_style"])  # validates
    return s


def _distance(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 5.0 < float(v) <= 200.0:
        raise ValueError(f"{key} must be a distance in (5, 200] m, got {v!r}")
    return float(v)


def _stage(i: int, stage) -> dict:
    """One curriculum stage: {pose_max_distance: m, epochs: n}, checked by key."""
    key = f"model.pretrain.curriculum[{i}]"
    if not isinstance(stage, dict) or set(stage) != {"pose_max_distance", "epochs"}:
        raise ValueError(f"{key} must have exactly the keys pose_max_distance and epochs, got {stage!r}")
    e = stage["epochs"]
    if not isinstance(e, int) or isinstance(e, bool) or e < 1:
        raise ValueError(f"{key}.epochs must be an integer >= 1, got {e!r}")
    return {"pose_max_distance": _distance(f"{key}.pose_max_distance", stage["pose_max_distance"]), "epochs": e}


def pretrain_hash(tiny_digest: str, settings: dict) -> str:
    """12 hex of the tiny model's hash, the pretraining settings that shape the weights and the format."""
    shaping = {k: v for k, v in settings.items() if k != "workers"}  # the process count does not change the data
    if shaping["vocabulary"] == "open":  # the unseen lists only matter for a closed vocabulary
        shaping.pop("unseen_categories"), shaping.pop("unseen_style")
    if not shaping["curriculum"]:  # no stage and the full pose range draw exactly what they drew before these keys
        shaping.pop("curriculum")
    if shaping["pose_max_distance"] == MAX_DISTANCE:
        shaping.pop("pose_max_distance")
    if shaping["dense_weight"] == 0.0:
        shaping.pop("dense_weight")
    payload = {"tiny": tiny_digest, "settings": shaping, "format": FORMAT_VERSION}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


# ----------------------------------------------------------------------------- data

_GEN: dict = {}


def _world_job(index: int):
    g = _GEN
    return index, make_world_samples(g["seed"], index, g["heldout"], g["categories"], g["styles"], g["poses"],
                                     g["questions"], g["image_size"], g["kinds"], g["max_distance"], g["stream"],
                                     g["token_block"])


def generate_vqa(settings: dict, image_size: int, heldout: bool = False, stage: "int | None" = None,
                 token_block: int = 0) -> tuple[list, list, dict, "list | None"]:
    """(views, samples, counts, token labels) over the training worlds (or the held-out ones):
    the main stage's poses, or curriculum stage `stage`'s (its own draw of poses in the same worlds).
    Token labels (per render, for the dense grounding loss) only with `token_block` > 0, else None.
    Worlds are rendered in `workers` forked processes; the order of the result is the world order."""
    cats, styles = vocabulary(settings["vocabulary"], settings["unseen_categories"], settings["unseen_style"])
    n = settings["heldout_worlds"] if heldout else settings["worlds"]
    dist = settings["pose_max_distance"] if stage is None else settings["curriculum"][stage]["pose_max_distance"]
    _GEN.update(seed=settings["seed"], heldout=heldout, categories=cats, styles=styles, poses=settings["poses_per_world"],
                questions=settings["questions_per_view"], image_size=int(image_size), kinds=settings["kinds"],
                max_distance=float(dist), stream=0 if stage is None else stage + 1, token_block=int(token_block))
    try:
        if settings["workers"] > 1 and n > 1 and sys.platform == "linux":
            from ..workers import fork_pool

            with fork_pool(settings["workers"]) as pool:
                results = dict(pool.imap_unordered(_world_job, range(n), chunksize=2))
        else:
            results = dict(_world_job(i) for i in range(n))
    finally:
        _GEN.clear()
    views, samples, counts, labels = [], [], Counter(), []
    for i in range(n):
        v, ss, c, lab = results[i]
        base = len(views)
        views += v
        labels += lab or []
        samples += [type(s)(s.key + base, s.kind, s.subject, s.question, s.answer) for s in ss]
        counts.update(c)
    counts.update(worlds=n, renders=len(views), questions=len(samples))
    return views, samples, dict(counts), (labels if token_block else None)


class VQADataset(Dataset):
    """Encodes (question chat, the render's two views, answer); text encodings are cached.
    With `labels` (per render, generate_vqa's token labels) each example also carries
    ``token_labels`` ((2 x tokens, 2): front then down, as the views' tokens are ordered)."""

    def __init__(self, samples, views, processor, labels=None):
        self.samples, self.views, self.processor, self.labels = samples, views, processor, labels
        self._text: dict = {}

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        from .encoding import encode_example, image_inputs

        s = self.samples[i]
        ims = list(self.views[s.key])
        if i in self._text:
            ex = dict(self._text[i])
            ex.update(image_inputs(self.processor, ims, expect_grid=ex["image_grid_thw"]))
        else:
            ex = encode_example(self.processor, pretrain_messages(s.question, s.answer), ims, train=True)
            self._text[i] = {k: v for k, v in ex.items() if k != "pixel_values"}
        if self.labels is not None:
            ex["token_labels"] = torch.from_numpy(self.labels[s.key].reshape(-1, 2).astype(np.int64))
        return ex


# ----------------------------------------------------------------------------- training


def pretrain_model(model, processor, samples, views, settings: dict, log=print, stages=(), labels=None) -> dict:
    """Full training on the questions (AdamW, linear warmup + cosine over every stage, the
    answer-only loss): first each curriculum stage of `stages` ((samples, views, epochs[, labels]),
    in order), then the main data for settings["epochs"]; returns the loss curve summary.
    settings["dense_weight"] > 0 adds the dense grounding loss (needs each phase's token labels)."""
    from .encoding import Collator
    from .module import warmup_cosine

    gen = torch.Generator().manual_seed(int(settings["seed"]))
    collate = DenseCollator(Collator(processor.tokenizer.pad_token_id, padding_side="right"))
    dense = settings.get("dense_weight", 0.0) > 0
    phase_data = [(f"stage {i}", st) for i, st in enumerate(stages)] + \
        [("main", (samples, views, settings["epochs"], labels))]
    phases = []
    for name, (ss, vv, ep, *lab) in phase_data:
        lab = lab[0] if lab else None
        if dense and lab is None:
            raise ValueError(f"model.pretrain.dense_weight > 0 needs token labels for the {name} data")
        ds = VQADataset(ss, vv, processor, lab if dense else None)
        phases.append((name, DataLoader(ds, batch_size=settings["batch_size"], shuffle=True, generator=gen,
                                        collate_fn=collate), ep))
    total = sum(ep * len(loader) for _, loader, ep in phases)
    warmup = int(math.ceil(settings["warmup_ratio"] * total))
    heads = DenseGrounding(model, settings["dense_weight"]) if dense else None
    params = list(model.parameters()) + (list(heads.parameters()) if heads is not None else [])
    opt = torch.optim.AdamW(params, lr=settings["lr"], weight_decay=settings["weight_decay"])
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, total, warmup))
    model.train()
    curve, step, t0 = [], 0, time.perf_counter()
    try:
        for name, loader, epochs in phases:
            for epoch in range(epochs):
                step = _epoch(model, loader, opt, sched, step, total, curve, f"{name} epoch {epoch}", t0, log, heads)
    finally:
        if heads is not None:
            heads.remove()
    model.eval()
    return {"steps": step, "samples_seen": step * settings["batch_size"], "loss_curve": curve,
            "final_loss": curve[-1]["loss"] if curve else float("nan"), "seconds": round(time.perf_counter() - t0, 1)}


def _epoch(model, loader, opt, sched, step: int, total: int, curve: list, name: str, t0: float, log,
           heads: "DenseGrounding | None" = None) -> int:
    from .module import answer_loss

    run, run_dense = 0.0, 0.0
    for k, batch in enumerate(loader):
        token_labels = batch.pop("token_labels", None)
        loss = answer_loss(model, batch)
        if heads is not None:
            dense = heads.loss(token_labels)
            run_dense += dense.item()
            loss = loss + heads.weight * dense
        if not torch.isfinite(loss):
            raise FloatingPointError(f"pretraining loss is {loss.item()} at step {step}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        run += loss.item()
        if (k + 1) % 100 == 0 or k + 1 == len(loader):
            curve.append({"step": step, "phase": name, "loss": run / ((k % 100) + 1)})
            if heads is not None:  # "loss" stays the total; the dense part beside it
                curve[-1]["dense_loss"] = run_dense / ((k % 100) + 1)
            log(f"pretrain {name} step {step}/{total} loss {curve[-1]['loss']:.4f} ({time.perf_counter() - t0:.0f} s)")
            run, run_dense = 0.0, 0.0
    return step


# ----------------------------------------------------------------------------- the cached base


@contextmanager
def _build_lock(path: Path):
    """One builder at a time (parallel demo jobs would otherwise both pretrain)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _valid(final: Path, digest: str) -> bool:
    try:
        return json.loads((final / REPORT_FILE).read_text()).get("hash") == digest
    except (OSError, ValueError):
        return False


def _heldout(settings: dict, image_size: int, stage: "int | None") -> tuple[list, list, dict]:
    """(questions, views, counts): `heldout_questions` questions drawn from the held-out worlds' renders."""
    hv, hs, hcounts, _ = generate_vqa(settings, image_size, heldout=True, stage=stage)
    rng = np.random.default_rng([settings["seed"], 0xE7A1] + ([] if stage is None else [stage + 1]))
    hs = [hs[i] for i in sorted(rng.choice(len(hs), size=min(len(hs), settings["heldout_questions"]), replace=False))]
    return hs, hv, hcounts


def build_pretrained_tiny(out: Path, image_size: int, tiny_kwargs: dict, settings: dict, log=print) -> dict:
    """Build the random-init tiny model, pretrain it and save it with its report into `out`."""
    from .loading import load_model_and_processor
    from .tiny import build_tiny_model, read_stamp

    t0 = time.perf_counter()
    build_tiny_model(out, image_size=image_size, **tiny_kwargs)
    tiny_digest = read_stamp(out)["hash"]
    model, processor = load_model_and_processor(out, dtype="float32", device="cpu")
    vc = model.config.vision_config  # a merged token covers (patch x merge)^2 pixels
    block = int(vc.patch_size) * int(vc.spatial_merge_size) if settings["dense_weight"] > 0 else 0
    views, samples, counts, labels = generate_vqa(settings, image_size, token_block=block)
    stages = [generate_vqa(settings, image_size, stage=i, token_block=block) for i in range(len(settings["curriculum"]))]
    hs, hv, hcounts = _heldout(settings, image_size, None)
    held_stages = [_heldout(settings, image_size, i) for i in range(len(stages))]  # near poses, per stage
    t_data = time.perf_counter() - t0
    log(f"pretraining data: {counts} (held out: {hcounts}; curriculum stages: {[c for _, _, c, _ in stages]}), "
        f"{t_data:.0f} s")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(settings["seed"]))
        before = grounding_accuracy(answer_questions(model, processor, hs, hv), hs)
        fit = pretrain_model(model, processor, samples, views, settings, log=log, labels=labels,
                             stages=[(ss, vv, st["epochs"], lab)
                                     for (vv, ss, _, lab), st in zip(stages, settings["curriculum"])])
    t_eval = time.perf_counter()
    after = grounding_accuracy(answer_questions(model, processor, hs, hv), hs)
    # grounding where each curriculum stage's poses are (near objects): does it hold there?
    after_stages = {f"stage {i}": {"pose_max_distance": st["pose_max_distance"],
                                   **grounding_accuracy(answer_questions(model, processor, q, v), q)}
                    for i, ((q, v, _), st) in enumerate(zip(held_stages, settings["curriculum"]))}
    model.save_pretrained(out)
    processor.save_pretrained(out)
    report = {"hash": pretrain_hash(tiny_digest, settings), "tiny_hash": tiny_digest, "settings": settings,
              "format": FORMAT_VERSION, "data": counts, "heldout_data": hcounts, "kinds": Counter(s.kind for s in samples),
              "curriculum_data": [c for _, _, c, _ in stages],
              "training": fit, "heldout_before": before, "heldout": after, "heldout_stages": after_stages,
              "threads": torch.get_num_threads(),
              "seconds": {"data": round(t_data, 1), "train": fit["seconds"],
                          "eval": round(time.perf_counter() - t_eval, 1), "total": round(time.perf_counter() - t0, 1)}}
    (out / REPORT_FILE).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    return report


def ensure_pretrained_tiny(cache_dir, image_size: int, tiny_kwargs: dict, pretrain: dict, log=print) -> Path:
    """``<cache>/tiny-qwen3vl-<tiny hash>-pre-<hash>``: built once (under a lock, into a temp
    dir, then renamed) and reused while its report's hash matches the settings."""
    from .tiny import tiny_hash, tiny_settings

    settings = pretrain_settings(**pretrain)
    tiny_digest = tiny_hash(tiny_settings(image_size=image_size, **tiny_kwargs))
    digest = pretrain_hash(tiny_digest, settings)
    cache = Path(cache_dir)
    final = cache / f"tiny-qwen3vl-{tiny_digest}-pre-{digest}"
    if _valid(final, digest):
        return final
    with _build_lock(cache / f".tiny-qwen3vl-{tiny_digest}-pre-{digest}.lock"):
        if _valid(final, digest):  # another process built it while this one waited
            return final
        tmp = Path(tempfile.mkdtemp(prefix=f".pre-{digest}-", dir=cache))
        try:
            log(f"building the pretrained tiny base {final.name} (once)")
            build_pretrained_tiny(tmp, image_size, tiny_kwargs, settings, log=log)
            os.chmod(tmp, 0o755)
            if final.exists():
                shutil.rmtree(final)
            os.rename(tmp, final)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return final
