"""UAV-VLN-FOV reader/writer, spawn-area target rule, bad-input handling."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dbfly.data import uav_vln_fov as ds
from dbfly.data import uav_vln_fov_writer as dw
from dbfly.data.episode import Episode
from dbfly.data.errors import SKIP_REASONS, DatasetError, LoadReport
from dbfly.data.instructions import make_instruction
from dbfly.data.spawnarea import (SpawnRecord, load_spawnareas, resolve_target, spawnarea_record_row,
                                  write_spawnareas)
from dbfly.geometry import yaw_to_quat
from helpers import shared_data

SPAWN_JSON = shared_data("map_spawnarea_info.json")


# ---------------------------------------------------------------- spawn areas, real file

def test_real_spawnareas_counts_and_quaternion_order():
    raw = json.loads(SPAWN_JSON.read_text())
    records, skipped = load_spawnareas(SPAWN_JSON)
    assert len(records) == 14 and set(records) == set(raw)
    for scene, rows in raw.items():
        short = sum(1 for r in rows if len(r) < 18)
        assert skipped[scene] == short
        assert len(records[scene]) == len(rows) - short
    assert sum(skipped.values()) == 4
    r0 = records["Carla_Town01"][0]
    assert raw["Carla_Town01"][0][12:16] == pytest.approx([0.6788, 0, 0, 0.7343], abs=1e-4)  # w,x,y,z on disk
    np.testing.assert_allclose(r0.orientation_xyzw, [0, 0, 0.7343, 0.6788], atol=1e-4)
    assert r0.asset == "SM_Woman44" and r0.scale == 1
    np.testing.assert_array_equal(r0.object_position, raw["Carla_Town01"][0][9:12])
    assert spawnarea_record_row(r0) == raw["Carla_Town01"][0]


def _release_find_closest(coord, areas):
    """The released metric's loop, kept as an independent reference."""
    best, info = float("inf"), None
    for area in areas:
        if len(area) < 18:
            continue
        d = math.dist(coord, [area[0] + 1, area[1] + 1, area[2] + 0.5])
        if d < best:
            best, info = d, area
    return info


def test_resolve_target_matches_release_loop(tmp_path):
    raw = json.loads(SPAWN_JSON.read_text())
    records, _ = load_spawnareas(SPAWN_JSON)
    rng = np.random.default_rng(0)
    for scene in ("Carla_Town07", "NYCEnvironmentMegapa"):  # one with short records, one large
        valid = [r for r in raw[scene] if len(r) >= 18]
        for k in rng.integers(0, len(valid), 20):
            mark = np.array(valid[k][:3]) + [1, 1, 0.5] + rng.normal(0, 0.3, 3)
            rec, idx, dist = resolve_target(records[scene], mark)
            ref = _release_find_closest(mark.tolist(), raw[scene])
            assert valid[idx] == ref
            np.testing.assert_array_equal(rec.object_position, ref[9:12])
            assert dist == pytest.approx(math.dist(mark, np.add(ref[:3], [1, 1, 0.5])))
    # writer round trip: short records are dropped, order and values kept
    write_spawnareas(tmp_path / "s.json", records)
    again, skipped = load_spawnareas(tmp_path / "s.json")
    assert sum(skipped.values()) == 0
    for scene in records:
        assert [spawnarea_record_row(r) for r in again[scene]] == [r for r in raw[scene] if len(r) >= 18]


# ---------------------------------------------------------------- a tmp dataset

def _episode(i: int, scene: str, prior: str = "front", n: int = 6, split: str = "test") -> Episode:
    t = np.arange(n, dtype=float)
    pos = np.stack([t * 1.5 + i, 0.1 * t * i, -5.0 - 0.3 * t], 1)
    ori = yaw_to_quat(0.05 * t + 0.1 * i)
    raw = make_instruction(f"Fly to the object number {i}.", prior)
    return Episode(id=f"ep-{i:04d}", split=split, scene=scene, raw_instruction=raw, instruction="", prior=prior,
                   target_position=np.array([20.0 + i, 3.0, -1.0]), positions=pos, orientations=ori,
                   object_name=f"object_{i}")


