"""Rerun episode recordings: write a hand-made episode, read the .rrd back with the
installed reader (rerun.chunk.RrdReader) and check what was logged."""
from __future__ import annotations

import threading
from collections import defaultdict

import numpy as np
import pytest

from rerun.chunk import RrdReader

from dbfly.geometry import body_to_world, yaw_to_quat
from dbfly.sim.world import KIND_OBSTACLE, add_boxes, add_object, add_region, empty_world
from dbfly.tracking.rerun_log import record_episode, should_record

ACTIONS = ["forward", "forward_left", "descend"]


def _world():
    w = empty_world("city", extent=40.0)
    add_region(w, (-10.0, -5.0, 10.0, 5.0), "road", (60, 60, 60))
    add_boxes(w, [[20.0, 10.0, -5.0]], [[4.0, 4.0, 5.0]], 0.3, (150, 150, 150), KIND_OBSTACLE, "building")
    add_boxes(w, [[-15.0, 12.0, -3.0]], [[1.0, 1.0, 3.0]], 0.0, (40, 90, 40), KIND_OBSTACLE, "tree")
    target_id = add_object(w, "car", "red", np.array([12.0, 0.0]), 0.5)
    add_object(w, "car", "blue", np.array([12.0, 6.0]), 0.0)
    add_object(w, "person", "yellow", np.array([8.0, -6.0]), 1.0)
    return w, target_id


def _record(world, target_id, seed=0):
    rng = np.random.default_rng(seed)
    target = world.object_center(target_id)
    positions = np.array([[0.0, 0.0, -10.0], [3.0, 0.0, -9.0], [6.0, 0.5, -8.0], [9.0, 0.2, -6.0]])
    orientations = yaw_to_quat(np.array([0.0, 0.1, 0.05, 0.0]))
    decisions = []
    for t in range(3):
        d = float(np.linalg.norm(positions[t + 1] - target))
        decisions.append({
            "target_direction": "front", "diagnosis": "forward_progress", "action": ACTIONS[t],
            "stop": t == 2, "waypoints_body": (np.arange(1, 6)[:, None] * np.array([1.0, 0.1, 0.2])).tolist(),
            "parse_ok": t != 1, "reason": None if t != 1 else "missing_field", "corridor_state": "corridor_centered",
            "distance": d, "raw_text": '{"action": "%s"}' % ACTIONS[t]})
    frames = [{"front": rng.integers(0, 255, (16, 16, 3), dtype=np.uint8),
               "down": rng.integers(0, 255, (16, 16, 3), dtype=np.uint8)} for _ in range(3)]
    record = {"id": f"ep{seed}", "split": "test_seen", "success": True, "oracle_success": True,
              "final_distance": decisions[-1]["distance"], "path_length": 10.2, "expert_path_length": 9.5,
              "steps": 3, "end_reason": "stop", "parse_failures": 1, "positions": positions.tolist(),
              "orientations": orientations.tolist(), "target": target.tolist(), "decisions": decisions,
              "flown_positions": np.linspace(positions[0], positions[-1], 20).tolist()}
    return record, frames


def _read(path):
    """entity path -> list of (chunk, record batch) for the first recording store."""
    out = defaultdict(list)
    for chunk in RrdReader(path).stream().to_chunks():
        out[chunk.entity_path].append((chunk, chunk.to_record_batch()))
    return out


def _column(entries, name, mono=False):
    """(step or None, value) rows of one component column over the chunks of one entity.
    Each cell is a batch (list); mono=True unwraps single-instance cells."""
    rows = []
    for chunk, rb in entries:
        if name not in rb.schema.names:
            continue
        steps = rb.column("step").to_pylist() if "step" in rb.schema.names else [None] * rb.num_rows
        rows += [(s, v) for s, v in zip(steps, rb.column(name).to_pylist()) if v is not None]
    if mono:
        assert all(len(v) == 1 for _, v in rows), name
        rows = [(s, v[0]) for s, v in rows]
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    world, tid = _world()
    record, frames = _record(world, tid)
    path = tmp_path_factory.mktemp("rrd") / "episodes" / "ep0.rrd"
    expert = np.linspace([0.0, 0.0, -10.0], record["target"], 8)
    out = record_episode(path, record, world=world, frames=frames, expert_positions=expert,
                         instruction="Fly to the red car on the road.")
    return out, world, record, frames, _read(out)


