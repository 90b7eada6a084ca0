"""How fast the tiny model learns to see a small coloured object: a controlled probe of the
vision pathway, side by side over patch-embedding inits and seeds.

Each trial builds the tiny model (the default size, 128 px views), then trains it from scratch
on one question, "Is the red car visible?", over synthetic views: grey ground with pixel noise,
and in half of them a red square of 10-64 px at a random place. Answers are the pretraining
stage's ("yes, in the front view." / "no."). It reports the held-out accuracy of greedy answers
after each block of steps. Chance is ~50%; a model that only learnt the answer format sits there.

Why: the pretraining and fine-tuning runs showed held-out grounding at the majority answer. This
probe separates "the task is hard" from "the vision pathway does not learn local colour": at the
tiny recipe's lr 3e-3 a red square is learnt in 0 of 3 seeds from HF's random patch filters and 1
of 3 from low-pass ones; at lr 1e-3 with low-pass filters, in 3 of 3 within 100-200 steps.
"""
from __future__ import annotations

import tempfile
import time

import numpy as np

from ..model.pretrain_data import block_majority, pretrain_messages

QUESTION = "Is the red car visible?"
YES, NO = "yes, in the front view.", "no."
# task "binding": the question names one of these colours; a square of another colour is always there,
# so the answer needs the colour word bound to the pixels, not "is there a square"
BINDING_COLOURS = {"red": (200, 30, 30), "green": (30, 170, 40), "blue": (30, 50, 200), "yellow": (220, 200, 40)}
TASKS = ("colour", "binding")
PALETTES = ("probe", "world")  # binding's colours: the 4 above, or the simulator's 11 (sim.world.COLOURS)
BACKGROUNDS = ("noise", "render")  # grey ground with pixel noise, or views of object-free simulator worlds
MIN_SQUARE_PIXELS = 4  # dense grounding: a token is labelled with a square covering at least this many of its pixels


def palette(name: str) -> dict:
    if name == "world":
        from ..sim.world import COLOURS

        return dict(COLOURS)
    if name != "probe":
        raise ValueError(f"bench.vision.palette_name {name!r}: one of {PALETTES}")
    return dict(BINDING_COLOURS)


def render_backgrounds(size: int, n: int, heldout: bool) -> list[np.ndarray]:
    """Views of object-free pretraining worlds (their seed space, never a benchmark scene) at random
    poses 3-40 m up, front and down views in turn: the scenes' ground, buildings and sky behind the squares."""
    from ..geometry import yaw_to_quat
    from ..model.pretrain_data import WORLD_EXTENT, world_seed
    from ..sim.layout import make_world
    from ..sim.render import render_views
    from ..sim.world import STYLES

    out = []
    for k in range(n):
        rng = np.random.default_rng(world_seed(7, k, heldout))
        world = make_world(STYLES[k % len(STYLES)], rng, extent=WORLD_EXTENT)
        for _ in range(200):  # a pose clear of the buildings
            p = np.array([*rng.uniform(-WORLD_EXTENT + 20, WORLD_EXTENT - 20, 2), -rng.uniform(3, 40)])
            if not world.obstacle_hit(p[None], clearance=2.0, include_objects=True)[0]:
                break
        else:
            raise RuntimeError(f"render_backgrounds: no pose clear of obstacles in world {k} after 200 tries")
        front, down = render_views(world, (p, yaw_to_quat(float(rng.uniform(-np.pi, np.pi)))), size=size)
        out.append((front if k % 2 == 0 else down).rgb)
    return out


def curriculum_square(stages, square, step: int):
    """The square sizes at training step `step` (1-based): stage k's (lo, hi) for its steps, in order, then `square`."""
    for lo, hi, n in stages:
        if step <= n:
            return lo, hi
        step -= n
    return square


def probe_views(rng: np.random.Generator, size: int, colour, square: tuple[int, int], present: bool) -> list[np.ndarray]:
    """Both views: grey ground (110 +- 25 noise per channel), with a square of `colour` if present."""
    v = np.clip(110 + rng.integers(-25, 25, (size, size, 3)), 0, 255).astype(np.uint8)
    if present:
        s = int(rng.integers(square[0], square[1] + 1))
        i, j = rng.integers(0, size - s, 2)
        v[i:i + s, j:j + s] = colour
    return [v, v]