def _record(anchor_min, obj) -> SpawnRecord:
    return SpawnRecord(np.array(anchor_min, float), np.add(anchor_min, 2.0), np.zeros(3), np.array(obj, float),
                       np.array([0.0, 0.0, 0.6, 0.8]), "SM_Car", 1)


@pytest.fixture
def dataset(tmp_path):
    """4 episodes in SceneA (with spawn records), 2 in SceneB (no records)."""
    root = tmp_path / "ds"
    eps = [_episode(i, "SceneA" if i < 4 else "SceneB", prior=("front", "down", "front_left", "front_right")[i % 4])
           for i in range(6)]
    recs = [_record([19.0 + i, 2.0, -1.5], [20.5 + i, 3.2, -0.9]) for i in range(4)]
    for ep in eps:
        dw.write_episode(root, ep)
    dw.write_meta(root, {ep.id: ep.raw_instruction for ep in eps}, {"SceneA": recs})
    return root, eps, recs


def test_round_trip(dataset):
    root, eps, recs = dataset
    loaded = ds.load_episodes(root, "test")
    assert [e.id for e in loaded] == [e.id for e in eps]  # sorted by scene then id
    for got, ep in zip(loaded, eps):
        assert (got.split, got.scene, got.raw_instruction, got.prior, got.object_name) == \
            (ep.split, ep.scene, ep.raw_instruction, ep.prior, ep.object_name)
        assert got.instruction == ep.raw_instruction.split("It's")[0].strip()
        np.testing.assert_allclose(got.positions, ep.positions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.orientations, ep.orientations, rtol=0, atol=1e-9)
        assert got.root == str(root / "test" / ep.scene / ep.id)
        np.testing.assert_allclose(got.extras["mark_target_position"], ep.target_position, atol=1e-9)
    # SceneA: the nearest record's object position; SceneB: mark.json's position, counted
    for got, rec in zip(loaded[:4], recs):
        np.testing.assert_array_equal(got.target_position, rec.object_position)
    for got, ep in zip(loaded[4:], eps[4:]):
        np.testing.assert_allclose(got.target_position, ep.target_position, atol=1e-9)
    rep = loaded.report
    assert rep.loaded == 6 and rep.total_skipped == 0
    assert rep.warnings["target_fallback"] == 2 and rep.warnings["no_cue"] == 0
    assert set(rep.as_dict()["skipped"]) >= set(SKIP_REASONS) and "loaded 6" in rep.summary()
    # write what was read: same files' content
    dw.write_episode(root / "copy", loaded[0])
    again = ds.load_episodes(root / "copy", "test", meta_dir=root / "meta")[0]
    np.testing.assert_array_equal(again.target_position, loaded[0].target_position)


def test_log_fallback_and_length_mismatch(dataset):
    root, eps, _ = dataset
    a = root / "test" / "SceneA"
    (a / "ep-0000" / "merged_data.json").unlink()
    (a / "ep-0001" / "log" / "000005.json").unlink()
    loaded = ds.load_episodes(root, "test", scenes=["SceneA"])
    assert loaded[0].extras["trajectory_source"] == "log"
    np.testing.assert_allclose(loaded[0].positions, eps[0].positions, atol=1e-9)
    assert loaded[1].extras["trajectory_source"] == "merged_data.json" and loaded[1].num_frames == 6
    assert loaded.report.warnings["trajectory_length_mismatch"] == 1
    # log/ order comes from each file's "frame" field, not from its name
    (a / "ep-0001" / "merged_data.json").unlink()
    logs = sorted((a / "ep-0001" / "log").glob("*.json"))
    for f in logs:
        f.rename(f.with_name(f"x{f.name}"))
    for f, name in zip(sorted((a / "ep-0001" / "log").glob("*.json")), reversed([f.name for f in logs])):
        f.rename(f.with_name(name))
    again = ds.load_episodes(root, "test", scenes=["SceneA"])[1]
    np.testing.assert_allclose(again.positions, eps[1].positions[:5], atol=1e-9)


