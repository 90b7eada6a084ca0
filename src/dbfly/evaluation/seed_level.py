"""The seed-level view of a comparison over seeds: one SR difference per run pair (a training seed).

`dbfly-eval compare` pools every episode of every run pair into one paired test. That test sees the episodes'
variance, not the training seed's: two trainings of one recipe at different seeds differ by more than their
episodes' noise, so a pooled p-value can resolve a difference that another draw of seeds would not repeat. Here
each pair is one unit: the mean of the pairs' differences, a Student-t interval over them (df = pairs - 1) and
the exact sign-flip p-value (every assignment of signs to the pairs' differences; with n pairs it is never
below 2 / 2**n, e.g. 0.25 for 3 seeds).

Runs of two rows need not share seeds (or number): the unpaired view (:func:`unpaired_sr`) takes each run's SR
as one draw of its row, the difference of the rows' means with a Welch t-interval (Welch-Satterthwaite df, rounded
down: a slightly wider interval) and the exact two-sided permutation p-value over every way of dealing the runs'
SRs into groups of the two rows' sizes."""
from __future__ import annotations

import itertools
import math
import statistics
from typing import Sequence

from ..vocab import EVAL_SPLITS
from .metrics import load_records

# Two-sided 95% Student t quantiles t_{0.975, df}, df = 1..30.
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)
_Z975 = 1.959963984540054


def t975(df: int) -> float:
    """t_{0.975, df}: the table for df <= 30, the Cornish-Fisher expansion beyond (error < 1e-4)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z, v = _Z975, float(df)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3))


def sign_flip_p(diffs: Sequence[float]) -> float:
    """Exact two-sided sign-flip p-value of mean(diffs) = 0: the share of the 2**n sign assignments whose |sum| is at
    least the observed |sum|."""
    d = [abs(float(x)) for x in diffs]
    if not d:
        raise ValueError("sign-flip test needs at least one difference")
    observed = abs(sum(float(x) for x in diffs))
    hits = sum(abs(sum(s * x for s, x in zip(signs, d))) >= observed - 1e-9
               for signs in itertools.product((1, -1), repeat=len(d)))
    return hits / 2 ** len(d)


def seed_summary(diffs: Sequence[float]) -> dict:
    """Mean of the pairs' differences, its t interval (None for one pair) and the sign-flip p-value."""
    d = [float(x) for x in diffs]
    m = statistics.fmean(d)
    ci = None
    if len(d) > 1:
        half = t975(len(d) - 1) * statistics.stdev(d) / math.sqrt(len(d))
        ci = [m - half, m + half]
    return {"pairs": len(d), "diffs": d, "mean": m, "t_interval": ci, "sign_flip_p": sign_flip_p(d),
            "smallest_possible_p": 2 / 2 ** len(d) if d else None}


def welch_df(var_a: float, n_a: int, var_b: float, n_b: int) -> float:
    """Welch-Satterthwaite degrees of freedom of mean(a) - mean(b) from the sample variances."""
    qa, qb = var_a / n_a, var_b / n_b
    if qa + qb == 0:
        return float(n_a + n_b - 2)  # both rows constant: no spread to weigh, the pooled df
    return (qa + qb) ** 2 / (qa ** 2 / (n_a - 1) + qb ** 2 / (n_b - 1))


def permutation_p(a: Sequence[float], b: Sequence[float]) -> tuple[float, int]:
    """Exact two-sided permutation p-value of mean(a) - mean(b) = 0 (the share of the C(n_a + n_b, n_a) ways of
    dealing the pooled values into groups of those sizes whose |difference of means| reaches the observed one), and
    that number of ways."""
    pooled = [float(x) for x in a] + [float(x) for x in b]
    na, total = len(a), sum(pooled)
    observed = abs(statistics.fmean(a) - statistics.fmean(b))
    hits = ways = 0
    for idx in itertools.combinations(range(len(pooled)), na):
        sa = sum(pooled[i] for i in idx)
        ways += 1
        hits += abs(sa / na - (total - sa) / (len(pooled) - na)) >= observed - 1e-9
    return hits / ways, ways