def binding_views(rng: np.random.Generator, size: int, square: tuple[int, int], named: str,
                  present: bool, colours_by_name: "dict | None" = None, background: "np.ndarray | None" = None,
                  mask: "np.ndarray | None" = None) -> list[np.ndarray]:
    """Grey ground (or `background`) with a distractor square of another colour in one half, and the
    named colour's square in the other half if present. `mask` (size, size), if given, is filled with
    each painted square's colour as 1 + its index in the palette (0: no square)."""
    pal = colours_by_name or BINDING_COLOURS
    v = np.clip(110 + rng.integers(-25, 25, (size, size, 3)), 0, 255).astype(np.uint8) if background is None \
        else background.copy()
    others = [c for c in pal if c != named]
    colours = [pal[others[int(rng.integers(len(others)))]]] + ([pal[named]] if present else [])
    halves = rng.permutation(2)
    half = size // 2
    for colour, h in zip(colours, halves):
        s = int(rng.integers(square[0], min(square[1], half - 1) + 1))
        i, j = int(rng.integers(0, size - s)), int(h * half + rng.integers(0, half - s))
        v[i:i + s, j:j + s] = colour
        if mask is not None:
            mask[i:i + s, j:j + s] = 1 + [tuple(c) for c in pal.values()].index(tuple(colour))
    return [v, v]


def _example(processor, rng, size, colour, square, train: bool, task: str = "colour", scene: "dict | None" = None,
             mask: "np.ndarray | None" = None):
    """scene: {"palette": colours by name, "backgrounds": views} of the binding task (None: the 4 colours on noise).
    `mask`: filled with the binding squares' colour labels (binding_views)."""
    from ..model.encoding import encode_example

    present = bool(rng.random() < 0.5)
    a = YES if present else NO
    if task == "binding":
        pal = (scene or {}).get("palette") or BINDING_COLOURS
        bgs = (scene or {}).get("backgrounds")
        named = list(pal)[int(rng.integers(len(pal)))]
        bg = None if not bgs else bgs[int(rng.integers(len(bgs)))]
        question, views = f"Is the {named} car visible?", binding_views(rng, size, square, named, present, pal, bg, mask)
    else:
        question, views = QUESTION, probe_views(rng, size, colour, square, present)
    ex = encode_example(processor, pretrain_messages(question, a if train else None), views, train=train)
    return ex, a


def _accuracy(model, processor, rng, size, colour, square, n: int, task: str = "colour", scene=None) -> float:
    import torch

    from ..model.encoding import Collator

    col = Collator(processor.tokenizer.pad_token_id, padding_side="left")
    ok = 0
    with torch.no_grad():
        for i in range(0, n, 16):
            batch = [_example(processor, rng, size, colour, square, train=False, task=task, scene=scene)
                     for _ in range(min(16, n - i))]
            inputs = col([e for e, _ in batch])
            out = model.generate(**inputs, max_new_tokens=10, do_sample=False)
            texts = processor.tokenizer.batch_decode(out[:, inputs["input_ids"].shape[1]:], skip_special_tokens=True)
            ok += sum(t.strip() == a for t, (_, a) in zip(texts, batch))
    return ok / n


