"""Mirror augmentation (train.mirror): a training sample seen reflected through the body x-z plane."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dbfly.data.mirror import (check_mirror, mirror_answer, mirror_draw, mirror_grounding, mirror_name, mirror_sample,
                               mirror_token_rows, mirror_views, mirror_waypoints)
from dbfly.data.samples import Sample
from dbfly.model.finetune_grounding import block_pixels
from dbfly.prompting import serialize_answer
from dbfly.variants import get_variant
from dbfly import vocab

WP = [[1.0, 0.5, 0.0], [2.0, 0.7, 0.1], [3.0, -0.2, 0.2], [4.0, 0.0, 0.3], [5.0, 1.4, 0.4]]


def _reflect_episode(ep):
    """The episode in the world reflected through its x-z plane: y -> -y of every position and of the target,
    the body's attitude reflected (quaternion (x, y, z, w) -> (-x, y, -z, w): yaw and roll change sign, pitch
    stays), the prior's left and right exchanged."""
    pos, tgt = np.array(ep.positions, float), np.array(ep.target_position, float)
    pos[:, 1], tgt[1] = -pos[:, 1], -tgt[1]
    q = np.array(ep.orientations, float) * np.array([-1.0, 1.0, -1.0, 1.0])
    swap = {"front_left": "front_right", "front_right": "front_left"}
    return dataclasses.replace(ep, positions=pos, target_position=tgt, orientations=q,
                               prior=swap.get(ep.prior, ep.prior))


def test_left_and_right_are_exchanged_in_every_vocabulary_and_the_rest_stays():
    by_hand = {"front_left": "front_right", "corridor_left_deviation": "corridor_right_deviation",
               "lateral_realign_left": "lateral_realign_right", "forward_left": "forward_right",
               "align_left_down": "align_right_down"}
    by_hand.update({b: a for a, b in list(by_hand.items())})
    for names in (vocab.DIRECTIONS, vocab.CORRIDOR_STATES, vocab.DIAGNOSES, vocab.ACTIONS):
        for n in names:
            assert mirror_name(n) == by_hand.get(n, n)
            assert ("left" in n) == ("right" in mirror_name(n))  # no lateral word is left out
    assert mirror_name(None) is None
    with pytest.raises(ValueError, match="'sideways'"):
        mirror_name("sideways")


def test_the_mirrored_answer_is_the_answer_of_the_mirrored_labels():
    v = get_variant("full")
    answer = serialize_answer("front_left", "lateral_realign_left", "align_left_down", False, WP, v, decimals=1)
    wp = np.array(WP)
    wp[:, 1] *= -1  # by hand: y negated
    expected = serialize_answer("front_right", "lateral_realign_right", "align_right_down", False, wp, v, decimals=1)
    assert mirror_answer(answer, v, 1) == expected
    assert mirror_answer(expected, v, 1) == answer  # an involution, to the digit
    # a variant without the decision fields: only the waypoints change
    wo = get_variant("wo_vgsd")
    plain = serialize_answer(None, None, None, None, WP, wo, decimals=4)
    assert json.loads(mirror_answer(plain, wo, 4))["waypoints_body"] == wp.tolist()


def test_a_bad_answer_is_refused_by_what_is_wrong():
    v = get_variant("full")
    with pytest.raises(ValueError, match="not JSON"):
        mirror_answer("{oops", v, 1)
    with pytest.raises(ValueError, match="waypoints_body"):
        mirror_answer('{"target_direction": "front"}', v, 1)


def test_a_sample_keeps_its_frame_and_instruction_and_reflects_its_prompt_and_answer():
    v = get_variant("full")
    s = Sample(3, "ep3", 7, "Fly to the red car.", "front_left", "corridor_right_deviation",
               serialize_answer("front", "forward_progress", "forward", True, WP, v, decimals=1))
    m = mirror_sample(s, v, 1)
    assert (m.episode_index, m.episode_id, m.t, m.instruction) == (3, "ep3", 7, "Fly to the red car.")
    assert (m.prior, m.corridor_state) == ("front_right", "corridor_left_deviation")
    assert json.loads(m.answer)["stop"] == "yes" and json.loads(m.answer)["target_direction"] == "front"
    assert mirror_sample(m, v, 1) == s


