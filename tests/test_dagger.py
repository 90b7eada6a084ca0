"""DAgger (train.dagger_rounds): relabelling the learner's visited states with the expert,
the skips and their counts, the subsampling cap, determinism, and dbfly-train end to end."""
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dbfly.data import load_episodes
from dbfly.data.uav_vln_fov import load_frame_images
from dbfly.deliberation import label_episode
from dbfly.model.dagger import (SKIP_REASONS, aggregate, dagger_settings, even_subsample, limit_new_samples,
                                relabel_round, round_episode_ids, visited_states)
from dbfly.prompting import serialize_answer
from dbfly.sim.expert import ExpertPlanningError, plan_expert
from dbfly.sim.scene_io import load_scene
from dbfly.variants import get_variant

FULL = get_variant("full")


@pytest.fixture(scope="module", autouse=True)
def renderer():
    from dbfly.data.uav_vln_fov import set_scene_renderer
    from dbfly.sim.scene_io import scene_renderer

    prev = set_scene_renderer(scene_renderer(64))
    yield
    set_scene_renderer(prev)


@pytest.fixture(scope="module")
def train_eps(tiny_bench):
    return load_episodes(tiny_bench, "train")


def episode(train_eps, prior="front", min_frames=20):
    return next(e for e in train_eps if e.prior == prior and len(e.positions) >= min_frames)


def record(ep, positions, orientations, collided_at=None):
    """A flight record as the rollout engine writes it: poses, one decision per flight."""
    n = len(positions)
    return {"id": ep.id, "positions": np.asarray(positions), "orientations": np.asarray(orientations),
            "decisions": [{"t": i, "collided": i == collided_at} for i in range(n - 1)]}


class Recording:
    """plan_expert, remembering its output per start position (and failing where told)."""

    def __init__(self, fail_at=()):
        self.plans, self.fail_at = {}, [np.asarray(p) for p in fail_at]

    def __call__(self, world, position, yaw, target, rng):
        if any(np.allclose(position, p) for p in self.fail_at):
            raise ExpertPlanningError("told to fail")
        out = plan_expert(world, position, yaw, target, rng)
        self.plans[tuple(np.round(position, 9))] = out
        return out


def test_relabelled_states_are_the_label_builder_on_prefix_plus_expert_plan(train_eps):
    ep = episode(train_eps)
    n = 10  # the learner flew exactly the expert's first poses: states ON the expert's trajectory
    planner = Recording()
    rs = relabel_round({ep.id: ep}, [record(ep, ep.positions[:n], ep.orientations[:n])], FULL, "paper", seed=5,
                       states_per_episode=None, planner=planner)
    assert [s["t"] for s in rs.states] == list(range(n)) and rs.visited == n
    kept = [s for s in rs.states if s["outcome"] == "kept"]
    assert len(kept) == rs.kept == len(rs.samples) > 0 and rs.kept + sum(rs.skipped.values()) == n
    for k, (s, sample) in enumerate(zip(kept, rs.samples)):
        t = s["t"]
        plan_pos, plan_ori = planner.plans[tuple(np.round(ep.positions[t], 9))]
        assert np.allclose(plan_pos[0], ep.positions[t])  # plan_expert starts at the state itself
        # by hand: the flown prefix p_0..p_t, then the plan without its duplicated first pose
        traj = dataclasses.replace(ep, positions=np.concatenate([ep.positions[: t + 1], plan_pos[1:]]),
                                   orientations=np.concatenate([ep.orientations[: t + 1], plan_ori[1:]]))
        want = label_episode(traj, "paper", FULL).row(t)
        got = rs.labels.row(int(rs.sample_rows[k]))
        for key in ("corridor_state", "target_direction", "action", "diagnosis", "stop", "excluded", "b_prox", "b_conv"):
            assert got[key] == want[key], (t, key)
        # the waypoints are R_t^T (p_{t+k} - p_t) of the expert's plan from p_t (plan[0] = p_t)
        R = Rotation.from_quat(ep.orientations[t]).as_matrix()  # [x, y, z, w]: body -> world
        fut = plan_pos[np.minimum(np.arange(1, 6), len(plan_pos) - 1)]
        np.testing.assert_allclose(got["waypoints_body"], (fut - ep.positions[t]) @ R, atol=1e-9)
        assert sample.t == t and sample.episode_id == ep.id and rs.episodes[sample.episode_index].positions.shape[0] == \
            t + len(plan_pos)
        assert (sample.instruction, sample.prior) == (ep.instruction, ep.prior)
        assert sample.corridor_state == want["corridor_state"]
        assert sample.answer == serialize_answer(want["target_direction"], want["diagnosis"], want["action"], want["stop"],
                                                 want["waypoints_body"], FULL)


