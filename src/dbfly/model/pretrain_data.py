"""Grounding and visual question answering on procedural renders: the tiny model's stand-in
for a VLM's pretraining (before it is fine-tuned on the navigation answers).

A real Qwen3-VL arrives knowing how to find "the white truck" in an image, how far away and
where it is. This module makes such knowledge teachable to the tiny model: worlds of the
procedural simulator, built from a seed space disjoint from every benchmark scene
(:data:`PRETRAIN_SEED_BASE`), a few objects placed near each other (as a target and its
distractors), UAV poses around them, and plain-text questions about one named object
answered from the renderer's own object masks and the geometry:

- visibility: is the object in the front view, the downward view, both, or neither;
- location: which third of each view (left / centre / right, top / middle / bottom);
- direction: front, front_left, front_right or down (the project's target direction rule);
- range: distance and height below, to the nearest 5 m;
- surroundings: the landmark phrase the benchmark's instructions use ("near the building");
- a description that chains all of them.

An object that is in neither view is "not visible" whatever is asked (nothing in the images
tells where it is), and so is a named object that is not in the world at all.

The vocabulary is a setting: ``open`` (default) draws every category and scene style of
the simulator, as a real VLM has seen trucks and waterfronts before it is fine-tuned;
``closed`` leaves out the benchmark's unseen categories and unseen style. Neither ever uses a
benchmark scene: the worlds come from other seeds (tested against the benchmarks' scenes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..deliberation.decision_chain import target_direction
from ..deliberation.presets import PAPER
from ..vocab import DIRECTIONS, LANDMARK_PHRASES
from ..geometry import world_to_body, yaw_to_quat
from ..sim.render import render_views
from ..sim.layout import make_world
from ..sim.world import COLOURS, OBJECT_CATEGORIES, STYLES, World, add_object, sample_object_position

__all__ = ["PRETRAIN_SEED_BASE", "QUESTION_KINDS", "SYSTEM_PROMPT", "VQASample", "ViewFacts", "world_seed",
           "vocabulary", "object_facts", "answer", "question", "make_world_samples", "object_label", "block_majority",
           "render_token_labels", "corpus_texts", "pretrain_messages"]

# World seeds of the pretraining data start here. Benchmark scenes use seed * 1000 + < 1000
# (sim.benchmark.scene_specs): disjoint for every benchmark seed below 2 million.
PRETRAIN_SEED_BASE = 2**31
HELDOUT_OFFSET = 2**30  # held-out worlds (grounding accuracy) use seeds above the training ones
WORLD_EXTENT = 160.0  # as the benchmark's worlds
MIN_PIXELS = 2  # an object covering fewer pixels of a view is not visible in it
MAX_DISTANCE = 95.0  # m: poses ahead of an object are drawn up to this far from it
SYSTEM_PROMPT = "You answer questions about the two camera views of a UAV: (1) front view, (2) downward view."
QUESTION_KINDS = ("visible", "where", "direction", "range", "near", "describe")
KIND_SHARES = {"visible": 0.12, "where": 0.12, "direction": 0.14, "range": 0.12, "near": 0.1,
               "describe": 0.4}  # the description carries every fact at once
NOT_VISIBLE = "not visible."
VISIBLE_SHARE = 0.75  # questions about an object the views show; the rest: out of view or absent


@dataclass(frozen=True)
class ViewFacts:
    """What the renderer and the geometry say about one named object at one pose."""

    front: "tuple[str, str] | None"  # (column, row) third in the front view, None: not visible there
    down: "tuple[str, str] | None"
    direction: str  # one of DIRECTIONS (PROTOCOL section 2's rule on r = R^T (p_obj - p))
    distance_m: int  # to the nearest 5 m
    below_m: int
    near: str  # the landmark phrase at the object

    @property
    def visible(self) -> bool:
        return self.front is not None or self.down is not None


@dataclass(frozen=True)
class VQASample:
    """One question about one render: `key` indexes the render (views) it asks about."""

    key: int
    kind: str
    subject: str  # "<colour> <category>"
    question: str
    answer: str


def world_seed(seed: int, index: int, heldout: bool = False) -> int:
    """The seed of pretraining world `index`: disjoint from the benchmark scenes' seeds."""
    return PRETRAIN_SEED_BASE + (HELDOUT_OFFSET if heldout else 0) + int(seed) * 1_000_000 + int(index)


