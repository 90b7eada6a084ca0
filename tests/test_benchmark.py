"""The procedural benchmark, generated and read back through the console script."""
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbfly.data import load_episodes
from dbfly.deliberation import ACTIONS, DIAGNOSES, label_episodes
from dbfly.geometry import quat_to_matrix
from dbfly.sim.scene_io import load_scene

SIZES = {"train": 30, "test": 6, "unobject": 6, "unscene": 6}
CUE = {"It's straight ahead.": "front", "It's down below you.": "down",
       "It's off to the front-left.": "front_left", "It's off to the front-right.": "front_right"}


def dbfly_data(*args, cwd=None, check=True):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.data", *args], capture_output=True, text=True, cwd=cwd)
    if check and r.returncode != 0:
        raise AssertionError(f"dbfly-data {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}")
    return r


def generate(root, seed=0):
    splits = "{" + ",".join(f"{k}:{v}" for k, v in SIZES.items()) + "}"
    return dbfly_data("generate", "benchmark=small", f"data.root={root}", f"benchmark.splits={splits}",
                      f"benchmark.seed={seed}", "benchmark.workers=2", f"hydra.run.dir={root}/_run")


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench") / "b"
    generate(root)
    return root


@pytest.fixture(scope="module")
def episodes(bench):
    return {s: load_episodes(bench, s) for s in SIZES}


def test_split_sizes_and_layout(bench, episodes):
    for split, n in SIZES.items():
        assert len(episodes[split]) == n
        ep = episodes[split][0]
        d = Path(ep.root)
        assert (d / "mark.json").is_file() and (d / "merged_data.json").is_file() and (d / "scene.json").is_file()
        assert len(list((d / "log").glob("*.json"))) == ep.num_frames
    assert (bench / "meta" / "instruction.json").is_file() and (bench / "meta" / "map_spawnarea_info.json").is_file()


def test_spawn_records_resolve_exactly_to_each_target(episodes):
    for split, eps in episodes.items():
        for ep in eps:
            world, meta = load_scene(ep.extras["scene_path"])
            centre = world.object_center(meta["target_object_id"])
            assert ep.extras["target_match_distance"] == pytest.approx(0.0, abs=1e-9)
            np.testing.assert_allclose(ep.target_position, centre, atol=1e-9)


def test_unseen_splits_are_unseen(episodes):
    def cats(eps):
        out = set()
        for ep in eps:
            world, meta = load_scene(ep.extras["scene_path"])
            out.add(world.box_category[list(world.box_id).index(meta["target_object_id"])])
        return out

    def styles(eps):
        return {load_scene(ep.extras["scene_path"])[0].style for ep in eps}

    train_cats = cats(episodes["train"]) | cats(episodes["test"])
    assert not (cats(episodes["unobject"]) & train_cats)
    assert not (styles(episodes["unscene"]) & styles(episodes["train"]))
    assert styles(episodes["test"]) <= styles(episodes["train"]) | {"city", "park", "industrial"}


def test_instruction_cue_matches_start_geometry(episodes):
    pat = re.compile(r"^Fly to the (\w+) ([\w ]+?) ((?:on|near|in|by|beside) [\w ]+)\. (It's .+\.)$")
    for eps in episodes.values():
        for ep in eps:
            m = pat.match(ep.raw_instruction)
            assert m, ep.raw_instruction
            assert CUE[m.group(4)] == ep.prior
            # recompute the start direction by hand: r = R_0^T (p_tar - p_0)
            r = quat_to_matrix(ep.orientations[0]).T @ (ep.target_position - ep.positions[0])
            if r[2] >= math.hypot(r[0], r[1]):
                want = "down"
            else:
                phi = math.degrees(math.atan2(r[1], r[0]))
                want = "front_left" if phi < -30 else "front_right" if phi > 30 else "front"
            assert want == ep.prior


def test_start_pose_ranges(episodes):
    for eps in episodes.values():
        for ep in eps:
            d = np.linalg.norm(ep.positions[0] - ep.target_position)
            assert 19.0 <= d <= 91.0
            assert 5.0 <= -ep.positions[0][2] <= 40.0


def test_target_visible_in_start_view(episodes):
    from dbfly.sim.render import render_views

    for ep in episodes["test"] + episodes["unscene"]:
        world, meta = load_scene(ep.extras["scene_path"])
        front, down = render_views(world, (ep.positions[0], ep.orientations[0]), size=128)
        view = down if ep.prior == "down" else front
        assert np.any(view.object_id == meta["target_object_id"])


def test_expert_reaches_target_without_collision(episodes):
    for eps in episodes.values():
        for ep in eps:
            assert np.linalg.norm(ep.positions[-1] - ep.target_position) <= 10.0
            steps = np.linalg.norm(np.diff(ep.positions, axis=0), axis=1)
            assert 0.5 <= np.median(steps) <= 1.5
            world, _ = load_scene(ep.extras["scene_path"])
            dense = np.concatenate([np.linspace(a, b, 8, endpoint=False) for a, b in zip(ep.positions[:-1], ep.positions[1:])])
            assert not world.obstacle_hit(dense).any()


