"""Reader reliability (issue 13, data items 8-13): duplicate ids, far target matches, bad spawn
records, strings for numbers, truncated scene.json / PNGs, export with missing images, and
`dbfly-data stats data.split=...`. Every bad input is a DatasetError naming its file (and the
episode or record), or with skip_invalid a skip counted by reason."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from dbfly.data import uav_vln_fov as ds
from dbfly.data import uav_vln_fov_writer as dw
from dbfly.data.episode import Episode
from dbfly.data.errors import SKIP_REASONS, SPAWN_RECORD_REASONS, DatasetError
from dbfly.data.instructions import make_instruction
from dbfly.data.spawnarea import SpawnRecord
from dbfly.geometry import yaw_to_quat

# Scene layout used throughout: episode i's mark.json target is [20+i, 3, -1], exactly the anchor
# (area_min + [1, 1, 0.5]) of spawn record i, whose object sits at [20.5+i, 3.2, -0.9].
ANCHORS = [[20.0 + i, 3.0, -1.0] for i in range(4)]
OBJECTS = [[20.5 + i, 3.2, -0.9] for i in range(4)]
PNG_TRAILER = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the PNG spec's final (IEND) chunk


def _episode(i: int, scene: str, split: str = "test", n: int = 6, ep_id: str | None = None) -> Episode:
    t = np.arange(n, dtype=float)
    pos = np.stack([t * 1.5 + i, 0.1 * t * i, -5.0 - 0.3 * t], 1)
    return Episode(id=ep_id or f"ep-{i:04d}", split=split, scene=scene,
                   raw_instruction=make_instruction(f"Fly to the object number {i}.", "front"), instruction="",
                   prior="front", target_position=np.array(ANCHORS[i % 4]), positions=pos,
                   orientations=yaw_to_quat(0.05 * t), object_name=f"object_{i}")


def _records() -> list[SpawnRecord]:
    return [SpawnRecord(np.subtract(a, [1.0, 1.0, 0.5]), np.add(a, [1.0, 1.0, 0.5]), np.zeros(3), np.array(o),
                        np.array([0.0, 0.0, 0.6, 0.8]), "SM_Car", 1) for a, o in zip(ANCHORS, OBJECTS)]


def _write(root: Path, eps: list[Episode], images: bool = False, scenes=("SceneA",)) -> Path:
    rng = np.random.default_rng(0)
    for ep in eps:
        views = [tuple(rng.integers(0, 256, (8, 10, 3), dtype=np.uint8) for _ in range(2))
                 for _ in range(ep.num_frames)] if images else None
        dw.write_episode(root, ep, images=views)
    dw.write_meta(root, {ep.id: ep.raw_instruction for ep in eps}, {s: _records() for s in scenes})
    return root


@pytest.fixture
def scene_a(tmp_path):
    """4 episodes of SceneA (test split), each exactly at its own spawn record's anchor."""
    return _write(tmp_path / "ds", [_episode(i, "SceneA") for i in range(4)])


def _edit(path: Path, fn) -> None:
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))  # json.dumps writes NaN / Infinity for non-finite floats


def _load_error(root, **kw) -> DatasetError:
    with pytest.raises(DatasetError) as ei:
        ds.load_episodes(root, "test", **kw)
    return ei.value


# ---------------------------------------------------------------- item 8: duplicate ids

def test_duplicate_episode_id_across_scenes_names_both_paths(tmp_path):
    eps = [_episode(0, "SceneA"), _episode(1, "SceneA"), _episode(2, "SceneB"),
           _episode(3, "SceneB", ep_id="ep-0001")]  # ep-0001 again, in another scene
    root = _write(tmp_path / "ds", eps, scenes=("SceneA", "SceneB"))
    err = _load_error(root)
    assert err.reason == "duplicate_id" and "ep-0001" in str(err)
    for scene in ("SceneA", "SceneB"):
        assert str(root / "test" / scene / "ep-0001") in str(err)
    # loading one scene still sees the clash: ids are unique per split (records are keyed by split and id)
    assert _load_error(root, scenes=["SceneA"]).reason == "duplicate_id"
    # skip_invalid: neither copy can be told to be the right one, both are skipped and counted
    loaded = ds.load_episodes(root, "test", skip_invalid=True)
    assert [e.id for e in loaded] == ["ep-0000", "ep-0002"]
    assert loaded.report.skipped["duplicate_id"] == 2 and loaded.report.total_skipped == 2
    assert "duplicate_id" in SKIP_REASONS


