"""The tiny model's pretraining stage: grounding / VQA data from worlds disjoint from the
benchmark's scenes, facts derived by hand, accuracy scoring, the cached deterministic base and
`dbfly-train pretrain`."""
from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dbfly.geometry import yaw_to_quat
from dbfly.model.pretrain import REPORT_FILE, ensure_pretrained_tiny, generate_vqa, pretrain_settings
from dbfly.model.pretrain_scoring import _fields, grounding_accuracy
from dbfly.model.pretrain_data import (NOT_VISIBLE, PRETRAIN_SEED_BASE, ViewFacts, answer, make_world_samples,
                                       object_facts, view_location, vocabulary, world_seed)
from dbfly.sim.benchmark import WORLD_EXTENT, scene_specs
from dbfly.sim.render import render_views
from dbfly.sim.layout import make_world
from dbfly.sim.world import STYLES, add_object, empty_world

CONF = Path(__file__).resolve().parents[1] / "conf"
TINY_PRE = {"worlds": 2, "poses_per_world": 5, "questions_per_view": 2, "heldout_worlds": 1, "heldout_questions": 6,
            "epochs": 1, "batch_size": 4, "workers": 1}


def _layout_sha(world) -> str:
    d = world.to_dict()
    return hashlib.sha256(json.dumps({k: d[k] for k in ("region_rect", "box_center", "box_half")}, sort_keys=True,
                                     default=lambda a: np.asarray(a).tolist()).encode()).hexdigest()


@pytest.mark.parametrize("preset", ["small", "paper"])
def test_pretraining_worlds_are_never_benchmark_scenes(preset):
    """Seeds and layouts: no pretraining world is one of the benchmark's scenes (any split)."""
    cfg = yaml.safe_load((CONF / "benchmark" / f"{preset}.yaml").read_text())
    specs = {s for split in scene_specs(cfg).values() for s in split}
    bench_seeds = {s.seed for s in specs}
    pre_seeds = {world_seed(0, i, h) for i in range(200) for h in (False, True)}
    assert min(pre_seeds) >= PRETRAIN_SEED_BASE > max(bench_seeds)
    assert not bench_seeds & pre_seeds
    # the layouts themselves, for the worlds a small pretraining draws (same style -> same builder)
    bench_layouts = {_layout_sha(make_world(s.style, np.random.default_rng(s.seed), extent=WORLD_EXTENT)) for s in specs}
    for i in range(3):
        rng = np.random.default_rng(world_seed(0, i))
        style = STYLES[int(rng.integers(len(STYLES)))]
        assert _layout_sha(make_world(style, np.random.default_rng(world_seed(0, i)), extent=WORLD_EXTENT)) not in bench_layouts


def test_closed_vocabulary_leaves_out_the_unseen_categories_and_style():
    cats, styles = vocabulary("closed", ["horse", "tent"], "waterfront")
    assert "horse" not in cats and "tent" not in cats and "car" in cats
    assert styles == [s for s in STYLES if s != "waterfront"]
    open_cats, open_styles = vocabulary("open")
    assert "horse" in open_cats and "waterfront" in open_styles
    with pytest.raises(ValueError, match="vocabulary"):
        vocabulary("half")
    with pytest.raises(ValueError, match="unknown unseen"):
        vocabulary("closed", ["unicorn"], None)
    # a closed pretraining asks about no unseen category
    _, samples, _, _ = make_world_samples(0, 0, False, cats, styles, 6, 3, 64)
    assert samples and not any(s.subject.endswith((" horse", " tent")) for s in samples)


def _scene(obj_xy, category="car"):
    w = empty_world("city", extent=150.0, background="road")
    oid = add_object(w, category, "red", np.asarray(obj_xy, float), 0.0)
    return w, oid


def _facts(w, oid, pos, yaw, size=128):
    front, down = render_views(w, (np.asarray(pos, float), yaw_to_quat(yaw)), size=size)
    return object_facts(w, oid, np.asarray(pos, float), yaw, front.object_id, down.object_id)


def test_facts_straight_ahead_by_hand():
    # a car 30 m north of a UAV at 10 m altitude facing north (yaw 0)
    w, oid = _scene([30.0, 0.0])
    f = _facts(w, oid, [0.0, 0.0, -10.0], 0.0)
    cz = w.object_center(oid)[2]  # the car's centre is ~0.75 m above the ground (z = -0.75)
    assert f.direction == "front"
    assert f.front is not None and f.front[0] == "centre" and f.down is None
    # depression atan(9.25/30) = 17 deg under a 45 deg half FOV: below the image centre, in the middle third
    assert f.front[1] == "middle"
    assert f.distance_m == 5 * round(math.hypot(30.0, 10.0 + cz) / 5) == 30
    assert f.below_m == 5 * round((10.0 + cz) / 5) == 10