def test_file_and_entities(written):
    path, world, record, _, ents = written
    assert path.exists() and path.stat().st_size > 0
    assert not list(path.parent.glob(".*.part"))  # temporary file renamed away
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["dbfly"]
    assert len(reader.blueprints()) == 1  # the default blueprint travels with the file
    assert len(reader.store()) > 0  # footer/manifest written: the file was finalised
    for e in ("/world", "/world/ground", "/world/obstacles", "/world/objects/distractors", "/world/objects/target",
              "/world/target", "/world/path/flown", "/world/path/expert", "/world/uav", "/world/uav/body",
              "/world/waypoints/points", "/world/waypoints/line", "/images/front", "/images/down",
              "/plots/distance", "/log", "/decision", "/episode"):
        assert e in ents, e
    assert _column(ents["/world"], "ViewCoordinates:xyz")  # NED view coordinates at the root


def test_boxes_match_world(written):
    _, world, _, _, ents = written
    n = {e: len(_column(ents[e], "Boxes3D:centers")[0][1])
         for e in ("/world/obstacles", "/world/objects/distractors", "/world/objects/target")}
    assert sum(n.values()) == world.num_boxes
    assert n["/world/obstacles"] == int((world.box_kind == KIND_OBSTACLE).sum()) == 2
    target_parts = int((world.box_id == world.object_ids()[0]).sum())
    assert n["/world/objects/target"] == target_parts
    labels = _column(ents["/world/objects/distractors"], "Boxes3D:labels")[0][1]
    assert "blue car" in labels and "yellow person" in labels
    assert set(_column(ents["/world/obstacles"], "Boxes3D:labels")[0][1]) == {"building", "tree"}
    centres = np.array(_column(ents["/world/obstacles"], "Boxes3D:centers")[0][1])
    np.testing.assert_allclose(centres, world.box_center[:2], atol=1e-5)
    quats = np.array(_column(ents["/world/obstacles"], "Boxes3D:quaternions")[0][1])
    np.testing.assert_allclose(quats, yaw_to_quat(world.box_yaw[:2]), atol=1e-6)


def test_ground_texture(written):
    _, world, _, _, ents = written
    fmt = _column(ents["/world/ground"], "Mesh3D:albedo_texture_format", mono=True)[0][1]
    n = fmt["width"]
    assert fmt["height"] == n
    tex = np.asarray(_column(ents["/world/ground"], "Mesh3D:albedo_texture_buffer", mono=True)[0][1], np.uint8)
    tex = tex.reshape(n, n, 3)

    def ij(x, y):
        return tuple(int((v + world.extent) / (2 * world.extent) * n) for v in (x, y))

    assert tuple(tex[ij(0.0, 0.0)]) == (60, 60, 60)  # the road region
    assert tuple(tex[ij(9.0, -4.0)]) == (60, 60, 60)  # row = north, column = east
    assert tuple(tex[ij(-9.0, 7.0)]) == tuple(world.background_colour)
    assert tuple(tex[ij(-30.0, -30.0)]) == tuple(world.background_colour)


def test_steps_poses_images_distance_log(written):
    _, _, record, frames, ents = written
    trans = _column(ents["/world/uav"], "Transform3D:translation", mono=True)
    assert [s for s, _ in trans] == [0, 1, 2]  # one pose per step on the "step" timeline
    np.testing.assert_allclose([v for _, v in trans], np.array(record["positions"][:3]), atol=1e-5)
    for key in ("front", "down"):
        fmt = _column(ents[f"/images/{key}"], "Image:format", mono=True)
        buf = _column(ents[f"/images/{key}"], "Image:buffer", mono=True)
        assert [s for s, _ in fmt] == [0, 1, 2]
        assert all((f["width"], f["height"]) == (16, 16) for _, f in fmt)
        for (s, b) in buf:
            np.testing.assert_array_equal(np.asarray(b, np.uint8).reshape(16, 16, 3), frames[s][key])
    dist = _column(ents["/plots/distance"], "Scalars:scalars", mono=True)
    assert [s for s, _ in dist] == [0, 1, 2]
    np.testing.assert_allclose([v for _, v in dist], [d["distance"] for d in record["decisions"]])
    lines = _column(ents["/log"], "TextLog:text", mono=True)
    assert [s for s, _ in lines] == [0, 1, 2]
    for (s, text), action in zip(lines, ACTIONS):
        assert f"action={action}" in text and f"step {s}:" in text
    assert "parse_failed" in lines[1][1]
    levels = [v for _, v in _column(ents["/log"], "TextLog:level", mono=True)]
    assert levels == ["INFO", "WARN", "INFO"]
    steps = set()
    for entries in ents.values():
        for chunk, rb in entries:
            if "step" in chunk.timeline_names:
                steps |= set(rb.column("step").to_pylist())
    assert steps == {0, 1, 2}