def test_the_label_builder_commutes_with_the_reflection(tiny_bench):
    """The premise of the augmentation: labelling the episodes of the reflected world gives the reflected labels
    (every rule of PROTOCOL section 4 is symmetric in body y; a tie broken towards one side would show here)."""
    from dbfly.data.uav_vln_fov import load_episodes
    from dbfly.deliberation import label_episodes

    eps = list(load_episodes(str(tiny_bench), "train"))
    a, b = label_episodes(eps), label_episodes([_reflect_episode(e) for e in eps])
    assert len(a) == len(b) > 50
    for col in ("target_direction", "corridor_state", "action", "diagnosis"):
        want = [mirror_name(n) for n in a.names(col)]
        assert b.names(col) == want, col
    assert np.array_equal(a.stop, b.stop) and np.array_equal(a.kept, b.kept)
    assert np.allclose(b.waypoints_body, np.stack([mirror_waypoints(w) for w in a.waypoints_body]), atol=1e-9)
    lateral = sum(n in ("front_left", "front_right") for n in a.names("target_direction"))
    assert lateral > 0  # the check saw lateral states, not only front and down


def _reflect_world(world):
    c, r = world.box_center.copy(), world.region_rect.copy()
    c[:, 1] = -c[:, 1]
    r[:, [1, 3]] = -r[:, [3, 1]]
    return dataclasses.replace(world, box_center=c, box_yaw=-world.box_yaw, region_rect=r)


def test_both_cameras_see_the_reflected_world_flipped_left_right(tiny_bench):
    """Image x is body y in both views: the reflected world's object masks, rendered from the reflected pose, are
    the views' masks flipped left-right (the colours differ only by the ground's texture and the lighting)."""
    from dbfly.data.uav_vln_fov import load_episodes
    from dbfly.sim.render import render_views
    from dbfly.sim.scene_io import load_scene

    ep = list(load_episodes(str(tiny_bench), "train"))[0]
    world, _ = load_scene(str(ep.extras["scene_path"]))
    rep = _reflect_episode(ep)
    checked = 0
    for t in (0, len(ep.positions) // 2, len(ep.positions) - 1):
        plain = render_views(world, (ep.positions[t], ep.orientations[t]), size=64)
        mirrored = render_views(_reflect_world(world), (rep.positions[t], rep.orientations[t]), size=64)
        for p, m in zip(plain, mirrored):
            flipped = mirror_views([p.object_id[..., None]])[0][..., 0]
            assert np.mean(flipped == m.object_id) > 0.99  # edge pixels may round either way
            checked += int((p.object_id > 0).any())
    assert checked > 0


def test_the_token_labels_of_the_flipped_views_are_the_flipped_tokens():
    rng = np.random.default_rng(0)
    masks = rng.random((2, 64, 64)) < 0.3
    block = 16
    tokens = np.concatenate([block_pixels(m, block) for m in masks])
    flipped = np.concatenate([block_pixels(m[:, ::-1], block) for m in masks])  # second way: flip, then count
    assert np.array_equal(mirror_token_rows(tokens, 2, 4), flipped)
    labels = np.stack([tokens, tokens * 2], 1)
    dist = np.concatenate([tokens / tokens.sum(), [0.0]]).astype(np.float32)
    ml, md = mirror_grounding(labels, dist)
    assert np.array_equal(ml[:, 0], flipped) and np.array_equal(ml[:, 1], 2 * flipped)
    assert np.allclose(md[:-1], flipped / flipped.sum()) and md[-1] == 0.0
    with pytest.raises(ValueError, match="tokens \\+ 1"):
        mirror_grounding(labels, dist[:-1])


def test_views_are_flipped_along_their_width():
    im = np.arange(2 * 3 * 3).reshape(2, 3, 3).astype(np.uint8)
    assert mirror_views([im])[0][:, 0].tolist() == im[:, 2].tolist()


def test_the_draws_are_seeded_per_sample_and_access_with_the_asked_probability():
    d = [mirror_draw(7, i, k, 0.5) for i in range(400) for k in range(5)]
    assert abs(np.mean(d) - 0.5) < 0.05  # 2,000 draws: sd 0.011
    assert d == [mirror_draw(7, i, k, 0.5) for i in range(400) for k in range(5)]
    assert d != [mirror_draw(8, i, k, 0.5) for i in range(400) for k in range(5)]
    assert not any(mirror_draw(7, i, 0, 0.0) for i in range(50)) and all(mirror_draw(7, i, 0, 1.0) for i in range(50))


@pytest.mark.parametrize("bad", [-0.1, 1.5, "half", None, True])
def test_a_probability_outside_0_1_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="train.mirror"):
        check_mirror(bad)