def test_facts_off_to_the_right_and_below_by_hand():
    # 40 deg to the right (phi > gamma = 30 deg): front_right, in the right third of the front view
    w, oid = _scene([30.0 * math.cos(math.radians(40)), 30.0 * math.sin(math.radians(40))])
    f = _facts(w, oid, [0.0, 0.0, -10.0], 0.0)
    assert f.direction == "front_right" and f.front is not None and f.front[0] == "right"
    # the UAV turned 78 deg to the right: the same car is now 38 deg to its left, still in view
    f = _facts(w, oid, [0.0, 0.0, -10.0], math.radians(78))
    assert f.direction == "front_left" and f.front is not None and f.front[0] == "left"
    # straight below: the downward cone (r_z >= |r_xy|), centre of the downward view, not in the front view
    w, oid = _scene([1.0, 0.0])
    f = _facts(w, oid, [0.0, 0.0, -20.0], 0.0)
    assert f.direction == "down" and f.front is None and f.down == ("centre", "middle")
    # behind the UAV: in neither view -> every question but "visible" answers "not visible."
    w, oid = _scene([-40.0, 0.0])
    f = _facts(w, oid, [0.0, 0.0, -10.0], 0.0)
    assert not f.visible
    assert answer("visible", f) == "no." and answer("direction", f) == NOT_VISIBLE == answer("describe", None)


def test_view_location_thirds_and_min_pixels():
    m = np.zeros((9, 9), bool)
    m[7:9, 0:2] = True  # bottom-left corner
    assert view_location(m) == ("left", "bottom")
    m = np.zeros((9, 9), bool)
    m[0, 4] = True  # one pixel: below MIN_PIXELS
    assert view_location(m) is None


def test_answer_texts():
    f = ViewFacts(("left", "bottom"), None, "front_left", 55, 15, "near the building")
    assert answer("visible", f) == "yes, in the front view."
    assert answer("where", f) == "front view: left, bottom; downward view: not visible."
    assert answer("range", f) == "55 m away, 15 m below."
    assert answer("describe", f) == ("front_left; front view: left, bottom; downward view: not visible; "
                                     "55 m away, 15 m below; near the building.")
    both = ViewFacts(("centre", "bottom"), ("centre", "top"), "front", 10, 10, "on the road")
    assert answer("visible", both) == "yes, in both views."


def test_grounding_accuracy_scores_by_kind_and_fact():
    from dbfly.model.pretrain_data import VQASample

    gold = ("front_left; front view: left, bottom; downward view: not visible; 55 m away, 15 m below; near the building.")
    wrong_range = gold.replace("55 m", "60 m")
    samples = [VQASample(0, "describe", "red car", "q", gold), VQASample(0, "visible", "red car", "q", "no."),
               VQASample(0, "visible", "red van", "q", "no.")]
    r = grounding_accuracy([wrong_range, "no.", "yes, in the front view."], samples)
    assert r["exact_match"] == pytest.approx(1 / 3)
    assert r["by_kind"]["describe"]["accuracy"] == 0.0 and r["by_kind"]["visible"]["accuracy"] == 0.5
    assert r["by_kind"]["visible"]["majority_answer_accuracy"] == 1.0
    assert r["by_fact"]["direction"]["accuracy"] == 1.0 and r["by_fact"]["range"]["accuracy"] == 0.0
    assert r["by_fact"]["near"]["accuracy"] == 1.0 and r["by_fact"]["where"]["accuracy"] == 1.0
    assert _fields("describe", "garbage")["range"] == "garbage"


def test_generation_is_deterministic_and_counts_blocked_poses():
    s = pretrain_settings(**TINY_PRE)
    v1, q1, c1, _ = generate_vqa(s, 64)
    v2, q2, c2, _ = generate_vqa(s, 64)
    assert q1 == q2 and c1 == c2 and all(np.array_equal(a[0], b[0]) for a, b in zip(v1, v2))
    assert c1["renders"] + c1["blocked_poses"] == s["worlds"] * s["poses_per_world"]
    assert all(0 <= q.key < len(v1) for q in q1)
    hv, hq, _, _ = generate_vqa(s, 64, heldout=True)  # other worlds
    assert not any(np.array_equal(hv[0][0], v[0]) for v in v1)