# ---------------------------------------------------------------- item 9: far target match

def _move_mark(root: Path, ep_id: str, pos) -> Path:
    path = root / "test" / "SceneA" / ep_id / "mark.json"
    _edit(path, lambda d: d["target"].update(position=list(pos)))
    return path


def test_target_far_from_every_spawn_record_is_refused(scene_a):
    # 2.7 km north of ep-0002's record: the nearest anchor is record 3's, [23, 3, -1], 2722 - 23 = 2699 m away
    mark = _move_mark(scene_a, "ep-0002", [2722.0, 3.0, -1.0])
    err = _load_error(scene_a)
    assert err.reason == "target_too_far" and str(mark) in str(err)
    assert "ep-0002" in str(err) and "2699.0 m" in str(err) and "50" in str(err)
    loaded = ds.load_episodes(scene_a, "test", skip_invalid=True)
    assert [e.id for e in loaded] == ["ep-0000", "ep-0001", "ep-0003"]
    assert loaded.report.skipped["target_too_far"] == 1 and "target_too_far" in SKIP_REASONS
    # a wider limit, or none, matches it to the nearest record as the released loop does
    for limit in (3000.0, None):
        ep2 = ds.load_episodes(scene_a, "test", max_target_match_m=limit)[2]
        np.testing.assert_array_equal(ep2.target_position, OBJECTS[3])
        assert ep2.extras["target_match_distance"] == pytest.approx(2699.0)


def test_target_match_limit_boundary(scene_a):
    _move_mark(scene_a, "ep-0000", [20.0, 43.0, -1.0])  # 40 m east of its own anchor, farther from the others
    ep0 = ds.load_episodes(scene_a, "test")[0]  # the default limit (50 m) admits it
    assert ep0.extras["target_match_distance"] == pytest.approx(40.0)
    np.testing.assert_array_equal(ep0.target_position, OBJECTS[0])
    err = _load_error(scene_a, max_target_match_m=30.0)
    assert err.reason == "target_too_far" and "ep-0000" in str(err) and "40.0 m" in str(err)


# ---------------------------------------------------------------- item 10: non-finite spawn records

def _set_record_field(root: Path, k: int, value) -> Path:
    path = root / "meta" / "map_spawnarea_info.json"
    _edit(path, lambda d: d["SceneA"][2].__setitem__(k, value))
    return path


@pytest.mark.parametrize("k, value", [(0, float("nan")), (1, float("inf")), (9, float("nan")), (11, float("-inf")),
                                      (13, float("nan")), (17, float("nan"))])
def test_non_finite_spawn_record_is_named_or_skipped(scene_a, k, value):
    spawn = _set_record_field(scene_a, k, value)
    err = _load_error(scene_a)
    assert err.reason == "non_finite_spawn_record" and str(spawn) in str(err) and "SceneA[2]" in str(err)
    loaded = ds.load_episodes(scene_a, "test", skip_invalid=True)
    rep = loaded.report
    assert rep.spawn_records_invalid["non_finite_spawn_record"] == 1
    assert "non_finite_spawn_record" in SPAWN_RECORD_REASONS
    assert rep.as_dict()["spawn_records_invalid"]["non_finite_spawn_record"] == 1
    by_id = {e.id: e for e in loaded}
    for i in (0, 1, 3):  # the other records still give each episode its own object (no argmin over NaN)
        np.testing.assert_array_equal(by_id[f"ep-{i:04d}"].target_position, OBJECTS[i])
    assert all(np.isfinite(e.target_position).all() for e in loaded)
    if k >= 3:
        # the anchor is finite: ep-0002 still matches the rejected record, so its target is unknown
        assert "ep-0002" not in by_id and rep.skipped["invalid_spawn_record"] == 1
    # (k < 3: the anchor itself is not finite; as in the released loop, where NaN never compares
    # lower, that record cannot be matched, and ep-0002 goes to the nearest valid one)


# ---------------------------------------------------------------- item 11: numbers, not strings

def _merged_frame(key, i, value):
    def fn(d):
        d["trajectory_raw_detailed"][i][key] = value
    return fn