def test_corridor_state_stays_relative_to_the_episode_start(train_eps):
    """A state displaced sideways from the start's axis: beta = atan2(y, x) of R_0^T (p_t - p_0)
    outside B(front) = [-30deg, 30deg] gives a deviation to that side (PROTOCOL section 2)."""
    ep = episode(train_eps, "front")
    R0 = Rotation.from_quat(ep.orientations[0]).as_matrix()
    offsets = {"corridor_right_deviation": (4.0, 5.0, 0.0),  # beta = +51deg
               "corridor_left_deviation": (4.0, -5.0, 0.0),  # beta = -51deg
               "corridor_centered": (6.0, 1.0, 0.0)}  # beta = +9.5deg
    for want, off in offsets.items():
        pos = np.stack([ep.positions[0], ep.positions[0] + R0 @ np.array(off)])
        rs = relabel_round({ep.id: ep}, [record(ep, pos, [ep.orientations[0]] * 2)], FULL, seed=0,
                           states_per_episode=None)
        s = next(s for s in rs.states if s["t"] == 1)
        assert s["corridor_state"] == want, off
        if s["outcome"] == "kept":
            assert next(x for x in rs.samples if x.t == 1).corridor_state == want


def test_collisions_obstacles_and_planning_failures_are_skipped_and_counted(train_eps):
    ep = episode(train_eps)
    n = 12
    pos, ori = ep.positions[:n].copy(), ep.orientations[:n].copy()
    # decision 6's flight collided: poses 7.. come after the collision
    rec = record(ep, pos, ori, collided_at=6)
    assert visited_states(rec)[0].tolist() == list(range(7)) and visited_states(rec)[1] == n - 7
    world = load_scene(ep.extras["scene_path"])[0]
    pos[3] = world.box_center[0]  # a pose inside an obstacle
    rec = record(ep, pos, ori, collided_at=6)
    rs = relabel_round({ep.id: ep}, [rec], FULL, seed=1, states_per_episode=None, planner=Recording(fail_at=[pos[5]]))
    outcome = {s["t"]: s["outcome"] for s in rs.states}
    assert sorted(outcome) == list(range(7))  # no state after the collision is relabelled
    assert outcome[3] == "inside_obstacle" and outcome[5] == "expert_failed"
    rep = rs.report()
    assert rep["skipped"]["post_collision"] == n - 7 and rep["skipped"]["inside_obstacle"] == 1
    assert rep["skipped"]["expert_failed"] == 1 and set(rep["skipped"]) == set(SKIP_REASONS)
    assert rep["states_visited"] == n == rep["kept"] + sum(rep["skipped"].values()) + rep["states_capped"]
    assert rep["relabelled"] == 7 and sum(rep["labels"]["action"].values()) == rep["added"] == rep["kept"]
    # the engine's own collided record: the last pose is the post-collision one
    assert visited_states(record(ep, pos[:5], ori[:5], collided_at=3))[1] == 1


def test_subsampling_cap_and_determinism(train_eps):
    # linspace(0, 19, 8) = 0, 2.71, 5.43, 8.14, 10.86, 13.57, 16.29, 19 -> nearest integers
    assert even_subsample(np.arange(20), 8).tolist() == [0, 3, 5, 8, 11, 14, 16, 19]
    assert even_subsample(np.arange(6), 3).tolist() == [0, 3, 5]  # 2.5 -> 3 (no banker's rounding)
    assert even_subsample(np.arange(5), 8).tolist() == [0, 1, 2, 3, 4] and even_subsample(np.arange(5), None).size == 5
    eps = [e for e in train_eps if len(e.positions) >= 20]
    recs = [record(e, e.positions[:20], e.orientations[:20]) for e in eps]

    def run(seed):
        return relabel_round({e.id: e for e in eps}, recs, FULL, seed=seed, round_=1, states_per_episode=4)

    a, b, c = run(7), run(7), run(8)
    assert all(len([s for s in a.states if s["id"] == e.id]) == 4 for e in eps)
    assert a.capped == 16 * len(eps) and a.visited == 20 * len(eps)
    assert a.states == b.states and a.samples == b.samples  # same seed: same states, same labels
    assert [s["t"] for s in a.states] == [s["t"] for s in c.states]  # the cap is even spacing, not a draw
    assert [x.answer for x in a.samples] != [x.answer for x in c.samples]  # the expert's draws follow the seed
    ids = [e.id for e in train_eps]
    held = ids[:2]
    r1 = round_episode_ids(ids, held, 4, seed=42, round_=1)
    assert r1 == round_episode_ids(ids, held, 4, seed=42, round_=1) and len(r1) == 4 and not set(r1) & set(held)
    assert r1 != round_episode_ids(ids, held, 4, seed=42, round_=2)
    assert round_episode_ids(ids, held, 100, seed=0, round_=1) == sorted(set(ids) - set(held))
    # the cap on new samples: a seeded subset, counted, indices still onto the kept episodes
    lim = limit_new_samples(a, 5, seed=0, round_=1)
    assert len(lim.samples) == len(lim.episodes) == 5 and lim.dropped == len(a.samples) - 5
    assert lim.report()["added"] == 5 and sum(lim.report()["labels"]["stop"].values()) == 5
    assert all(lim.episodes[s.episode_index].extras["dagger_state"] == s.t for s in lim.samples)
    assert sum(s["outcome"] == "kept" for s in lim.states) == 5 and sum(s["outcome"] == "kept" for s in a.states) == a.kept
    assert sum(s["outcome"] == "dropped_max_samples" for s in lim.states) == lim.dropped


