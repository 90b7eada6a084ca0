"""The vision probe (dbfly-bench bench.suites=[vision]): its views and its trial bookkeeping."""
import numpy as np

from dbfly.bench.vision_probe import NO, YES, bench_vision, probe_views

TINY = {"hidden_size": 32, "intermediate_size": 64, "head_dim": 16, "mrope_section": [4, 2, 2],
        "vision_hidden_size": 16, "vision_intermediate_size": 32}


def test_probe_views_hold_the_square_only_when_present():
    rng = np.random.default_rng(0)
    red = np.array([200, 30, 30])
    for present in (True, False):
        front, down = probe_views(rng, 64, red, (10, 12), present)
        assert front is down or np.array_equal(front, down)
        n_red = int(np.all(front == red, -1).sum())
        # noise stays within 110 +- 25, so no ground pixel is the square's colour
        assert (100 <= n_red <= 144) if present else n_red == 0


def test_bench_vision_reports_every_trial_and_its_curve():
    r = bench_vision(inits=("random", "lowpass"), seeds=(0,), steps=2, eval_every=1, n_eval=4, batch_size=2,
                     image_size=64, size=TINY)
    assert [(t["patch_init"], t["seed"]) for t in r["trials"]] == [("random", 0), ("lowpass", 0)]
    for t in r["trials"]:
        assert [c["step"] for c in t["curve"]] == [1, 2]
        assert all(a * 4 == round(a * 4) and 0 <= a <= 1 for a in (c["accuracy"] for c in t["curve"]))
    assert all(t["lr"] == 3e-3 for t in r["trials"])
    s = r["summary"]["random lr 0.003 rgb(200, 30, 30)"]
    assert s["final_accuracy"] == [r["trials"][0]["final_accuracy"]] and YES != NO


def test_binding_views_always_hold_a_distractor_and_the_named_colour_only_when_present():
    from dbfly.bench.vision_probe import BINDING_COLOURS, binding_views

    rng = np.random.default_rng(1)
    for named in BINDING_COLOURS:
        for present in (True, False):
            front, _ = binding_views(rng, 64, (8, 10), named, present)
            counts = {c: int(np.all(front == np.array(rgb), -1).sum()) for c, rgb in BINDING_COLOURS.items()}
            assert (64 <= counts[named] <= 100) if present else counts[named] == 0
            others = [c for c in counts if c != named and counts[c]]
            assert len(others) == 1 and 64 <= counts[others[0]] <= 100  # one distractor square, never overlapped
            if present:  # the two squares sit in different halves of the view
                cols = {c: np.nonzero(np.all(front == np.array(BINDING_COLOURS[c]), -1))[1] for c in (named, others[0])}
                assert (cols[named].max() < 32) != (cols[others[0]].max() < 32)


def test_binding_task_summary_is_named():
    r = bench_vision(inits=("lowpass",), seeds=(0,), steps=1, eval_every=1, n_eval=2, batch_size=2, image_size=64,
                     size=TINY, tasks=("binding",))
    assert list(r["summary"]) == ["lowpass lr 0.003 binding (4 colours, a distractor)"] and r["trials"][0]["task"] == "binding"


def test_bench_vision_settings_override_the_tiny_model_size():
    from omegaconf import OmegaConf

    from dbfly.cli.bench import _tiny_model_size, _vision_settings

    tiny = _tiny_model_size()
    cfg = OmegaConf.create({"bench": {"vision": {"steps": 5, "size": {"patch_size": 8}}}})
    s = _vision_settings(cfg)
    assert s["size"]["patch_size"] == 8 and s["steps"] == 5 and s["image_size"] == tiny["image_size"]
    assert {k: v for k, v in s["size"].items() if k != "patch_size"} == tiny["size"]  # the rest stays model=tiny's
    assert _vision_settings(OmegaConf.create({"bench": {"vision": {}}}))["size"] == tiny["size"]