def _set_frame(path: Path, i: int, key: str, value) -> None:
    data = json.loads(path.read_text())
    data["trajectory_raw_detailed"][i][key] = value
    path.write_text(json.dumps(data))


def _truncate(p: Path):
    p.write_text(p.read_text()[:25])


# corruption kind -> (function on the episode dir, reason, file that must be named)
CORRUPTIONS = {
    "missing_mark": (lambda d: (d / "mark.json").unlink(), "missing_file", "mark.json"),
    "missing_trajectory": (lambda d: ((d / "merged_data.json").unlink(), shutil.rmtree(d / "log")),
                           "missing_file", "ep-0001"),
    "truncated_merged": (lambda d: _truncate(d / "merged_data.json"), "bad_json", "merged_data.json"),
    "truncated_mark": (lambda d: _truncate(d / "mark.json"), "bad_json", "mark.json"),
    "nan_pose": (lambda d: _set_frame(d / "merged_data.json", 2, "position", [1.0, float("nan"), 0.0]),
                 "non_finite_pose", "merged_data.json"),
    "zero_quaternion": (lambda d: _set_frame(d / "merged_data.json", 3, "orientation", [0, 0, 0, 0]),
                        "zero_quaternion", "merged_data.json"),
    "one_frame": (lambda d: (d / "merged_data.json").write_text(json.dumps(
        {"trajectory_raw_detailed": [{"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}]})),
        "too_few_frames", "merged_data.json"),
    "bad_format": (lambda d: (d / "mark.json").write_text('{"target": {}}'), "bad_format", "mark.json"),
    "nan_target": (lambda d: (d / "mark.json").write_text('{"target": {"position": [1, NaN, 2]}}'),
                   "non_finite_target", "mark.json"),
}


def _corrupt_meta(root: Path, ep_id: str, value) -> None:
    p = root / "meta" / "instruction.json"
    data = json.loads(p.read_text())
    if value is None:
        del data[ep_id]
    else:
        data[ep_id] = value
    p.write_text(json.dumps(data))


@pytest.mark.parametrize("kind", sorted(CORRUPTIONS))
def test_each_corruption_names_the_file(dataset, kind):
    root, _, _ = dataset
    fn, reason, named = CORRUPTIONS[kind]
    d = root / "test" / "SceneA" / "ep-0001"
    fn(d)
    with pytest.raises(DatasetError) as ei:
        ds.load_episodes(root, "test")
    assert ei.value.reason == reason and named in str(ei.value) and str(d) in str(ei.value)


@pytest.mark.parametrize("value, reason", [(None, "missing_instruction"), ("", "missing_instruction"),
                                           ("Fly to it. It's behind you.", "unknown_cue")])
def test_instruction_problems_name_instruction_json(dataset, value, reason):
    root, _, _ = dataset
    _corrupt_meta(root, "ep-0002", value)
    with pytest.raises(DatasetError) as ei:
        ds.load_episodes(root, "test")
    assert ei.value.reason == reason and "instruction.json" in str(ei.value) and "ep-0002" in str(ei.value)


def test_skip_invalid_counts_each_reason(tmp_path):
    root = tmp_path / "ds"
    kinds = sorted(CORRUPTIONS)
    eps = [_episode(i, "SceneA") for i in range(len(kinds) + 5)]
    for ep in eps:
        dw.write_episode(root, ep)
    dw.write_meta(root, {ep.id: ep.raw_instruction for ep in eps})
    for ep, kind in zip(eps, kinds):
        CORRUPTIONS[kind][0](root / "test" / "SceneA" / ep.id)
    n = len(kinds)
    _corrupt_meta(root, eps[n].id, None)
    _corrupt_meta(root, eps[n + 1].id, "Fly. It's far away.")
    _corrupt_meta(root, eps[n + 2].id, "Fly to the thing without a cue.")
    report = LoadReport()
    loaded = ds.load_episodes(root, "test", skip_invalid=True, report=report)
    assert loaded.report is report
    assert [e.id for e in loaded] == [ep.id for ep in eps[n + 2:]]
    expected = {"missing_file": 2, "bad_json": 2, "non_finite_pose": 1, "zero_quaternion": 1,
                "too_few_frames": 1, "bad_format": 1, "non_finite_target": 1, "missing_instruction": 1,
                "unknown_cue": 1}
    assert dict(report.skipped) == expected and report.total_skipped == len(report.messages) == 11
    assert report.warnings["no_cue"] == 1 and loaded[0].prior == "front"
    assert report.warnings["target_fallback"] == 3  # no spawn file: every loaded episode falls back
    assert report.as_dict()["skipped"]["unknown_cue"] == 1 and "non_finite_pose: 1" in report.summary()


def test_split_errors(dataset):
    root, _, _ = dataset
    with pytest.raises(DatasetError, match="unknown split 'val'.*present.*test"):
        ds.load_episodes(root, "val")
    with pytest.raises(DatasetError, match="split directory missing.*test"):
        ds.load_episodes(root, "unscene")
    with pytest.raises(DatasetError, match="SceneZ.*present: SceneA, SceneB"):
        ds.load_episodes(root, "test", scenes=["SceneZ"])
    with pytest.raises(DatasetError, match="instruction.json"):
        ds.load_episodes(root, "test", meta_dir=root / "nowhere")


def test_frame_images_and_renderer(tmp_path):
    ep = _episode(0, "SceneA", n=3)
    rng = np.random.default_rng(1)
    images = [tuple(rng.integers(0, 256, (8, 10, 3), dtype=np.uint8) for _ in range(2)) for _ in range(3)]
    dw.write_episode(tmp_path, ep, images=images)
    ep2 = _episode(1, "SceneA", n=3)
    dw.write_episode(tmp_path, ep2, scene_json={"objects": []}, write_log=False)
    ep3 = _episode(2, "SceneA", n=3)
    dw.write_episode(tmp_path, ep3)
    dw.write_meta(tmp_path, {e.id: e.raw_instruction for e in (ep, ep2, ep3)})
    a, b, c = ds.load_episodes(tmp_path, "test")
    front, down = ds.load_frame_images(a, 2)
    np.testing.assert_array_equal(front, images[2][0])
    np.testing.assert_array_equal(down, images[2][1])
    assert "scene_path" in b.extras and "front_dir" not in b.extras
    previous = ds.set_scene_renderer(None)
    try:
        with pytest.raises(DatasetError, match="scene.json.*no renderer"):
            ds.load_frame_images(b, 0)
        ds.set_scene_renderer(lambda path, p, q: (np.full((2, 2, 3), 7, np.uint8), np.asarray(p)))
        front, pos = ds.load_frame_images(b, 1)
        assert front[0, 0, 0] == 7 and np.allclose(pos, ep2.positions[1])
    finally:
        ds.set_scene_renderer(previous)
    with pytest.raises(DatasetError, match="neither"):
        ds.load_frame_images(c, 0)
    with pytest.raises(IndexError):
        ds.load_frame_images(a, 3)


def test_writer_refuses_invalid_episodes(tmp_path):
    ep = _episode(0, "SceneA")
    ep.orientations[1] = 0.0
    with pytest.raises(DatasetError, match="zero norm"):
        dw.write_episode(tmp_path, ep)
    ep = _episode(0, "SceneA")
    with pytest.raises(ValueError, match="image pairs"):
        dw.write_episode(tmp_path, ep, images=[])