def test_views_render_at_the_visited_pose_and_the_aggregate_indexes(train_eps):
    from dbfly.sim.scene_io import scene_renderer

    ep = episode(train_eps)
    R0 = Rotation.from_quat(ep.orientations[0]).as_matrix()
    pos = np.stack([ep.positions[0], ep.positions[0] + R0 @ np.array([5.0, 2.0, -1.0])])  # off the expert's path
    turned = Rotation.from_euler("z", 0.2) * Rotation.from_quat(ep.orientations[0])  # and yawed 0.2 rad right
    ori = np.stack([ep.orientations[0], turned.as_quat()])
    rs = relabel_round({ep.id: ep}, [record(ep, pos, ori)], FULL, seed=0, states_per_episode=None)
    s = next(x for x in rs.samples if x.t == 1)
    front, down = load_frame_images(rs.episodes[s.episode_index], s.t)
    ref_front, ref_down = scene_renderer(64)(ep.extras["scene_path"], pos[1], ori[1])
    assert np.array_equal(front, ref_front) and np.array_equal(down, ref_down)
    samples, episodes = aggregate(["base"], train_eps, rs.samples, rs.episodes)
    assert samples[0] == "base" and episodes[len(train_eps) + s.episode_index] is rs.episodes[s.episode_index]
    assert all(episodes[x.episode_index].extras.get("dagger_state") == x.t for x in samples[1:])


def test_grounding_labels_of_a_relabelled_state_are_counted_at_the_visited_pose(train_eps):
    """train.grounding with DAgger: the target's pixel shares of a relabelled state come from a render
    at the pose the learner visited (counted here per 32 px square), not from the expert's frame t."""
    from dbfly.model.finetune_grounding import MIN_PIXELS, frame_grounding
    from dbfly.sim.render import render_views

    ep = episode(train_eps)
    R0 = Rotation.from_quat(ep.orientations[0]).as_matrix()
    pos = np.stack([ep.positions[0], ep.positions[0] + R0 @ np.array([8.0, 3.0, 2.0])])  # off the expert's path
    rs = relabel_round({ep.id: ep}, [record(ep, pos, ep.orientations[:1].repeat(2, 0))], FULL, seed=0,
                       states_per_episode=None)
    s = next(x for x in rs.samples if x.t == 1)
    _, dist = frame_grounding(rs.episodes[s.episode_index], s.t, 64, 32)
    world, meta = load_scene(ep.extras["scene_path"])
    views = render_views(world, (pos[1], ep.orientations[0]), size=64)
    counts = np.array([(v.object_id[r:r + 32, c:c + 32] == meta["target_object_id"]).sum() for v in views
                       for r in (0, 32) for c in (0, 32)], float)
    assert counts.sum() >= MIN_PIXELS  # the target in view there, so the shares say where
    assert dist[-1] == 0 and np.allclose(dist[:-1], counts / counts.sum())
    _, expert_dist = frame_grounding(ep, 1, 64, 32)
    assert not np.allclose(dist, expert_dist)  # 8 m ahead and 2 m lower than the expert's frame 1