def test_binding_on_renders_with_the_world_palette_paints_only_the_asked_squares():
    """On a render background, the pixels that change are the squares: the named colour's only when
    present, always one distractor of another simulator colour; held-out backgrounds are other views."""
    from dbfly.bench.vision_probe import binding_views, palette, render_backgrounds
    from dbfly.sim.world import COLOURS

    train, held = render_backgrounds(64, 4, False), render_backgrounds(64, 2, True)
    assert len(palette("world")) == len(COLOURS) == 11
    assert all(np.array_equal(a, b) for a, b in zip(train, render_backgrounds(64, 4, False)))  # deterministic
    assert not any(np.array_equal(h, t) for h in held for t in train)
    rng = np.random.default_rng(2)
    for k, named in enumerate(["grey", "white", "pink", "black"]):
        for present in (True, False):
            bg = train[k]
            v, _ = binding_views(rng, 64, (8, 10), named, present, palette("world"), bg)
            changed = np.any(v != bg, -1)
            colours = {tuple(int(x) for x in c) for c in v[changed]}
            assert colours <= {tuple(c) for c in COLOURS.values()}
            assert (tuple(COLOURS[named]) in colours) == present
            assert len(colours - {tuple(COLOURS[named])}) == 1  # one distractor colour (a pixel may equal the ground)


def test_curriculum_settings_are_checked_and_reported():
    import pytest

    with pytest.raises(ValueError, match="curriculum"):
        bench_vision(inits=("lowpass",), seeds=(0,), steps=2, eval_every=1, n_eval=2, batch_size=2, image_size=64,
                     size=TINY, tasks=("binding",), curriculum=[[10, 20, 2]])
    r = bench_vision(inits=("lowpass",), seeds=(0,), steps=2, eval_every=1, n_eval=2, batch_size=2, image_size=64,
                     size=TINY, tasks=("binding",), curriculum=[[10, 20, 1]], square=(3, 8), palette_name="world")
    t = r["trials"][0]
    assert t["curriculum"] == [[10, 20, 1]] and t["square"] == [3, 8] and t["palette"] == "world"
    assert list(r["summary"]) == ["lowpass lr 0.003 binding (11 colours, a distractor)"]


def test_curriculum_square_follows_the_stages_in_order():
    from dbfly.bench.vision_probe import curriculum_square

    stages = [(10, 64, 3), (6, 16, 2)]
    got = [curriculum_square(stages, (3, 8), t) for t in range(1, 8)]
    assert got == [(10, 64)] * 3 + [(6, 16)] * 2 + [(3, 8)] * 2
    assert curriculum_square([], (3, 8), 1) == (3, 8)


def test_binding_mask_labels_exactly_the_painted_squares():
    from dbfly.bench.vision_probe import BINDING_COLOURS, binding_views

    rng = np.random.default_rng(4)
    names = list(BINDING_COLOURS)
    for present in (True, False):
        mask = np.zeros((64, 64), np.int64)
        bg = np.full((64, 64, 3), 110, np.uint8)  # a flat background no square colour equals
        front, _ = binding_views(rng, 64, (6, 12), "green", present, background=bg, mask=mask)
        assert np.array_equal(mask > 0, np.any(front != bg, -1))
        for label in np.unique(mask[mask > 0]):
            assert np.all(front[mask == label] == BINDING_COLOURS[names[label - 1]])
        assert (names.index("green") + 1 in mask) == present


def test_token_labels_take_the_majority_square_per_block():
    from dbfly.model.pretrain_data import block_majority

    m = np.zeros((8, 8), np.int64)
    m[0:2, 5:8] = 3  # block (0, 1): 6 px of label 3
    m[4:5, 0:3] = 2  # block (1, 0): 3 px, under the 4 px floor
    m[4:5, 4:8], m[5:6, 4:7], m[6:8, 4:7] = 1, 2, 2  # block (1, 1): 4 px of 1, 9 of 2
    assert block_majority(m, 4, 4).tolist() == [0, 3, 0, 2]  # row-major blocks


def test_dense_weight_is_checked_and_reported():
    import pytest

    with pytest.raises(ValueError, match="dense_weight"):
        bench_vision(inits=("lowpass",), seeds=(0,), steps=1, eval_every=1, n_eval=2, batch_size=2, image_size=64,
                     size=TINY, tasks=("colour",), dense_weight=1.0)
    r = bench_vision(inits=("lowpass",), seeds=(0,), steps=2, eval_every=1, n_eval=2, batch_size=2, image_size=64,
                     size=TINY, tasks=("binding",), dense_weight=1.0)
    assert r["trials"][0]["dense_weight"] == 1.0 and len(r["trials"][0]["curve"]) == 2