def test_settings_are_validated():
    with pytest.raises(ValueError, match="unknown pretrain settings"):
        pretrain_settings(wrold=3)
    with pytest.raises(ValueError, match="model.pretrain.epochs"):
        pretrain_settings(epochs=0)
    with pytest.raises(ValueError, match="model.pretrain.lr"):
        pretrain_settings(lr=0.0)


def test_base_builds_once_deterministically(tmp_path):
    """Byte-identical weights on a rebuild; reused from the cache; another setting, another base."""
    a = ensure_pretrained_tiny(tmp_path / "a", 64, {"seed": 0}, TINY_PRE, log=lambda *_: None)
    b = ensure_pretrained_tiny(tmp_path / "b", 64, {"seed": 0}, TINY_PRE, log=lambda *_: None)
    assert a.name == b.name
    assert (a / "model.safetensors").read_bytes() == (b / "model.safetensors").read_bytes()
    report = json.loads((a / REPORT_FILE).read_text())
    assert report["data"]["questions"] > 0 and 0.0 <= report["heldout"]["exact_match"] <= 1.0
    # the weights moved away from the random init
    from safetensors.numpy import load_file

    from dbfly.model.tiny import build_tiny_model

    init = load_file(build_tiny_model(tmp_path / "init", seed=0, image_size=64) / "model.safetensors")
    trained = load_file(a / "model.safetensors")
    assert any(not np.array_equal(init[k], trained[k]) for k in init)
    mtime = (a / "model.safetensors").stat().st_mtime_ns
    assert ensure_pretrained_tiny(tmp_path / "a", 64, {"seed": 0}, TINY_PRE) == a
    assert (a / "model.safetensors").stat().st_mtime_ns == mtime  # reused, not rebuilt
    c = ensure_pretrained_tiny(tmp_path / "a", 64, {"seed": 0}, {**TINY_PRE, "lr": 2e-3}, log=lambda *_: None)
    assert c != a and c.parent == a.parent


def test_cli_pretrain_prints_the_accuracy_table(tmp_path):
    over = [f"model.pretrain.{k}={v}" for k, v in TINY_PRE.items()]
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "pretrain", f"paths.cache_dir={tmp_path / 'cache'}",
                        "model.image_size=64", "threads=1", *over, f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "pretrained base (built)" in r.stdout and "| direction |" in r.stdout
    report = json.loads((tmp_path / "run" / REPORT_FILE).read_text())
    assert report["settings"]["worlds"] == TINY_PRE["worlds"] and report["settings"]["vocabulary"] == "open"
    again = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "pretrain", f"paths.cache_dir={tmp_path / 'cache'}",
                            "model.image_size=64", "threads=1", *over, f"hydra.run.dir={tmp_path / 'run1'}"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "pretrained base (reused)" in again.stdout, again.stderr[-2000:]
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "pretrain", "model.pretrain.enabled=false",
                        f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={tmp_path / 'run2'}"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "pretraining stage" in (r.stderr + r.stdout)


def test_near_poses_stay_within_their_distance():
    """sample_pose(max_distance=d): every pose lies within d of its object (both branches)."""
    from dbfly.model.pretrain_data import MAX_DISTANCE, sample_pose

    w = empty_world("city", extent=150.0, background="road")
    target = np.array([0.0, 0.0, 0.0])
    for d in (12.0, 25.0, 60.0):
        rng = np.random.default_rng(3)
        poses = [p for p in (sample_pose(w, target, rng, d) for _ in range(300)) if p is not None]
        dist = np.array([np.linalg.norm(p - target) for p, _ in poses])
        assert len(poses) > 250 and dist.max() <= d + 1e-6 and dist.min() >= 3.0
    assert MAX_DISTANCE == 95.0


def test_default_draws_are_those_of_before_the_curriculum():
    """The cached base keeps its hash when pose_max_distance and curriculum are at their defaults, so
    their draws must be exactly the old ones: digest of every render and question of a small
    generation, computed with the code of commit ef183b6 (before these settings existed)."""
    import hashlib

    h = hashlib.sha256()
    s = pretrain_settings(**TINY_PRE)
    for heldout in (False, True):
        views, questions, _, _ = generate_vqa(s, 64, heldout=heldout)
        for a, b in views:
            h.update(a.tobytes()), h.update(b.tobytes())
        for q in questions:
            h.update(repr((q.key, q.kind, q.subject, q.question, q.answer)).encode())
    assert h.hexdigest() == "afbb6f169ec16f09c711f8c161bb45fe9f04606f4eb4b9fccea7de78596e252f"


