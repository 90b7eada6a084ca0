"""LLaMA-Factory export = the training conversation: for every exported sample, the system, user
and answer texts are those the training dataset encodes for that sample (sample_messages), and
the two images are that frame's [front, down] views, in that order. Rendered views (procedural
scene.json) and stored PNGs (UAV-VLN-FOV layout) both."""
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from dbfly.data import load_episodes
from dbfly.data import uav_vln_fov as ds
from dbfly.data import uav_vln_fov_writer as dw
from dbfly.data.export import export_llamafactory
from dbfly.data.samples import build_samples
from dbfly.model.datamodule import sample_messages
from dbfly.variants import get_variant


@pytest.fixture(scope="module", autouse=True)
def renderer():
    from dbfly.sim.scene_io import scene_renderer

    prev = ds.set_scene_renderer(scene_renderer(128))
    yield
    ds.set_scene_renderer(prev)


@pytest.fixture(scope="module")
def stored(tiny_bench, tmp_path_factory):
    """Two test episodes rewritten with their views as PNGs (no scene.json): the dataset's own layout."""
    root = tmp_path_factory.mktemp("stored")
    shutil.copytree(tiny_bench / "meta", root / "meta")
    for ep in load_episodes(tiny_bench, "test")[:2]:
        dw.write_episode(root, ep, images=[ds.load_frame_images(ep, t) for t in range(ep.num_frames)])
    return root


def pixels(path):
    return np.asarray(Image.open(path).convert("RGB"))


@pytest.mark.parametrize("source", ["rendered", "stored"])
@pytest.mark.parametrize("variant", ["full", "wo_cv"])  # corridor and all fields / neither
def test_export_equals_the_training_sample(request, tmp_path, source, variant):
    root = request.getfixturevalue("tiny_bench" if source == "rendered" else "stored")
    eps = load_episodes(root, "test")
    assert all(("front_dir" in e.extras) == (source == "stored") for e in eps)
    ss = build_samples(eps, variant)
    # a few samples: each episode's first, the first of each corridor state, the last three
    picks = {}
    for key in ("episode_index", "corridor_state"):
        for x in ss.samples:
            picks.setdefault((key, getattr(x, key)), x)
    ss = replace(ss, samples=list({id(x): x for x in [*picks.values(), *ss.samples[-3:]]}.values()))
    if variant == "full":
        assert len({x.corridor_state for x in ss.samples}) > 1
    report = export_llamafactory(ss, eps, tmp_path / "out", "d")
    data = json.loads((tmp_path / "out" / "d.json").read_text())
    assert len(data) == len(ss.samples) == report["samples"] > 0
    v = get_variant(variant)
    for rec, s in zip(data, ss.samples):
        system, user, answer = sample_messages(s, v, s.answer)  # what training encodes for this sample
        assert rec["system"] == system["content"][0]["text"]
        assert [c["type"] for c in user["content"]] == ["image", "image", "text"]
        assert [m["role"] for m in rec["messages"]] == ["user", "assistant"]
        assert rec["messages"][0]["content"] == "<image><image>" + user["content"][2]["text"]
        assert rec["messages"][1]["content"] == answer["content"][0]["text"] == s.answer
        front, down = ds.load_frame_images(eps[s.episode_index], s.t)
        assert not np.array_equal(front, down)  # so that the order below is seen
        assert len(rec["images"]) == 2
        np.testing.assert_array_equal(pixels(rec["images"][0]), front)
        np.testing.assert_array_equal(pixels(rec["images"][1]), down)