def vocabulary(kind: str, unseen_categories=(), unseen_style: "str | None" = None) -> tuple[list[str], list[str]]:
    """(categories, styles) of the pretraining worlds: every one (open), or without the
    benchmark's unseen ones (closed)."""
    if kind == "open":
        return list(OBJECT_CATEGORIES), list(STYLES)
    if kind != "closed":
        raise ValueError(f"pretrain vocabulary must be 'open' or 'closed', got {kind!r}")
    bad = [c for c in unseen_categories if c not in OBJECT_CATEGORIES]
    if bad or (unseen_style is not None and unseen_style not in STYLES):
        raise ValueError(f"unknown unseen categories {bad} or style {unseen_style!r}")
    return [c for c in OBJECT_CATEGORIES if c not in set(unseen_categories)], [s for s in STYLES if s != unseen_style]


# ----------------------------------------------------------------------------- facts


def _third(x: float, names: tuple[str, str, str]) -> str:
    return names[min(2, max(0, int(x * 3)))]


def view_location(mask: np.ndarray) -> "tuple[str, str] | None":
    """(column, row) third of the mask's centroid; None below MIN_PIXELS."""
    rows, cols = np.nonzero(mask)
    if len(rows) < MIN_PIXELS:
        return None
    h, w = mask.shape
    return _third((cols.mean() + 0.5) / w, ("left", "centre", "right")), _third((rows.mean() + 0.5) / h, ("top", "middle", "bottom"))


def _round5(x: float) -> int:
    return int(5 * round(float(x) / 5))


def object_facts(world: World, oid: int, position: np.ndarray, yaw: float, front_ids: np.ndarray,
                 down_ids: np.ndarray) -> ViewFacts:
    centre = world.object_center(oid)
    r = np.asarray(world_to_body(centre, position, yaw_to_quat(yaw)))
    return ViewFacts(front=view_location(front_ids == oid), down=view_location(down_ids == oid),
                     direction=DIRECTIONS[int(target_direction(r[None], PAPER)[0])],
                     distance_m=_round5(np.linalg.norm(r)), below_m=_round5(r[2]), near=world.landmark_near(centre[:2]))


# ----------------------------------------------------------------------------- text


def question(kind: str, subject: str) -> str:
    return {
        "visible": f"Is the {subject} visible?",
        "where": f"Where is the {subject} in the views?",
        "direction": f"Which way is the {subject}: front, front_left, front_right or down?",
        "range": f"How far away is the {subject}, and how far below?",
        "near": f"What is near the {subject}?",
        "describe": f"Describe where the {subject} is.",
    }[kind]


def _loc(loc: "tuple[str, str] | None") -> str:
    return "not visible" if loc is None else f"{loc[0]}, {loc[1]}"


def answer(kind: str, f: "ViewFacts | None") -> str:
    """The plain-text answer of a question kind from the facts (None: not in the world)."""
    if f is None or not f.visible:
        return "no." if kind == "visible" else NOT_VISIBLE
    views = "both views" if f.front and f.down else ("the front view" if f.front else "the downward view")
    rng = f"{f.distance_m} m away, {f.below_m} m below."
    return {
        "visible": f"yes, in {views}.",
        "where": f"front view: {_loc(f.front)}; downward view: {_loc(f.down)}.",
        "direction": f"{f.direction}.",
        "range": rng,
        "near": f"{f.near}.",
        "describe": f"{f.direction}; front view: {_loc(f.front)}; downward view: {_loc(f.down)}; {rng[:-1]}; {f.near}.",
    }[kind]


def pretrain_messages(q: str, a: "str | None" = None) -> list[dict]:
    """The chat of one question: the same template, image order and processor as the navigation prompt."""
    msgs = [{"role": "system", "content": [{"type": "text", "text": SYSTEM_PROMPT}]},
            {"role": "user", "content": [{"type": "image"}, {"type": "image"}, {"type": "text", "text": q}]}]
    if a is not None:
        msgs.append({"role": "assistant", "content": [{"type": "text", "text": a}]})
    return msgs


def corpus_texts(seed: int = 0, n: int = 600) -> list[str]:
    """Question and answer texts for the tokenizer's corpus (every kind, category, colour,
    direction, location and landmark word), deterministic in `seed`."""
    rng = np.random.default_rng([seed, 0x9E7])
    cats, cols = list(OBJECT_CATEGORIES), list(COLOURS)
    nears = sorted(LANDMARK_PHRASES)
    locs = [None] + [(c, r) for c in ("left", "centre", "right") for r in ("top", "middle", "bottom")]
    out = [SYSTEM_PROMPT] * 4
    for i in range(n):
        subject = f"{cols[rng.integers(len(cols))]} {cats[rng.integers(len(cats))]}"
        kind = QUESTION_KINDS[i % len(QUESTION_KINDS)]
        front, down = locs[rng.integers(len(locs))], locs[rng.integers(len(locs))]
        f = ViewFacts(front, down, DIRECTIONS[rng.integers(len(DIRECTIONS))], _round5(rng.uniform(0, 110)),
                      _round5(rng.uniform(0, 50)), nears[rng.integers(len(nears))])
        out += [question(kind, subject), answer(kind, f)]
    return out