NOT_NUMBERS = {  # name -> (file under the episode dir, edit, what the message names)
    "mark_string": ("mark.json", lambda d: d["target"].update(position=["22.0", 3.0, -1.0]), "target.position"),
    "mark_bool": ("mark.json", lambda d: d["target"].update(position=[22.0, True, -1.0]), "target.position"),
    "merged_string": ("merged_data.json", _merged_frame("position", 2, [4.5, "12.5", -5.6]), "frame 2 position"),
    "merged_bool_quaternion": ("merged_data.json", _merged_frame("orientation", 1, [0, 0, 0, True]),
                               "frame 1 orientation"),
    "log_string": ("log/000003.json", lambda d: d["sensors"]["state"].update(position=["1", "2", "3"]),
                   "frame 3 position"),
}


@pytest.mark.parametrize("kind", sorted(NOT_NUMBERS))
def test_positions_must_be_json_numbers(scene_a, kind):
    rel, fn, what = NOT_NUMBERS[kind]
    d = scene_a / "test" / "SceneA" / "ep-0002"
    if rel.startswith("log/"):
        (d / "merged_data.json").unlink()  # log/ is read only without merged_data.json
    _edit(d / rel, fn)
    err = _load_error(scene_a)
    assert err.reason == "bad_format" and str(d / rel) in str(err) and what in str(err)
    loaded = ds.load_episodes(scene_a, "test", skip_invalid=True)
    assert loaded.report.skipped["bad_format"] == 1 and len(loaded) == 3


def test_spawn_record_string_field_is_named_or_skipped(scene_a):
    spawn = _set_record_field(scene_a, 9, "20.5")
    err = _load_error(scene_a)
    assert err.reason == "bad_format" and str(spawn) in str(err) and "SceneA[2]" in str(err)
    rep = ds.load_episodes(scene_a, "test", skip_invalid=True).report
    assert rep.spawn_records_invalid["bad_format"] == 1 and rep.skipped["invalid_spawn_record"] == 1


# ---------------------------------------------------------------- item 12: truncated scene.json and PNGs

def test_truncated_scene_json_is_a_named_dataset_error(tmp_path):
    from dbfly.sim.scene_io import load_scene

    eps = [_episode(i, "SceneA", n=3) for i in range(2)]
    root = tmp_path / "ds"
    for ep in eps:
        dw.write_episode(root, ep, scene_json={"objects": [], "scene_name": "SceneA"}, write_log=False)
    dw.write_meta(root, {ep.id: ep.raw_instruction for ep in eps}, {"SceneA": _records()})
    scene = root / "test" / "SceneA" / "ep-0001" / "scene.json"
    scene.write_text(scene.read_text()[:20])
    err = _load_error(root)
    assert err.reason == "bad_json" and str(scene) in str(err)
    loaded = ds.load_episodes(root, "test", skip_invalid=True)
    assert [e.id for e in loaded] == ["ep-0000"] and loaded.report.skipped["bad_json"] == 1
    with pytest.raises(DatasetError, match="scene.json") as ei:  # the simulator's reader names it too
        load_scene(str(scene))
    assert ei.value.path == str(scene)


@pytest.fixture
def with_images(tmp_path):
    return _write(tmp_path / "ds", [_episode(i, "SceneA", n=3) for i in range(3)], images=True)


def test_truncated_png_is_named_and_skippable(with_images):
    png = with_images / "test" / "SceneA" / "ep-0001" / "frontcamera" / "000001.png"
    png.write_bytes(png.read_bytes()[:40])
    err = _load_error(with_images)
    assert err.reason == "bad_image" and str(png) in str(err) and "bad_image" in SKIP_REASONS
    loaded = ds.load_episodes(with_images, "test", skip_invalid=True)
    assert [e.id for e in loaded] == ["ep-0000", "ep-0002"] and loaded.report.skipped["bad_image"] == 1


def test_missing_png_is_named_and_skippable(with_images):
    png = with_images / "test" / "SceneA" / "ep-0002" / "downcamera" / "000002.png"
    png.unlink()
    err = _load_error(with_images)
    assert err.reason == "missing_file" and str(png) in str(err)
    loaded = ds.load_episodes(with_images, "test", skip_invalid=True)
    assert len(loaded) == 2 and loaded.report.skipped["missing_file"] == 1