@pytest.fixture()
def scene_views():
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.sim.scene_io import scene_renderer

    prev = set_scene_renderer(scene_renderer(128))
    yield
    set_scene_renderer(prev)


def test_the_datamodule_mirrors_training_accesses_only_and_counts_them(tiny_bench, tmp_path, scene_views):
    from dbfly.model.datamodule import DBFlyDataModule, SampleDataset, sample_messages
    from dbfly.model.encoding import encode_example
    from dbfly.model.loading import load_model_and_processor
    from dbfly.model.tiny import ensure_tiny_model

    _, proc = load_model_and_processor(ensure_tiny_model(tmp_path, seed=0, image_size=64))
    v = get_variant("full")
    with pytest.raises(ValueError, match="train.num_workers=0"):
        DBFlyDataModule(str(tiny_bench), v, proc, 0, 64, mirror=0.5, num_workers=1)
    dm = DBFlyDataModule(str(tiny_bench), v, proc, proc.tokenizer.pad_token_id, 64, val_fraction=0.25, mirror=1.0,
                         decimals=1)
    dm.setup("fit")
    assert dm.val_set.mirror == 0.0 and dm.train_set.mirror == 1.0
    ds = dm.train_set
    lateral = next(i for i, s in enumerate(ds.samples) if json.loads(s.answer)["target_direction"] == "front_left")
    s = ds.samples[lateral]
    ex = ds[lateral]
    want = encode_example(proc, sample_messages(mirror_sample(s, v, 1), v, mirror_sample(s, v, 1).answer),
                          mirror_views(ds.images(s)), train=True)
    for k in ("input_ids", "labels", "pixel_values"):
        assert np.array_equal(ex[k].numpy(), want[k].numpy()), k
    assert '"front_right"' in proc.tokenizer.decode(ex["input_ids"][ex["labels"] != -100])
    again = ds[lateral]  # the cached text, the views flipped again
    assert np.array_equal(again["pixel_values"].numpy(), want["pixel_values"].numpy())
    assert ds.mirror_counts == {"accesses": 2, "mirrored": 2}
    plain = SampleDataset(ds.samples, ds.episodes, proc, v, 64)
    assert not np.array_equal(plain[lateral]["input_ids"].numpy(), ex["input_ids"].numpy())


def test_dagger_s_aggregate_keeps_the_mirror_and_its_access_counts():
    """DAgger's relabelled samples join through SampleDataset.extended: they are mirrored as the expert's, and a
    sample's later accesses continue its count (its draws are not replayed from access 0)."""
    from dbfly.model.datamodule import SampleDataset

    v = get_variant("full")
    answer = serialize_answer("front", "forward_progress", "forward", False, WP, v, decimals=1)
    def mk(n, e):
        return [Sample(e, f"ep{e}", t, "Fly to the red car.", "front", "corridor_centered", answer) for t in range(n)]

    eps = [object()]
    ds = SampleDataset(mk(4, 0), eps, None, v, 64, mirror=0.5, mirror_seed=3, decimals=1)
    first = [ds._draw_mirror(0) for _ in range(3)]
    ext = ds.extended(mk(4, 0) + mk(2, 1), eps + [object()])
    assert (ext.mirror, ext.mirror_seed, ext.decimals) == (0.5, 3, 1) and ext.mirror_counts is ds.mirror_counts
    assert ext._draw_mirror(0) == mirror_draw(3, 0, 3, 0.5)  # access 3 of sample 0
    assert first == [mirror_draw(3, 0, k, 0.5) for k in range(3)]
    assert ds.mirror_counts["accesses"] == 4 and ds.mirror_counts["mirrored"] == sum(first) + mirror_draw(3, 0, 3, 0.5)