def unpaired_summary(a: Sequence[float], b: Sequence[float]) -> dict:
    """Row a's runs against row b's, unpaired: their means, the difference, a Welch t-interval and the exact
    permutation p. Each row needs two runs (a variance); the exact test enumerates at most 20 runs in all."""
    a, b = [float(x) for x in a], [float(x) for x in b]
    if len(a) < 2 or len(b) < 2:
        raise ValueError(f"unpaired seed level: each row needs at least 2 runs, got {len(a)} and {len(b)}")
    if len(a) + len(b) > 20:
        raise ValueError(f"unpaired seed level: the exact permutation test enumerates at most 20 runs in all, "
                         f"got {len(a)} + {len(b)}")
    va, vb = statistics.variance(a), statistics.variance(b)
    diff = statistics.fmean(a) - statistics.fmean(b)
    df = welch_df(va, len(a), vb, len(b))
    half = t975(max(1, math.floor(df))) * math.sqrt(va / len(a) + vb / len(b))
    p, ways = permutation_p(a, b)
    return {"runs_a": len(a), "runs_b": len(b), "sr_a": a, "sr_b": b, "mean_a": statistics.fmean(a),
            "mean_b": statistics.fmean(b), "diff": diff, "welch_df": df, "t_interval": [diff - half, diff + half],
            "permutation_p": p, "assignments": ways}


def _success_rate(records: Sequence[dict]) -> float:
    return 100.0 * sum(bool(r["success"]) for r in records) / len(records)


def _loaded(dirs: Sequence[str]) -> list[dict]:
    return [load_records(d) for d in dirs]


def common_splits(*rows: Sequence[dict]) -> list[str]:
    """The splits every run of every row has (loaded records, {split: records})."""
    return sorted(set.intersection(*(set(r) for row in rows for r in row)))


def sr_by_run(recs: Sequence[dict], splits: Sequence[str]) -> dict:
    """{split: [SR of each run]} over `splits`, plus ``overall`` over the evaluation splits among them (each run's
    episodes pooled). Both rows of a comparison take the same `splits`, so their overall pools the same splits."""
    out = {s: [_success_rate(r[s]) for r in recs] for s in splits}
    pooled = [s for s in EVAL_SPLITS if s in splits]
    if len(pooled) > 1:
        out["overall"] = [_success_rate([x for s in pooled for x in r[s]]) for r in recs]
    return out


def seed_level_sr(a_dirs: Sequence[str], b_dirs: Sequence[str]) -> dict:
    """{split: seed_summary of SR(a_k) - SR(b_k)} for the splits every run has, plus ``overall`` over the
    evaluation splits (each pair's episodes pooled)."""
    if len(a_dirs) != len(b_dirs) or not a_dirs:
        raise ValueError(f"seed level: a and b need the same number of runs, got {len(a_dirs)} and {len(b_dirs)}")
    ra, rb = _loaded(a_dirs), _loaded(b_dirs)
    splits = common_splits(ra, rb)
    sa, sb = sr_by_run(ra, splits), sr_by_run(rb, splits)
    return {s: seed_summary([x - y for x, y in zip(sa[s], sb[s])]) for s in sa}


def unpaired_sr(a_dirs: Sequence[str], b_dirs: Sequence[str]) -> dict:
    """{split: unpaired_summary of the runs' SRs} for the splits every run of both rows has (and ``overall``):
    rows of any seeds and sizes, each run one draw."""
    ra, rb = _loaded(a_dirs), _loaded(b_dirs)
    splits = common_splits(ra, rb)
    sa, sb = sr_by_run(ra, splits), sr_by_run(rb, splits)
    return {s: unpaired_summary(sa[s], sb[s]) for s in sa}