def test_waypoints_in_world_frame(written):
    _, _, record, _, ents = written
    pts = _column(ents["/world/waypoints/points"], "Points3D:positions")
    assert [s for s, _ in pts] == [0, 1, 2]
    for s, v in pts:
        expected = body_to_world(np.asarray(record["decisions"][s]["waypoints_body"]),
                                 np.asarray(record["positions"][s]), np.asarray(record["orientations"][s]))
        np.testing.assert_allclose(np.asarray(v), expected, atol=1e-4)


def test_properties_and_documents(written):
    _, _, record, _, ents = written
    props = ents["/__properties/episode"]
    rb = props[0][1]
    assert rb.column("end_reason").to_pylist() == [["stop"]]
    assert rb.column("success").to_pylist() == [[True]]
    assert rb.column("instruction").to_pylist() == [["Fly to the red car on the road."]]
    doc = _column(ents["/episode"], "TextDocument:text", mono=True)[0][1]
    assert "red car" in doc and "stop" in doc
    assert [v for _, v in _column(ents["/__properties"], "RecordingInfo:name", mono=True)] == ["test_seen/ep0"]


def test_two_threads_write_separate_files(tmp_path):
    world, tid = _world()
    jobs = [(tmp_path / f"ep{i}.rrd", *_record(world, tid, seed=i)) for i in (1, 2)]
    errors = []

    def work(path, record, frames):
        try:
            record_episode(path, record, world=world, frames=frames, blueprint=False)
        except BaseException as e:  # noqa: BLE001 - pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=job) for job in jobs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    ids = set()
    for path, record, frames in jobs:
        reader = RrdReader(path)
        (rec,) = reader.recordings()
        assert not reader.blueprints()
        ids.add(rec.recording_id)
        ents = _read(path)
        dist = _column(ents["/plots/distance"], "Scalars:scalars", mono=True)
        np.testing.assert_allclose([v for _, v in dist], [d["distance"] for d in record["decisions"]])
        buf = _column(ents["/images/front"], "Image:buffer", mono=True)
        np.testing.assert_array_equal(np.asarray(buf[0][1], np.uint8).reshape(16, 16, 3), frames[0]["front"])
    assert len(ids) == 2


def test_minimal_record_without_world_or_frames(tmp_path):
    record = {"id": "m", "split": "val", "success": False, "positions": [[0, 0, -5], [1, 0, -5]],
              "target": [5, 0, 0], "decisions": [{"action": "forward", "waypoints_body": None, "parse_ok": False,
                                                  "distance": 4.0}]}
    ents = _read(record_episode(tmp_path / "m.rrd", record))
    assert "/world/uav" in ents and "/images/front" not in ents and "/world/obstacles" not in ents
    assert _column(ents["/world/uav"], "Transform3D:quaternion", mono=True)[0][1] == [0.0, 0.0, 0.0, 1.0]
    assert [v for _, v in _column(ents["/plots/distance"], "Scalars:scalars", mono=True)] == [4.0]


def test_failure_leaves_no_file(tmp_path):
    record = {"id": "bad", "positions": [[0, 0, -5], [1, 0, -5]], "decisions": [{"waypoints_body": [[1, 2]]}]}
    with pytest.raises(ValueError):
        record_episode(tmp_path / "bad.rrd", record)
    assert not list(tmp_path.iterdir())


def test_should_record():
    assert all(should_record("all", i, s) for i in range(3) for s in (True, False))
    assert not any(should_record("none", i, s) for i in range(3) for s in (True, False))
    assert should_record("failures", 0, False) and not should_record("failures", 0, True)
    assert [should_record("first:2", i, True) for i in range(4)] == [True, True, False, False]
    assert not should_record("first:0", 0, False)
    for bad in ("some", "first:", "first:x", "first:-1", "", "failure"):
        with pytest.raises(ValueError, match="record policy"):
            should_record(bad, 0, True)


def test_target_highlight(written):
    _, world, _, _, ents = written
    assert _column(ents["/world/target"], "Points3D:labels", mono=True)[0][1] == "target: red car"
    lo, hi = world.object_bounds(world.object_ids()[0])
    centre = np.asarray(_column(ents["/world/target/bounds"], "Boxes3D:centers", mono=True)[0][1])
    np.testing.assert_allclose(centre, (lo + hi) / 2, atol=1e-4)
    assert set(_column(ents["/world/objects/target"], "Boxes3D:labels")[0][1]) == {"red car"}