def test_curriculum_stage_draws_other_poses_of_the_same_worlds():
    s = pretrain_settings(**TINY_PRE, curriculum=[{"pose_max_distance": 20, "epochs": 1}])
    main_v, main_q, _, _ = generate_vqa(s, 64)
    st_v, st_q, st_c, _ = generate_vqa(s, 64, stage=0)
    assert st_c["worlds"] == s["worlds"] and st_q
    assert not any(np.array_equal(a[0], b[0]) for a in main_v for b in st_v)  # other poses
    # the same worlds: the objects the stage's views show are objects the main stage's views show too
    seen = lambda qs: {q.subject for q in qs if q.kind == "visible" and q.answer != "no."}  # noqa: E731
    w_main = make_world_samples(0, 0, False, *vocabulary("open"), 12, 3, 64, {"visible": 1.0})[1]
    w_stage = make_world_samples(0, 0, False, *vocabulary("open"), 12, 3, 64, {"visible": 1.0}, 20.0, 1)[1]
    w_other = make_world_samples(0, 1, False, *vocabulary("open"), 12, 3, 64, {"visible": 1.0})[1]
    assert seen(w_stage) & seen(w_main) and not seen(w_stage) & seen(w_other) - seen(w_main)


@pytest.mark.parametrize("bad, key", [
    ({"curriculum": [{"pose_max_distance": 20}]}, r"curriculum\[0\] must have exactly"),
    ({"curriculum": [{"pose_max_distance": 20, "epochs": 0}]}, r"curriculum\[0\]\.epochs"),
    ({"curriculum": [{"pose_max_distance": 2, "epochs": 1}]}, r"curriculum\[0\]\.pose_max_distance"),
    ({"pose_max_distance": "far"}, r"model\.pretrain\.pose_max_distance"),
])
def test_curriculum_settings_are_refused_by_key(bad, key):
    with pytest.raises(ValueError, match=key):
        pretrain_settings(**bad)


def test_curriculum_trains_its_stages_first_in_one_schedule(tmp_path):
    """Steps = sum over phases of epochs x batches; the report keeps each stage's held-out accuracy."""
    cur = [{"pose_max_distance": 20, "epochs": 1}]
    p = ensure_pretrained_tiny(tmp_path, 64, {"seed": 0}, {**TINY_PRE, "curriculum": cur}, log=lambda *_: None)
    report = json.loads((p / REPORT_FILE).read_text())
    batches = lambda n: math.ceil(n / TINY_PRE["batch_size"])  # noqa: E731
    expected = batches(report["curriculum_data"][0]["questions"]) + TINY_PRE["epochs"] * batches(report["data"]["questions"])
    assert report["training"]["steps"] == expected
    phases = [c["phase"] for c in report["training"]["loss_curve"]]
    assert phases[0].startswith("stage 0") and phases[-1].startswith("main")
    assert report["heldout_stages"]["stage 0"]["pose_max_distance"] == 20.0
    assert 0.0 <= report["heldout_stages"]["stage 0"]["exact_match"] <= 1.0
    # a curriculum (or a nearer pose range) is another base; the no-op defaults are not
    from dbfly.model.pretrain import pretrain_hash

    plain = pretrain_hash("t", pretrain_settings(**TINY_PRE))
    assert plain == pretrain_hash("t", pretrain_settings(**TINY_PRE, curriculum=[], pose_max_distance=95.0))
    assert len({plain, pretrain_hash("t", pretrain_settings(**TINY_PRE, curriculum=cur)),
                pretrain_hash("t", pretrain_settings(**TINY_PRE, pose_max_distance=40.0))}) == 3


# ----------------------------------------------------------------------------- dense grounding


def test_render_token_labels_by_hand():
    from dbfly.model.pretrain_data import render_token_labels

    ids = np.full((8, 8), 1, np.int32)  # ground id 1, a building 7, named objects 5 and 9
    ids[0:2, 0:3] = 5  # block (0, 0): 6 px of object 5
    ids[0:4, 4:8] = 7  # block (0, 1): the building only -> no label
    ids[4, 0] = 9  # block (1, 0): 1 px of 9, under MIN_PIXELS = 2
    ids[4:6, 4:6], ids[6:8, 4:7] = 5, 9  # block (1, 1): 4 px of 5, 6 of 9
    got = render_token_labels(ids, 4, {5: (2, 3), 9: (1, 1)})
    assert got.tolist() == [[2, 3], [0, 0], [0, 0], [1, 1]]
    assert render_token_labels(ids, 4, {}).tolist() == [[0, 0]] * 4  # a world without named objects


