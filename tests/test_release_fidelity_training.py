"""Issue 14, items 7 and 8: the rebalancing draw has its own seed (data.sampling_seed, 42 as in
the paper), independent of the training seed; train=paper trains on the whole train split."""
import json
import subprocess
import sys

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from dbfly.cli.common import CONFIG_DIR, sampling_seed
from dbfly.data.samples import build_samples
from dbfly.data.uav_vln_fov import load_episodes
from dbfly.model.datamodule import DBFlyDataModule


def train_cfg(*overrides):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("train_app", overrides=list(overrides))


def datamodule(root, **kw):
    dm = DBFlyDataModule(str(root), __import__("dbfly.variants", fromlist=["x"]).get_variant("full"), None, 0, 64, **kw)
    dm.setup("fit")
    return dm


def keys(ds):
    return [(s.episode_id, s.t, s.answer) for s in ds.samples]


# --- item 7 -------------------------------------------------------------------------------------
def test_sampling_seed_defaults_to_the_papers_42_whatever_the_training_seed():
    assert sampling_seed(train_cfg("seed=7")) == 42
    assert sampling_seed(train_cfg("seed=7", "data=uav_vln_fov")) == 42
    assert sampling_seed(train_cfg("seed=7", "data.sampling_seed=3")) == 3


def test_training_seeds_train_on_the_same_rebalanced_samples(tiny_bench):
    eps = load_episodes(tiny_bench, "train")
    paper_draw = build_samples(eps, "full", seed=42)  # the paper's rebalancing: seed 42
    a = datamodule(tiny_bench, seed=1, sampling_seed=42, val_fraction=0.25)
    b = datamodule(tiny_bench, seed=7, sampling_seed=42, val_fraction=0.25)
    assert keys(a.train_set) == keys(b.train_set) and keys(a.val_set) == keys(b.val_set)
    assert [s.answer for s in a.sample_set.samples] == [s.answer for s in paper_draw.samples]
    assert np.array_equal(a.sample_set.selection.indices, paper_draw.selection.indices)
    # another sampling seed draws another rebalanced set (the forward half kept differs)
    c = datamodule(tiny_bench, seed=1, sampling_seed=3, val_fraction=0.25)
    assert not np.array_equal(c.sample_set.selection.indices, a.sample_set.selection.indices)


def test_dbfly_data_stats_draws_with_the_sampling_seed(tiny_bench, tmp_path):
    def stats(run, *extra):
        r = subprocess.run([sys.executable, "-m", "dbfly.cli.data", "stats", f"data.root={tiny_bench}", "data.split=train",
                            f"hydra.run.dir={run}", *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr
        return json.loads((run / "label_stats.json").read_text())

    a, b = stats(tmp_path / "a", "seed=1"), stats(tmp_path / "b", "seed=7")
    assert a["train"]["sampling"] == b["train"]["sampling"] and a["_config"]["sampling_seed"] == 42


# --- item 8 -------------------------------------------------------------------------------------
def test_paper_recipe_trains_on_every_train_episode(tiny_bench):
    assert train_cfg("model=qwen3vl_8b", "model.path=/nowhere").train.val_fraction == 0.0  # train=paper
    assert train_cfg().train.val_fraction == pytest.approx(0.05)  # model=tiny: a CPU-sized held-out slice
    dm = datamodule(tiny_bench, val_fraction=0.0)
    ids = {e.id for e in load_episodes(tiny_bench, "train")}
    assert {s.episode_id for s in dm.train_set.samples} == ids and len(ids) == 8  # all 8 train episodes
    assert len(dm.val_set) == 0 and dm.val_episode_ids == [] and dm.val_dataloader() == []


def test_closed_loop_validation_without_a_held_out_slice_is_refused(tiny_bench, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.train", f"data.root={tiny_bench}", "tracking=none",
                        "model.pretrain.enabled=false", "train.val_fraction=0.0", "train.val_closed_loop=true",
                        f"paths.cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "train.val_fraction > 0" in r.stderr
