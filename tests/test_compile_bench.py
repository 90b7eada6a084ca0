"""The compile suite's bookkeeping (dbfly-bench bench.suites=[compile]); its timings are the suite's, never a test's."""
import math

import pytest

from dbfly.bench.compile_bench import break_even_steps, compile_parts


def test_break_even_is_the_overhead_over_the_saving_per_step():
    # 120 s of compiling, 0.25 s -> 0.20 s a step: 120 / 0.05 = 2,400 steps
    assert break_even_steps(120.0, 0.25, 0.20) == pytest.approx(2400.0)
    assert break_even_steps(120.0, 0.20, 0.25) == math.inf  # a slower compiled step never pays off
    assert break_even_steps(120.0, 0.20, 0.20) == math.inf


def test_unknown_parts_are_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown \['vision_tower'\]"):
        compile_parts(object(), ["vision_tower"])


def test_the_suite_measures_the_default_recipes_architecture():
    """The sizes handed to the suite are model=tiny's under its default recipe (the conv patch stem), read from
    the composed configs rather than copied into the bench."""
    from omegaconf import OmegaConf

    from dbfly.cli.bench import SUITES, _default_recipe_size
    from test_platform import compose_train

    assert "compile" in SUITES
    size = _default_recipe_size()
    assert size == OmegaConf.to_container(compose_train([]).model.size)
    assert size["patch_stem"] == "conv"