def test_labels_exercise_every_action_and_most_diagnoses(episodes):
    lab = label_episodes(episodes["train"])
    acts = set(lab.names("action")) - {None}
    diags = set(lab.names("diagnosis")) - {None}
    assert acts == set(ACTIONS)
    assert len(diags) >= 6 and {"terminal_converging", "approach_and_contract", "forward_progress"} <= diags
    assert set(DIAGNOSES) >= diags


def test_generation_is_deterministic(bench, tmp_path):
    other = tmp_path / "again"
    generate(other)
    for rel in ("meta/instruction.json", "meta/map_spawnarea_info.json"):
        assert (bench / rel).read_bytes() == (other / rel).read_bytes()
    a = sorted(p.relative_to(bench) for p in bench.glob("test/*/*/merged_data.json"))
    assert a == sorted(p.relative_to(other) for p in other.glob("test/*/*/merged_data.json"))
    for rel in a:
        assert (bench / rel).read_bytes() == (other / rel).read_bytes()


def test_stats_command(bench, tmp_path):
    r = dbfly_data("stats", f"data.root={bench}", f"hydra.run.dir={tmp_path}")
    stats = json.loads((tmp_path / "label_stats.json").read_text())
    eps = load_episodes(bench, "train")
    assert stats["train"]["samples"] == sum(e.num_frames - 1 for e in eps)
    assert stats["train"]["episodes"] == SIZES["train"]
    assert stats["test"]["target_visible_at_start"]["share"] == 1.0
    acts = stats["train"]["labels_kept"]["action"]
    assert sum(acts.values()) == stats["train"]["kept"]
    s = stats["train"]["sampling"]
    assert s["after"]["forward"] == math.floor(0.5 * s["before"]["forward"] + 0.5)
    assert "== train" in r.stdout and "after sampling" in r.stdout


def test_preview_command(bench, tmp_path):
    from PIL import Image

    dbfly_data("preview", f"data.root={bench}", f"hydra.run.dir={tmp_path}", "preview.split=test", "preview.frames=4")
    png = list(tmp_path.glob("preview_*.png"))
    assert len(png) == 1
    im = Image.open(png[0])
    assert im.width >= 4 * 128 and im.height >= 2 * 128


def test_export_llamafactory(bench, tmp_path):
    dbfly_data("export", "format=llamafactory", f"data.root={bench}", "variant=full", "data.split=test",
               f"hydra.run.dir={tmp_path}")
    out = tmp_path / "llamafactory"
    info = json.loads((out / "dataset_info.json").read_text())
    entry = info["dbfly_full_test"]
    assert entry["formatting"] == "sharegpt" and entry["columns"]["images"] == "images"
    data = json.loads((out / entry["file_name"]).read_text())
    report = json.loads((tmp_path / "export.json").read_text())
    assert len(data) == report["sampling"]["sampling"]["samples_after"]
    rec = data[0]
    assert rec["messages"][0]["content"].startswith("<image><image>Instruction: ")
    assert json.loads(rec["messages"][1]["content"])["waypoints_body"].__len__() == 5
    assert all(Path(p).is_file() for p in rec["images"]) and len(rec["images"]) == 2


def test_corrupt_episode_named_or_skipped(bench, tmp_path):
    import shutil

    root = tmp_path / "corrupt"
    shutil.copytree(bench / "meta", root / "meta")
    shutil.copytree(bench / "test", root / "test")
    victim = sorted((root / "test").glob("*/*/merged_data.json"))[0]
    victim.write_text(victim.read_text()[:50])  # truncated JSON
    r = dbfly_data("stats", f"data.root={root}", f"hydra.run.dir={tmp_path}/a", check=False)
    assert r.returncode != 0 and str(victim) in (r.stderr + r.stdout)
    dbfly_data("stats", f"data.root={root}", "data.skip_invalid=true", f"hydra.run.dir={tmp_path}/b")
    stats = json.loads((tmp_path / "b" / "label_stats.json").read_text())
    assert stats["test"]["episodes"] == SIZES["test"] - 1
    assert stats["test"]["load_report"]["skipped"]["bad_json"] == 1


def test_a_larger_train_split_leaves_the_test_splits_episode_for_episode(bench, tmp_path):
    # benchmark=small_wide's claim: growing the train split (4x) changes no test episode, so a job trained on it
    # is evaluated on the small benchmark's test splits and dbfly-eval compare pairs the two
    wide = tmp_path / "wide"
    dbfly_data("generate", "benchmark=small_wide", f"data.root={wide}", "benchmark.splits={train:" + str(4 * SIZES["train"])
               + ",test:6,unobject:6,unscene:6}", "benchmark.workers=2", f"hydra.run.dir={wide}/_run")
    assert len(load_episodes(wide, "train")) == 4 * SIZES["train"]
    small_meta, wide_meta = (json.loads((r / "meta" / "instruction.json").read_text()) for r in (bench, wide))
    for split in ("test", "unobject", "unscene"):
        a, b = load_episodes(bench, split), load_episodes(wide, split)
        assert [e.id for e in a] == [e.id for e in b] and len(a) == SIZES[split]
        for ea, eb in zip(a, b):
            for f in ("mark.json", "merged_data.json", "scene.json"):
                assert (Path(ea.root) / f).read_bytes() == (Path(eb.root) / f).read_bytes(), (split, ea.id, f)
            assert small_meta[ea.id] == wide_meta[eb.id]
