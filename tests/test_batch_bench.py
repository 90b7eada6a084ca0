"""dbfly-bench bench.suites=[batch]: fine-tuning steps per (batch size, threads), side by side."""
import pytest
import yaml

from dbfly.bench.batch_bench import bench_batch_size, per_sample_speedup
from test_platform import CONF


def test_per_sample_speedup_is_the_ratio_of_times_per_sample():
    # 8 samples in 160 ms (20 ms each) against 16 in 240 ms (15 ms each): 20 / 15 = 4/3 more samples a second
    assert per_sample_speedup(160 / 8, 240 / 16) == pytest.approx(4 / 3)
    assert per_sample_speedup(20.0, 40.0) == pytest.approx(0.5)


def test_the_batch_suite_times_every_setting_from_one_set_of_weights():
    """Every (batch size, threads) pair is a row; the first is the ratios' base; at one batch size the copies for
    the two thread counts take the same first batch from the same weights, so their first losses agree (up to the
    order of float sums across threads), and a larger batch holds other samples, so its first loss differs."""
    from dbfly.cli.bench import SUITES

    size = yaml.safe_load((CONF / "model" / "tiny.yaml").read_text())["size"]
    out = bench_batch_size(size, batch_sizes=(2, 4), threads=(1, 2), steps=2, warmup_steps=1)
    assert "batch" in SUITES
    rows = out["settings"]
    assert [(r["batch_size"], r["threads"]) for r in rows] == [(2, 1), (2, 2), (4, 1), (4, 2)]
    assert rows[0]["samples_per_s_vs_first"] == 1.0
    for r in rows:
        assert r["step_ms"] > 0
        assert r["ms_per_sample"] * r["batch_size"] == pytest.approx(r["step_ms"])
        assert r["samples_per_s_vs_first"] == pytest.approx(rows[0]["ms_per_sample"] / r["ms_per_sample"])
    assert rows[0]["first_loss"] == pytest.approx(rows[1]["first_loss"], rel=1e-5)
    assert rows[2]["first_loss"] == pytest.approx(rows[3]["first_loss"], rel=1e-5)
    assert rows[0]["first_loss"] != pytest.approx(rows[2]["first_loss"], rel=1e-6)


@pytest.mark.parametrize("kw", [{"batch_sizes": ()}, {"threads": (0,)}, {"batch_sizes": (0, 8)}])
def test_the_batch_suite_refuses_empty_or_nonpositive_settings(kw):
    with pytest.raises(ValueError, match="bench.batch"):
        bench_batch_size({}, **kw)