def test_settings_are_validated_with_the_key_named():
    d = dagger_settings({})
    assert (d.rounds, d.episodes, d.states_per_episode, d.epochs, d.max_samples) == (0, 64, 8, 1, None)
    for key, bad in (("dagger_rounds", -1), ("dagger_rounds", True), ("dagger_rounds", 1.5), ("dagger_episodes", 0),
                     ("dagger_states_per_episode", 0), ("dagger_epochs", 0), ("dagger_max_samples", -3)):
        with pytest.raises(ValueError, match=f"train.{key}"):
            dagger_settings({key: bad})
    assert dagger_settings({"dagger_states_per_episode": None, "dagger_max_samples": 0}).max_samples == 0


@pytest.mark.parametrize("teacher, dropout, mirror", [(False, 0.0, 0.0), (True, 0.5, 0.5)])  # the second: priors, mirror
def test_dbfly_train_with_one_dagger_round(tiny_bench, tmp_path, teacher, dropout, mirror):
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "variant=full", f"data.root={tiny_bench}", "tracking=none",
                        f"paths.cache_dir={tmp_path / 'cache'}", "++model.pretrain.enabled=false", "threads=1",
                        "train.max_train_samples=16", "train.prefetch_workers=1",
                        "+trainer.max_steps=2", "train.batch_size=4", "train.val_fraction=0.25", "train.eval_splits=test",
                        "eval.max_steps=3", "eval.rerun=none", "eval.progress=false", "trainer.enable_progress_bar=false",
                        "trainer.log_every_n_steps=1",
                        "train.dagger_rounds=1", "train.dagger_episodes=3", "train.dagger_states_per_episode=3",
                        f"train.dagger_teacher_stop={str(teacher).lower()}", f"train.prior_dropout={dropout}",
                        f"train.mirror={mirror}", f"hydra.run.dir={run}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    summary = json.loads((run / "train_summary.json").read_text())
    dg = summary["dagger"]
    (rd,) = dg["rounds"]
    recs = [json.loads(x) for x in (run / "dagger" / "round_1" / "records" / "train.jsonl").read_text().splitlines()]
    assert rd["episodes_flown"] == len(recs) == 3 and not {x["id"] for x in recs} & set(summary["data"]["val_episodes"])
    assert rd["states_visited"] == sum(len(x["positions"]) for x in recs)
    assert rd["kept"] + sum(rd["skipped"].values()) + rd["states_capped"] == rd["states_visited"]
    assert rd["relabelled"] == rd["states_visited"] - rd["states_capped"] - rd["skipped"]["post_collision"] <= 3 * 3
    assert rd["added"] == rd["kept"] > 0 and sum(rd["labels"]["action"].values()) == sum(rd["labels"]["stop"].values()) \
        == rd["added"]
    assert dg["base_samples"] == summary["data"]["train_samples"] == 16
    assert dg["aggregate_samples"] == rd["aggregate_samples"] == 16 + rd["added"]
    assert rd["global_step"] >= 1 and set(rd["seconds"]) == {"fly", "relabel", "render", "train"}
    # the new states' views come through the render store (a fresh cache: every visited pose is rendered, once)
    assert rd["prefetch"]["views"] == rd["added"] and rd["prefetch"]["render_store"]["rendered"] == rd["added"]
    states = json.loads((run / "dagger" / "round_1" / "states.json").read_text())
    assert len(states) == rd["relabelled"] and sum(s["outcome"] == "kept" for s in states) == rd["kept"]
    assert (run / "logs" / "dagger_round_1" / "metrics.csv").is_file() and (run / "model" / "config.json").is_file()
    assert (run / "dagger" / "round_1" / "checkpoints" / "last.ckpt").is_file()
    test_recs = (run / "records" / "test.jsonl").read_text().splitlines()
    assert summary["policy_stats"]["decisions"] == sum(json.loads(x)["steps"] for x in test_recs)  # evaluation's alone
    assert "DAgger round 1" in r.stderr + r.stdout
    # the teacher's steps are counted in the round's report, one per decision it replaced in the flights
    taught = sum(d["reason"] == "teacher_after_wrong_stop" for x in recs for d in x["decisions"])
    if teacher:
        assert rd["teacher"].get("teacher_steps", 0) == taught <= rd["teacher"].get("wrong_stops", 0)
        for x in recs:  # a flight ends by a stop only where that stop is right (or the expert had no plan there)
            if x["end_reason"] == "stop":
                at = np.asarray(x["positions"][len(x["decisions"]) - 1])
                assert np.linalg.norm(at - np.asarray(x["target"])) <= 10.0 or rd["teacher"].get("teacher_failed")
    else:
        assert "teacher" not in rd and taught == 0
    # train.prior_dropout: the expert samples' and the round's new samples' prompts alike, each counted
    if dropout:
        assert summary["data"]["prior_dropout"]["replaced"] == round(dropout * 16)
        assert rd["prior_dropout"]["samples"] == rd["added"] and rd["prior_dropout"]["replaced"] == round(dropout * rd["added"])
    else:
        assert "prior_dropout" not in summary["data"] and "prior_dropout" not in rd
    # train.mirror: every training access of both fits counted (batches of 4; the loader may fetch one batch ahead)
    if mirror:
        m, steps = summary["mirror"], summary["global_step"] + rd["global_step"]
        assert m["probability"] == mirror and 4 * steps <= m["accesses"] <= 4 * (steps + 2)
        assert 0 < m["mirrored"] < m["accesses"]
    else:
        assert "mirror" not in summary