def test_undecodable_png_read_later_is_a_named_dataset_error(with_images):
    ep = ds.load_episodes(with_images, "test")[0]
    png = Path(ep.extras["front_dir"]) / "000001.png"
    png.write_bytes(b"this is not a PNG" + PNG_TRAILER)  # corrupt after the load's checks
    with pytest.raises(DatasetError) as ei:
        ds.load_frame_images(ep, 1)
    assert ei.value.reason == "bad_image" and ei.value.path == str(png)


def test_export_refuses_missing_images(with_images, tmp_path):
    from dbfly.data.export import export_llamafactory
    from dbfly.data.samples import build_samples

    eps = ds.load_episodes(with_images, "test")
    ss = build_samples(eps, "full")
    assert len(ss.samples) > 0
    gone = sorted({Path(eps[s.episode_index].extras["front_dir"]) / f"{s.t:06d}.png" for s in ss.samples})
    for p in gone:  # deleted between load and export
        p.unlink()
    out = tmp_path / "out"
    with pytest.raises(DatasetError) as ei:
        export_llamafactory(ss, eps, out, "d")
    msg = str(ei.value)
    assert ei.value.reason == "missing_file" and f"{len(gone)} image file(s)" in msg and str(gone[0]) in msg
    assert not (out / "d.json").exists() and not (out / "dataset_info.json").exists()


# ---------------------------------------------------------------- item 13 (and 9, 12): the console script

def _dbfly_data(monkeypatch, *args):
    from dbfly.cli import data as cli

    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")  # the exception itself, not Hydra's exit(1)
    monkeypatch.setattr(sys, "argv", ["dbfly-data", *args])
    cli.main()


@pytest.fixture
def two_splits(tmp_path):
    root = tmp_path / "ds"
    eps = [_episode(i, "SceneA", split=s, ep_id=f"{s}-{i}") for s in ("train", "test") for i in range(2)]
    return _write(root, eps, images=True)


def test_stats_honours_data_split(two_splits, tmp_path, monkeypatch):
    common = ("data=uav_vln_fov", f"data.root={two_splits}")
    _dbfly_data(monkeypatch, "stats", *common, "data.split=test", f"hydra.run.dir={tmp_path / 'a'}")
    stats = json.loads((tmp_path / "a" / "label_stats.json").read_text())
    assert sorted(k for k in stats if not k.startswith("_")) == ["test"]
    assert stats["test"]["episodes"] == 2 and stats["test"]["samples"] == 2 * 5  # 6 poses -> 5 samples each
    # without data.split: stats.splits (every split present)
    _dbfly_data(monkeypatch, "stats", *common, f"hydra.run.dir={tmp_path / 'b'}")
    stats = json.loads((tmp_path / "b" / "label_stats.json").read_text())
    assert sorted(k for k in stats if not k.startswith("_")) == ["test", "train"]


def test_cli_threads_max_target_match_and_refuses_missing_pngs(two_splits, tmp_path, monkeypatch):
    common = ("data=uav_vln_fov", f"data.root={two_splits}", "data.split=test")
    _edit(two_splits / "test" / "SceneA" / "test-1" / "mark.json",
          lambda d: d["target"].update(position=[20.0, 3.0, -401.0]))  # 400 m below record 0's anchor
    with pytest.raises(DatasetError, match="test-1.*400.0 m"):
        _dbfly_data(monkeypatch, "stats", *common, f"hydra.run.dir={tmp_path / 'a'}")
    _dbfly_data(monkeypatch, "stats", *common, "data.max_target_match_m=500", f"hydra.run.dir={tmp_path / 'b'}")
    assert json.loads((tmp_path / "b" / "label_stats.json").read_text())["test"]["episodes"] == 2
    # export with a frame image missing: a named error, no dataset pointing at absent files
    png = two_splits / "test" / "SceneA" / "test-0" / "frontcamera" / "000003.png"
    png.unlink()
    with pytest.raises(DatasetError, match=str(png)):
        _dbfly_data(monkeypatch, "export", "format=llamafactory", "variant=full", *common,
                    "data.max_target_match_m=500", f"hydra.run.dir={tmp_path / 'c'}")
    assert not (tmp_path / "c" / "llamafactory").exists()
