"""The compile suite's bookkeeping (dbfly-bench bench.suites=[compile]); its timings are the suite's, never a test's."""
import math

import pytest
import yaml

from dbfly.bench.compile_bench import bench_compile, break_even_steps, compile_parts
from test_platform import CONF


def test_break_even_is_the_overhead_over_the_saving_per_step():
    # 120 s of compiling, 0.25 s -> 0.20 s a step: 120 / 0.05 = 2,400 steps
    assert break_even_steps(120.0, 0.25, 0.20) == pytest.approx(2400.0)
    assert break_even_steps(120.0, 0.20, 0.25) == math.inf  # a slower compiled step never pays off
    assert break_even_steps(120.0, 0.20, 0.20) == math.inf


def test_unknown_parts_are_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown \['vision_tower'\]"):
        compile_parts(object(), ["vision_tower"])


def test_the_suite_measures_the_default_recipes_architecture():
    """The sizes handed to the suite are model=tiny's under its default recipe: conf/model/tiny.yaml's size with the
    model.size of the recipe it derives from (conf/recipe/grounded.yaml: the conv patch stem), read from those files."""
    from dbfly.cli.bench import SUITES, _default_recipe_size

    tiny = yaml.safe_load((CONF / "model" / "tiny.yaml").read_text())["size"]
    grounded = yaml.safe_load((CONF / "recipe" / "grounded.yaml").read_text())["model"]["size"]
    assert "compile" in SUITES
    assert _default_recipe_size() == {**tiny, **grounded}


def test_with_nothing_compiled_the_two_copies_train_identically():
    """The side-by-side bookkeeping: with no part compiled, the 'compiled' copy is an independent copy of the eager
    model stepping on the same batches with its own optimizer, so their losses agree exactly at the first and the
    last step (shared weights would be stepped twice and part by the last step)."""
    size = {**yaml.safe_load((CONF / "model" / "tiny.yaml").read_text())["size"], "patch_stem": "conv",
            "patch_init": "random"}
    out = bench_compile(size, steps=2, warmup_steps=1, batch_size=2, parts=())
    assert out["parts"] == [] and out["steps"] == 2 and out["warmup_steps"] == 1
    assert out["first_loss_abs_diff"] == 0.0 and out["last_loss_abs_diff"] == 0.0
    assert out["eager_step_ms"] > 0 and out["compiled_step_ms"] > 0
    assert out["speedup"] == pytest.approx(out["eager_step_ms"] / out["compiled_step_ms"])
