"""The paper's rebalancing (section 5.1): counts derived by hand."""
import numpy as np

from dbfly.data.sampling import no_sampling, rebalance
from dbfly.vocab import ACTION_CODE as A


def make_actions():
    acts = [A["forward"]] * 101 + [A["descend"]] * 3 + [A["forward_left"]] * 20 + [A["align_left_down"]] * 5 + [-1] * 7
    return np.array(acts)


def test_rebalance_counts():
    acts = make_actions()
    kept = acts >= 0
    res = rebalance(acts, kept, seed=42)
    # forward: round(0.5 * 101) = 51 (half up); target = round(0.1 * 51) = 5
    assert res.counts_before["forward"] == 101 and res.counts_after["forward"] == 51
    assert res.target_count == 5
    assert res.counts_after["descend"] == 5  # 3 topped up with 2 draws
    assert res.counts_after["align_left_down"] == 5  # already at target: unchanged
    assert res.counts_after["forward_left"] == 20  # above target: unchanged
    assert res.counts_after["hover"] == 0 and "hover" in res.unfillable
    assert len(res.indices) == 51 + 5 + 20 + 5
    # the forward subset has no duplicates; the top-up draws come from the class itself
    fwd = res.indices[acts[res.indices] == A["forward"]]
    assert len(np.unique(fwd)) == 51
    desc = res.indices[acts[res.indices] == A["descend"]]
    assert set(desc) == set(np.flatnonzero(acts == A["descend"]))
    # excluded samples are never drawn
    assert np.all(acts[res.indices] >= 0)


def test_rebalance_is_deterministic_and_seeded():
    acts = make_actions()
    a, b = rebalance(acts, seed=42), rebalance(acts, seed=42)
    assert np.array_equal(a.indices, b.indices)
    c = rebalance(acts, seed=7)
    assert not np.array_equal(a.indices, c.indices)


def test_rebalance_respects_kept_mask():
    acts = make_actions()
    kept = acts >= 0
    kept[:40] = False  # 40 forward samples excluded upstream
    res = rebalance(acts, kept)
    assert res.counts_before["forward"] == 61
    assert res.counts_after["forward"] == 31  # round(30.5) half up
    assert np.all(kept[res.indices])


def test_no_sampling_keeps_everything_kept():
    acts = make_actions()
    res = no_sampling(acts, acts >= 0)
    assert len(res.indices) == 129 and res.counts_after == res.counts_before
