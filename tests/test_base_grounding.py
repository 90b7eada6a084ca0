"""Held-out grounding of pretrained bases, paired by question (`dbfly-eval grounding`): the paired difference and
its McNemar p by hand, each base's accuracy against the pretraining's own scorer on the same questions, and the
refusals (bases whose held-out questions differ, a directory that is no base)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dbfly.evaluation.base_grounding import accuracy_with_interval, compare_bases, heldout_questions, paired_accuracy
from dbfly.model.pretrain import ensure_pretrained_tiny
from dbfly.model.pretrain_scoring import answer_questions, grounding_accuracy

TINY_PRE = {"worlds": 2, "poses_per_world": 5, "questions_per_view": 2, "heldout_worlds": 1, "heldout_questions": 4,
            "epochs": 1, "batch_size": 4, "workers": 1}


def test_paired_accuracy_by_hand():
    a = np.array([1, 1, 1, 1, 1, 0, 1, 0], dtype=bool)
    b = np.array([0, 0, 0, 0, 0, 0, 1, 0], dtype=bool)
    r = paired_accuracy(a, b, n_boot=500)
    assert (r["a"], r["b"], r["diff"]) == (75.0, 12.5, 62.5)
    assert (r["only_a"], r["only_b"]) == (5, 0)
    assert r["p_value"] == pytest.approx(2 / 2**5)  # every discordant question on a's side: 2 * (1/2)^5
    assert r["ci"][0] <= 62.5 <= r["ci"][1] and r["ci"][0] > 0
    same = paired_accuracy(a, a)
    assert same["diff"] == 0.0 and same["p_value"] == 1.0 and same["ci"] == [0.0, 0.0]
    acc = accuracy_with_interval(np.array([1, 0, 0, 0], dtype=bool))
    assert acc["accuracy"] == 25.0 and acc["n"] == 4 and 0.0 <= acc["ci"][0] <= 25.0 <= acc["ci"][1] <= 100.0
    with pytest.raises(ValueError, match="same questions"):
        paired_accuracy(a, b[:3])


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bases")
    quiet = dict(log=lambda *_: None)
    one = ensure_pretrained_tiny(tmp, 64, {"seed": 0}, TINY_PRE, **quiet)
    longer = ensure_pretrained_tiny(tmp, 64, {"seed": 0}, {**TINY_PRE, "worlds": 3}, **quiet)
    other_seed = ensure_pretrained_tiny(tmp, 64, {"seed": 0}, {**TINY_PRE, "seed": 1}, **quiet)
    return one, longer, other_seed


def test_compare_bases_pairs_every_heldout_question(bases):
    one, longer, _ = bases
    res = compare_bases([longer, one], n_boot=200, log=lambda *_: None)
    settings = json.loads((one / "pretrain_report.json").read_text())["settings"]
    samples, views = heldout_questions(settings, 64)
    # every question of the held-out world, not the report's draw of 4
    assert res["questions"] == len(samples) > TINY_PRE["heldout_questions"]
    from dbfly.model.loading import load_model_and_processor

    correct = {}
    for base in (one, longer):  # each base's accuracy, as the pretraining's own scorer gives it on the same questions
        model, processor = load_model_and_processor(base, dtype="float32", device="cpu")
        answers = answer_questions(model, processor, samples, views)
        correct[base] = np.array([a == s.answer for a, s in zip(answers, samples)])
        own = grounding_accuracy(answers, samples)
        assert res["per_base"][str(base)]["all"]["accuracy"] == pytest.approx(100.0 * own["exact_match"])
        for kind, r in own["by_kind"].items():
            assert res["per_base"][str(base)]["by_kind"][kind]["accuracy"] == pytest.approx(100.0 * r["accuracy"])
            assert res["majority_answer"][kind] == pytest.approx(100.0 * r["majority_answer_accuracy"])
    p = res["paired"]["all"]
    assert p["a"] == pytest.approx(res["per_base"][str(longer)]["all"]["accuracy"])
    assert p["diff"] == pytest.approx(p["a"] - p["b"])
    c_long, c_one = correct[longer], correct[one]  # the discordant questions, from the answers themselves
    assert (p["only_a"], p["only_b"]) == (int((c_long & ~c_one).sum()), int((~c_long & c_one).sum()))
    assert sum(r["n"] for r in res["paired"]["by_kind"].values()) == len(samples)


def test_compare_bases_refuses_what_cannot_be_paired(bases, tmp_path):
    one, _, other_seed = bases
    with pytest.raises(ValueError, match="held-out questions differ"):
        compare_bases([one, other_seed], log=lambda *_: None)
    with pytest.raises(ValueError, match="not a pretrained tiny base"):
        compare_bases([tmp_path], log=lambda *_: None)
    with pytest.raises(ValueError, match="one base or two"):
        compare_bases([one, one, one], log=lambda *_: None)


def test_cli_grounding_prints_and_writes_the_comparison(bases, tmp_path):
    one, longer, _ = bases
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "grounding", f"+bases=[{longer},{one}]",
                        "eval.n_boot=100", "tracking=none", f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((tmp_path / "run" / "grounding.json").read_text())
    assert res["bases"] == [str(longer), str(one)] and "paired" in res
    assert "| all |" in r.stdout and "McNemar" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", "grounding", "tracking=none",
                          f"hydra.run.dir={tmp_path / 'run2'}"], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "+bases=" in (bad.stderr + bad.stdout)