# ----------------------------------------------------------------------------- worlds and poses


def _place_objects(world: World, categories: list[str], rng: np.random.Generator, n: int) -> list[int]:
    """n objects near one another (a target and its distractors: same category in another
    colour about a third of the time); returns their ids, the first one the cluster's centre."""
    ids: list[int] = []
    centre = None
    first = None
    for _ in range(40):
        if len(ids) >= n:
            break
        if first is not None and rng.random() < 0.35:
            cat, col = first[0], [c for c in COLOURS if c != first[1]][int(rng.integers(len(COLOURS) - 1))]
        else:
            cat, col = categories[int(rng.integers(len(categories)))], list(COLOURS)[int(rng.integers(len(COLOURS)))]
        if any(world.box_category[i] == cat and world.box_colour_name[i] == col for i in range(world.num_boxes)):
            continue  # a name must pick one object
        xy = sample_object_position(world, cat, rng, center=centre if centre is not None else np.zeros(2),
                                    radius=35.0 if centre is not None else WORLD_EXTENT - 50.0)
        if xy is None:
            continue
        ids.append(add_object(world, cat, col, xy, float(rng.uniform(-math.pi, math.pi)), rng))
        if centre is None:
            centre, first = xy, (cat, col)
    return ids


def sample_pose(world: World, target: np.ndarray, rng: np.random.Generator,
                max_distance: float = MAX_DISTANCE) -> "tuple[np.ndarray, float] | None":
    """A UAV pose around a target, as the benchmark's episodes visit them: far and ahead
    (often off to a side or out of view), or close and above it; None if it is blocked.
    `max_distance` bounds both (a curriculum's near stage: the object a large share of the view)."""
    yaw = float(rng.uniform(-math.pi, math.pi))
    if rng.random() < 0.3:  # over the target: horizontal offset within the altitude
        h = float(rng.uniform(3.0, min(40.0, max_distance / math.sqrt(2))))  # distance <= h * sqrt(2)
        horiz, az = float(rng.uniform(0.0, h)), float(rng.uniform(-math.pi, math.pi))
    else:
        dist = float(rng.uniform(5.0, max_distance))  # settings keep max_distance > 5
        h = float(rng.uniform(3.0, max(3.5, min(45.0, 0.7 * dist))))
        horiz = math.sqrt(max(dist**2 - h**2, 1.0))
        az = math.radians(float(rng.uniform(-55.0, 55.0)))
    bearing = yaw + az
    p = np.array([target[0] - horiz * math.cos(bearing), target[1] - horiz * math.sin(bearing), -h])
    if np.any(np.abs(p[:2]) > WORLD_EXTENT - 5) or world.obstacle_hit(p[None], clearance=2.0, include_objects=True)[0]:
        return None
    return p, yaw


def _absent_subject(world: World, categories: list[str], rng: np.random.Generator) -> str:
    present = {(world.box_category[i], world.box_colour_name[i]) for i in range(world.num_boxes)}
    for _ in range(50):
        cat, col = categories[int(rng.integers(len(categories)))], list(COLOURS)[int(rng.integers(len(COLOURS)))]
        if (cat, col) not in present:
            return f"{col} {cat}"
    raise RuntimeError("no absent colour/category pair")  # 11 colours x categories: unreachable


def _kind(rng: np.random.Generator, shares: dict) -> str:
    p = np.array([float(shares.get(k, 0.0)) for k in QUESTION_KINDS])
    return QUESTION_KINDS[int(rng.choice(len(QUESTION_KINDS), p=p / p.sum()))]


def check_shares(shares: dict) -> dict:
    bad = sorted(set(shares) - set(QUESTION_KINDS))
    if bad or not shares or any(float(v) < 0 for v in shares.values()) or sum(float(v) for v in shares.values()) <= 0:
        raise ValueError(f"question kind shares {shares!r}: kinds among {QUESTION_KINDS}, shares >= 0, not all 0")
    return {k: float(v) for k, v in shares.items()}


