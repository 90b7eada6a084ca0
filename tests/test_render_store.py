"""The render store (dbfly.sim.render_store, data.render_store): a hit is the renderer's own output bit for bit,
the key moves with everything the pixels depend on, a damaged entry is an error naming it, and a training
prefetch counts what it loaded and what it rendered."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from dbfly.data import load_episodes
from dbfly.data.errors import DatasetError
from dbfly.sim import render_store as rs
from dbfly.sim.render import render_views
from dbfly.sim.scene_io import load_scene


@pytest.fixture()
def state(tiny_bench):
    ep = load_episodes(tiny_bench, "train")[0]
    return ep, str(ep.extras["scene_path"]), ep.positions[3], ep.orientations[3]


def test_a_stored_state_is_the_render_bit_for_bit_and_is_read_back_not_rendered(state, tmp_path):
    _, scene, pos, ori = state
    front, down = render_views(load_scene(scene)[0], (pos, ori), size=64)
    store = rs.RenderStore(tmp_path)
    calls = []

    def render():
        calls.append(1)
        return render_views(load_scene(scene)[0], (pos, ori), size=64)

    for expect in ({"loaded": 0, "rendered": 1}, {"loaded": 1, "rendered": 1}):  # first rendered, then loaded
        (f_rgb, f_id), (d_rgb, d_id) = store.views(scene, pos, ori, 64, render)
        assert store.counts == expect
        assert np.array_equal(f_rgb, front.rgb) and np.array_equal(d_rgb, down.rgb)
        assert np.array_equal(f_id, front.object_id) and np.array_equal(d_id, down.object_id)
    assert len(calls) == 1  # the second call read the entry
    assert len(list(tmp_path.rglob("*.npz"))) == 1 and not list(tmp_path.rglob("*.tmp"))


def test_the_key_moves_with_the_pose_the_size_the_scene_bytes_and_the_simulator_code(state, tmp_path, monkeypatch):
    _, scene, pos, ori = state
    key = rs.render_key(scene, pos, ori, 64)
    assert rs.render_key(scene, pos, ori, 64) == key
    assert rs.render_key(scene, pos + np.array([0, 0, 1e-9]), ori, 64) != key  # the pose as float64, exactly
    assert rs.render_key(scene, pos, ori, 128) != key
    other = tmp_path / "scene.json"
    d = json.loads(open(scene).read())
    shutil.copy(scene, other)
    assert rs.render_key(other, pos, ori, 64) == key  # the file's bytes, not its path
    d["target_object_id"] = -7
    other.write_text(json.dumps(d))
    assert rs.render_key(other, pos, ori, 64) != key
    monkeypatch.setattr(rs, "source_digest", lambda: "another renderer")
    assert rs.render_key(scene, pos, ori, 64) != key


def test_a_damaged_entry_is_an_error_that_names_it(state, tmp_path):
    _, scene, pos, ori = state
    store = rs.RenderStore(tmp_path)

    def render():
        return render_views(load_scene(scene)[0], (pos, ori), size=64)

    store.views(scene, pos, ori, 64, render)
    entry = next(tmp_path.rglob("*.npz"))
    entry.write_bytes(entry.read_bytes()[:100])  # truncated
    with pytest.raises(DatasetError, match="unreadable render store entry") as e:
        store.views(scene, pos, ori, 64, render)
    assert str(entry) in str(e.value)


def test_a_prefetch_through_the_store_gives_the_same_views_and_labels_and_counts_them(tiny_bench, tmp_path):
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.data.samples import build_samples
    from dbfly.model.datamodule import SampleDataset
    from dbfly.sim.scene_io import scene_renderer
    from dbfly.variants import get_variant

    eps = load_episodes(tiny_bench, "train")
    samples = build_samples(eps, get_variant("full"), "paper", {}, seed=0).samples[:12]
    prev_renderer, prev_store = set_scene_renderer(scene_renderer(64)), rs.set_render_store(None)

    def prefetched(workers):
        ds = SampleDataset(samples, eps, None, get_variant("full"), 64, grounding_block=32)
        return ds, ds.prefetch(workers)

    try:
        plain, report = prefetched(1)
        assert "render_store" not in report
        n = report["views"]
        rs.set_render_store(rs.RenderStore(tmp_path))
        first, report1 = prefetched(2)
        second, report2 = prefetched(2)
    finally:
        set_scene_renderer(prev_renderer)
        rs.set_render_store(prev_store)
    # one render per state serves both its views and its grounding labels; a later job renders nothing
    assert report1["render_store"] == {"rendered": n, "loaded": n}
    assert report2["render_store"] == {"rendered": 0, "loaded": 2 * n}
    for ds in (first, second):
        assert ds._cache.keys() == plain._cache.keys() and ds._ground.keys() == plain._ground.keys()
        for k in plain._cache:
            assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(ds._cache[k], plain._cache[k]))
            assert all(np.array_equal(a, b) for a, b in zip(ds._ground[k], plain._ground[k]))


def test_dbfly_train_reports_the_store_and_a_null_store_renders_without_one(tiny_bench, tmp_path):
    base = [sys.executable, "-m", "dbfly.cli.train", "variant=full", "recipe=plain", f"data.root={tiny_bench}",
            "tracking=none", f"paths.cache_dir={tmp_path / 'cache'}", "model.pretrain.enabled=false",
            "model.image_size=64", "data.image_size=64", "train.max_train_samples=6", "+trainer.max_steps=1",
            "train.batch_size=3", "train.eval_after=false", "trainer.enable_progress_bar=false",
            "train.prefetch_workers=1", "train.val_fraction=0"]
    for name, extra in (("on", []), ("again", []), ("off", ["data.render_store=null"])):
        r = subprocess.run([*base, *extra, f"hydra.run.dir={tmp_path / name}"], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    pre = {n: json.loads((tmp_path / n / "train_summary.json").read_text())["data"]["prefetch"]["train"]
           for n in ("on", "again", "off")}
    views = pre["on"]["views"]
    assert views > 0
    assert pre["on"]["render_store"] == {"loaded": 0, "rendered": views}
    assert pre["again"]["render_store"] == {"loaded": views, "rendered": 0}
    assert "render_store" not in pre["off"]
    assert len(list((tmp_path / "cache" / "renders").rglob("*.npz"))) == views