def _decimals_of(text: str) -> set[int]:
    """The numbers of decimals printed in an answer's waypoints (after the "waypoints_body" key)."""
    import re

    return {len(m) for m in re.findall(r"-?\d+\.(\d+)", text.split('"waypoints_body"', 1)[1])}


def test_relabelled_answers_keep_the_asked_decimals(train_eps):
    """DAgger's relabelled states are serialized at the run's `decimals` (job=full_decimals1: 1), not the paper's 4."""
    ep = episode(train_eps)
    rec = record(ep, ep.positions[:4], ep.orientations[:4])
    one, four = (relabel_round({ep.id: ep}, [rec], FULL, seed=0, states_per_episode=None, decimals=d) for d in (1, 4))
    assert one.samples and [s.t for s in one.samples] == [s.t for s in four.samples]
    for a, b in zip(one.samples, four.samples):
        assert _decimals_of(a.answer) == {1} and _decimals_of(b.answer) == {4}
        # the same plan: each 1-decimal waypoint is the 4-decimal one rounded (within half a unit of the last digit)
        wa, wb = (np.array(json.loads(s.answer)["waypoints_body"]) for s in (a, b))
        assert np.all(np.abs(wa - wb) <= 0.05 + 1e-9)


def test_dbfly_train_at_one_decimal_decodes_and_relabels_at_one_decimal(tiny_bench, tmp_path):
    """The top-level `decimals` reaches the grammar of constrained decoding in DAgger's flights and in evaluation."""
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", "variant=full", f"data.root={tiny_bench}", "tracking=none",
                        f"paths.cache_dir={tmp_path / 'cache'}", "++model.pretrain.enabled=false", "threads=1",
                        "decimals=1", "train.max_train_samples=16", "train.prefetch_workers=1",
                        "+trainer.max_steps=2", "train.batch_size=4", "train.val_fraction=0.25", "train.eval_splits=test",
                        "eval.max_steps=2", "eval.rerun=none", "eval.progress=false", "trainer.enable_progress_bar=false",
                        "train.dagger_rounds=1", "train.dagger_episodes=2", "train.dagger_states_per_episode=2",
                        f"hydra.run.dir={run}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    texts = [d["raw_text"] for f in (run / "records" / "test.jsonl", run / "dagger" / "round_1" / "records" / "train.jsonl")
             for line in f.read_text().splitlines() for d in json.loads(line)["decisions"]]
    assert texts and all(_decimals_of(t) == {1} for t in texts)
    assert json.loads((run / "config.json").read_text())["decimals"] == 1
    assert json.loads((run / "model" / "dbfly_answer.json").read_text()) == {"decimals": 1}  # recorded with the weights
    # decoded at the paper's 4 decimals, the exported model is refused by name, not silently forced into them
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "policy=vlm", f"model.path={run / 'model'}", "decimals=4",
                        f"data.root={tiny_bench}", "data.split=test", "tracking=none", f"hydra.run.dir={tmp_path / 'four'}"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "trained to answer with 1 decimals" in r.stderr + r.stdout
    assert not (tmp_path / "four" / "records").exists()
    # flown again, the job is decoded at its own decimals, not the invocation's default
    again = tmp_path / "again"
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "reevaluate", f"+run={run}", f"data.root={tiny_bench}",
                        "tracking=none", f"hydra.run.dir={again}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    texts = [d["raw_text"] for line in (again / "records" / "test.jsonl").read_text().splitlines()
             for d in json.loads(line)["decisions"]]
    assert texts and all(_decimals_of(t) == {1} for t in texts)