def make_world_samples(seed: int, index: int, heldout: bool, categories: list[str], styles: list[str], poses: int,
                       questions: int, image_size: int, shares: "dict | None" = None,
                       max_distance: float = MAX_DISTANCE, stream: int = 0, token_block: int = 0,
                       ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[VQASample], dict, "list[np.ndarray] | None"]:
    """The renders and questions of one pretraining world (deterministic in its arguments).

    `stream` > 0 draws another set of poses and questions in the same world (a curriculum
    stage), with poses up to `max_distance` from their object.
    Returns (views per render, samples with `key` = render index in this world, counts of
    the poses that were blocked, per render its views' token labels if `token_block` > 0
    (:func:`render_token_labels`), else None)."""
    wseed = world_seed(seed, index, heldout)
    rng = np.random.default_rng(wseed)
    world = make_world(styles[int(rng.integers(len(styles)))], np.random.default_rng(wseed), extent=WORLD_EXTENT)
    ids = _place_objects(world, categories, rng, int(rng.integers(3, 7)))
    info = {oid: world.object_info(oid) for oid in ids}
    if stream:  # the same world and objects, an independent draw of poses and questions
        rng = np.random.default_rng([wseed, int(stream)])
    views, samples, blocked, labels = [], [], 0, []
    named = {oid: object_label(info[oid]["category"], info[oid]["colour_name"]) for oid in ids}
    for _ in range(poses):
        subject_id = ids[int(rng.integers(len(ids)))]
        pose = sample_pose(world, info[subject_id]["center"], rng, max_distance)
        if pose is None:
            blocked += 1
            continue
        p, yaw = pose
        front, down = render_views(world, (p, yaw_to_quat(yaw)), size=image_size)
        key = len(views)
        views.append((front.rgb, down.rgb))
        if token_block:
            labels.append(np.stack([render_token_labels(v.object_id, token_block, named) for v in (front, down)]))
        facts = {oid: object_facts(world, oid, p, yaw, front.object_id, down.object_id) for oid in ids}
        seen = [oid for oid in ids if facts[oid].visible]
        asked: set = set()
        for _q in range(questions):
            if seen and rng.random() < VISIBLE_SHARE:  # mostly about what the views show
                oid = seen[int(rng.integers(len(seen)))]
            else:  # an object out of view, or one the world does not hold
                unseen = [oid for oid in ids if not facts[oid].visible]
                oid = unseen[int(rng.integers(len(unseen)))] if unseen and rng.random() < 0.5 else None
            subject = _absent_subject(world, categories, rng) if oid is None else \
                f"{info[oid]['colour_name']} {info[oid]['category']}"
            kind = _kind(rng, shares or KIND_SHARES)
            if (kind, subject) in asked:
                continue
            asked.add((kind, subject))
            samples.append(VQASample(key, kind, subject, question(kind, subject), answer(kind, facts.get(oid))))
    return views, samples, {"blocked_poses": blocked, "objects": len(ids)}, (labels if token_block else None)


def object_label(category: str, colour: str) -> tuple[int, int]:
    """(1 + category index, 1 + colour index) in OBJECT_CATEGORIES / COLOURS: a dense label (0 is "no named
    object"); a category or colour outside them is a ValueError naming it."""
    cats, cols = list(OBJECT_CATEGORIES), list(COLOURS)
    if category not in cats or colour not in cols:
        raise ValueError(f"a {colour!r} {category!r} is outside the grounding labels (categories {cats}, colours {cols})")
    return cats.index(category) + 1, cols.index(colour) + 1


def block_majority(idx: np.ndarray, block: int, min_pixels: int) -> np.ndarray:
    """Per block x block square of `idx` (row-major, as Qwen3-VL's merger emits its tokens): the
    non-zero value covering most of its pixels if at least `min_pixels`, else 0."""
    h, w = idx.shape[0] // block, idx.shape[1] // block
    cells = idx[:h * block, :w * block].reshape(h, block, w, block).transpose(0, 2, 1, 3).reshape(h * w, -1)
    out = np.zeros(h * w, np.int64)
    for t, c in enumerate(cells):
        counts = np.bincount(c)
        counts[0] = 0
        if counts.max() >= min_pixels:
            out[t] = int(counts.argmax())
    return out


def render_token_labels(object_id: np.ndarray, block: int, named: dict, min_pixels: int = MIN_PIXELS) -> np.ndarray:
    """(tokens, 2) int8: per visual token (a block x block square of the view), the (category,
    colour) of the named object covering most of its pixels, each as 1 + its index in
    OBJECT_CATEGORIES / COLOURS; (0, 0) where no named object covers `min_pixels` (the ground,
    buildings, sky). The dense targets of model.pretrain.dense_weight: where each named thing
    is, as a VLM's encoder arrives knowing."""
    oids = np.array(sorted(named), dtype=object_id.dtype)
    table = np.array([(0, 0)] + [named[o] for o in oids], np.int8)
    pos = np.searchsorted(oids, object_id)
    hit = (pos < len(oids)) & (oids[np.minimum(pos, len(oids) - 1)] == object_id) if len(oids) else \
        np.zeros(object_id.shape, bool)
    return table[block_majority(np.where(hit, pos + 1, 0), block, min_pixels)]