def test_token_labels_leave_the_draw_alone_and_name_only_visible_objects():
    """The labels add nothing to the random draw (views and questions as without them), one per
    render and view, and every label is the (category, colour) of an object the questions say is in that view."""
    from dbfly.sim.world import COLOURS, OBJECT_CATEGORIES

    args = (0, 0, False, *vocabulary("open"), 8, 3, 64, {"visible": 1.0})
    v0, q0, c0, none = make_world_samples(*args)
    v1, q1, c1, labels = make_world_samples(*args, token_block=32)
    assert none is None and q0 == q1 and c0 == c1 and all(np.array_equal(a[0], b[0]) for a, b in zip(v0, v1))
    assert len(labels) == len(v1) and all(lab.shape == (2, 4, 2) for lab in labels)
    cats, cols = list(OBJECT_CATEGORIES), list(COLOURS)
    checked = 0
    for q in q1:
        if q.answer == NOT_VISIBLE:
            continue
        colour, category = q.subject.split(" ", 1)
        for view, name in ((0, "front"), (1, "downward")):
            if (cats.index(category) + 1, cols.index(colour) + 1) in {tuple(t) for t in labels[q.key][view]}:
                assert name in q.answer or "both" in q.answer, (q.answer, view)
                checked += 1
    assert checked > 0


def test_dense_grounding_trains_its_heads_and_leaves_a_plain_base(tmp_path):
    from dbfly.model.pretrain import pretrain_hash

    p = ensure_pretrained_tiny(tmp_path, 64, {"seed": 0}, {**TINY_PRE, "dense_weight": 1.0}, log=lambda *_: None)
    report = json.loads((p / REPORT_FILE).read_text())
    curve = report["training"]["loss_curve"]
    assert curve and all(np.isfinite(c["dense_loss"]) and c["dense_loss"] < c["loss"] for c in curve)
    from safetensors.numpy import load_file

    plain = ensure_pretrained_tiny(tmp_path, 64, {"seed": 0}, TINY_PRE, log=lambda *_: None)
    a, b = load_file(p / "model.safetensors"), load_file(plain / "model.safetensors")
    assert a.keys() == b.keys()  # no head saved: a plain Qwen3-VL
    assert any(not np.array_equal(a[k], b[k]) for k in a if "visual" in k)
    assert "dense_loss" not in json.loads((plain / REPORT_FILE).read_text())["training"]["loss_curve"][0]
    h0 = pretrain_hash("t", pretrain_settings(**TINY_PRE))
    assert h0 == pretrain_hash("t", pretrain_settings(**TINY_PRE, dense_weight=0))  # the no-op keeps the hash
    assert h0 != pretrain_hash("t", pretrain_settings(**TINY_PRE, dense_weight=0.5))
    with pytest.raises(ValueError, match="dense_weight"):
        pretrain_settings(dense_weight=-1)


def test_dense_grounding_refuses_labels_that_do_not_match_the_tokens(tmp_path):
    """The heads read the vision tower's merged tokens through a hook: a label count other than
    the token count (views of another size, a wrong block) is an error, never a silent broadcast."""
    import torch

    from dbfly.model.dense_grounding import DenseGrounding
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.tiny import build_tiny_model

    model, processor = load_model_and_processor(build_tiny_model(tmp_path / "m", seed=0, image_size=64))
    heads = DenseGrounding(model, 1.0)
    try:
        views = [np.zeros((64, 64, 3), np.uint8)] * 2
        inputs = processor.image_processor(images=views, return_tensors="pt")
        with torch.no_grad():
            model.model.get_image_features(inputs["pixel_values"], inputs["image_grid_thw"])
        n = 2 * (64 // 32) ** 2  # 2 views x (64 / (16 * 2))^2 merged tokens
        assert heads._merged[-1].shape[0] == n
        with pytest.raises(ValueError, match=f"{n} visual tokens, {n + 1} token labels"):
            heads.loss(torch.zeros((n + 1, 2), dtype=torch.long))
    finally:
        heads.remove()
    assert not model.model.visual._forward_hooks  # removed