def probe_trial(patch_init: str, seed: int, steps: int = 400, eval_every: int = 100, colour=(200, 30, 30),
                square=(10, 64), image_size: int = 128, lr: float = 3e-3, batch_size: int = 16, n_eval: int = 96,
                size: "dict | None" = None, task: str = "colour", curriculum=(), palette_name: str = "probe",
                background: str = "noise", dense_weight: float = 0.0) -> dict:
    """One model from scratch: held-out accuracy after every `eval_every` steps, always on
    `square` sizes. `curriculum`: [[lo, hi, steps], ...] trained first (e.g. large squares
    before small ones), counted in `steps` (the last stage, on `square`, gets the rest)."""
    if task not in TASKS:
        raise ValueError(f"bench.vision task {task!r}: one of {TASKS}")
    stages = [(int(lo), int(hi), int(n)) for lo, hi, n in curriculum]
    if any(not 1 <= lo <= hi or n < 1 for lo, hi, n in stages) or sum(n for *_, n in stages) >= steps:
        raise ValueError(f"bench.vision.curriculum {curriculum!r}: [[lo, hi, steps], ...] with 1 <= lo <= hi, "
                         f"steps >= 1, fewer steps in all than bench.vision.steps={steps}")
    if dense_weight < 0 or (dense_weight > 0 and task != "binding"):
        raise ValueError(f"bench.vision.dense_weight {dense_weight!r}: >= 0, and > 0 only with task binding")
    if background not in BACKGROUNDS:
        raise ValueError(f"bench.vision.background {background!r}: one of {BACKGROUNDS}")
    train_scene = {"palette": palette(palette_name),
                   "backgrounds": render_backgrounds(image_size, 48, False) if background == "render" else None}
    eval_scene = {**train_scene, "backgrounds": render_backgrounds(image_size, 24, True) if background == "render" else None}

    import torch

    from ..model.encoding import Collator
    from ..model.loading import load_model_and_processor
    from ..model.module import answer_loss
    from ..model.tiny import build_tiny_model

    size = dict(size or {})
    d = build_tiny_model(tempfile.mkdtemp(prefix="dbfly-probe-"), seed=seed, image_size=image_size,
                         patch_init=patch_init, **size)
    model, processor = load_model_and_processor(d)
    rng = np.random.default_rng([seed, 0x5EE])
    col = Collator(processor.tokenizer.pad_token_id)
    torch.manual_seed(seed)
    params = list(model.parameters())
    if dense_weight > 0:
        head = torch.nn.Linear(model.config.text_config.hidden_size, 1 + len(train_scene["palette"]))
        params += list(head.parameters())
        merged = []
        model.model.visual.register_forward_hook(lambda mod, inp, out: merged.append(out.pooler_output))
        block = 2 * int(model.config.vision_config.patch_size)
    opt = torch.optim.AdamW(params, lr=lr)
    curve, t0 = [], time.perf_counter()
    for step in range(1, steps + 1):
        model.train()
        sq = curriculum_square(stages, square, step)
        masks = [np.zeros((image_size, image_size), np.int64) for _ in range(batch_size)]
        if dense_weight > 0:
            merged.clear()  # evaluation's forwards appended too
        loss = answer_loss(model, col([_example(processor, rng, image_size, colour, sq, True, task, train_scene, m)[0]
                                       for m in masks]))
        if dense_weight > 0:
            per_view = [block_majority(m, block, MIN_SQUARE_PIXELS) for m in masks]
            labels = torch.from_numpy(np.concatenate([np.tile(t, 2) for t in per_view]))  # both views are the same
            loss = loss + dense_weight * torch.nn.functional.cross_entropy(head(merged[-1]), labels)
            merged.clear()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % eval_every == 0:
            model.eval()
            acc = _accuracy(model, processor, np.random.default_rng([seed, 0xE7A1]), image_size, colour, square, n_eval,
                            task, eval_scene)
            curve.append({"step": step, "accuracy": acc, "loss": round(float(loss.detach()), 4)})
    return {"patch_init": patch_init, "seed": seed, "colour": list(colour), "task": task, "curve": curve,
            "dense_weight": float(dense_weight),
            "square": list(square), "curriculum": [list(st) for st in stages], "palette": palette_name,
            "background": background,
            "final_accuracy": curve[-1]["accuracy"] if curve else float("nan"), "seconds": round(time.perf_counter() - t0, 1)}


def bench_vision(inits=("random", "lowpass"), seeds=(0, 1, 2), steps: int = 400, colours=((200, 30, 30),),
                 lrs=(3e-3,), tasks=("colour",), **kw) -> dict:
    """Every (task, colour, lr, init, seed) trial, interleaved by seed so that machine load hits the
    settings alike. The binding task names its own colours (``colours`` applies to "colour")."""
    grid = [(task, c) for task in tasks for c in (colours if task == "colour" else ((0, 0, 0),))]
    trials = [dict(probe_trial(init, seed, steps=steps, colour=tuple(c), lr=float(lr), task=task, **kw), lr=float(lr))
              for task, c in grid for lr in lrs for seed in seeds for init in inits]
    summary = {}
    for task, c in grid:
        for lr in lrs:
            for init in inits:
                accs = [t["final_accuracy"] for t in trials if t["patch_init"] == init and t["colour"] == list(c)
                        and t["lr"] == float(lr) and t["task"] == task]
                pal, bg = kw.get("palette_name", "probe"), kw.get("background", "noise")
                name = f"rgb{tuple(c)}" if task == "colour" else \
                    f"binding ({len(palette(pal))} colours, a distractor{', on renders' if bg == 'render' else ''})"
                summary[f"{init} lr {float(lr):g} {name}"] = {
                    "final_accuracy": accs, "mean": float(np.mean(accs)), "learnt (>= 90%)": int(sum(a >= 0.9 for a in accs))}
    return {"steps": steps, "seeds": list(seeds), "summary": summary, "trials": trials}
