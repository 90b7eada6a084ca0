"""Direction prior dropout (train.prior_dropout): a seeded share of the training prompts show another prior."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dbfly.data.prior_dropout import check_prior_dropout, drop_priors, other_prior
from dbfly.data.samples import Sample
from dbfly.model.datamodule import DBFlyDataModule, sample_messages
from dbfly.variants import get_variant
from dbfly.vocab import DIRECTIONS


def _samples(n: int, prior=None) -> list[Sample]:
    return [Sample(episode_index=i // 7, episode_id=f"ep{i // 7}", t=i % 7, instruction=f"Fly to the red car {i}",
                   prior=prior or DIRECTIONS[i % 4], corridor_state="corridor_centered", answer=f'{{"n": {i}}}')
            for i in range(n)]


def test_a_rounded_share_of_the_samples_shows_another_prior_and_nothing_else_changes():
    base = _samples(203)
    out, rep = drop_priors(base, 0.3, seed=5)
    changed = [i for i, (a, b) in enumerate(zip(base, out)) if a != b]
    assert len(out) == 203 and len(changed) == rep["replaced"] == 61  # round(0.3 * 203) = round(60.9)
    for a, b in zip(base, out):
        if a.prior != b.prior:
            assert b.prior in DIRECTIONS
        assert dataclasses.replace(b, prior=a.prior) == a  # answer, corridor state, instruction, frame: as labelled
    pairs = [f"{base[i].prior}->{out[i].prior}" for i in changed]
    assert rep["changed"] == {k: pairs.count(k) for k in sorted(set(pairs))} and rep["samples"] == 203


def test_the_draw_is_seeded_and_the_salt_separates_the_dagger_rounds():
    base = _samples(120)
    a, _ = drop_priors(base, 0.5, seed=1)
    assert a == drop_priors(base, 0.5, seed=1)[0]
    assert a != drop_priors(base, 0.5, seed=2)[0] and a != drop_priors(base, 0.5, seed=1, salt=1)[0]


def test_no_dropout_returns_the_samples_as_they_are():
    base = _samples(10)
    out, rep = drop_priors(base, 0.0, seed=0)
    assert out == base and rep == {"fraction": 0.0, "samples": 10, "replaced": 0}


def test_the_shown_prior_is_uniform_over_the_other_three():
    rng = np.random.default_rng(0)
    shown = [other_prior("front", rng) for _ in range(6000)]
    assert "front" not in shown
    for d in ("front_left", "front_right", "down"):
        assert abs(shown.count(d) / 6000 - 1 / 3) < 0.03  # ~5 standard errors (sqrt(2/9/6000) = 0.006)


@pytest.mark.parametrize("bad", [1.0, -0.1, "half", None])
def test_a_share_outside_0_1_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="train.prior_dropout"):
        check_prior_dropout(bad)
    with pytest.raises(ValueError, match="train.prior_dropout"):
        DBFlyDataModule("unused", get_variant("full"), None, 0, 64, prior_dropout=bad)


def test_an_unknown_prior_is_refused():
    with pytest.raises(ValueError, match="'up'"):
        other_prior("up", np.random.default_rng(0))


def test_the_datamodule_drops_priors_in_the_training_prompts_only(tiny_bench):
    def dm(f):
        d = DBFlyDataModule(str(tiny_bench), get_variant("full"), None, 0, 64, val_fraction=0.25, prior_dropout=f)
        d.setup("fit")
        return d

    plain, dropped = dm(0.0), dm(0.5)
    assert "prior_dropout" not in plain.report and dropped.val_set.samples == plain.val_set.samples
    a, b = plain.train_set.samples, dropped.train_set.samples
    changed = [i for i in range(len(a)) if a[i].prior != b[i].prior]
    assert len(a) == len(b) and len(changed) == round(0.5 * len(a)) == dropped.report["prior_dropout"]["replaced"] > 0
    assert all(a[i].answer == b[i].answer and a[i].corridor_state == b[i].corridor_state for i in range(len(a)))
    i = changed[0]
    text = sample_messages(b[i], get_variant("full"), b[i].answer)[-2]["content"][-1]["text"]
    assert f"Initial direction prior: {b[i].prior}." in text and f"prior: {a[i].prior}." not in text
